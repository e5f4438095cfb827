"""Why q̇ jumps: each tick of a tracked-operator run whose per-tick change exceeds a limit,
classified by an LP of its own (SciPy's HiGHS) on the tick's built problem.

    python benchmarks/probes/jump_causes.py 30:1024 30:1777 30:661 [--limit 0.5]

A run is ``seed:index`` of ``bench_operator.py runs`` (its set-up and closed loop,
``bench_operator.random_run`` and ``closed_loop``, as ``run_case`` runs them). For every
tick with max |q̇ − q̇_last| above ``--limit`` [rad/s] it prints the status, then, over
the clearance rows G q̇ ≤ h that q̇ = 0 breaks (the others and the limit bounds kept), the
least total shortfall Σ max(0, G q̇ − h) [m/s] (an L1 LP)

* ``free``: within the speed limits alone — 0 means a q̇ meets every row (safety can be
  kept), and the jump is safety's, which stands above smoothness in the order;
* ``in box``: within the per-tick box |q̇ − q̇_last| ≤ qp.max_qdot_change as well — what
  staying smooth would have cost;
* ``at q̇``: what the tick's q̇ leaves;

so ``in box − free`` is what the jump bought [m/s]. Then the holding arm's reach
|shoulder − wrist| / (upper arm + forearm) and the keypoints' speeds [m/s]: at the
scenario's REACH_SHARE the generator's operator steps after the handle, so the shoulder
moves with the device's own motion of the tick before (a one-tick feedback the resolver,
which takes the keypoints as given, cannot see).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import bench_operator as bo  # noqa: E402

from vishard7_qp.scenarios import REACH_SHARE  # noqa: E402


def least_shortfall(G: np.ndarray, h: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> float:
    """min Σ y s.t. G_v q̇ − y ≤ h_v (the rows q̇ = 0 breaks), y ≥ 0, the other rows hold,
    lb ≤ q̇ ≤ ub; inf where the other rows and the bounds leave no q̇."""
    from scipy.optimize import linprog

    active = np.isfinite(h)
    G, h = G[active], h[active]
    broken = h < 0.0
    nb, nv = int(broken.sum()), G.shape[1]
    if nb == 0:
        return 0.0
    A = np.zeros((G.shape[0], nv + nb))
    A[:, :nv] = G
    A[np.flatnonzero(broken), nv + np.arange(nb)] = -1.0
    cost = np.concatenate((np.zeros(nv), np.ones(nb)))
    bounds = list(zip(lb, ub)) + [(0.0, None)] * nb
    res = linprog(cost, A_ub=A, b_ub=h + 1e-9, bounds=bounds, method="highs")
    return float(res.fun) if res.status == 0 else float("inf")


def trace(seed: int, index: int, limit: float) -> list[str]:
    """The classified jumps of one run."""
    robot, config, _meter, scenario, resolver, q = bo.random_run(seed, index)
    box = config.qp.max_qdot_change
    reach = scenario.operator.upper + scenario.operator.fore
    rows = sum(p.witness_count for p in resolver.pairs)
    last_qd = None
    lines = []
    for k, q, _q_next, _twist, points, vel, out in bo.closed_loop(robot, config, scenario, resolver, q):
        qd = out.qdot.copy()
        if last_qd is not None and np.abs(qd - last_qd).max() > limit:
            problem = resolver._problem(rate_box=False)
            G, h = problem.G[:rows], problem.h[:rows]
            lo, hi = np.maximum(problem.lb, last_qd - box), np.minimum(problem.ub, last_qd + box)
            free = least_shortfall(G, h, problem.lb, problem.ub)
            in_box = least_shortfall(G, h, lo, hi) if np.all(lo <= hi) else float("inf")
            at = float(np.maximum(0.0, (G @ qd - h)[np.isfinite(h) & (h < 0.0)]).sum())
            share = float(np.linalg.norm(points[0] - points[2])) / reach
            speeds = np.linalg.norm(vel, axis=1)
            cause = ("safety kept, not within the box" if free <= 1e-9 else
                     f"safety cannot be kept: the jump bought {in_box - free:.4f} m/s")
            lines.append(f"{seed}:{index} tick {k} change {np.abs(qd - last_qd).max():.3f} rad/s | {out.detail} | "
                         f"shortfall free {free:.4f} in box {in_box:.4f} at q̇ {at:.4f} m/s: {cause} | reach "
                         f"{share:.3f}{' (the operator steps after the handle)' if share >= REACH_SHARE - 1e-6 else ''}"
                         f" | keypoint speeds {np.array2string(speeds, precision=3)}")
        last_qd = qd
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="seed:index of bench_operator's random runs")
    parser.add_argument("--limit", type=float, default=0.5, help="per-tick change to explain [rad/s]")
    args = parser.parse_args(argv)
    for run in args.runs:
        seed, index = (int(x) for x in run.split(":"))
        for line in trace(seed, index, args.limit):
            print(line, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
