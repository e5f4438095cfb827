"""The shoulder ramped straight at link 4: a harsher operator than bench_moving's smooth one.

    python benchmarks/probes/shoulder_ramp.py [--seed 9090] [--runs 20] [--at 0.5] [--seconds 1.5]
    python benchmarks/probes/shoulder_ramp.py --seed 9090 --trace 6 --at 1.0  # one run, tick by tick

bench_moving's starts and handle commands (:func:`vishard7_qp.scenarios.random_moving_operator`),
but the shoulder, instead of wandering on smooth waves, stands still for 1 s and then moves
at a constant 0.3 m/s (a velocity step, which the issue's generator does not make) for
``--seconds`` towards the point of link 4 at ``--at`` along it (0: its start, 1: its end, as
the robot starts). Per run, as bench_moving measures it (``run_case``): the smallest coal
clearance, the ticks below d_s − 1 mm and of them those where a safe q̇ existed (LP), the
ticks with no safe q̇, and the largest per-tick change of q̇. ``--trace N`` prints run N's
ticks whose q̇ changed by more than 0.1 rad/s: the status (which levels gave way), the
distances and q̇.

Measured 2026-12-23 (seed 9090, 20 runs each, on adce748): ``--at 0.5 --seconds 1``:
every run at ≥ 50.0 mm, 4 runs with a change above 0.5 rad/s (0.51-0.90), each at the
velocity step itself (tick 1000: the damper's obstacle term jumps with the shoulder's
velocity, so q̇ must); ``--at 1.0 --seconds 1.5``: run 6 is squeezed between the column and
the arm (29 ticks without a safe q̇) and jumps 1.475 rad/s in the tick where level 1's least
shortfall moves to another vertex (0.0246 → 0.0244 m/s on the violated row for the
jump). Damping level 1 (½μ|q̇ − q̇_last|²_W, μ = 1e-4, on the ticks where no q̇ meets
every row) spread that jump over ticks but did not remove it, and on the tracked operator's
six jump runs (bench_operator, seed 30) cut three of them (3.39 → 0.72, 1.47 → 0.83, 3.65
→ 2.63 rad/s) while run 1673 spent 177 ticks below d_s − 1 mm instead of 99 (all without a
safe q̇); not kept.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import bench_moving as bm  # noqa: E402

import vishard7_qp as v7  # noqa: E402
from vishard7_qp import scenarios as S  # noqa: E402

#: The shoulder's speed along its ramp [m/s], and when the ramp starts [s].
SPEED, START = 0.3, 1.0


def ramped(at: float, seconds: float):
    """random_moving_operator with the shoulder's waves replaced by the ramp at link 4."""
    original = S.random_moving_operator

    def make(rng, index=0, **kw):
        scenario, q0 = original(rng, index, **kw)
        robot = kw["robot"]
        model, data = robot.model, robot.model.createData()
        pin.framesForwardKinematics(model, data, q0)
        a = data.oMf[model.getFrameId("link4_start")].translation[:2]
        b = data.oMf[model.getFrameId("link4_end")].translation[:2]
        shoulder = np.array(robot.geometry.shoulder) + np.array(scenario.shoulder_offset)
        d = (1.0 - at) * a + at * b - shoulder
        d /= np.linalg.norm(d)
        return dataclasses.replace(scenario, shoulder_waves=(), shoulder_direction=(float(d[0]), float(d[1])),
                                   shoulder_profile=S.Profile(SPEED * seconds, seconds, "ramp", start=START)), q0

    return make


def trace(seed: int, index: int) -> None:
    robot, config = v7.Vishard7(), v7.Config()
    scenario, q = S.random_moving_operator(np.random.default_rng([seed, index]), index, robot=robot)
    resolver = v7.make_resolver(robot, config)
    model, data, fid = robot.model, robot.model.createData(), robot.frame_id
    pin.framesForwardKinematics(model, data, q)
    p0, r0 = data.oMf[fid].translation.copy(), data.oMf[fid].rotation.copy()
    twist, last = np.empty(6), None
    for k in range(int(round(scenario.duration / resolver.dt))):
        t = k * resolver.dt
        ref = scenario.reference(t, p0, r0)
        pin.framesForwardKinematics(model, data, q)
        pose = data.oMf[fid]
        twist[:3] = ref.linear + config.simulation.pose_gain * (ref.position - pose.translation)
        twist[3:] = ref.angular + config.simulation.pose_gain * pin.log3(ref.rotation @ pose.rotation.T)
        out = resolver.step(q, twist, scenario.obstacles(t, robot.geometry.shoulder))
        change = float(np.abs(out.qdot - last).max()) if last is not None else 0.0
        if change > 0.1:
            print(k, f"change {change:.3f}", out.detail, "d [mm]", [round(x * 1e3, 1) for x in out.distances],
                  "qdot", np.round(out.qdot, 2))
        last = out.qdot.copy()
        q = q + resolver.dt * out.qdot


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=9090)
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--at", type=float, default=0.5, help="where along link 4 the shoulder heads (0-1)")
    parser.add_argument("--seconds", type=float, default=1.0, help="how long the ramp lasts [s]")
    parser.add_argument("--trace", type=int, default=None, help="print one run tick by tick")
    args = parser.parse_args()
    S.random_moving_operator = ramped(args.at, args.seconds)
    if args.trace is not None:
        trace(args.seed, args.trace)
        return 0
    settings = v7.Config().to_dict()
    for i in range(args.runs):
        r = bm.run_case((args.seed, i, False, settings))
        if r["exception"]:
            print(i, r["name"], r["exception"])
            continue
        print(i, r["name"], f"min {r['min_clearance_coal'] * 1e3:.1f} mm, below d_s - 1 mm {r['ticks_below_safety']} "
              f"(a safe q̇ existed: {r['ticks_below_safety_feasible']}), no safe q̇ {r['ticks_no_safe_velocity']}, "
              f"max change {r['max_qdot_change']:.3f} rad/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
