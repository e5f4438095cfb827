"""The 2-arm operator's compiled work, timed inside compiled code (no dispatcher).

    python benchmarks/probes/operator_split.py [--rounds 15]

On the recorded inputs of ``bench_operator.py cost`` (the three 3-D operator scenarios and
man_machine_yaw, 17,000 ticks, two tracked arms and the torso): per tick the keypoints placed
(``kernels.limbs.put_limbs``) and the task Jacobian with its chain placements, with and
without the pairs' features after them (``placed_features``: VISHARD7's column pair and the
19 primitive pairs). Each round times both loops once; printed, ns a tick: the least of
each and the features' share (least with − least without, and the median of the rounds'
differences), then the whole ``run_tick`` after the placement (mean: the hard ticks
included). Compare two checkouts by running one per core at the same time, then swapped.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import bench_operator as bo  # noqa: E402

import vishard7_qp as v7  # noqa: E402
from vishard7_qp.kernels import limbs as KL  # noqa: E402
from vishard7_qp.kernels import ticks as T  # noqa: E402
from vishard7_qp.kernels.table import f64_matrix, f64_vector, i64_vector  # noqa: E402
from vishard7_qp.simulation import simulate  # noqa: E402


@njit(cache=False)
def _placed(qs, points, vels, limbs, table, with_features):
    model, kinds = f64_matrix(table, T.T_MODEL), i64_vector(table, T.T_KINDS)
    params, ws, lay = f64_matrix(table, T.T_PARAMS), f64_vector(table, T.T_WS), i64_vector(table, T.T_LAY)
    jac6 = f64_matrix(table, T.T_JAC)
    FE, feat, aux, L, V, c_ca, info, GH, Lf, scratch, prm, offsets, q, twist = T.views(ws, lay)
    R, p, hands, tmp = T._place_views(f64_vector(table, T.T_PLACE), model.shape[0] - 1, qs.shape[1])
    s = 0.0
    for i in range(qs.shape[0]):
        KL.put_limbs(points[i], vels[i], limbs, 1e6, 0)
        T.placed_frame_jacobian(qs[i], model, R, p, jac6, hands[:3])
        if with_features:
            T.placed_features(qs[i], kinds, params, offsets, FE, feat, aux, L, R, p, tmp)
        s += FE[0, 0]
    return s


@njit(cache=False)
def _whole(qs, twists, points, vels, limbs, table, record):
    s = 0.0
    for i in range(qs.shape[0]):
        KL.put_limbs(points[i], vels[i], limbs, 1e6, 0)
        s += T.run_tick(qs[i], twists[i], table, record)[0]
    return s


def recorded_inputs(robot):
    """(q, twist, keypoints, their velocities) of every tick of the cost run's scenarios."""
    rows = ([], [], [], [])
    for name in ("operator_lean_in", "operator_other_arm_reach", "operator_elbow_swing_yaw", "man_machine_yaw"):
        run = simulate(robot, v7.make_resolver(robot, v7.Config.from_dict(bo.TRACKED)), bo._with_arms(name))
        lg = run.log
        for k in range(lg["t"].size):
            pts = lg["operator"][k].reshape(6, 3)
            vel = np.zeros((6, 3)) if k == 0 else (pts - lg["operator"][k - 1].reshape(6, 3)) / run.dt
            for out, x in zip(rows, (lg["q"][k], lg["twist"][k], pts, vel)):
                out.append(x)
    return tuple(np.ascontiguousarray(np.array(x)) for x in rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=15)
    args = parser.parse_args()
    robot = v7.Vishard7()
    qs, twists, points, vels = recorded_inputs(robot)
    resolver = v7.make_resolver(robot, v7.Config.from_dict(bo.TRACKED))
    resolver.step(qs[0], twists[0], {"operator": (points[0].copy(), vels[0].copy())})
    limbs, table = resolver._body_fast["operator"], resolver._tick_table.table
    n = qs.shape[0]

    def timed(fn):
        t0 = time.perf_counter_ns()
        fn()
        return (time.perf_counter_ns() - t0) / n

    without = lambda: _placed(qs, points, vels, limbs, table, False)  # noqa: E731
    with_ = lambda: _placed(qs, points, vels, limbs, table, True)  # noqa: E731
    whole = lambda: _whole(qs, twists, points, vels, limbs, table, np.empty(0))  # noqa: E731
    for fn in (without, with_, whole):
        fn()
    a = np.array([timed(without) for _ in range(args.rounds)])
    b = np.array([timed(with_) for _ in range(args.rounds)])
    pair = np.array([timed(with_) - timed(without) for _ in range(args.rounds)])
    w = min(timed(whole) for _ in range(max(args.rounds // 3, 1)))
    print(f"{v7.__file__}: {n} ticks; keypoints + Jacobian {a.min():.0f} ns, with the features {b.min():.0f} ns: "
          f"features {b.min() - a.min():.0f} ns (median of paired rounds {np.median(pair):.0f}); "
          f"keypoints + run_tick {w:.0f} ns (mean)")


if __name__ == "__main__":
    main()
