"""The hard QP reduced to the null space (k = nv − m dimensions) against quadprog on the
full problem, and the position task (``resolver.task = "position"``) that uses it."""

from __future__ import annotations

import numpy as np
import pytest
import quadprog
from conftest import coal_clearance

import vishard7_qp as v7
from vishard7_qp import kernels as K
from vishard7_qp.arms.panda import SPHERE_ON_PATH, panda_obstacle_demo
from vishard7_qp.errors import ConfigError, InputError

SAFETY = v7.Config().damper.safety


def _full_qp(W, qdot0, J, twist, G, h, lb, ub):
    """quadprog on the whole problem: min ½|q̇ − q̇₀|²_W s.t. J q̇ = ω, G q̇ ≤ h, lb ≤ q̇ ≤ ub."""
    nv = len(qdot0)
    C = np.vstack([J, -G, np.eye(nv), -np.eye(nv)]).T
    b = np.concatenate([twist, -h, lb, -ub])
    return quadprog.solve_qp(np.diag(W), W * qdot0, C, b, meq=J.shape[0])[0]


def _problem(rng, m, nv=7, rows=12):
    J = rng.normal(size=(m, nv))
    W = rng.uniform(0.5, 2.0, nv)
    qdot0 = 2.0 * rng.normal(size=nv)  # far from the feasible set: rows and bounds bind
    twist = rng.normal(size=m) * 0.3
    # rows and bounds that a random feasible point meets with slack, many of them active at the optimum
    x_feas = np.linalg.lstsq(J, twist, rcond=None)[0]
    G = rng.normal(size=(rows, nv))
    h = G @ x_feas + rng.uniform(0.0, 0.5, rows)
    lb, ub = x_feas - rng.uniform(0.1, 1.0, nv), x_feas + rng.uniform(0.1, 1.0, nv)
    return J, W, qdot0, twist, G, h, lb, ub


@pytest.mark.parametrize("m", [6, 5, 4, 3])  # k = 1 .. 4
def test_reduced_qp_equals_quadprog_on_the_full_problem(m):
    rng = np.random.default_rng(100 + m)
    active_seen = 0
    for _ in range(40):
        J, W, qdot0, twist, G, h, lb, ub = _problem(rng, m)
        nv = len(qdot0)
        gram = J @ np.diag(1.0 / W) @ J.T
        Lf = np.zeros((6, 6))
        Lf[:m, :m] = np.linalg.cholesky(gram)
        qgp = qdot0 + (1.0 / W) * (J.T @ np.linalg.solve(gram, twist - J @ qdot0))
        GH = np.zeros((len(h) + 2, nv + 1))
        GH[:len(h), :nv], GH[:len(h), nv] = G, h
        GH[len(h):, nv] = np.inf  # unused rows are skipped
        out = np.empty(nv)
        assert K.reduced_solve(np.ascontiguousarray(J), qgp, 1.0 / W, W, Lf, GH, lb, ub, out)
        want = _full_qp(W, qdot0, J, twist, G, h, lb, ub)
        np.testing.assert_allclose(out, want, atol=1e-8)
        np.testing.assert_allclose(J @ out, twist, atol=1e-10)
        active_seen += int(np.sum(G @ out >= h - 1e-9) + np.sum(out <= lb + 1e-9) + np.sum(out >= ub - 1e-9))
    assert active_seen >= 20  # rows and bounds bind in most of the 40 problems (at most k at once)


def test_reduced_qp_says_infeasible():
    rng = np.random.default_rng(7)
    J, W, qdot0, twist, G, h, lb, ub = _problem(rng, 3)
    nv = len(qdot0)
    gram = J @ np.diag(1.0 / W) @ J.T
    Lf = np.zeros((6, 6))
    Lf[:3, :3] = np.linalg.cholesky(gram)
    qgp = qdot0 + (1.0 / W) * (J.T @ np.linalg.solve(gram, twist - J @ qdot0))
    GH = np.zeros((2, nv + 1))
    GH[0, :nv], GH[0, nv] = J[0], twist[0] - 1.0  # J₀ q̇ ≤ ω₀ − 1 contradicts J₀ q̇ = ω₀
    GH[1, nv] = np.inf
    assert not K.reduced_solve(np.ascontiguousarray(J), qgp, 1.0 / W, W, Lf, GH, lb, ub, np.empty(nv))


def test_position_task_is_configured_and_checked():
    with pytest.raises(ConfigError, match="resolver.task"):
        v7.Config.from_dict({"resolver": {"task": "orientation"}})
    robot, pairs, q0, _ = panda_obstacle_demo(capsules=True)
    config = v7.Config.from_dict({"resolver": {"task": "position"}})
    resolver = v7.make_resolver(robot, config, kind="qp", pairs=pairs)
    assert resolver.task_size == 3
    with pytest.raises(InputError, match="twist"):
        resolver.step(q0, np.zeros(6))
    out = resolver.step(q0, np.array((0.0, 0.05, 0.0)))
    assert out.detail.startswith("solved")
    robot.update(q0)
    np.testing.assert_allclose(robot.jacobian()[:3] @ out.qdot, (0.0, 0.05, 0.0), atol=1e-10)


def test_position_task_on_the_panda_keeps_the_clearance_by_coal():
    """The hand's position only, past and then into a sphere on its path: exact where the
    hard problem is feasible (reduced QP), relaxed where not; d_s kept, by coal."""
    robot, pairs, q0, scenario = panda_obstacle_demo(center=SPHERE_ON_PATH, capsules=True)
    config = v7.Config.from_dict({"resolver": {"task": "position"}})
    resolver = v7.make_resolver(robot, config, kind="qp", pairs=pairs)
    res = v7.simulate(robot, resolver, scenario, config=config, q0=q0)
    s = res.summary
    assert s["fallback_ticks"] == 0 and s["non_finite_ticks"] == 0
    solved = np.array([not (r or d) for r, d in zip(res.log["relaxed"], res.log["damped"])])
    assert solved.sum() > 1000 and np.abs(res.log["residual"][solved]).max() <= 1e-9
    worst = coal_clearance(robot, pairs, res.log["q"][::5])
    assert worst >= SAFETY - 1e-3, worst


def test_relaxed_position_task_is_the_scaled_task_and_moves_along_the_command():
    """Where the sphere on the hand's path makes the hard problem infeasible, the compiled
    tick's scaled task in reduced form (s, t ∈ R^4) against DAQP on the scaled task posed
    whole in (q̇, s) (``scale_task``), tick by tick; the hand moves along its command, less."""
    from vishard7_qp.qp.backends import make_backend
    from vishard7_qp.qp.problem import scale_task

    daqp = make_backend("daqp", v7.Config().qp)
    robot, pairs, q0, scenario = panda_obstacle_demo(center=SPHERE_ON_PATH, capsules=True)
    config = v7.Config.from_dict({"resolver": {"task": "position"}})
    resolver = v7.make_resolver(robot, config, kind="qp", pairs=pairs)
    step = resolver.step
    seen = {"compared": 0, "worst": 0.0, "last": None, "blended": 0}
    mu = config.qp.change_weight

    def checked(q, twist, obstacles=None):
        out = step(q, twist, obstacles)
        if out.relaxed and seen["compared"] < 300:
            # within one motion (the per-tick bound on) with the least-change term
            within = resolver._info[K.I_RATEBOX] == 1.0 and seen["last"] is not None
            seen["blended"] += within
            ref = daqp.solve(scale_task(resolver.last_problem, out.task_weight, mu if within else 0.0,
                                        seen["last"] if within else None))
            assert ref.found, ref.status
            seen["worst"] = max(seen["worst"], float(np.abs(ref.x[:7] - out.qdot).max()))
            assert ref.x[7] == pytest.approx(out.task_scale[0], abs=1e-6)
            seen["compared"] += 1
        seen["last"] = out.qdot.copy()
        return out

    resolver.step = checked  # type: ignore[method-assign]
    res = v7.simulate(robot, resolver, scenario, config=config, q0=q0)
    assert seen["compared"] == 300 and seen["worst"] <= 1e-6 and seen["blended"] > 200, seen
    s = res.summary
    assert s["relaxed_ticks"] > 1000 and s["fallback_ticks"] == 0
    assert s["max_uncommanded_linear"] <= 1e-6  # along the command, shortened: never sideways


def test_general_backends_get_the_reduced_problem_and_return_the_structural_optimum(robot):
    """With ``resolver.solver`` a general backend, each tick's hard QP goes to it in t
    (q̇ = q̇_gp + N t). The resolver's reduced problem equals ``reduce_to_nullspace`` of
    ``last_problem`` (written apart, in numpy), and each backend's q̇ equals the
    structural solve's."""
    from oracles import reduce_to_nullspace

    rng = np.random.default_rng(4)
    structural = v7.make_resolver(robot, v7.Config.from_dict({"resolver": {"kind": "qp"}}))
    for solver in ("proxsuite", "daqp", "quadprog"):
        resolver = v7.make_resolver(robot, v7.Config.from_dict({"resolver": {"kind": "qp", "solver": solver}}))
        compared = 0
        for _ in range(60):
            q = rng.uniform(robot.q_min, robot.q_max)
            twist = rng.normal(size=6) * 0.1
            structural.reset()
            resolver.reset()
            want = structural.step(q, twist)
            if not want.detail.startswith("solved") or structural._info[K.I_LAM] != 0.0:
                continue  # (near rank loss a general backend gets the damped problem instead)
            got = resolver.step(q, twist)
            np.testing.assert_allclose(got.qdot, want.qdot, atol=1e-7)
            reduced, basis, particular = resolver._reduced(resolver._jac)
            oracle = reduce_to_nullspace(resolver.last_problem, basis, particular)
            np.testing.assert_allclose(reduced.P, oracle.P, atol=1e-12)
            np.testing.assert_allclose(reduced.q, oracle.q, atol=1e-12)
            np.testing.assert_allclose(reduced.G, oracle.G, atol=1e-12)
            np.testing.assert_allclose(reduced.h, oracle.h, atol=1e-12)
            compared += 1
        assert compared >= 30, (solver, compared)
