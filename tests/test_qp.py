"""The QP resolver (SPEC.md section 4): equivalence with gp, constraints, degradation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import random_posture
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vishard7_qp as v7
from vishard7_qp.qp import constraints
from vishard7_qp.qp.problem import relax
from vishard7_qp.resolvers.qp import ACCEPT_TOL

BACKENDS = v7.available_solvers()
SCENARIOS = v7.scenarios.names()
SAFETY = v7.Config().damper.safety


def qp_resolver(robot, solver="nullspace", config=None):
    return v7.make_resolver(robot, config or v7.Config(), kind="qp", solver=solver)


@pytest.mark.parametrize("solver", BACKENDS)
def test_equals_gradient_projection_when_no_inequality_is_active(robot, solver):
    rng = np.random.default_rng(7)
    gp = v7.make_resolver(robot, kind="gp")
    qp = qp_resolver(robot, solver)  # the backend itself must find it
    compared = 0
    for _ in range(600):  # a bounded draw: fails below instead of hanging
        if compared == 30:
            break
        q = random_posture(robot, rng)
        twist = 0.1 * rng.normal(size=6)
        ref = gp.step(q, twist)
        out = qp.step(q, twist)
        problem = qp.last_problem
        r = problem.residuals(ref.qdot)
        if r.inequality > -1e-3 or r.bounds > -1e-3:
            continue  # a constraint would bind: the two need not agree
        assert not out.relaxed, out.detail
        assert out.detail in ("solved", "solved (nullspace)"), out.detail
        np.testing.assert_allclose(out.qdot, ref.qdot, atol=1e-6)
        np.testing.assert_allclose(out.qdot0, ref.qdot0, atol=0)
        compared += 1
    assert compared == 30, f"only {compared} of 600 random postures had no binding constraint"


@pytest.fixture(scope="module")
def qp_runs(robot):
    return {name: v7.simulate(robot, qp_resolver(robot), v7.scenarios.get(name)) for name in SCENARIOS}


@pytest.mark.parametrize("name", SCENARIOS)
def test_constraints_hold_on_every_tick(robot, qp_runs, name):
    res = qp_runs[name]
    lg = res.log
    ok = ~lg["relaxed"]
    assert ok.all(), f"{(~ok).sum()} relaxed ticks"
    assert lg["residual"][ok].max() <= 1e-6
    assert np.nanmax(lg["constraint_violation"]) <= ACCEPT_TOL
    s = res.summary
    assert s["damper_violations"] == 0
    assert s["joint_limit_violations"] == 0
    assert lg["distance"].min() >= SAFETY - 1e-4
    assert s["max_position_error"] < 1e-3 and s["max_orientation_error"] < 0.01


@pytest.mark.parametrize("name", SCENARIOS)
def test_rebuilt_rows_hold_for_the_returned_velocity(robot, qp_runs, name):
    """Independent of the resolver's own bookkeeping: rebuild the damper rows and bounds
    from the logged posture with fresh constraint objects and check the logged q̇."""
    lg = qp_runs[name].log
    config = v7.Config()
    d, lim = config.damper, config.limits
    damper = constraints.VelocityDamper(d.influence, d.safety, d.xi)
    limits = constraints.JointLimits(robot, lim.gain, lim.margin, lim.return_rate)
    pairs = robot.distance_pairs()
    for k in range(0, len(lg["t"]), 7):
        q, qdot = lg["q"][k], lg["qdot"][k]
        robot.update(q)
        rows = damper.rows([p.evaluate(robot)[1] for p in pairs], robot.nv)
        assert rows.violation(qdot) <= 1e-6
        assert limits.bounds(q).violation(qdot) <= 1e-6
        np.testing.assert_allclose(robot.jacobian() @ qdot, lg["twist"][k], atol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("solver", [b for b in BACKENDS if b != "proxsuite"])
def test_every_backend_keeps_the_constraints_in_the_translation(robot, solver):
    res = v7.simulate(robot, qp_resolver(robot, solver),
                      v7.scenarios.get("machine_machine_translation"), duration=6.0)
    s = res.summary
    assert s["relaxed_ticks"] == 0
    assert s["max_task_residual"] <= 1e-6
    assert s["damper_violations"] == 0 and s["joint_limit_violations"] == 0
    assert s["min_constraint_margin"] >= -ACCEPT_TOL


@pytest.fixture(scope="module")
def translation_states(robot):
    """Postures and twists of the translation scenario (q3 reaches its limit, the column
    damper is active), with quadprog's exact active-set answers."""
    res = v7.simulate(robot, qp_resolver(robot, "quadprog"),
                      v7.scenarios.get("machine_machine_translation"))
    return res.log["q"][::10], res.log["twist"][::10], res.log["qdot"][::10]


@pytest.mark.parametrize("solver", [b for b in BACKENDS if b != "quadprog"])
def test_every_backend_finds_the_same_optimum_with_active_rows(robot, translation_states, solver):
    # strictly convex QP: a unique optimum, so every backend must agree to solver precision,
    # also where a bound is weakly active (interior-point methods need a tight gap there)
    qp = qp_resolver(robot, solver)
    worst = 0.0
    for q, twist, ref in zip(*translation_states):
        out = qp.step(q, twist)
        assert not out.relaxed
        worst = max(worst, float(np.abs(out.qdot - ref).max()))
    assert worst <= 1e-6


#: Largest |q̇ − q̇_nullspace|∞ allowed of a general backend (issue: 1e-8).
AGREE = 1e-8


def assert_no_clearance_worse(problem, qdot):
    """Each pair's clearance (its closest feature: the smallest bound h of its rows, the
    obstacles being still) does not approach: G q̇ ≤ max(h, 0) on that row."""
    groups: dict[str, list[int]] = {}
    for i, name in enumerate(problem.names):
        if np.isfinite(problem.h[i]):
            groups.setdefault(name.split("[")[0], []).append(i)
    for rows in groups.values():
        # the closest feature has the smallest h; inside d_s - recovery/gain several share
        # the capped h = -recovery_speed: one of them is the closest
        low = min(problem.h[rows])
        tied = [i for i in rows if problem.h[i] <= low + 1e-9]
        worst = min(problem.G[i] @ qdot - max(problem.h[i], 0.0) for i in tied)
        assert worst <= ACCEPT_TOL, [problem.names[i] for i in tied]


def _near_limit_states(robot, translation_states, rng):
    """The translation's states with q pushed to within 0.05 of a random joint's
    limit and a perturbed twist: bounds and damper rows active together."""
    out = []
    for q, twist, _ in zip(*translation_states):
        q = q.copy()
        j = int(rng.integers(7))
        side = robot.q_min[j] if rng.random() < 0.5 else robot.q_max[j]
        q[j] = side + (0.05 * rng.random()) * (1.0 if side == robot.q_min[j] else -1.0)
        out.append((q, twist + 0.1 * rng.normal(size=6)))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("solver", [b for b in BACKENDS if b != "nullspace"])
def test_every_backend_gives_the_structural_solution(robot, qp_runs, translation_states, solver):
    """Every general backend, handed the tick's QP (``last_problem``), returns the
    structural solve's q̇ to 1e-8: on every 25th tick of the three scenarios and on
    perturbed near-limit states (W = I and a non-uniform W)."""
    from vishard7_qp.qp.backends import make_backend

    rng = np.random.default_rng(11)
    backend = make_backend(solver, v7.Config().qp)
    worst, active, compared, missed = 0.0, 0, 0, []
    for weights in ([], [1.0, 2.0, 1.0, 0.5, 1.0, 3.0, 1.0]):
        config = v7.Config().with_overrides(resolver={"joint_weights": weights})
        structural = qp_resolver(robot, config=config)
        # the same ticks without the exact task first: which ones the damping rule marks
        marker = qp_resolver(robot, config=config.with_overrides(qp={"exact_when_feasible": False}))
        states = [(lg["q"][k], lg["twist"][k]) for lg in (r.log for r in qp_runs.values())
                  for k in range(0, len(lg["t"]), 25)]
        for q, twist in states + _near_limit_states(robot, translation_states, rng):
            structural.reset()
            marker.reset()
            out = structural.step(q, twist)
            # compared where the task is well conditioned: near a rank loss (λ > 0) the
            # exact solve is the kernel's own choice, which iterative backends' feasibility
            # tolerances (qpsolvers' proxqp: 1e-4) are not made for
            if not out.detail.startswith("solved (nullspace") or marker.step(q, twist).damped:
                continue
            res = backend.solve(structural.last_problem)
            if not res.found:
                missed.append(res.status)
                continue
            worst = max(worst, float(np.abs(res.x - out.qdot).max()))
            active += out.detail != "solved (nullspace)"
            compared += 1
    assert compared > 300 and active > 50, (compared, active)
    assert worst <= AGREE, f"{solver}: max |dq| = {worst:.3g}"
    # qpsolvers' proxqp call cannot set ProxQP's infeasibility tolerance (1e-4): it calls
    # one feasible near-limit problem infeasible (the direct "proxsuite" path sets 1e-8)
    assert len(missed) <= (1 if solver == "proxqp" else 0), missed


def test_qp_keeps_the_margin_where_gp_with_a_low_gain_collides(robot):
    config = v7.Config().with_overrides(criteria={"k_ca": 2.0})
    scenario = v7.scenarios.get("machine_machine_translation")
    gp = v7.simulate(robot, v7.make_resolver(robot, config, kind="gp"), scenario)
    qp = v7.simulate(robot, v7.make_resolver(robot, config, kind="qp"), scenario)
    assert gp.summary["min_distance_machine"] < config.criteria.dist_min
    assert qp.summary["min_distance_machine"] >= config.damper.safety - 1e-4
    assert qp.summary["relaxed_ticks"] == 0


def _near_obstacle_posture(robot, draw):
    """A posture whose link 4 is near the column or the operator's arm."""
    if draw(st.booleans()):
        r = draw(st.floats(0.05, 0.3))
        a = draw(st.floats(-math.pi, math.pi))
        p = (r * math.cos(a), r * math.sin(a))
        heading = a + math.pi + draw(st.floats(-1.0, 1.0))
    else:
        p = (draw(st.floats(0.25, 0.4)), draw(st.floats(-0.15, 0.15)))
        heading = draw(st.floats(-math.pi, math.pi))
    q6 = draw(st.floats(0.2, math.pi - 0.2))
    try:
        return robot.posture_from_handle(p, heading, q6=q6)
    except v7.InputError:
        return None


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_property_constraints_or_relaxed(robot, data):
    q = _near_obstacle_posture(robot, data.draw)
    if q is None:
        return
    twist = np.array(data.draw(st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6)))
    resolver = qp_resolver(robot)
    out = resolver.step(q, twist)
    assert np.all(np.isfinite(out.qdot))
    assert np.all(np.abs(out.qdot) <= robot.v_max + 1e-6)
    problem = resolver.last_problem
    r = problem.residuals(out.qdot)
    if not out.relaxed and not out.damped:
        assert r.ok(ACCEPT_TOL)
        assert out.task_residual <= ACCEPT_TOL
    else:  # the task gives way (scaled); no bound does, and no row but where standing still breaks it
        assert out.detail.startswith(("damped", "relaxed", "fallback"))
        assert out.relaxed or out.detail.startswith("damped")
        if out.fallback:
            return
        assert r.bounds <= ACCEPT_TOL
        if "safety" in out.detail or "wrist margin" in out.detail:
            # a row gave way (priority order): only where no q̇ within the bounds meets them all
            from scipy.optimize import linprog

            rows = np.isfinite(problem.h)
            lp = linprog(np.zeros(7), A_ub=problem.G[rows], b_ub=problem.h[rows],
                         bounds=list(zip(problem.lb, problem.ub)), method="highs")
            assert lp.status == 2, (out.detail, lp.status)
        else:
            assert r.inequality <= ACCEPT_TOL


@pytest.mark.parametrize("model, x, heading", [("paper", 0.03, 0.0), ("clearance", 0.09, math.pi)])
def test_infeasible_twist_into_the_column_is_relaxed(robot, model, x, heading):
    # Handle x from the column axis: the closest point is the handle itself (in the
    # clearance model its cylinder, 0.035 m from the column's face, link 4 pointing
    # away), whose velocity the task fixes; pushing it inwards cannot meet the damper
    # (which asks d to grow, d < d_s).
    q = robot.posture_from_handle((x, 0.0), heading)
    resolver = qp_resolver(robot, config=v7.Config().with_overrides(geometry={"model": model}))
    out = resolver.step(q, np.array([-0.2, 0.0, 0.0, 0.0, 0.0, 0.0]))
    assert out.relaxed and not out.fallback
    assert out.detail.startswith("relaxed")
    assert np.all(np.isfinite(out.qdot))
    p = resolver.last_problem
    # some q̇ meets every clearance row (safety does not give way): the rows and bounds as
    # built hold, and the handle leaves its command only because they push it aside
    assert "safety" not in out.detail
    assert max(p.residuals(out.qdot)[1:]) <= ACCEPT_TOL
    assert out.task_residual > 1e-3  # the task had to give
    assert out.detail == "relaxed (scaled task; gave way: hand)", out.detail


@pytest.mark.parametrize("solver", BACKENDS)
def test_wrist_singularity_is_damped_not_nan(robot, solver):
    q = robot.posture_from_handle((0.3, 0.1), -1.2, q6=0.0)
    resolver = qp_resolver(robot, solver)
    out = resolver.step(q, np.array([0.0, 0.0, 0.0, 0.0, 0.5, 0.0]))  # about the lost axis
    assert np.all(np.isfinite(out.qdot))
    assert out.damped and out.damping > 0.0 and not out.fallback, out.detail
    assert out.task_residual > 0.1
    # as gradient projection damps it, with every damper row and bound kept
    assert max(resolver.last_problem.residuals(out.qdot)[1:]) <= ACCEPT_TOL


def test_relaxed_problem_is_the_eliminated_slack(robot, rng):
    resolver = qp_resolver(robot)
    q = random_posture(robot, rng)
    resolver.step(q, rng.normal(size=6))
    hard = resolver.last_problem
    soft = relax(hard, 1e4)
    x = rng.normal(size=7)
    slack = hard.A @ x - hard.b
    assert soft.objective(x) == pytest.approx(hard.objective(x) + 0.5e4 * slack @ slack - 0.5e4 * hard.b @ hard.b)


def test_singularity_damper_keeps_the_margin(robot):
    scenario = v7.scenarios.get("machine_machine_translation")
    plain = v7.simulate(robot, qp_resolver(robot), scenario)
    config = v7.Config().with_overrides(
        damper={"singularity": True, "singularity_safety": 0.4, "singularity_influence": 0.7})
    damped = v7.simulate(robot, qp_resolver(robot, config=config), scenario)
    assert plain.summary["min_singularity_margin"] < 0.4
    assert damped.summary["min_singularity_margin"] >= 0.4 - 1e-3
    assert damped.summary["relaxed_ticks"] == 0


def test_conflicting_margins_relax_the_task_not_the_margins(robot):
    # machine_machine_yaw: the q2 limit stops link 4, so q6 must carry the yaw; a
    # singularity margin of 0.3 rad then conflicts with the commanded yaw.
    config = v7.Config().with_overrides(damper={"singularity": True, "singularity_safety": 0.3})
    res = v7.simulate(robot, qp_resolver(robot, config=config), v7.scenarios.get("machine_machine_yaw"))
    s = res.summary
    assert s["relaxed_ticks"] > 0 and s["fallback_ticks"] == 0
    assert s["min_singularity_margin"] >= 0.3 - 1e-3
    assert s["joint_limit_violations"] == 0 and s["damper_violations"] == 0
    assert np.all(np.isfinite(res.log["qdot"]))
    assert s["max_task_residual"] > 1e-3  # the task gave way, and the log says by how much


def test_unknown_solver_is_refused_with_the_list(robot):
    with pytest.raises(v7.UnknownSolverError) as info:
        v7.make_resolver(robot, kind="qp", solver="cplex-9000")
    assert set(BACKENDS) == set(info.value.available)


@pytest.mark.parametrize("model", ["clearance", "paper"])
def test_constant_problem_size(robot, rng, model):
    resolver = qp_resolver(robot, config=v7.Config().with_overrides(geometry={"model": model}))
    rows = sum(p.witness_count for p in resolver.pairs) + 1  # + the singularity damper
    shapes = set()
    for _ in range(20):
        resolver.step(random_posture(robot, rng), rng.normal(size=6))
        shapes.add(resolver.last_problem.G.shape)
    assert shapes == {(rows, 7)}
    assert rows == (19 if model == "clearance" else 3)


def test_failed_warm_start_is_retried_cold(robot, rng):
    from vishard7_qp.qp.backends import ProxsuiteBackend

    resolver = qp_resolver(robot, "proxsuite")
    backend = resolver.backend
    assert isinstance(backend, ProxsuiteBackend)
    resolver.step(random_posture(robot, rng), 0.1 * rng.normal(size=6))  # a warm object exists
    (warm,) = backend._solvers.values()
    warm.settings.max_iter = 1  # make the warm object fail, as a stale iterate did in the sweep
    out = resolver.step(random_posture(robot, rng), 0.3 * rng.normal(size=6))
    assert not out.relaxed and not out.fallback
    assert out.detail == "solved (cold retry)"
    assert out.task_residual <= 1e-6
    assert backend._solvers and next(iter(backend._solvers.values())) is not warm


def test_no_backend_writes_to_the_process_stdout(capfd):
    """osqp 1.1 prints "Polishing not needed ..." from C despite verbose=False where no
    row is active: every backend's solve leaves file descriptors 1 and 2 untouched, and
    what the caller printed before stays."""
    from vishard7_qp.qp.backends import make_backend
    from vishard7_qp.qp.problem import QPProblem

    problem = QPProblem(np.eye(3), np.ones(3), None, None, np.ones((1, 3)), np.array([10.0]),
                        -5 * np.ones(3), 5 * np.ones(3), ("r",))
    for name in v7.available_solvers():
        print(f"before {name}")
        result = make_backend(name, v7.Config().qp).solve(problem)
        assert result.found, (name, result.status)
        np.testing.assert_allclose(result.x, -np.ones(3), atol=1e-6)
    captured = capfd.readouterr()
    assert captured.out == "".join(f"before {n}\n" for n in v7.available_solvers())
    assert captured.err == ""
