"""Another arm from the config file ([robot]) and through the command line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import vishard7_qp as v7
from vishard7_qp.apps.cli import main
from vishard7_qp.arms import panda
from vishard7_qp.arms.build import build_arm
from vishard7_qp.config import RobotConfig

ROOT = Path(__file__).resolve().parents[1]
PANDA_TOML = ROOT / "examples" / "panda.toml"


def test_the_panda_runs_past_its_sphere_from_the_command_line(tmp_path, capsys):
    """examples/panda.toml through `vishard7-qp run`: the compiled primitive pairs of every
    moving capsule part against the sphere, the hand on its path, the clearance kept
    (the compiled distances equal coal's where the bodies are apart: test_primitives)."""
    out = tmp_path / "panda"
    assert main(["run", "panda_past_sphere", "--config", str(PANDA_TOML), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "on panda" in printed and f"written to {out}/ (summary.json, log.csv, distance.png)" in printed
    summary = json.loads((out / "summary.json").read_text())
    distances = {k: v for k, v in summary.items() if k.startswith("min_distance_panda_")}
    gm = panda.load_panda(capsules=True).geometry_model
    moving = {g.name for g in gm.geometryObjects if g.parentJoint != 0}
    assert {k[len("min_distance_"):] for k in distances} == moving  # one pair per moving part
    assert min(distances.values()) >= 0.05 - 1e-3
    assert summary["max_position_error"] < 1e-3 and summary["fallback_ticks"] == 0
    assert (out / "distance.png").is_file() and not (out / "top_view.png").exists()  # no VISHARD7 plots


def test_a_vishard7_scenario_is_refused_for_another_arm_and_the_reverse(tmp_path, capsys):
    assert main(["run", "man_machine_yaw", "--config", str(PANDA_TOML), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "'man_machine_yaw' is a VISHARD7 scenario" in err and "panda_past_sphere" in err
    assert err.count("\n") == 1
    assert main(["run", "panda_past_sphere", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "is a scenario for another arm" in err and "man_machine_yaw" in err and "panda_past_sphere" not in \
        err.split("VISHARD7's:")[1]


def test_the_examples_are_installed_with_the_package_and_named_when_missing(tmp_path):
    assert (v7.examples_dir() / "panda.toml").is_file() and (v7.examples_dir() / "bridge_client.c").is_file()
    assert v7.load_config(v7.examples_dir() / "panda.toml").robot.model == "panda"
    with pytest.raises(v7.ConfigError, match="installed with the package: .*panda.toml"):
        v7.load_config(tmp_path / "examples" / "panda.toml")  # e.g. run outside the checkout


def test_the_usage_page_own_urdf_block_runs_on_a_urdf():
    """docs/usage.md's block for your own arm, on the Panda's URDF file (9 joints with its
    fingers, so 9 start values): it builds, pairs, steps."""
    from vishard7_qp.arms.panda import panda_urdf

    readme = (ROOT / "docs" / "usage.md").read_text()
    (code,) = [c for c in (b.split("```", 1)[0] for b in readme.split("```python\n")[1:]) if "build_arm" in c]
    urdf, frame = panda_urdf(), "panda_hand"
    code = code.replace('"my_arm.urdf"', repr(str(urdf))).replace('"tool0"', repr(frame))
    code = code.replace("q0=(0.0, -0.8, 0.0, -2.4, 0.0, 1.6, 0.8)", "q0=(0.0, -0.8, 0.0, -2.4, 0.0, 1.6, 0.8, 0.01, 0.01)")
    assert "0.01, 0.01" in code
    namespace = {"np": np, "v7": v7}
    exec(compile(code, "usage.md", "exec"), namespace)
    out = namespace["out"]
    assert np.all(np.isfinite(out.qdot)) and len(out.distances) == len(namespace["arm"].pairs) > 0


def test_build_arm_pairs_every_moving_geometry_with_every_sphere():
    config = RobotConfig(model="panda", spheres=((0.05, 0.2, 0.8, 0.05), (0.4, 0.0, 0.3, 0.04)))
    arm = build_arm(config)
    links = [g.name for g in arm.robot.geometry_model.geometryObjects if g.parentJoint != 0]
    assert [p.name for p in arm.pairs] == [f"{g}/sphere{k}" for k in (0, 1) for g in links]
    np.testing.assert_allclose(arm.q0, panda.PANDA_READY)
    resolver = v7.make_resolver(arm.robot, v7.Config().with_overrides(resolver={"kind": "qp"}), pairs=arm.pairs)
    out = resolver.step(arm.q0, np.zeros(6))
    assert len(out.distances) == 2 * len(links) and np.all(np.isfinite(out.qdot))


def test_a_urdf_robot_with_more_joints_runs_from_a_config(tmp_path):
    """Any URDF: here the Panda's own file with its two finger joints (9 joints, a
    3-D null space: the reduced QP)."""
    urdf = panda.panda_urdf().with_name("panda_collision.urdf")
    q0 = [float(v) for v in panda.PANDA_READY] + [0.01, 0.01]
    cfg = tmp_path / "urdf.toml"
    cfg.write_text(f'[robot]\nmodel = "{urdf}"\nframe = "panda_hand"\nq0 = {q0}\n'
                   'spheres = [[0.05, 0.20, 0.80, 0.05]]\n[resolver]\nkind = "qp"\n')
    out = tmp_path / "run"
    assert main(["run", "arm_reach_down", "--config", str(cfg), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert min(v for k, v in summary.items() if k.startswith("min_distance_panda_")) >= 0.05 - 1e-3
    assert summary["max_position_error"] < 1e-3


@pytest.mark.parametrize("section, key, text", [
    ({"model": "ur5"}, "robot.model", "unknown robot 'ur5'"),
    ({"model": "panda", "spheres": [[1, 2, 3]]}, "robot.spheres[0]", "[x, y, z, radius]"),
    ({"model": "panda", "spheres": [[1, 2, 3, 0.0]]}, "robot.spheres[0]", "radius > 0"),
    ({"spheres": [[1, 2, 3, 0.1]]}, "robot.spheres", "does not apply to VISHARD7"),
    ({"model": "panda", "collision": "boxes"}, "robot.collision", "'capsules', 'meshes'"),
    ({"model": "arm.urdf"}, "robot.frame", "needs its task frame"),
])
def test_wrong_robot_keys_are_refused_by_name(section, key, text):
    with pytest.raises(v7.ConfigError) as err:
        v7.Config.from_dict({"robot": section})
    assert err.value.key == key and text in str(err.value)


@pytest.mark.parametrize("robot, key, text", [
    (RobotConfig(model="panda", frame="nope"), "robot.frame", "no frame 'nope'"),
    (RobotConfig(model="panda", q0=(0.0, 0.0)), "robot.q0", "7 values"),
    (RobotConfig(model="panda", q0=(0.0, 3.0, 0.0, -2.0, 0.0, 1.5, 0.7)), "robot.q0[1]", "outside the joint's range"),
    (RobotConfig(model="/no/such.urdf", frame="tool", q0=(0.0,)), "robot.model", "no URDF file"),
])
def test_wrong_robots_are_refused_when_built(robot, key, text):
    with pytest.raises(v7.ConfigError) as err:
        build_arm(robot)
    assert err.value.key == key and text in str(err.value)


def test_compare_runs_the_arm_with_its_closest_pair(tmp_path, capsys):
    cfg = tmp_path / "panda.toml"
    cfg.write_text(PANDA_TOML.read_text() + '\n[compare]\nsolvers = ["daqp"]\n')
    out = tmp_path / "cmp"
    assert main(["compare", "panda_past_sphere", "--config", str(cfg), "--out", str(out)]) == 0
    table = (out / "comparison.md").read_text()
    assert "closest pair" in table and "Robot: panda (7 joints" in table
    rows = [line for line in table.splitlines() if line.startswith("| panda_past_sphere")]
    assert [r.split("|")[2].strip() for r in rows] == ["gp-sa", "gp", "qp"]
    summaries = json.loads((out / "comparison.json").read_text())
    qp = [s for s in summaries if s["resolver"] == "qp"][0]
    assert min(v for k, v in qp.items() if k.startswith("min_distance_panda_")) >= 0.05 - 1e-3
    assert (out / "panda_past_sphere_distance.png").is_file()
    assert not list(out.glob("*_top_view.png"))  # the planar plots are VISHARD7's


def test_the_bridge_serves_vishard7_only(tmp_path, capsys):
    assert main(["serve", "--config", str(PANDA_TOML), "--port", "0"]) == 2
    assert "serve runs VISHARD7 only" in capsys.readouterr().err
    # and VISHARD7 does not take another arm's scenario
    assert main(["run", "panda_past_sphere", "--out", str(tmp_path / "r")]) == 2
    assert "a scenario for another arm" in capsys.readouterr().err


def test_view_draws_another_arm_from_the_command_line(capsys):
    pytest.importorskip("viser")
    assert main(["view", "panda_past_sphere", "--config", str(PANDA_TOML), "--resolver", "qp",
                 "--duration", "0.5", "--port", "0"]) == 0
    assert "vishard7-qp view: http://127.0.0.1:" in capsys.readouterr().out
