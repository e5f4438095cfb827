"""The compiled kernels: the dual active-set solver of the soft problem, the
structural solve as a backend, the workspace layout."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

import vishard7_qp as v7
from vishard7_qp import kernels as K
from vishard7_qp.qp.backends import DaqpBackend, NullspaceBackend, make_backend
from vishard7_qp.qp.problem import QPProblem, relax


def _solve(H, f, G, h, lb, ub):
    n = f.shape[0]
    C = np.vstack((-G, np.eye(n), -np.eye(n)))
    b = np.concatenate((-h, lb, -ub))
    x = np.zeros(n)
    status, _ = K.dual_active_set(H.copy(), f, C, b, C.shape[0], x, np.zeros(n + 1), np.zeros(n + 1, np.int64),
                                  np.zeros(n))
    return status, x


def _random_problem(rng, duplicate):
    n, m = 7, int(rng.integers(1, 25))
    A = rng.normal(size=(n, n))
    H = A @ A.T + 10.0 ** rng.uniform(-3, 1) * np.eye(n)
    f = 3.0 * rng.normal(size=n)
    G = rng.normal(size=(m, n))
    h = 0.5 * rng.normal(size=m) + (rng.random() < 0.5)
    if duplicate:  # repeated and parallel rows, as neighbouring features give
        G = np.vstack((G, G[:3], 2.0 * G[:2]))
        h = np.concatenate((h, h[:3], 2.0 * h[:2]))
    lb, ub = -rng.uniform(0.1, 2.0, size=n), rng.uniform(0.1, 2.0, size=n)
    return H, f, G, h, lb, ub


@pytest.mark.parametrize("duplicate", [False, True], ids=["plain", "repeated rows"])
def test_dual_active_set_matches_daqp(duplicate):
    rng = np.random.default_rng(5)
    daqp = DaqpBackend()
    worst, solved, infeasible = 0.0, 0, 0
    for _ in range(600):
        H, f, G, h, lb, ub = _random_problem(rng, duplicate)
        status, x = _solve(H, f, G, h, lb, ub)
        ref = daqp.solve(QPProblem(H, f, None, None, G, h, lb, ub, ()))
        if ref.found:
            assert status == 0
            worst = max(worst, float(np.abs(x - ref.x).max()))
            solved += 1
        else:  # DAQP proves infeasibility: so must we
            assert status == 1
            infeasible += 1
    assert worst <= 1e-8
    assert solved > 200 and infeasible > 50  # both outcomes were exercised


def test_dual_active_set_matches_daqp_on_degenerate_problems():
    """Many rows in a low-dimensional subspace (as the features of one pair and a tight
    per-tick box give): the active set fills the subspace and a violated row lies in
    its span, which takes the method's dual-only steps. (A multiplier lost in that step
    once returned a feasible, non-optimal q̇ on 0.15 % of the 10,000-run sweep's ticks.)"""
    rng = np.random.default_rng(9)
    daqp = DaqpBackend()
    worst, compared = 0.0, 0
    for _ in range(800):
        n = 7
        A = rng.normal(size=(n, n))
        H = A @ A.T + 0.1 * np.eye(n)
        f = 5.0 * rng.normal(size=n)
        dims = rng.choice(n, size=int(rng.integers(1, 4)), replace=False)
        m = int(rng.integers(3, 20))
        G = np.zeros((m, n))
        G[:, dims] = rng.normal(size=(m, dims.size))
        h = 0.3 * rng.normal(size=m) + 0.5
        centre = 0.1 * rng.normal(size=n)
        lb, ub = centre - rng.uniform(0.05, 0.3, size=n), centre + rng.uniform(0.05, 0.3, size=n)
        status, x = _solve(H, f, G, h, lb, ub)
        ref = daqp.solve(QPProblem(H, f, None, None, G, h, lb, ub, ()))
        if not ref.found:
            assert status != 0 or max((G @ x - h).max(), (lb - x).max(), (x - ub).max()) > 1e-9
            continue
        assert status == 0
        worst = max(worst, float(np.abs(x - ref.x).max()))
        compared += 1
    assert compared > 300
    assert worst <= 1e-8


def test_dual_active_set_reports_an_infeasible_row_and_a_bad_hessian():
    H, f = np.eye(7), np.zeros(7)
    zero_row = np.zeros((1, 7))
    lb, ub = -np.ones(7), np.ones(7)
    assert _solve(H, f, zero_row, np.array([-1.0]), lb, ub)[0] == 1  # 0 · x ≤ −1
    assert _solve(H, f, zero_row, np.array([1.0]), lb, ub)[0] == 0
    assert _solve(-H, f, zero_row, np.array([1.0]), lb, ub)[0] == 3


@pytest.mark.parametrize("model, x, heading", [("paper", 0.03, 0.0), ("clearance", 0.09, math.pi)])
def test_builtin_relaxed_solve_equals_daqp(robot, model, x, heading):
    """An infeasible hard task (the handle pushed into the column, standing still
    breaks its damper): the compiled priority order gives the q̇ of the same levels
    solved one by one by DAQP (tests/lexicographic.py), meets every clearance row (the
    safety level does not give way: some q̇ meets them) and moves the handle off its
    command only where the rows demand it. A resolver whose relaxed solver is DAQP
    recovers it by the soft task."""
    from lexicographic import priority_order

    q = robot.posture_from_handle((x, 0.0), heading)
    twist = np.array([-0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    config = v7.Config().with_overrides(geometry={"model": model})
    builtin = v7.make_resolver(robot, config.with_overrides(qp={"relaxed_solver": "builtin"}), kind="qp")
    daqp = v7.make_resolver(robot, config.with_overrides(qp={"relaxed_solver": "daqp"}), kind="qp")
    a, b = builtin.step(q, twist), daqp.step(q, twist)
    assert a.relaxed and b.relaxed and not a.fallback and not b.fallback
    assert b.detail.startswith("relaxed") and "safety" not in a.detail
    problem = builtin.last_problem
    assert (problem.G @ a.qdot - problem.h).max() <= 1e-6  # every row as built holds
    _G, _hk, _lb, _ub, ref, _bits, aside = priority_order(builtin, q, None, a.task_weight)
    if ref is None:  # the rows push the handle aside: by no more than they demand
        assert a.detail == "relaxed (scaled task; gave way: hand)"
        np.testing.assert_allclose(a.qdot, aside[0], atol=1e-6)
    else:
        np.testing.assert_allclose(a.qdot, ref, atol=1e-7)
    soft = relax(daqp.last_problem, daqp.slack_weight)
    np.testing.assert_allclose(b.qdot, DaqpBackend().solve(soft).x, atol=1e-8)


def test_nullspace_backend_solves_a_structured_problem_and_hands_on_the_rest(robot, rng):
    from conftest import random_posture

    resolver = v7.make_resolver(robot, kind="qp")
    backend = make_backend("nullspace")
    assert isinstance(backend, NullspaceBackend)
    quadprog = make_backend("quadprog")
    agreed = 0
    for _ in range(40):
        out = resolver.step(random_posture(robot, rng), 0.2 * rng.normal(size=6))
        problem = resolver.last_problem
        if not out.detail.startswith("solved (nullspace"):
            continue
        res, ref = backend.solve(problem), quadprog.solve(problem)
        assert res.found and res.status == "solved (nullspace)"
        np.testing.assert_allclose(res.x, ref.x, atol=1e-8)
        np.testing.assert_allclose(res.x, out.qdot, atol=1e-12)
        agreed += 1
    assert agreed > 10
    soft = relax(problem, 400.0)  # no equality: no 1-D structure
    res = backend.solve(soft)
    assert res.found and "no 1-D structure" in res.status
    np.testing.assert_allclose(res.x, quadprog.solve(soft).x, atol=1e-8)


def test_layout_views_do_not_overlap():
    lay = K.layout([10, 8], 7, 19, 6)
    ws = np.arange(int(lay[K.L_END]), dtype=float)
    v = K.views(ws, lay)
    views = [getattr(v, name) for name in v._fields if name != "offsets"]  # (offsets: in lay)
    assert v.q.shape == (7,) and v.twist.shape == (6,)
    seen = np.zeros(ws.size, int)
    for v in views:
        idx = v.reshape(-1).astype(int)
        seen[idx] += 1
    assert np.all(seen == 1)  # every float belongs to exactly one array


def test_a_changed_kernel_module_empties_the_cache_of_all_of_them(tmp_path):
    """numba keys a cached function on its own file only, so a caller compiled with an
    edited callee of another module would keep the old code: the whole folder's cache
    goes when any module of it changes (and only then), other files stay."""
    from vishard7_qp.kernels.common import CACHE_STAMP, drop_stale_cache

    src, cache = tmp_path / "src", tmp_path / "cache"
    src.mkdir()
    cache.mkdir()
    (src / "ticks.py").write_text("a = 1\n")
    (src / "constraints.py").write_text("b = 2\n")

    def fill():
        for name in ("ticks.run_tick-10.py311.nbi", "ticks.run_tick-10.py311.1.nbc",
                     "constraints.damper_rows-5.py311.nbi", "other.f-1.py311.nbi"):
            (cache / name).write_text("x")

    fill()
    assert drop_stale_cache(src, cache)  # no stamp yet: built from unknown sources
    assert sorted(p.name for p in cache.iterdir()) == sorted(["other.f-1.py311.nbi", CACHE_STAMP])
    fill()
    assert not drop_stale_cache(src, cache)  # same sources: the cache is kept
    assert len(list(cache.glob("ticks.*"))) == 2
    (src / "constraints.py").write_text("b = 3\n")  # a callee's module edited
    assert drop_stale_cache(src, cache)
    assert not list(cache.glob("ticks.*")) and not list(cache.glob("constraints.*"))
    assert (cache / "other.f-1.py311.nbi").exists()


def test_importing_the_package_compiles_and_deletes_nothing():
    """The kernels compile (or load) on first use or by v7.warm_up(); the stale-cache check
    runs with the first robot, not at import."""
    code = ("import vishard7_qp, vishard7_qp.kernels as K\n"
            "from numba.core.registry import CPUDispatcher\n"
            "from vishard7_qp.kernels import common\n"
            "assert not common._CACHE_CHECKED, 'the cache was checked at import'\n"
            "compiled = [n for n in dir(K) if isinstance(getattr(K, n), CPUDispatcher) and getattr(K, n).signatures]\n"
            "assert not compiled, compiled\n"
            "vishard7_qp.Vishard7()\n"
            "assert common._CACHE_CHECKED\n")
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, timeout=120)


def test_an_array_table_lists_writable_c_arrays_and_the_compiled_views_are_those_arrays():
    """kernels.table: the compiled side reads and writes the very arrays a table lists
    (by address and shape), and a table refuses any array those views could not be."""
    from numba import njit

    from vishard7_qp.kernels.table import ArrayTable, f64_matrix, f64_vector, i64_vector

    @njit(cache=False)
    def touch(table):
        m, v, iv = f64_matrix(table, 0), f64_vector(table, 1), i64_vector(table, 2)
        m[1, 2] += 1.0
        v[3] = m[0, 1] + iv[1]
        iv[0] = m.shape[0] * 100 + m.shape[1]
        return v.shape[0]

    m, v, iv = np.arange(12.0).reshape(3, 4), np.zeros(5), np.array([0, 7], dtype=np.int64)
    t = ArrayTable((m, v, iv))
    assert t.arrays[0] is m and t.table.dtype == np.int64 and t.table.shape == (9,)
    assert touch(t.table) == 5
    assert m[1, 2] == 7.0 and v[3] == 1.0 + 7 and iv[0] == 304
    read_only = np.zeros(3)
    read_only.flags.writeable = False
    for i, bad in enumerate((np.zeros(4, np.float32), np.zeros((4, 4))[:, 1], read_only, np.zeros((2, 2, 2)),
                             [0.0, 1.0], np.zeros(3, np.int32))):
        with pytest.raises(TypeError, match="table entry 1"):
            ArrayTable((v, bad))


def test_the_resolver_tables_follow_its_arrays(robot):
    """The tick's table lists the resolver's current arrays after its pairs are
    replaced (a new workspace), and the shoulder's fast path its current kept state
    after the shoulder changes from 2 to 3 entries and back: the same q̇ and kept state
    as the checked path (lists) on every step."""
    q = robot.posture_from_handle((0.3, 0.0), -1.5)
    twist = np.array([0.02, -0.01, 0.0, 0.0, 0.0, 0.1])
    fast, checked = v7.make_resolver(robot), v7.make_resolver(robot)
    for k in range(12):
        x = 0.62 + 0.004 * k
        pos = np.array([x, 0.03, 0.4]) if (k // 3) % 2 else np.array([x, 0.03])
        vel = np.full(pos.shape, -0.2)
        a = fast.step(q, twist, {"shoulder": (pos, vel)})
        b = checked.step(q, twist, {"shoulder": (pos.tolist(), vel.tolist())})
        assert np.array_equal(a.qdot, b.qdot) and np.array_equal(a.distances, b.distances), k
        kept = fast.obstacles["shoulder"]
        assert np.array_equal(kept[0], pos) and np.array_equal(kept[1], vel), k
        assert fast._shoulder_table is not None
    pairs = fast.pairs
    fast.pairs = pairs  # a new workspace: the tick's table must list it
    assert fast._tick_table.arrays[4] is fast._ws and fast._tick_table.arrays[3] is fast._params
    fresh = v7.make_resolver(robot)
    shoulder = {"shoulder": (np.array([0.66, 0.02]), np.array([-0.1, 0.0]))}
    for _ in range(3):
        assert np.array_equal(fast.step(q, twist, shoulder).qdot, fresh.step(q, twist, shoulder).qdot)


def test_dual_active_set_in_its_work_space_solves_the_same_and_allocates_nothing():
    """With das_work_size floats of work the dual active set takes its arrays from it:
    the same status and x, bit for bit, as with its own allocations (work of n), and no
    allocation in the call (counted by numba's runtime in a fresh process)."""
    rng = np.random.default_rng(11)
    for _ in range(300):
        H, f, G, h, lb, ub = _random_problem(rng, bool(rng.integers(2)))
        n = f.shape[0]
        C = np.vstack((-G, np.eye(n), -np.eye(n)))
        b = np.concatenate((-h, lb, -ub))
        out = []
        for size in (n, K.das_work_size(n, C.shape[0])):
            x = np.zeros(n)
            status, iters = K.dual_active_set(H.copy(), f, C, b, C.shape[0], x, np.zeros(n + 1),
                                              np.zeros(n + 1, np.int64), np.full(size, np.nan))
            out.append((status, iters, x))
        assert out[0][:2] == out[1][:2] and np.array_equal(out[0][2], out[1][2])
    code = """
import numpy as np
from numba import njit
from numba.core.runtime import rtsys
from vishard7_qp import kernels as K

@njit
def solve(times, H, f, C, b, x, u, active, work):
    for _ in range(times):
        Hc = H.copy()
        K.dual_active_set(Hc, f, C, b, C.shape[0], x, u, active, work)

n = 7
rng = np.random.default_rng(1)
A = rng.normal(size=(n, n))
H, f = A @ A.T + np.eye(n), rng.normal(size=n)
C, b = np.vstack((np.eye(n), -np.eye(n))), np.full(2 * n, -0.1)
args = (H, f, C, b, np.zeros(n), np.zeros(n + 1), np.zeros(n + 1, np.int64))
for size in (n, K.das_work_size(n, 2 * n)):
    work = np.zeros(size)
    solve(1, *args, work)
    counts = []
    for times in (1, 11):
        before = rtsys.get_allocation_stats().alloc
        solve(times, *args, work)
        counts.append(rtsys.get_allocation_stats().alloc - before)
    print((counts[1] - counts[0]) // 10)  # per call, less the copy of H
"""
    env = dict(os.environ, NUMBA_NRT_STATS="1")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600)
    assert run.returncode == 0, run.stderr
    own, in_work = (int(x) for x in run.stdout.split())
    assert own == 1 + 6 and in_work == 1  # (the copy of H in the loop is the one left)


def test_an_array_table_alone_keeps_its_arrays_alive():
    """A caller may keep only ``ArrayTable(...).table`` (the resolver's tables did, and a
    work array listed nowhere else was freed and then written by the tick: the bridge
    test caught it): the table array itself holds the arrays it points to."""
    import gc
    import weakref

    from numba import njit

    from vishard7_qp.kernels.table import ArrayTable, f64_matrix

    @njit(cache=False)
    def total(table):
        m = f64_matrix(table, 0)
        return m.sum()

    work = np.arange(12.0).reshape(4, 3)
    alive = weakref.ref(work)
    table = ArrayTable((work,)).table
    del work
    gc.collect()
    churn = [np.full((4, 3), -1.0) for _ in range(1000)]  # would reuse freed memory
    assert alive() is not None and total(table) == 66.0
    del table, churn
    gc.collect()
    assert alive() is None  # and nothing leaks once the table goes


def test_the_kernels_run_as_pure_python_under_numba_disable_jit_with_the_same_qdot():
    """NUMBA_DISABLE_JIT=1 (numba's switch for stepping through kernels in a debugger or
    measuring their coverage): the package imports and a resolver steps in pure Python,
    the tables read back by a registry of their arrays, and q̇ is the compiled tick's bit
    for bit (the same IEEE operations in the same order) — on the paper's man-machine
    scenario and with the tracked operator's primitive pairs; and a step given lists and
    tuples, which the strict entry points refuse (TypeError) for Python to convert."""
    code = (
        "import numpy as np, vishard7_qp as v7\n"
        "robot = v7.Vishard7()\n"
        "for cfg, name in (({}, 'man_machine_yaw'), ({'operator': {'model': 'tracked', 'arms': 2}}, 'operator_lean_in')):\n"
        "    config = v7.Config.from_dict(cfg)\n"
        "    sc = v7.scenarios.get(name)\n"
        "    r = v7.simulate(robot, v7.make_resolver(robot, config), sc, config=config, duration=0.15)\n"
        "    np.save(name + '.npy', r.log['qdot'])\n"
        "res = v7.make_resolver(robot, v7.Config())\n"  # (lists and tuples: the strict tick refuses, Python converts)
        "out = res.step(list(robot.posture_from_handle((0.3, 0.0), -1.5)), [0.01, 0, 0, 0, 0, 0.1],\n"
        "               obstacles={'shoulder': ((0.7, 0.05), (0.0, -0.1))})\n"
        "np.save('lists.npy', out.qdot)\n")
    import tempfile
    with tempfile.TemporaryDirectory() as folder:
        for jit in ("0", "1"):
            env = dict(os.environ, NUMBA_DISABLE_JIT=jit)
            run = subprocess.run([sys.executable, "-c", code.replace("name + '.npy'", f"name + '{jit}.npy'")
                                  .replace("'lists.npy'", f"'lists{jit}.npy'")],
                                 capture_output=True, text=True, env=env, cwd=folder, timeout=600)
            assert run.returncode == 0, run.stderr
        for name in ("man_machine_yaw", "operator_lean_in", "lists"):
            compiled, python = (np.load(os.path.join(folder, f"{name}{j}.npy")) for j in "01")
            assert compiled.shape == python.shape and (compiled.shape[0] >= 100 or name == "lists")
            assert np.array_equal(compiled, python), name


def test_the_soft_problem_of_a_damped_tick_without_null_space_meets_the_rows_and_is_the_soft_optimum():
    """kernels.relaxation._soft (a damped tick of an arm with no null space to move in: a
    6-joint arm's pose task, where the damped q̇ breaks a row): the soft task's optimum,
    min ½|q̇ − q̇₀|²_W + ½ρ|Jq̇ − ω|² under the rows and the bounds, first within the
    per-tick bound, then, where that cannot be met, within the limit bounds and the reach
    alone (info[I_DROPPED] says the smoothness level gave way). Checked against quadprog
    on the same QP; the rows hold. (Neither the hard sweep, the moving runs nor the QP,
    safety, faithfulness, regression and damping tests reach this path: measured with
    NUMBA_DISABLE_JIT=1 and coverage.)"""
    from vishard7_qp.config import Config
    from vishard7_qp.kernels import relaxation as RX

    rng = np.random.default_rng(4)
    nv = 6
    jac = rng.normal(size=(6, nv))
    jac[5] = jac[4] + 1e-3 * rng.normal(size=nv)  # nearly singular: a damped tick
    twist = np.array([0.05, -0.02, 0.01, 0.0, 0.2, 0.2])
    q = np.zeros(nv)
    prm, V, info = np.zeros(K.N_PRM), np.zeros((K.NV_ROWS, nv)), np.zeros(K.N_INFO)
    prm[K.P_SOFT], prm[K.P_LGAIN], prm[K.P_MAXJUMP] = 1.0, 10.0, 0.5
    V[K.V_W] = rng.uniform(0.5, 2.0, nv)
    V[K.V_LOW], V[K.V_HIGH], V[K.V_VMAX] = -3.0, 3.0, 2.0
    V[K.V_QP0] = rng.normal(scale=0.1, size=nv)
    GH = np.zeros((2, nv + 1))
    GH[0, :nv], GH[0, nv] = rng.normal(size=nv), 0.02  # a clearance row
    GH[1, :nv], GH[1, nv] = 0.0, np.inf  # a row not watched this tick
    quadprog = make_backend("quadprog", Config().qp)
    rho = 50.0
    for rate_box, c in ((True, 0.05), (True, 1e-4), (False, 0.0)):
        last = rng.normal(scale=0.05, size=nv)
        V[K.V_LASTQD] = last
        K.limit_bounds(q, V[K.V_LOW], V[K.V_HIGH], V[K.V_VMAX], prm[K.P_LGAIN], V[K.V_LB], V[K.V_UB])
        limit_lb, limit_ub = V[K.V_LB].copy(), V[K.V_UB].copy()
        if rate_box:  # the per-tick box about the last q̇, as the tick builds it
            V[K.V_LB], V[K.V_UB] = np.maximum(limit_lb, last - c), np.minimum(limit_ub, last + c)
        info[:] = 0.0
        info[K.I_RATEBOX] = 1.0 if rate_box else 0.0
        info[K.I_CODE] = K.CODE_NEED_SOFT
        # a box so tight (1e-4 about the last q̇) that the clearance row cannot be met in it
        GH[0, nv] = 0.02 if c != 1e-4 else float(GH[0, :nv] @ last) - 0.01
        RX._soft(q, twist, jac, prm, V, GH, info, rho, K.CODE_DAMPED_SOFT)
        assert info[K.I_CODE] == K.CODE_DAMPED_SOFT
        qd = V[K.V_QDOT].copy()
        lb, ub = V[K.V_LB], V[K.V_UB]
        if c == 1e-4:  # the box's QP was infeasible: solved again within the limits and the reach
            assert info[K.I_DROPPED] == RX.GAVE_SMOOTH
            lb, ub = np.maximum(limit_lb, last - 0.5), np.minimum(limit_ub, last + 0.5)
        W = V[K.V_W]
        P = np.diag(W) + rho * jac.T @ jac
        f = -W * V[K.V_QP0] - rho * jac.T @ twist
        ref = quadprog.solve(QPProblem(P, f, None, None, GH[:1, :nv], GH[:1, nv], lb, ub, ("row",)))
        assert ref.found
        assert GH[0, :nv] @ qd <= GH[0, nv] + 1e-9
        assert np.all(qd >= lb - 1e-9) and np.all(qd <= ub + 1e-9)
        assert np.allclose(qd, ref.x, atol=1e-7), (rate_box, c, qd - ref.x)
