"""Regression cases of the 10,000-run random sweep (``bench_compare.py --runs 10000
--seed 31``), stored as (scenario, start posture) in tests/fixtures/sweep_cases.json: the
worst runs of earlier versions, each with what went wrong then."""

from __future__ import annotations

import cases
import numpy as np
import pytest

import vishard7_qp as v7

pytestmark = pytest.mark.slow  # closed-loop runs of 3-6 s each


def test_the_stored_cases_are_the_sweeps_own():
    """The fixture is what bench_compare's stream gives for seed 31 (its first case
    checked: replaying to the others takes minutes)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import bench_compare

    stored, q0 = cases.load("random_1420_free")
    robot = v7.Vishard7()
    for scenario, start in bench_compare.candidates(31, robot):
        if scenario.name == stored.name:
            assert scenario == stored and np.array_equal(start, q0)
            break


def _run_case(robot, name: str, **qp):
    """The default qp run of the stored sweep case ``name`` (tests/fixtures/sweep_cases.json),
    with the ``[qp]`` keys ``qp`` changed."""
    scenario, q0 = cases.load(name)
    config = v7.Config().with_overrides(qp=qp)
    return v7.simulate(robot, v7.make_resolver(robot, config, kind="qp"), scenario, config=config, q0=q0)


def test_stretched_arm_against_a_damper_does_not_chatter(robot):
    """Sweep case random_1420_free of seed 31: the arm stretched out, the handle pulled
    out of reach along the operator's arm damper. With the shortfall weight 1e6 and no
    least-change term its scaled optimum swung between far vertices: q̇ changed by more
    than 0.05 rad/s on 2,385 of 4,231 ticks and jumped by 6 rad/s where the per-tick bound
    had to go; now neither (a change at the per-tick bound, 0.05, to rounding, is not
    counted as over it)."""
    result = _run_case(robot, "random_1420_free")
    change = np.abs(np.diff(result.log["qdot"], axis=0)).max(axis=1)
    assert change.max() <= 0.5, change.max()
    over = change > 0.05 * (1.0 + 1e-9)
    assert over.sum() <= 200, over.sum()
    assert result.summary["fallback_ticks"] == 0 and result.summary["max_uncommanded_linear"] <= 5e-3


def test_joints_held_outside_their_range_leave_no_chatter_at_the_task_weight_floor(robot):
    """Sweep case random_7993_outside_limit of seed 31: q5 held outside its range, the
    wrist's other axes aligned, so the joints left free are singular for the task and
    the scaled task's weight ρ sits at its floor. With the floor at 1 the discrete-time
    bound was undone: s_w swung 0.27 ↔ 0.77 and q̇7 ±0.15 rad/s tick to tick for
    seconds (775 ticks changing q̇ by more than 0.05 rad/s). Measured with the floor at
    0.01: 32 — and the handle still follows (only slower), never elsewhere."""
    result = _run_case(robot, "random_7993_outside_limit")
    change = np.abs(np.diff(result.log["qdot"], axis=0)).max(axis=1)
    assert change.max() <= 0.5, change.max()
    assert (change > 0.05).sum() <= 100, (change > 0.05).sum()
    s = result.summary
    assert s["fallback_ticks"] == 0 and s["max_uncommanded_linear"] <= 5e-3 and s["max_uncommanded_angular"] <= 0.02
    assert min(s["min_distance_human"], s["min_distance_machine"]) >= 0.05 - 1e-4


def test_wrist_inside_its_margin_on_a_stretched_arm_recovers_without_jumps(robot):
    """Sweep case random_11007_near_singularity of seed 31: q6 starts 0.042 rad from π
    (inside its 0.1 rad margin) with the arm stretched, where the self-motion hardly
    turns q6 (n₆ ≈ ±0.005, changing sign along the motion). Meeting the wrist row's
    whole recovery demand needed ~2 rad/s of self-motion whose sign flipped: jumps of
    5.4 rad/s with the per-tick bound dropped (1,063 ticks over 0.05), or ±1.5 rad/s
    oscillation at the bound. In the priority order smoothness comes before the wrist
    margin, so the recovery is as fast as the per-tick bound lets it be, never a jump."""
    result = _run_case(robot, "random_11007_near_singularity")
    change = np.abs(np.diff(result.log["qdot"], axis=0)).max(axis=1)
    assert change.max() <= 0.5, change.max()
    assert (change > 0.05).sum() <= 150, (change > 0.05).sum()
    q6 = result.log["q"][:, 5]
    margin = np.minimum(np.abs(q6), np.abs(np.pi - q6))
    assert margin[0] < 0.05 and margin[-1] >= 0.09, (margin[0], margin[-1])  # never stuck inside it
    # never worse on the way out, and once out never back in: beyond d_s the wrist's row asks
    # nothing (q6 may drift there, as it does by 2e-9 rad a tick once the margin is reached)
    d_s = v7.Config().damper.singularity_safety
    inside = margin[:-1] < d_s
    assert np.all(np.diff(margin)[inside] >= -1e-9), np.diff(margin)[inside].min()
    out = int(np.argmax(margin >= d_s))
    assert margin[out:].min() >= d_s - 1e-9, margin[out:].min()
    assert result.summary["fallback_ticks"] == 0 and result.summary["max_uncommanded_linear"] <= 5e-3


@pytest.mark.parametrize(("name", "qp"), [("random_0401_free", {"shortfall_weight": 1e4}),
                                          ("random_5951_outside_limit", {})])
def test_the_handle_leaves_its_command_only_while_the_per_tick_bound_brakes_it(robot, name, qp):
    """Sweep cases of seed 31 where the handle ran furthest off its command (71 and
    59 mm/s, 2026-12-21): the per-tick bound (level 2) leaves no q̇ on the command's
    segment while q̇ brakes, and the hand (level 4) gives way below it. Wherever q̇ = 0
    met every level above the hand — the rows, the bounds and the per-tick bound — the
    segment was reachable (s = 0 is on it), and the strict order must keep the handle on
    it exactly; the per-tick change stays within its bound throughout. random_0401 brakes
    only at the shortfall weight of that date, 1e4 (at the default 1e3 it stays on its
    command: the next test); the order's guarantee does not depend on the weight."""
    result = _run_case(robot, name, **qp)
    s = result.summary
    assert s["max_uncommanded_linear"] > 1e-3  # the case still brakes off its command
    assert s["max_uncommanded_linear_rest_reachable"] <= 1e-6, s["max_uncommanded_linear_rest_reachable"]
    assert s["max_uncommanded_angular_rest_reachable"] <= 1e-5, s["max_uncommanded_angular_rest_reachable"]
    assert s["max_qdot_change"] <= 0.05 * (1.0 + 1e-9)
    assert s["fallback_ticks"] == 0 and s["non_finite_ticks"] == 0


def test_at_the_default_shortfall_weight_random_0401_stays_on_its_command(robot):
    """At ρ = 1e4 the null space of random_0401 rode the per-tick bound to buy a little
    more s, and braking out of it took the handle 71 mm/s off its command; at the default
    1e3 (docs/results.md, "Why the QP's weights") it does not ride it."""
    s = _run_case(robot, "random_0401_free").summary
    assert s["max_uncommanded_linear"] <= 1e-6 and s["max_uncommanded_angular"] <= 1e-5, (
        s["max_uncommanded_linear"], s["max_uncommanded_angular"])
    assert s["max_qdot_change"] <= 0.05 * (1.0 + 1e-9) and s["non_finite_ticks"] == 0
