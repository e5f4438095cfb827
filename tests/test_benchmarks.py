"""The benchmark scripts' own logic: reproducible sweep, complete tables, verified timing."""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

import vishard7_qp as v7
from vishard7_qp.apps.comparison import markdown_table, run_all

#: closed-loop benchmark runs, a Dask cluster: `pytest -m "not slow"` leaves them out
pytestmark = pytest.mark.slow

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


def _load(name: str):
    """Import a benchmark script as the module ``name`` (its folder on sys.path, as
    when it runs as a script, so its ``import common`` and the sweep's worker
    processes find it)."""
    if str(BENCH) not in sys.path:
        sys.path.insert(0, str(BENCH))
    module = importlib.import_module(name)
    assert Path(module.__file__).resolve() == BENCH / f"{name}.py"
    return module


@pytest.fixture(scope="module")
def bench_compare():
    return _load("bench_compare")


@pytest.fixture(scope="module")
def bench_tick():
    return _load("bench_tick")


def test_candidates_reproducible_and_valid(bench_compare, robot):
    a = [c for _, c in zip(range(5), bench_compare.candidates(3))]
    b = [c for _, c in zip(range(5), bench_compare.candidates(3))]
    other = [c for _, c in zip(range(5), bench_compare.candidates(4))]
    for (sa, qa), (sb, qb) in zip(a, b):
        assert sa == sb
        np.testing.assert_array_equal(qa, qb)
    assert any(not np.array_equal(qa, qo) for (_, qa), (_, qo) in zip(a, other))
    pairs = robot.distance_pairs()
    kinds = [k for k, _ in bench_compare.START_KINDS]
    moving = 0
    for scenario, q0 in [c for _, c in zip(range(40), bench_compare.candidates(3))]:
        name = scenario.name.removesuffix("_shoulder")
        assert scenario.moves_shoulder == (name != scenario.name)
        moving += scenario.moves_shoulder
        kind = next(k for k in kinds if name.endswith(k))
        outside = np.maximum(robot.q_min - q0, q0 - robot.q_max)
        if kind == "outside_limit":  # one joint outside, by at most 0.1 rad (0.04 m for q1)
            assert (outside > 0).sum() == 1 and outside.max() <= 0.1
        else:
            assert np.all(outside <= 0.0)
        if kind == "near_singularity":
            assert 0.02 <= min(q0[5], np.pi - q0[5]) <= 0.3
        robot.update(q0)
        assert min(p.compute(robot).distance for p in pairs) >= bench_compare.START_CLEARANCE
    assert 4 <= moving <= 24  # a share of the cases (SHOULDER_SHARE = 0.3) moves the shoulder


def test_sweep_reproducible_and_screened(bench_compare):
    config = v7.Config()
    variants = (("gp-sa", None), ("gp", None))
    one = bench_compare.run_sweep(11, 2, config, variants=variants, progress=False)
    two = bench_compare.run_sweep(11, 2, config, variants=variants, jobs=2, progress=False)
    assert len(one) == 2 and all(len(case) == 2 for case in one)
    drop = ("tick_us_median", "tick_us_p99")
    for c1, c2 in zip(one, two):
        for s1, s2 in zip(c1, c2):
            assert {k: v for k, v in s1.items() if k not in drop} == {k: v for k, v in s2.items() if k not in drop}
    for case in one:
        assert [s["resolver"] for s in case] == ["gp-sa", "gp"]
        assert len({s["scenario"] for s in case}) == 1  # the same run for every resolver
        # every kept case brings link 4 within d_inf without avoidance (the screen)
        assert bench_compare._min_distance(case[0]) < config.damper.influence
    stats = bench_compare.sweep_statistics(one, config.damper.safety)
    assert [s["resolver"] for s in stats] == ["gp-sa", "gp"]
    d = [bench_compare._min_distance(case[0]) for case in one]
    assert stats[0]["min_distance_min"] == min(d)
    assert stats[0]["runs_in_collision"] == sum(x < bench_compare.COLLISION_DISTANCE for x in d)


def test_comparison_table_row_per_resolver_and_scenario():
    robot = v7.Vishard7()
    config = v7.Config()
    kinds = [("gp-sa", None), ("gp", None), ("qp", "proxsuite"), ("qp", "daqp")]
    scenarios = v7.scenarios.all_scenarios()
    results = run_all(robot, scenarios, config, kinds=kinds)
    table = markdown_table([r.summary for r in results])
    rows = [line for line in table.splitlines()[2:] if line.startswith("|")]
    assert len(rows) == len(scenarios) * len(kinds)
    seen = {(r.split("|")[1].strip(), r.split("|")[2].strip(), r.split("|")[3].strip()) for r in rows}
    expected = {(s.name, k, sv or "none") for s in scenarios for k, sv in kinds}
    assert seen == expected


def test_gains_table_has_every_cell(bench_compare):
    rows = [{"scenario": s, "resolver": k, "k_ca": g, "min_distance": 0.1 * g, "relaxed_ticks": 0}
            for s in ("a", "b") for k in ("gp", "qp") for g in (1.0, 2.0)]
    table = bench_compare.gains_markdown(rows).splitlines()
    assert table[0].count("k_CA=") == 2
    assert len(table) == 2 + 4
    assert "| a | gp | 0.1000 | 0.2000 |" in table


def test_timing_harness_verifies_qdot(bench_tick, robot):
    config = v7.Config()
    scenario = v7.scenarios.get("machine_machine_translation")
    gp = v7.simulate(robot, v7.make_resolver(robot, config, kind="gp"), scenario, config=config, duration=0.3)
    ticks = range(0, 300, 10)
    assert bench_tick.reference_gp(robot, gp, ticks) < bench_tick.VERIFY_TOL
    qp = v7.simulate(robot, v7.make_resolver(robot, config, kind="qp"), scenario, config=config, duration=0.3)
    assert bench_tick.reference_qp(robot, config, [qp], "nullspace") < bench_tick.VERIFY_TOL
    # the check can fail: a corrupted q̇ is caught
    gp.log["qdot"][10] += 1e-3
    assert bench_tick.reference_gp(robot, gp, ticks) > bench_tick.VERIFY_TOL
    qp.log["qdot"][20, 2] -= 1e-3
    assert bench_tick.reference_qp(robot, config, [qp], "nullspace") > bench_tick.VERIFY_TOL


def test_percentiles(bench_tick):
    us = np.arange(1.0, 101.0)
    p = bench_tick.percentiles(us)
    assert p["median"] == 50.5 and p["max"] == 100.0 and p["ticks"] == 100
    assert 90.0 <= p["p90"] <= 91.0 and 99.0 <= p["p99"] <= 100.0


def test_sweep_on_a_dask_cluster_gives_the_local_results(bench_compare):
    pytest.importorskip("distributed", reason="the optional 'cluster' extra (dask.distributed) is not installed")
    config = v7.Config()
    variants = (("gp-sa", None), ("qp", None))
    local = bench_compare.run_sweep(5, 3, config, variants=variants, progress=False)
    executor, close = bench_compare.dask_executor("local", 2)
    try:
        dask = bench_compare.run_sweep(5, 3, config, variants=variants, progress=False, executor=executor)
        gains = bench_compare.run_gains(config, gains=(20.0,), progress=False, executor=executor)
    finally:
        close()
    timing = ("tick_us_median", "tick_us_p99", "solve_us_median")
    for c1, c2 in zip(local, dask, strict=True):
        for s1, s2 in zip(c1, c2, strict=True):
            assert {k: v for k, v in s1.items() if k not in timing} == {k: v for k, v in s2.items() if k not in timing}
    def table(runs):  # the sweep's table (its statistics hold the tick time as well)
        return markdown_table(bench_compare.sweep_statistics(runs, 0.05), bench_compare.SWEEP_COLUMNS)

    assert table(local) == table(dask)
    assert gains == bench_compare.run_gains(config, gains=(20.0,), progress=False)


def test_benchmarks_write_outside_the_tracked_tree_by_default(bench_compare):
    """The default --out of every benchmark is git-ignored, so running the README's
    commands leaves `git status` clean; the committed results are written only when asked."""
    import subprocess

    common = importlib.import_module("common")
    root = BENCH.parent
    assert common.RESULTS.resolve() != common.COMMITTED.resolve()
    if not (root / ".git").exists():
        pytest.skip("not a git checkout")
    probe = common.RESULTS / "sweep.json"
    ignored = subprocess.run(["git", "check-ignore", "-q", str(probe)], cwd=root)
    assert ignored.returncode == 0, f"{probe} would be tracked"
    for script in ("bench_compare", "bench_tick", "bench_soak"):
        text = (BENCH / f"{script}.py").read_text()
        assert 'default=str(common.RESULTS)' in text, script


def test_bench_tick_quick_verifies_its_ticks(bench_tick, tmp_path):
    """`bench_tick.py --quick`: the default qp and gp only, every timed q̇ checked against an
    independent solve (exit 0), no empty-cache start-up (the minute-long part)."""
    assert bench_tick.main(["--quick", "--out", str(tmp_path)]) == 0
    payload = json.loads((tmp_path / "tick.json").read_text())
    assert [r["variant"] for r in payload["rows"]] == ["gp-sa", "gp", "qp (nullspace, default)"]
    assert payload["startup"]["cold"] is None and "pink" not in payload
    assert all(r["verified"] for r in payload["rows"] + payload["sweep"]["rows"])


@pytest.mark.parametrize("index", [209, 261, 265])
def test_worst_moving_operator_runs_keep_clear_and_smooth(index):
    """Regression cases of benchmarks/bench_moving.py (seed 1), the shoulder wandering at
    up to 0.3 m/s beside link 4: with the ladder of relaxation levels, runs 261 and 265
    came to 32.8 and 31.7 mm of link 4 by coal (d_s 50 mm) where a safe q̇ existed, and
    run 209 changed q̇ by 3 rad/s in one tick. In the priority order each keeps d_s − 1 mm
    by coal on its checked ticks, changes q̇ by at most 0.5 rad/s per tick, and no tick
    sits below d_s − 1 mm with a safe q̇ (the LP)."""
    bench = _load("bench_moving")
    row = bench.run_case((1, index, False, {"resolver": {"kind": "qp"}}))
    assert row["exception"] is None, row["exception"]
    assert not row["nan"]
    assert row["min_clearance_coal"] >= 0.05 - bench.SAFETY_TOLERANCE, row["min_clearance_coal"]
    assert row["ticks_below_safety_feasible"] == 0
    assert row["max_qdot_change"] <= bench.JUMP_LIMIT, row["max_qdot_change"]
    assert row["q6_crossings"] == 0


def test_moving_merge_joins_chunks_in_run_order_and_refuses_a_run_twice(tmp_path):
    """bench_moving --merge: the runs of chunks of one sweep, sorted by run, with the first
    file's environment; a run in two files stops the merge, naming it."""
    import gzip

    bench = _load("bench_moving")
    names = ["moving_0002_column", "moving_0000_shoulder", "moving_0001_out_of_reach"]
    files = []
    for i, chunk in enumerate((names[:1], names[1:])):
        path = tmp_path / f"chunk{i}.json.gz"
        with gzip.open(path, "wt") as f:
            json.dump({"environment": {"chunk": i}, "runs": [{"name": n} for n in chunk]}, f)
        files.append(path)
    rows, env = bench.merged_runs(files)
    assert [r["name"] for r in rows] == sorted(names)
    assert env == {"chunk": 0}
    with pytest.raises(SystemExit, match="moving_0002_column"):
        bench.merged_runs(files + files[:1])


@pytest.mark.parametrize("setting, values", [("config_overrides", ({"qp": {"shortfall_weight": 1e4}}, None)),
                                             ("seed", (31, 30)), ("keypoint_speed", (0.3, float("inf")))])
def test_merge_refuses_chunks_whose_runs_were_made_otherwise(tmp_path, setting, values):
    """Chunks of another seed, other config overrides or another keypoint speed are other
    runs under the same indices: the merge stops and names the setting."""
    import gzip

    bench = _load("bench_moving")
    files = []
    for i, value in enumerate(values):
        path = tmp_path / f"chunk{i}.json.gz"
        with gzip.open(path, "wt") as f:
            json.dump({"environment": {setting: value}, "runs": [{"index": i}]}, f)
        files.append(path)
    with pytest.raises(SystemExit, match=f"chunk1.json.gz was run with another {setting} than chunk0"):
        bench.merged_runs(files, key="index")
    assert [r["index"] for r in bench.merged_runs(files[1:], key="index")[0]] == [1]  # one file alone


def test_a_moving_merge_takes_the_chunks_config(tmp_path):
    """bench_moving --merge: the markdown names the config overrides the chunks were run
    with (not a --config of the merge's own), and a --config other than theirs is refused."""
    import argparse
    import gzip

    bench = _load("bench_moving")
    overrides = {"damper": {"safety": 0.06}}
    env = {"date_utc": "2026-12-25", "cpu": "cpu", "packages": {}, "config_overrides": overrides}
    path = tmp_path / "chunk0.json.gz"
    with gzip.open(path, "wt") as f:
        json.dump({"environment": env, "runs": [{"name": "moving_0000_column"}]}, f)
    other = tmp_path / "other.toml"
    other.write_text("[damper]\nsafety = 0.07\n")
    with pytest.raises(SystemExit, match="--config: .*other.toml is not the config the merged chunks were run with"):
        bench.main(["--merge", str(path), "--config", str(other), "--out", str(tmp_path)])
    args = argparse.Namespace(resolver="qp", seed=1, still=False, config=None)
    text = bench.markdown({"runs": 1, "statuses": {}, "worst_runs": []}, args, env)
    assert "Config set over the defaults (`--config`): `{'damper': {'safety': 0.06}}`" in text


def test_an_operator_merge_counts_below_the_chunks_own_safety_distance(tmp_path):
    """bench_operator runs --merge: "runs below d_s − 1 mm" is counted against the d_s of the
    config the chunks were run with (their recorded overrides), not the default's."""
    import gzip

    bench = _load("bench_operator")
    with gzip.open(BENCH / "results/operator/runs_seed31_0000_0300.json.gz", "rt") as f:
        data = json.load(f)
    row = dict(data["runs"][0], min_clearance_coal=0.055)  # above the default d_s − 1 mm, below 0.06's
    figures = {}
    for label, overrides in (("default", None), ("d_s 0.06", {"damper": {"safety": 0.06}})):
        env = {k: v for k, v in data["environment"].items() if k != "config_overrides"}
        if overrides:
            env["config_overrides"] = overrides
        files = []
        for i in range(2):
            path = tmp_path / f"{label}{i}.json.gz"
            with gzip.open(path, "wt") as f:
                json.dump({"environment": env, "runs": [dict(row, index=i)]}, f)
            files.append(str(path))
        bench.main(["runs", "--merge", *files, "--out", str(tmp_path), "--name", "merged"])
        with gzip.open(tmp_path / "merged.json.gz", "rt") as f:
            figures[label] = json.load(f)["statistics"]["runs_below_safety"]
    assert figures == {"default": 0, "d_s 0.06": 2}


@pytest.mark.slow
def test_operator_runs_merged_from_chunks_are_those_of_one_run(tmp_path):
    """bench_operator runs --merge: runs 0 and 1 run as two chunks (--first) and merged give
    the figures of one run of both."""
    import gzip

    bench = _load("bench_operator")
    common = ["runs", "--seed", "31", "--jobs", "1", "--out", str(tmp_path)]
    bench.main([*common, "--runs", "2", "--name", "whole"])
    for first in (1, 0):
        bench.main([*common, "--first", str(first), "--runs", "1", "--name", f"chunk{first}"])
    bench.main([*common, "--merge", str(tmp_path / "chunk1.json.gz"), str(tmp_path / "chunk0.json.gz"),
                "--name", "merged"])

    def figures(name):
        with gzip.open(tmp_path / f"{name}.json.gz", "rt") as f:
            return json.load(f)

    whole, merged = figures("whole"), figures("merged")
    assert merged["statistics"] == whole["statistics"] and merged["statistics"]["runs"] == 2
    assert [r["index"] for r in merged["runs"]] == [0, 1]
    assert "Merged from chunk1.json.gz, chunk0.json.gz" in (tmp_path / "merged.md").read_text()
    # the merge names the chunks' seed, not its own --seed's default
    bench.main(["runs", "--out", str(tmp_path), "--merge", str(tmp_path / "chunk0.json.gz"),
                "--name", "alone"])
    assert "(seed 31)" in (tmp_path / "alone.md").read_text()


def test_operator_runs_take_config_keys_over_the_tracked_model():
    """bench_operator runs --config: the file's keys over the tracked model's config (the
    model kept), the same draw of the run; a misspelt key refused by name."""
    from vishard7_qp.errors import ConfigError

    bench = _load("bench_operator")
    (_, base, *_), draws = bench.drawn_run(31, 3)
    (_, over, _m, _s, resolver, _q), draws_over = bench.drawn_run(31, 3, {"qp": {"shortfall_weight": 1e4}})
    assert base.qp.shortfall_weight == v7.Config().qp.shortfall_weight != 1e4
    assert over.qp.shortfall_weight == 1e4 and resolver.config.qp.shortfall_weight == 1e4
    assert over.operator == base.operator and over.operator.model == "tracked" and draws_over == draws
    with pytest.raises(ConfigError, match="shortfal_weight"):
        bench.drawn_run(31, 3, {"qp": {"shortfal_weight": 1e3}})


def test_moving_table_counts_each_level_that_gave_way(bench_compare):
    levels = bench_compare._moving_levels({"solved": 10, "relaxed (scaled task; gave way: safety, hand)": 3,
                                           "damped (scaled task; gave way: hand)": 2,
                                           "relaxed (scaled task; gave way: smoothness, hand)": 1})
    assert levels == {"safety": 3, "hand": 6, "smoothness": 1}
    row = {"resolver": "qp", "ticks": 16, "levels_gave_way": levels, "p999_qdot_change_is_bound": True,
           **{k: 0 for k, _ in bench_compare.MOVING_COLUMNS}, "p999_qdot_change": 0.01}
    table = bench_compare.moving_markdown([row])
    assert "| qp | 16 | 3 | 1 | 0 | 6 |" in table and "≤ 0.01" in table


def test_elbow_study_measures_the_swivel_it_is_given(tmp_path):
    """bench_operator's elbow study reads an elbow's swivel back as elbow_position set it,
    and on a few start postures the law's elbow differs from the fixed one by what the
    swivels' difference makes on the circle."""
    import argparse
    import math

    from vishard7_qp.kernels.limbs import elbow_position

    bench_operator = _load("bench_operator")
    rng = np.random.default_rng(5)
    down = np.array((0.0, -1.0, -1.0)) / math.sqrt(2.0)
    for _ in range(20):
        s = rng.uniform(-0.1, 0.1, 3)
        w = s + np.array((-0.3, 0.1, -0.25)) + rng.uniform(-0.05, 0.05, 3)
        swivel = float(rng.uniform(-2.5, 2.5))
        e = np.empty(3)
        r = elbow_position(s, w, 0.30, 0.27, swivel, down, e)
        got, radius = bench_operator._swivel_from(s, w, e, down)
        assert got == pytest.approx(swivel, abs=1e-9) and radius == pytest.approx(r, rel=1e-9)
    out, text = bench_operator.elbow(argparse.Namespace(runs=30, seed=30))
    st = out["statistics"]
    assert out["postures"] > 10 and "| the law's swivel minus the fixed 0.35 rad [deg] |" in text
    # the chord of the swivels' difference on the circle bounds the elbows' distance
    assert st["elbow_gap_m"]["max"] <= 2.0 * st["circle_radius_m"]["max"] * math.sin(
        math.radians(st["swivel_law_minus_fixed_deg"]["max"]) / 2.0) + 1e-9
    assert st["elbow_gap_m"]["median"] > 0.0


def test_tracked_operator_run_whose_least_shortfall_jumped_stays_within_the_reach():
    """Run 31:520 of bench_operator's random runs, a regression case: the holding elbow
    swings at up to 1.3 m/s, no q̇ keeps every clearance, and the exact least shortfall
    within the speed limits alone moved q̇ by 3.8 rad/s in one tick for 18 mm/s less
    shortfall. Within the device's reach (qp.max_qdot_jump) no tick changes q̇ by more,
    every tick below d_s − 1 mm is one where no q̇ within the speed limits meets every
    clearance row (or the damper's way back after one), and nothing is NaN."""
    bench_operator = _load("bench_operator")
    row = bench_operator.run_case((31, 520))
    assert row["exception"] is None and not row["nan"]
    assert row["max_qdot_change"] <= v7.Config().qp.max_qdot_jump * (1.0 + 1e-9), row["max_qdot_change"]
    assert row["ticks_below_safety_feasible"] == 0
    assert row["min_clearance_coal"] > 0.02, row["min_clearance_coal"]


def test_tracked_operator_run_that_chattered_at_the_per_tick_bound_moves_smoothly():
    """Run 31:646 of bench_operator's random runs, a regression case: the tracker's
    holding wrist lies on the line from the grip to the shoulder, so across it the wrist
    moves less than the handle. Taken to translate with the handle, the wrist's drift
    carried the last tick's q̇ into the rows where the holding forearm and link 4 move
    together: q̇ flipped by the per-tick bound on 2,185 of the 4,000 ticks (s_w
    alternating 0/1) and beyond it on hundreds. With the wrist's coupling
    (kernels.limbs.wrist_coupling) it rides at the bound on a handful of ticks, never
    beyond, and keeps d_s − 1 mm."""
    _assert_smooth_tracked_run(646, 50)


def _assert_smooth_tracked_run(index, most_at_bound):
    """Run 31:``index`` of bench_operator: no NaN or exception, at most ``most_at_bound``
    ticks that change q̇ by the per-tick bound, none beyond it, and d_s − 1 mm kept."""
    bench_operator = _load("bench_operator")
    row = bench_operator.run_case((31, index))
    assert row["exception"] is None and not row["nan"]
    bound = v7.Config().qp.max_qdot_change
    at_bound = sum(c >= bound * (1.0 - 1e-3) for c in row["qdot_change_tail"])
    assert at_bound <= most_at_bound, at_bound
    assert row["qdot_changes_over_limit"] == 0, row["qdot_changes_over_limit"]
    assert row["min_clearance_coal"] >= v7.Config().damper.safety - bench_operator.SAFETY_TOLERANCE, \
        row["min_clearance_coal"]


def test_tracked_operator_run_pushing_the_handle_aside_does_not_swing_the_null_space():
    """Run 31:867 of bench_operator's random runs, a regression case: the handle is
    commanded into the operator, the clearance rows push it aside (level 4 gives way),
    and the least deviation, with the criteria only as its ε-weighted tail, bought the
    last 1e-6 of deviation with a self-motion at the speed limits: joints 2-4 and 6
    swung between ±3 rad/s at the per-tick bound on 2,386 of the 4,000 ticks, the
    clearance steady. With level 4's optimum kept as a constraint of level 5
    (kernels.relaxation._kept_deviation) the criteria choose within DEVIATION_TOL of the
    least: it rides at the bound on 651, never beyond, and keeps d_s − 1 mm."""
    _assert_smooth_tracked_run(867, 1000)
