"""Safe at the edges: true clearances, joint limits as dampers, bounded q̇ changes, a
fallback that keeps the dampers, scale-free W, threads."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from conftest import random_posture

import vishard7_qp as v7
from vishard7_qp.qp.problem import QPProblem
from vishard7_qp.vishard7.clearance import CoalClearance

SAFETY = v7.Config().damper.safety
RETURN_RATE = v7.Config().limits.return_rate


@pytest.fixture(scope="module")
def coal_check(robot):
    return CoalClearance(robot)


def test_clearance_equals_coal_on_random_postures(robot, coal_check, rng):
    machine, human = robot.distance_pairs()
    compared = [0, 0]
    for _ in range(1500):
        q = rng.uniform(robot.q_min, robot.q_max)
        robot.update(q)
        ours = (machine.compute(robot).distance, human.compute(robot).distance)
        for i, (d, ref) in enumerate(zip(ours, coal_check.distances(q))):
            if ref >= 0.0:  # apart: the planar footprints give the 3-D distance
                assert d == pytest.approx(ref, abs=2e-6)
                compared[i] += 1
            else:  # penetration: coal may resolve it vertically; the sign agrees
                assert d < 0.0
    assert min(compared) > 500


def test_clearance_at_the_column_corner(robot, coal_check):
    """Link 4's long side passing the column's corner at 45°: the paper's point model
    reads 0.05 m (its d_s) where the bodies are 27 mm inside each other; the clearance
    model and coal agree on the air between them."""
    machine = robot.distance_pairs(("machine",))[0]
    paper = robot.distance_pairs(("machine",), model="paper")[0]
    heading = math.radians(-45.0)
    normal = np.array((math.cos(heading + math.pi / 2), math.sin(heading + math.pi / 2)))
    for axis_distance in (0.05, 0.077, 0.0766 + 0.01, 0.13):
        # the centreline at axis_distance from the column axis, the foot mid-link
        foot = axis_distance * normal
        handle = foot + 0.165 * np.array((math.cos(heading), math.sin(heading)))
        q = robot.posture_from_handle(tuple(handle), heading)
        robot.update(q)
        assert paper.compute(robot).distance == pytest.approx(axis_distance, abs=1e-9)
        clearance = machine.compute(robot).distance
        expected = axis_distance - 0.02 - 0.04 * math.sqrt(2.0)  # half width, half diagonal
        assert clearance == pytest.approx(expected, abs=1e-9)
        assert clearance == pytest.approx(coal_check.distances(q)[0], abs=2e-6)


@pytest.mark.parametrize("name", ["machine", "human"])
def test_witness_rows_match_finite_differences(robot, rng, name):
    pair = robot.distance_pairs((name,))[0]
    eps = 1e-7
    checked = 0
    while checked < 40:
        q = random_posture(robot, rng)
        robot.update(q)
        _, w = pair.evaluate(robot)
        qdot = rng.normal(size=7)
        robot.update(q + eps * qdot)
        _, w1 = pair.evaluate(robot)
        robot.update(q - eps * qdot)
        _, w0 = pair.evaluate(robot)
        for i in np.flatnonzero(np.isfinite(w.distance) & (w.distance > 1e-3)):
            rate = (w1.distance[i] - w0.distance[i]) / (2 * eps)
            assert rate == pytest.approx(w.rate_row[i] @ qdot, abs=1e-5), (name, i)
            checked += 1


@pytest.fixture(scope="module")
def clearance_runs(robot):
    config = v7.Config()
    return {name: v7.simulate(robot, v7.make_resolver(robot, config, kind="qp"), v7.scenarios.get(name))
            for name in v7.scenarios.names()}


@pytest.mark.parametrize("name", v7.scenarios.names())
def test_qp_keeps_air_between_the_bodies(robot, coal_check, clearance_runs, name):
    """With the clearance model d_s = 0.05 m means 5 cm of air, checked by coal."""
    lg = clearance_runs[name].log
    worst = min(min(coal_check.distances(q)) for q in lg["q"][::5])
    assert worst >= SAFETY - 1e-3
    s = clearance_runs[name].summary
    assert s["fallback_ticks"] == 0 and s["non_finite_ticks"] == 0
    assert s["joint_limit_violations"] == 0 and s["singularity_crossings"] == 0


@pytest.mark.parametrize("q, joint, returns", [
    ([0.0, 0.64, 0.0, -3.24, 0.0, 1.93, 0.0], 3, True),  # q4 beyond its -3.1 limit
    # q1 beyond +0.25 m: only q1 lifts the handle, so at zero twist the null space holds
    # no way back; it stays put and the handle with it
    ([0.30, 0.4, 1.2, -1.0, 0.0, 1.5, 0.0], 0, False),
    ([0.0, 0.4, 1.2, -1.0, 0.0, -0.40, 0.0], 5, True),   # q6 beyond -0.3 (and past the singularity)
])
@pytest.mark.parametrize("solver", ["proxsuite", "daqp", "osqp"])
def test_start_outside_a_limit_returns_gently(robot, q, joint, returns, solver):
    resolver = v7.make_resolver(robot, kind="qp", solver=solver)
    q = np.array(q)
    excess0 = max(robot.q_min[joint] - q[joint], q[joint] - robot.q_max[joint])
    assert excess0 > 0.0
    statuses = set()
    for _ in range(1000):  # 1 s at zero twist
        out = resolver.step(q, np.zeros(6))
        statuses.add(out.detail)
        assert np.all(np.isfinite(out.qdot))
        assert np.abs(out.qdot).max() <= RETURN_RATE + 1e-9, out.detail
        assert not out.fallback
        excess = max(robot.q_min[joint] - q[joint], q[joint] - robot.q_max[joint])
        q = q + resolver.dt * out.qdot
        excess_next = max(robot.q_min[joint] - q[joint], q[joint] - robot.q_max[joint])
        assert excess_next <= excess + 1e-9  # never further out
    assert not any("MAX_ITER" in s for s in statuses), statuses
    if returns:
        assert excess_next < 0.9 * excess0  # on its way back, as fast as the null space allows
    else:
        assert excess_next == pytest.approx(excess0, abs=1e-9)
        assert out.task_residual <= 1e-6


def _reach_out() -> v7.scenarios.Scenario:
    """The handle pulled 0.5 m outwards from (0, 0.7) along +y, away from the operator:
    past the arm's reach (1.03 m), through the stretched-arm singularity."""
    return v7.scenarios.Scenario("reach_out", "past the workspace boundary", (0.0, 0.7), math.pi / 2, 3.0,
                                 translation_direction=(0.0, 1.0),
                                 translation_profile=v7.scenarios.Profile(0.5, 2.0))


@pytest.mark.parametrize("case", ["reach_out", "yaw_against_the_margin"])
def test_relaxed_and_damped_runs_change_qdot_smoothly(robot, case):
    if case == "reach_out":
        config, scenario = v7.Config(), _reach_out()
    else:  # the q2 limit stops link 4 and a 0.3 rad margin on q6 conflicts with the yaw
        config = v7.Config().with_overrides(damper={"singularity_safety": 0.3})
        scenario = v7.scenarios.get("machine_machine_yaw")
    res = v7.simulate(robot, v7.make_resolver(robot, config, kind="qp"), scenario)
    s = res.summary
    assert s["relaxed_ticks"] + s["damped_ticks"] > 100
    assert s["fallback_ticks"] == 0 and s["non_finite_ticks"] == 0
    change = np.abs(np.diff(res.log["qdot"], axis=0)).max(axis=1)
    assert change.max() <= config.qp.max_qdot_change + 1e-9  # the relaxed ticks' bound holds
    if case == "yaw_against_the_margin":  # far from rank loss: smooth, no reversals
        assert np.percentile(change, 99) <= 0.05
        d = np.diff(res.log["qdot"], axis=0)
        flips = (np.abs(d[1:]) > 0.05) & (np.abs(d[:-1]) > 0.05) & (np.sign(d[1:]) != np.sign(d[:-1]))
        assert not flips.any()


@pytest.mark.parametrize("kind", ["gp", "qp"])
def test_scaling_w_changes_nothing(robot, rng, kind):
    """W = c·I is the same metric: the same q̇ to 1e-9, including damped ticks."""
    postures = [random_posture(robot, rng) for _ in range(6)]
    postures.append(robot.posture_from_handle((0.3, 0.1), -1.2, q6=0.0))  # wrist singular: DLS
    twists = [0.2 * rng.normal(size=6) for _ in postures]
    ref = v7.make_resolver(robot, kind=kind)
    expected = [ref.step(q, w).qdot for q, w in zip(postures, twists)]
    for c in (1e-3, 4.0, 1e3, 1e6, 1e150):
        config = v7.Config().with_overrides(resolver={"joint_weights": [c] * 7})
        resolver = v7.make_resolver(robot, config, kind=kind)
        for q, w, e in zip(postures, twists, expected):
            np.testing.assert_allclose(resolver.step(q, w).qdot, e, atol=1e-9)


def test_weights_too_far_apart_are_refused(robot):
    config = v7.Config().with_overrides(resolver={"joint_weights": [1e-10, 1, 1, 1, 1, 1, 1e10]})
    with pytest.raises(v7.ConfigError, match="ratio"):
        v7.make_resolver(robot, config, kind="qp")


@pytest.mark.parametrize("kind", ["gp", "qp"])
def test_two_resolvers_on_one_robot_in_two_threads(robot, kind):
    scenario = v7.scenarios.get("machine_machine_translation")
    log = v7.simulate(robot, v7.make_resolver(robot, kind=kind), scenario, duration=1.5).log
    a, b = v7.make_resolver(robot, kind=kind), v7.make_resolver(robot, kind=kind)
    ticks = range(0, log["q"].shape[0])
    serial_a = [a.step(log["q"][k], log["twist"][k]).qdot for k in ticks]
    serial_b = [b.step(log["q"][-1 - k], log["twist"][-1 - k]).qdot for k in ticks]
    a.reset(), b.reset()
    out: dict[str, list[np.ndarray]] = {"a": [], "b": []}

    def run(resolver, key, reverse):
        for k in ticks:
            i = -1 - k if reverse else k
            out[key].append(resolver.step(log["q"][i], log["twist"][i]).qdot)

    threads = [threading.Thread(target=run, args=(a, "a", False)), threading.Thread(target=run, args=(b, "b", True))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    np.testing.assert_array_equal(np.array(out["a"]), np.array(serial_a))
    np.testing.assert_array_equal(np.array(out["b"]), np.array(serial_b))


def test_safe_velocity_keeps_what_standing_still_keeps():
    rng = np.random.default_rng(4)
    for _ in range(200):
        G = rng.normal(size=(5, 7))
        h = rng.normal(size=5)
        h[0] = math.inf
        lb, ub = -rng.uniform(0, 2, 7), rng.uniform(0, 2, 7)
        problem = QPProblem(np.eye(7), np.zeros(7), None, None, G, h, lb, ub, ("r",) * 5)
        candidate = 3.0 * rng.normal(size=7)
        x = v7.QPResolver.safe_velocity(problem, candidate)
        assert np.all(G @ x <= np.maximum(h, 0.0) + 1e-12)
        assert np.all(x >= lb - 1e-12) and np.all(x <= ub + 1e-12)
        assert np.allclose(np.cross(x[:3], candidate[:3]), 0.0)  # along the candidate
    bad = QPProblem(np.eye(7), np.zeros(7), None, None, np.zeros((0, 7)), np.zeros(0), -np.ones(7),
                    np.ones(7), ())
    assert not v7.QPResolver.safe_velocity(bad, np.full(7, np.nan)).any()
    # the largest α by hand: a row g·x ≤ 0.3 with g·c = 0.6 gives α = 0.5; a bound
    # x_3 ≤ 0.2 with c_3 = 0.8 gives 0.25; both: 0.25; neither binding: c itself
    c = np.array([0.0, 0.0, 0.8, 0.0, 0.0, 0.0, 0.6])
    row = np.zeros((1, 7))
    row[0, 6] = 1.0
    def alpha(h, ub3):
        ub = np.ones(7)
        ub[2] = ub3
        p = QPProblem(np.eye(7), np.zeros(7), None, None, row, np.array([h]), -np.ones(7), ub, ("r",))
        x = v7.QPResolver.safe_velocity(p, c)
        return float(x[6] / c[6])
    assert alpha(0.3, 1.0) == pytest.approx(0.5, abs=1e-12)
    assert alpha(1.0, 0.2) == pytest.approx(0.25, abs=1e-12)
    assert alpha(0.3, 0.2) == pytest.approx(0.25, abs=1e-12)
    assert alpha(1.0, 1.0) == 1.0


def test_failed_solves_fall_back_to_a_velocity_that_keeps_the_dampers(robot, monkeypatch):
    from vishard7_qp.qp.backends import BackendResult

    # the relaxed problem on a backend (the in-kernel scaled task is then not used)
    config = v7.Config().with_overrides(qp={"relaxed_solver": "daqp"})
    # handle's cylinder 0.065 m from the column, link 4 along +y: clear of the arm too
    q = robot.posture_from_handle((0.12, 0.0), math.pi / 2)
    twist = np.array([-0.3, 0.0, 0.0, 0.0, 0.0, 0.0])  # pushed at it
    assert min(v7.make_resolver(robot, config, kind="qp").step(q, twist).distances) > SAFETY  # a clear start
    assert not v7.make_resolver(robot, config, kind="qp").step(q, twist).fallback  # solvable unpatched
    resolver = v7.make_resolver(robot, config, kind="qp")
    failed = BackendResult(None, False, "forced failure", 0.0)
    monkeypatch.setattr(resolver.backend, "solve", lambda problem: failed)
    monkeypatch.setattr(resolver.relaxed_backend, "solve", lambda problem: failed)
    out = resolver.step(q, twist)
    assert out.fallback
    assert np.abs(out.qdot).max() > 1e-3  # a scaled velocity, not standing still
    p = resolver.last_problem
    assert np.all(p.G @ out.qdot <= np.maximum(p.h, 0.0) + 1e-12)
    assert np.all(out.qdot >= p.lb - 1e-12) and np.all(out.qdot <= p.ub + 1e-12)


def test_panda_sphere_on_the_hands_path_with_the_default_backend():
    from vishard7_qp.arms.panda import SPHERE_ON_PATH, panda_obstacle_demo

    robot, pairs, q0, scenario = panda_obstacle_demo(center=SPHERE_ON_PATH, capsules=True)
    assert len(pairs) == 33
    config = v7.Config()
    resolver = v7.make_resolver(robot, config, kind="qp", pairs=pairs)
    assert resolver.solver_name == "nullspace"
    assert resolver._features.primitive is not None  # capsule parts against a sphere: the compiled closed form
    res = v7.simulate(robot, resolver, scenario, config=config, q0=q0)
    s = res.summary
    assert s["relaxed_ticks"] > 0  # the hard task runs into the sphere
    assert s["fallback_ticks"] == 0
    assert res.log["distance"].min() >= SAFETY - 1e-3
    assert s["max_qdot_change"] <= 0.5
