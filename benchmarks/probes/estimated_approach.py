"""The estimated operator with its shoulder heading for the handle: an independent coal check.

    python benchmarks/probes/estimated_approach.py [--runs 40] [--seed 20261223]

Per run: a random posture with the handle 35-50 cm out, the shoulder 25-35 cm beyond it and
25-40 cm above, a small commanded twist; after 0.5 s still, the shoulder moves straight at
the handle at 0.15-0.3 m/s (a velocity step) for 2 s, given to ``step`` every tick as
float64 arrays (the compiled fast path). Every 10th tick and every tick within 7 cm, the
estimated arm is rebuilt in Python from the same shoulder and the handle at the new q
(``ArmEstimate.keypoints``), placed on a tracked body and measured by coal against the
device's shapes, over the pairs the estimated model watches (link 4's vertical cylinder
and the holding forearm are left out by design: docs/operator.md). Printed: the smallest
clearance, the largest per-tick change of q̇, NaN runs, and for each run under
d_s − 1 mm or with a change over 0.5 rad/s the tick, the status and the shoulder's speed.

Measured 2026-12-23 (seed 20261223, 40 runs, e34d745): clearance ≥ 50.7 mm on every run, 0 NaN;
two runs change q̇ by more than 0.5 rad/s in a tick (0.83, 2.37), both on ticks where
safety gave way (no q̇ within the speed limits meets every row: the arm folds towards link
4 faster than the device can leave).
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import pinocchio as pin

import vishard7_qp as v7
from vishard7_qp.config import OperatorConfig
from vishard7_qp.distances.limbs import ArmEstimate
from vishard7_qp.vishard7.operator import operator_body, operator_pairs

UNWATCHED = "link4_1/forearm"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=40)
    parser.add_argument("--seed", type=int, default=20261223)
    args = parser.parse_args()
    robot = v7.Vishard7()
    cfg = v7.Config.from_dict({"operator": {"model": "estimated"}})
    body = operator_body(OperatorConfig(model="tracked"))
    pairs = [p for p in operator_pairs(robot, OperatorConfig(model="tracked"), body) if p.name != UNWATCHED]
    kin, model, data, fid = robot.fork(), robot.model, robot.model.createData(), robot.frame_id
    rng = np.random.default_rng(args.seed)
    worst, jumps, nan = [], [], 0
    for run in range(args.runs):
        r = v7.make_resolver(robot, cfg)
        e = r._estimated[0][0].estimate
        while True:
            try:
                q = robot.posture_from_handle((rng.uniform(0.35, 0.5), rng.uniform(-0.05, 0.15)), rng.uniform(-0.5, 1.0))
                break
            except v7.InputError:
                pass
        hand0 = robot.closed_form_handle_position(q)
        shoulder = hand0 + (rng.uniform(0.25, 0.35), rng.uniform(-0.1, 0.1), rng.uniform(0.25, 0.4))
        speed = rng.uniform(0.15, 0.3)
        twist = np.array((rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), 0, 0, 0, rng.uniform(-0.3, 0.3)))
        last, least, largest, at_least, at_jump = None, math.inf, 0.0, None, None
        for k in range(2500):
            pin.framesForwardKinematics(model, data, q)
            d = data.oMf[fid].translation - shoulder
            v = speed * d / np.linalg.norm(d) if k * r.dt > 0.5 else np.zeros(3)
            shoulder = shoulder + r.dt * v
            out = r.step(q, twist, {"shoulder": (shoulder.copy(), v.copy())})
            if not np.all(np.isfinite(out.qdot)):
                nan += 1
                break
            if last is not None and np.abs(out.qdot - last).max() > largest:
                largest = float(np.abs(out.qdot - last).max())
                at_jump = (k, out.detail, float(np.linalg.norm(v)))
            last = out.qdot.copy()
            q = q + r.dt * out.qdot
            if k % 10 == 0 or min(out.distances) < 0.07:
                pin.framesForwardKinematics(model, data, q)
                arm = ArmEstimate(upper=e.upper, fore=e.fore, hand_length=e.hand_length, swivel=e.swivel,
                                  shoulder=shoulder.copy(), down=e.down.copy(),
                                  head=None if e.head is None else e.head.copy())
                points, _ = arm.keypoints(data.oMf[fid].translation.copy(), np.zeros(3))
                body.place(points, np.zeros(body.shape))
                kin.update(q)
                c = min(p.compute(kin).distance for p in pairs)
                if c < least:
                    least, at_least = c, (k, out.detail, float(np.linalg.norm(v)))
        worst.append(least)
        jumps.append(largest)
        if least < 0.049 or largest > 0.5:
            print(f"run {run}: clearance {1e3 * least:.1f} mm at {at_least}; largest change {largest:.3f} rad/s "
                  f"at {at_jump}")
    w = np.array(worst)
    print(f"runs {w.size}: smallest clearance {1e3 * w.min():.1f} mm, runs below 49 mm {int((w < 0.049).sum())}; "
          f"largest change {max(jumps):.3f} rad/s, runs over 0.5: {sum(j > 0.5 for j in jumps)}; NaN runs {nan}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
