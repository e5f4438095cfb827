"""Where the compiled tick's time goes, timed inside compiled code (no dispatcher).

    python benchmarks/probes/compiled_split.py [--rounds 5]

bench_profile times each piece through its own call from Python, so each figure carries
a call's 0.3-1 µs. Here each piece runs in a compiled loop over the postures and twists
of the paper's closed-loop runs (VISHARD7, default qp): the whole ``run_tick``, the task
Jacobian with its placements (``placed_frame_jacobian``), the pairs' features
(``placed_features``) and ``tick`` (criteria, projection, rows, structural solve) after
them. Printed: ns a call, least and median over rounds.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from numba import njit

import vishard7_qp as v7
from vishard7_qp import kernels as K
from vishard7_qp.kernels import ticks as T
from vishard7_qp.kernels.table import f64_matrix, f64_vector, i64_vector


@njit(cache=False)
def _whole(qs, ws_, table, record):
    s = 0.0
    for i in range(qs.shape[0]):
        s += T.run_tick(qs[i], ws_[i], table, record)[0]
    return s


@njit(cache=False)
def _jacobian(qs, table):
    jac6, model = f64_matrix(table, T.T_JAC), f64_matrix(table, T.T_MODEL)
    nj = model.shape[0] - 1
    R, p, fp = np.empty((nj, 3, 3)), np.empty((nj, 3)), np.empty(3)
    for i in range(qs.shape[0]):
        T.placed_frame_jacobian(qs[i], model, R, p, jac6, fp)
    return jac6[0, 0]


if hasattr(T, "_place_views"):  # (the tick's own work space; an older checkout allocates)
    @njit(cache=False)
    def _features(qs, table):
        model, kinds = f64_matrix(table, T.T_MODEL), i64_vector(table, T.T_KINDS)
        params, ws, lay = f64_matrix(table, T.T_PARAMS), f64_vector(table, T.T_WS), i64_vector(table, T.T_LAY)
        FE, feat, aux, L, V, c_ca, info, GH, Lf, scratch, prm, offsets, q, twist = T.views(ws, lay)
        R, p, hands, tmp = T._place_views(f64_vector(table, T.T_PLACE), model.shape[0] - 1, qs.shape[1])
        for i in range(qs.shape[0]):
            T.placed_features(qs[i], kinds, params, offsets, FE, feat, aux, L, R, p, tmp)
        return FE[0, 0]
else:
    @njit(cache=False)
    def _features(qs, table):
        model, kinds = f64_matrix(table, T.T_MODEL), i64_vector(table, T.T_KINDS)
        params, ws, lay = f64_matrix(table, T.T_PARAMS), f64_vector(table, T.T_WS), i64_vector(table, T.T_LAY)
        FE, feat, aux, L, V, c_ca, info, GH, Lf, scratch, prm, offsets, q, twist = T.views(ws, lay)
        nj = model.shape[0] - 1
        R, p = np.empty((nj, 3, 3)), np.empty((nj, 3))
        for i in range(qs.shape[0]):
            T.placed_features(qs[i], kinds, params, offsets, FE, feat, aux, L, R, p)
        return FE[0, 0]


@njit(cache=False)
def _core(qs, ws_, table, jacs, FEs):
    """tick() alone: the Jacobian and features of each posture precomputed."""
    jac6, ws, lay = f64_matrix(table, T.T_JAC), f64_vector(table, T.T_WS), i64_vector(table, T.T_LAY)
    FE, feat, aux, L, V, c_ca, info, GH, Lf, scratch, prm, offsets, q, twist = T.views(ws, lay)
    s = 0.0
    for i in range(qs.shape[0]):
        jac6[:, :] = jacs[i]
        FE[:, :] = FEs[i]
        T.tick(True, qs[i], ws_[i], jac6[:ws_.shape[1]], FE, feat, offsets, prm, V, GH, c_ca, info, Lf, scratch)
        T.remember(qs[i], V, info)
        s += info[0]
    return s


@njit(cache=False)
def _staged(qs, ws_, table, jacs, FEs, stage):
    """tick()'s pieces in order, stopping after ``stage`` (1 criteria, 2 bounds and rows,
    3 projection, 4 dampers and rate box, 5 null vector, 6 structural solve)."""
    jac6, ws, lay = f64_matrix(table, T.T_JAC), f64_vector(table, T.T_WS), i64_vector(table, T.T_LAY)
    FE, feat, aux, L, V, c_ca, info, GH, Lf, scratch, prm, offsets, q, twist = T.views(ws, lay)
    m = ws_.shape[1]
    s = 0.0
    for i in range(qs.shape[0]):
        jac6[:, :] = jacs[i]
        FE[:, :] = FEs[i]
        q = qs[i]
        twist = ws_[i]
        jac = jac6[:m]
        T.preferred_velocity(q, jac, FE, offsets, prm, V, c_ca)
        if stage >= 2:
            qp0 = V[T.V_QP0]
            T.copy_into(qp0, V[T.V_QDOT0])
            T.return_velocity(q, V[T.V_LOW], V[T.V_HIGH], prm[T.P_LGAIN], prm[T.P_RETURN], V[T.V_WORK])
            T.limit_bounds(q, V[T.V_LOW], V[T.V_HIGH], V[T.V_VMAX], prm[T.P_LGAIN], V[T.V_LB], V[T.V_UB])
            T.singularity_row(q, int(prm[T.P_SING_JOINT]), prm[T.P_SINF], prm[T.P_SSAFE], prm[T.P_SXI], GH,
                              FE.shape[0])
            T.availability(True, prm, V, GH, FE.shape[0])
        if stage >= 3:
            lam, manip, rho = T.project(jac, twist, V[T.V_QP0], V[T.V_WINV], V[T.V_AVAIL], prm[T.P_THRESH],
                                        prm[T.P_LAMMAX], prm[T.P_RATE_LIN], prm[T.P_RATE_ANG], V[T.V_GP], Lf, scratch)
        if stage >= 4:
            T.damper_rows(FE, feat, prm[T.P_DGAIN], prm[T.P_DSAFE], prm[T.P_RECOVER], GH, 0)
        if stage >= 5:
            T.null_vector(jac, V[T.V_WINV], Lf, V[T.V_N], scratch)
        if stage >= 6:
            r = T.structural_solve(jac, twist, V[T.V_GP], V[T.V_N], GH, V[T.V_LB], V[T.V_UB], V[T.V_QDOT])
            s += r[3]
        s += V[T.V_QDOT0, 0]
    return s


@njit(cache=False)
def _copies(qs, table, jacs, FEs):
    jac6 = f64_matrix(table, T.T_JAC)
    ws, lay = f64_vector(table, T.T_WS), i64_vector(table, T.T_LAY)
    FE = T.views(ws, lay)[0]
    for i in range(qs.shape[0]):
        jac6[:, :] = jacs[i]
        FE[:, :] = FEs[i]
    return FE[0, 0]


def _ns(fn, n, rounds):
    fn()
    out = []
    for _ in range(rounds):
        t = time.perf_counter_ns()
        fn()
        out.append((time.perf_counter_ns() - t) / n)
    return min(out), float(np.median(out))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    robot, config = v7.Vishard7(), v7.Config()
    qs, ws_ = [], []
    for sc in v7.scenarios.paper_scenarios():
        res = v7.simulate(robot, v7.make_resolver(robot, config), sc, config=config)
        qs.append(res.log["q"])
        ws_.append(res.log["twist"])
    qs, ws_ = np.ascontiguousarray(np.vstack(qs)), np.ascontiguousarray(np.vstack(ws_))
    resolver = v7.make_resolver(robot, config)
    table = resolver._tick_table.table
    record = np.empty(0)
    ws_ = np.ascontiguousarray(ws_[:, :resolver.task_size])
    n = qs.shape[0]
    # each posture's Jacobian and features, for tick() alone
    jac_view, FE = f64_matrix(table, T.T_JAC), resolver._features.FE
    jacs, FEs = [], []
    for i in range(n):
        K.run_tick_strict(qs[i], ws_[i], table, record)
        jacs.append(np.array(jac_view))
        FEs.append(FE.copy())
    jacs, FEs = np.array(jacs), np.array(FEs)
    resolver.reset()
    print(f"{n} ticks, ns a call (least, median of {args.rounds} rounds)")
    for label, fn in (("run_tick (whole)", lambda: _whole(qs, ws_, table, record)),
                      ("  jacobian + placements", lambda: _jacobian(qs, table)),
                      ("  features", lambda: _features(qs, table)),
                      ("  tick() (+ copies)", lambda: (resolver.reset(), _core(qs, ws_, table, jacs, FEs))),
                      ("  copies alone", lambda: _copies(qs, table, jacs, FEs))) + tuple(
            (f"  staged to {k}", (lambda k=k: _staged(qs, ws_, table, jacs, FEs, k))) for k in range(1, 7)):
        lo, med = _ns(fn, n, args.rounds)
        print(f"{label:28s} {lo:8.0f} {med:8.0f}")


if __name__ == "__main__":
    main()
