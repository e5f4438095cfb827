"""Beyond VISHARD7: the QP and its dampers on the Panda, distances from coal."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import vishard7_qp as v7
from vishard7_qp.arms import panda
from vishard7_qp.arms.panda import panda_obstacle_demo

SAFETY = v7.Config().damper.safety


@pytest.fixture(scope="module")
def demo():
    return panda_obstacle_demo()


def test_coal_pair_jacobian_matches_finite_differences(demo):
    robot, pairs, q0, _ = demo
    rng = np.random.default_rng(3)
    eps = 1e-7
    for pair in pairs[:3]:
        for _ in range(5):
            q = q0 + 0.2 * rng.normal(size=7)
            robot.update(q)
            p = pair.compute(robot)
            qdot = rng.normal(size=7)
            robot.update(q + eps * qdot)
            d1 = pair.compute(robot).distance
            # coal's witness points move with the mesh: d is differentiable away from edges
            assert (d1 - p.distance) / eps == pytest.approx(p.distance_rate_row() @ qdot, abs=2e-3)
            np.testing.assert_allclose(np.linalg.norm(p.normal), 1.0)


def test_coal_distance_against_sphere_geometry(demo):
    robot, pairs, q0, _ = demo
    robot.update(q0)
    p = pairs[1].compute(robot)
    center = np.array(panda.SPHERE_CENTER)
    # the obstacle witness point lies on the sphere, and the link point radius + d from its centre
    assert np.linalg.norm(p.obstacle_point - center) == pytest.approx(0.05, abs=1e-6)
    assert np.linalg.norm(p.point - center) == pytest.approx(0.05 + p.distance, abs=1e-6)


def _run(kind, k_ca=20.0):
    robot, pairs, q0, scenario = panda_obstacle_demo()
    config = v7.Config().with_overrides(criteria={"k_ca": k_ca})
    resolver = v7.make_resolver(robot, config, kind=kind, pairs=pairs)
    return v7.simulate(robot, resolver, scenario, q0=q0)


def test_without_avoidance_the_forearm_hits_the_sphere():
    res = _run("gp", k_ca=0.0)
    assert res.log["distance"].min() < 0.0


def test_qp_damper_keeps_the_distance_while_the_hand_tracks():
    res = _run("qp")
    s = res.summary
    assert res.log["distance"].min() >= SAFETY - 1e-4
    assert s["relaxed_ticks"] == 0 and s["joint_limit_violations"] == 0
    assert s["max_task_residual"] <= 1e-6
    assert s["max_position_error"] < 1e-3 and s["max_orientation_error"] < 0.01
    # the hand really moved the 0.3 m of the scenario
    robot = panda.load_panda()
    data = robot.model.createData()
    ends = []
    for q in (res.log["q"][0], res.log["q"][-1]):
        pin.framesForwardKinematics(robot.model, data, q)
        ends.append(data.oMf[robot.frame_id].translation.copy())
    np.testing.assert_allclose(ends[1] - ends[0], [0.0, 0.3, 0.0], atol=2e-3)


def test_gp_with_the_same_gain_goes_below_the_safety_distance():
    # documents why the damper matters on this arm too
    assert _run("gp").log["distance"].min() < SAFETY


def test_pairs_added_after_the_resolver_are_computed():
    """A resolver computes on its own fork of the robot, made when the resolver is:
    distance pairs added to the robot afterwards must still work there."""
    import vishard7_qp as v7
    from vishard7_qp.arms.panda import PANDA_READY, load_panda
    from vishard7_qp.distances.coal import CoalDistancePair, add_sphere_obstacle

    robot = load_panda()
    pairs: list = []
    resolver = v7.make_resolver(robot, kind="qp", pairs=pairs)
    add_sphere_obstacle(robot, "sphere", (0.05, 0.20, 0.80), 0.05)
    pairs.append(CoalDistancePair("link5", robot, "panda_link5_0", "sphere"))
    resolver.pairs = tuple(pairs)
    out = resolver.step(PANDA_READY, np.zeros(6))
    robot.update(PANDA_READY)
    assert out.distances[0] == pytest.approx(pairs[0].compute(robot).distance, abs=1e-9)
