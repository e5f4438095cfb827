"""What each level of the priority order costs, inside compiled code, on the hard sweep's
relaxed and damped ticks.

    python benchmarks/probes/order_levels.py [--cases 10] [--seed 7] [--repeats 5]

Collects every tick the priority order settles in bench_tick's hard sweep (``--cases``
cases of bench_compare's sweep, seed ``--seed``: hard_replay's set-up, each tick's
workspace as ``kernels.prioritized`` found it and the tick's Jacobian), then runs the
order on each tick's state up to level 1, 2, 3 and 4-5 (:data:`kernels.PRIORITY_ORDER`:
the set-up — bounds and the kept rows' copy — then safety, smoothness, the wrist margin,
the hand), 3 times in a compiled loop, least of ``--repeats``, and prints each level's
cost (the difference of consecutive prefixes, µs: median, p90, p99) and the mean of each
over the 5 % dearest ticks. The set-up's figure includes one call from Python with its
13 arguments; the rest is compiled work. The levels are called as
``kernels.relaxation.prioritized`` calls them, on the same arrays.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import hard_replay  # noqa: E402

import vishard7_qp as v7  # noqa: E402
from vishard7_qp import kernels as K  # noqa: E402
from vishard7_qp.kernels import relaxation as RX  # noqa: E402
from vishard7_qp.kernels.common import (  # noqa: E402
    I_MOTION, P_LGAIN, V_HIGH, V_LASTQD, V_LOW, V_VMAX, copy_into)
from vishard7_qp.kernels.constraints import limit_bounds  # noqa: E402

LEVELS = ("safety", "smoothness", "wrist", "hand")


@njit(cache=False)
def _prefix(q, twist, jac, offsets, prm, V, GH, info, Lf, rho, stage, reps):
    """prioritized's levels up to ``stage`` (1: the set-up alone, 5: through the hand),
    ``reps`` times from the same state (V and info restored each time)."""
    nv = V.shape[1]
    nfeat = offsets[offsets.shape[0] - 1]
    keep_v, keep_info = V.copy(), info.copy()
    for _ in range(reps):
        V[:, :] = keep_v
        info[:] = keep_info
        buf = np.empty(5 * nv)
        lb, ub, lb0, ub0, w = buf[:nv], buf[nv:2 * nv], buf[2 * nv:3 * nv], buf[3 * nv:4 * nv], buf[4 * nv:]
        limit_bounds(q, V[V_LOW], V[V_HIGH], V[V_VMAX], prm[P_LGAIN], lb, ub)
        copy_into(lb0, lb)
        copy_into(ub0, ub)
        motion = info[I_MOTION] != 0.0
        ref = V[V_LASTQD] if motion else np.zeros(nv)
        GK = GH.copy()
        GK[:, nv] = math.inf
        RX.kept_levels(GH, nfeat, prm, V, GK, lb, ub, ref, motion, w, min(stage, 4) - 1)
        if stage >= 5:
            RX._hand(twist, jac, prm, V, GK, lb, ub, Lf, rho, motion, info, w)
    V[:, :] = keep_v
    info[:] = keep_info


class _States(list):
    """hard_replay's states with each tick's Jacobian kept (the resolver's is overwritten
    by the next tick)."""

    def append(self, item):
        super().append((*item, item[0]._jac6.copy()))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=10)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    robot, config = v7.Vishard7(), v7.Config()
    v7.kernels.warm_up()
    states = _States()
    hard_replay.collect(robot, config, args.cases, args.seed, 1, states)
    us = np.zeros((len(states), 5))
    for i, (r, ws, _code, jac6) in enumerate(states):
        v = K.views(ws, r._lay)
        call = (v.q, v.twist, jac6[:v.twist.shape[0]], v.offsets, v.prm, v.V, v.GH, v.info, v.Lf,
                v.info[K.I_RHO])
        for stage in range(1, 6):
            _prefix(*call, stage, 1)
            best = math.inf
            for _ in range(args.repeats):
                t0 = time.perf_counter_ns()
                _prefix(*call, stage, 3)
                best = min(best, (time.perf_counter_ns() - t0) / 3)
            us[i, stage - 1] = best / 1e3
    cost = np.column_stack((us[:, 0], np.diff(us, axis=1)))
    dear = us[:, 4] >= np.percentile(us[:, 4], 95)
    print(f"{len(states)} relaxed or damped ticks; µs: median / p90 / p99, and the mean over the 5 % dearest")
    for j, name in enumerate(("set-up (+ the call)", *LEVELS, "whole order")):
        col = us[:, 4] if j == 5 else cost[:, j]
        print(f"{name:20s} " + " / ".join(f"{np.percentile(col, p):.2f}" for p in (50, 90, 99))
              + f"   {col[dear].mean():.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
