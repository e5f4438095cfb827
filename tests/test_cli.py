"""``vishard7-qp`` subcommands write the files of SPEC.md section 6."""

from __future__ import annotations

import csv
import json

import pytest

import vishard7_qp as v7
from vishard7_qp.apps.cli import main


def test_scenarios_lists_all(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in v7.scenarios.names():
        assert name in out


def test_run_writes_summary_log_and_plots(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "man_machine_yaw", "--resolver", "gp", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(v7.simulation.SUMMARY_KEYS) <= set(summary)
    assert summary["scenario"] == "man_machine_yaw" and summary["resolver"] == "gp"
    with (out / "log.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:2] == ["t", "q1"] and "distance_human" in rows[0] and "residual" in rows[0]
    assert len(rows) == 1 + summary["ticks"]
    assert {p.name for p in out.glob("*.png")} >= {"criteria.png", "yaw_split.png", "top_view.png"}
    assert "min distance" in capsys.readouterr().out


def test_compare_writes_table(tmp_path, capsys):
    out = tmp_path / "cmp"
    config = tmp_path / "c.toml"
    config.write_text("[compare]\nsolvers = ['proxsuite']\n")
    assert main(["compare", "man_machine_yaw", "--config", str(config), "--out", str(out)]) == 0
    rows = json.loads((out / "comparison.json").read_text())
    kinds = [r["resolver"] for r in rows]
    assert kinds[:2] == ["gp-sa", "gp"]
    assert all(r["scenario"] == "man_machine_yaw" for r in rows)
    table = (out / "comparison.md").read_text()
    assert "| man_machine_yaw | gp-sa |" in table and "| man_machine_yaw | gp |" in table
    assert (out / "man_machine_yaw_distance.png").is_file()
    assert "gp-sa" in capsys.readouterr().out


def test_compare_prints_one_screen_one_qp_row_per_scenario(tmp_path, capsys):
    """stdout: the table (gp-sa, gp and the first QP backend per scenario) and the file
    list, nothing else; comparison.md keeps every backend's row; stderr a line per
    scenario when it is not a terminal."""
    config = tmp_path / "c.toml"
    config.write_text("[compare]\nsolvers = ['nullspace', 'daqp', 'osqp']\n")
    out = tmp_path / "cmp"
    assert main(["compare", "man_machine_yaw", "machine_machine_yaw", "--config", str(config), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert all(line.startswith("|") or line == "" or line.startswith("written to ") for line in lines), lines
    rows = [line for line in lines if line.startswith("| m")]
    assert [r.split(" | ")[1:3] for r in rows] == [["gp-sa", "none"], ["gp", "none"], ["qp", "nullspace"]] * 2
    assert lines[-1] == f"written to {out}/ (comparison.json, comparison.md, with qp on each of its 3 backends, *.png)"
    assert (out / "comparison.md").read_text().count("| qp |") == 6
    assert captured.err.splitlines() == ["running man_machine_yaw", "running machine_machine_yaw"]


@pytest.mark.parametrize("argv, fragment", [
    (["run", "nowhere"], "unknown scenario 'nowhere'"),
])
def test_errors_exit_2_with_a_message(argv, fragment, capsys, tmp_path):
    assert main(argv + ["--out", str(tmp_path)]) == 2
    assert fragment in capsys.readouterr().err


def test_solver_option_lists_the_backends(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["run", "man_machine_yaw", "--solver", "nosuch"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "argument --solver: invalid choice: 'nosuch'" in err
    for name in v7.available_solvers():
        assert f"'{name}'" in err
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    assert "nullspace" in capsys.readouterr().out


def test_solver_with_gradient_projection_warns(tmp_path, capsys):
    assert main(["run", "man_machine_yaw", "--resolver", "gp", "--solver", "osqp", "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "warning: --solver osqp has no effect" in err and "'gp'" in err


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"vishard7-qp {v7.__version__}") and "pin " in out and "Python " in out


def test_printed_table_has_units(tmp_path, capsys):
    config = tmp_path / "c.toml"
    config.write_text("[compare]\nsolvers = ['nullspace']\n")
    assert main(["compare", "man_machine_yaw", "--config", str(config), "--out", str(tmp_path / "o")]) == 0
    header = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("| scenario"))
    assert "min d machine [m]" in header and "tick median [µs]" in header and "_" not in header


def test_bad_config_file(tmp_path, capsys):
    config = tmp_path / "bad.toml"
    config.write_text("[criteria]\ndist_min = 0.3\n")
    assert main(["run", "man_machine_yaw", "--config", str(config), "--out", str(tmp_path)]) == 2
    assert "criteria.dist_min" in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["directory", "binary", "missing"])
def test_unreadable_config_files_are_one_line_errors(tmp_path, capsys, kind):
    path = tmp_path / "cfg"
    if kind == "directory":
        path.mkdir()
    elif kind == "binary":
        path.write_bytes(bytes(range(256)))
    assert main(["run", "man_machine_yaw", "--config", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vishard7-qp: error: config file") and err.count("\n") == 1
    assert {"directory": "is a directory", "binary": "not UTF-8", "missing": "no such file"}[kind] in err


def test_bad_out_is_refused_before_any_simulation(tmp_path, capsys, monkeypatch):
    import vishard7_qp.apps.comparison as comparison

    def never(*args, **kwargs):
        raise AssertionError("a simulation ran before --out was checked")

    monkeypatch.setattr(comparison, "run_all", never)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["compare", "--out", str(blocker)]) == 2
    assert "option --out" in capsys.readouterr().err
    assert main(["compare", "--out", str(blocker / "below")]) == 2  # a file as a parent
    err = capsys.readouterr().err
    assert "option --out" in err and "Traceback" not in err


def test_summary_records_config_and_versions(tmp_path):
    out = tmp_path / "run"
    assert main(["run", "man_machine_yaw", "--resolver", "qp", "--geometry", "paper", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["geometry"]["model"] == "paper"
    assert summary["config"]["resolver"]["kind"] == "qp"
    assert summary["versions"]["pin"] != "not installed"
    assert summary["max_qdot_change"] >= 0.0


def test_version_lists_every_backend(capsys):
    with pytest.raises(SystemExit):
        main(["--version"])
    out = capsys.readouterr().out
    for name in v7.available_solvers():
        assert name in out.split("QP backends:")[1]


def test_empty_out_is_an_error(capsys):
    assert main(["run", "man_machine_yaw", "--out", ""]) == 2
    err = capsys.readouterr().err
    assert "option --out: is empty" in err and err.count("\n") == 1


def test_view_refuses_a_taken_port_and_a_pause_outside_the_scenario(capsys):
    import socket

    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        port = held.getsockname()[1]
        assert main(["view", "man_machine_yaw", "--port", str(port), "--duration", "0.1"]) == 2
        err = capsys.readouterr().err
        assert f"option --port: 127.0.0.1:{port} is taken" in err and err.count("\n") == 1
    assert main(["view", "man_machine_yaw", "--port", "0", "--pause-at", "99"]) == 2
    err = capsys.readouterr().err
    assert "option --pause-at: got 99.0; allowed: a time within the scenario" in err and "config key" not in err


def test_ctrl_c_in_view_closes_the_server_and_exits_130(capsys, monkeypatch):
    import vishard7_qp.apps.viewer as viewer

    closed = []

    def interrupted(self, duration=None):
        raise KeyboardInterrupt

    close = viewer.Viewer.close
    monkeypatch.setattr(viewer.Viewer, "run", interrupted)
    monkeypatch.setattr(viewer.Viewer, "close", lambda self: (closed.append(True), close(self)))
    assert main(["view", "man_machine_yaw", "--port", "0"]) == 130
    captured = capsys.readouterr()
    assert captured.err.strip().splitlines()[-1] == "vishard7-qp: interrupted" and closed == [True]
    lines = captured.out.strip().splitlines()  # our line alone: viser's banner and "Server stopped" silenced
    assert len(lines) == 1 and lines[0].startswith("vishard7-qp view: http://"), lines


def test_a_port_in_time_wait_is_free_a_listening_one_taken():
    """After a browser's connection the server's side lingers in TIME_WAIT; the port is
    free for the next view (the web server binds with SO_REUSEADDR too)."""
    import socket

    from vishard7_qp.apps.cli import OptionError, _check_port_free

    with socket.socket() as server:
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's servers (viser's)
        server.bind(("127.0.0.1", 0))
        server.listen()
        port = server.getsockname()[1]
        client = socket.create_connection(("127.0.0.1", port))
        accepted, _ = server.accept()
        accepted.close()  # the server closes first: its side of the connection in TIME_WAIT
        client.recv(1)
        client.close()
        with pytest.raises(OptionError, match="is taken"):
            _check_port_free("127.0.0.1", port)  # still listening
    _check_port_free("127.0.0.1", port)  # TIME_WAIT only: free
    with socket.socket() as plain:  # what the check used to do: refused
        with pytest.raises(OSError):
            plain.bind(("127.0.0.1", port))


def test_ctrl_c_exits_130_in_one_line(capsys, monkeypatch, tmp_path):
    import vishard7_qp.apps.comparison as comparison

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(comparison, "run_all", interrupted)
    assert main(["compare", "man_machine_yaw", "--out", str(tmp_path)]) == 130
    err = capsys.readouterr().err
    assert err.startswith("vishard7-qp: interrupted") and "Traceback" not in err and err.count("\n") == 1


@pytest.mark.slow
def test_first_compile_is_announced(tmp_path):
    """With an empty numba cache the kernels compile: the notice comes on stderr within a
    few seconds, long before the compile ends (the process is stopped then)."""
    import os
    import subprocess
    import sys
    import time

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    proc = subprocess.Popen([sys.executable, "-m", "vishard7_qp", "run", "man_machine_yaw", "--out",
                             str(tmp_path / "out")], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
                            env=env, text=True)
    try:
        t0 = time.monotonic()
        line = proc.stderr.readline()
        took = time.monotonic() - t0
    finally:
        proc.kill()
        proc.wait(10)
    assert "compiling the kernels" in line and "once" in line, line
    assert took < 15.0, took


@pytest.mark.slow
def test_a_cached_load_is_not_announced_however_slow():
    """The notice waits for numba's compile event, not for the clock: with the notice's
    delay at 0 s, loading the cached kernels prints nothing (the first call fills the
    cache where this test runs first)."""
    import subprocess
    import sys

    code = ("import vishard7_qp.apps.cli as c; c.COMPILE_NOTICE_AFTER_S = 0.0; c._compile_kernels(); "
            "import time; time.sleep(0.3)")
    subprocess.run([sys.executable, "-c", code], capture_output=True, check=True, timeout=600)
    again = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=600)
    assert again.stderr == "" and again.stdout == ""


def test_table_columns_have_one_number_format():
    from vishard7_qp.apps.comparison import markdown_table

    rows = [{"scenario": "a", "tick_us_median": 10.2925, "max_task_residual": 1e-12, "min_distance_human": 0.05},
            {"scenario": "b", "tick_us_median": 1750.0, "max_task_residual": 0.3, "min_distance_human": 0.1234}]
    table = markdown_table(rows, ("scenario", "tick_us_median", "max_task_residual", "min_distance_human"))
    body = [line.split(" | ") for line in table.splitlines()[2:]]
    assert [r[1] for r in body] == ["10.3", "1750.0"]
    assert [r[2] for r in body] == ["1.00e-12", "3.00e-01"]
    assert [r[3].rstrip(" |") for r in body] == ["0.0500", "0.1234"]
