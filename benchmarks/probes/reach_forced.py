"""Ticks of a tracked-operator run that end below d_s − 1 mm with safety giving way
although an LP finds a q̇ within the speed limits meeting every clearance row: how far
from the last q̇ is the nearest such q̇ (max over joints), against the device's reach
in one tick (qp.max_qdot_jump), within which the priority order searches?

    python benchmarks/probes/reach_forced.py 31:120

A run is ``seed:index`` of ``bench_operator.py runs`` (its set-up and closed loop). Per such
tick: coal's clearance, the status and that distance [rad/s].
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import linprog

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import bench_operator as bo  # noqa: E402


def _nearest_safe(G: np.ndarray, h: np.ndarray, lb: np.ndarray, ub: np.ndarray, last: np.ndarray) -> float | None:
    """The least max_k |q̇_k − last_k| [rad/s] of a q̇ in [lb, ub] meeting G q̇ ≤ h (an LP in
    (q̇, t)); None where there is no such q̇."""
    active = np.isfinite(h)
    n = G.shape[1]
    eye = np.eye(n)
    A = np.vstack((np.hstack((G[active], np.zeros((int(active.sum()), 1)))),
                   np.hstack((eye, -np.ones((n, 1)))), np.hstack((-eye, -np.ones((n, 1))))))
    b = np.concatenate((h[active] + 1e-9, last, -last))
    c = np.zeros(n + 1)
    c[n] = 1.0
    res = linprog(c, A_ub=A, b_ub=b, bounds=list(zip(lb, ub)) + [(0.0, None)], method="highs")
    return float(res.x[n]) if res.status == 0 else None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="seed:index")
    args = parser.parse_args()
    for spec in args.runs:
        seed, index = (int(v) for v in spec.split(":"))
        robot, config, meter, scenario, resolver, q = bo.random_run(seed, index)
        rows = sum(p.witness_count for p in resolver.pairs)
        reach, last = config.qp.max_qdot_jump, None
        for k, q, q_next, _twist, points, _vel, out in bo.closed_loop(robot, config, scenario, resolver, q):
            if (min(out.distances[1:]) < 0.08 or k % 10 == 0) and last is not None:
                d = meter.clearance(q_next, points)
                if d < config.damper.safety - bo.SAFETY_TOLERANCE and "safety" in out.gave_way:
                    pb = resolver._problem(rate_box=False)
                    near = _nearest_safe(pb.G[:rows], pb.h[:rows], pb.lb, pb.ub, last)
                    if near is not None:
                        print(f"{spec} tick {k} clearance {d:.4f} m | {out.detail} | the nearest safe q̇ within "
                              f"the speed limits is {near:.3f} rad/s from the last (the reach: {reach})")
            last = out.qdot.copy()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
