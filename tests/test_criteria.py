"""Side criteria and weights of SPEC.md section 3 (paper eqs. 16-22)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import vishard7_qp as v7
from vishard7_qp.resolvers import make_preference
from vishard7_qp.resolvers.criteria import collision_weight

D_M, D_m = 0.15, 0.05


@pytest.mark.parametrize("d, expected", [(0.0, 1.0), (0.03, 1.0), (0.05, 1.0), (0.1, 0.5), (0.125, 0.25),
                                         (0.15, 0.0), (0.3, 0.0)])
def test_collision_weight_pieces(d, expected):
    assert collision_weight(d, D_m, D_M) == pytest.approx(expected)


@pytest.mark.parametrize("edge", [D_m, D_M])
def test_collision_weight_is_continuous(edge):
    for eps in (1e-6, 1e-9):
        assert collision_weight(edge - eps, D_m, D_M) == pytest.approx(
            collision_weight(edge + eps, D_m, D_M), abs=2 * eps / (D_M - D_m))


def test_collision_weight_is_linear_between():
    ds = np.linspace(D_m, D_M, 11)
    c = [collision_weight(d, D_m, D_M) for d in ds]
    np.testing.assert_allclose(np.diff(c), -0.1, atol=1e-12)


def test_singularity_criterion_minimum_and_gradient():
    h = v7.SingularityCriterion(5, 7)
    q = np.zeros(7)
    values = []
    for x in np.linspace(0.0, math.pi, 101):
        q[5] = x
        values.append(h.value(q))
    assert int(np.argmin(values)) == 50  # q6 = π/2
    for x in (0.1, 1.0, 2.5):
        q[5] = x
        g = h.gradient(q)
        eps = 1e-6
        qp, qm = q.copy(), q.copy()
        qp[5] += eps
        qm[5] -= eps
        assert g[5] == pytest.approx((h.value(qp) - h.value(qm)) / (2 * eps), rel=1e-6)
        assert np.count_nonzero(g) == 1
    q[5] = 0.3
    assert h.margin(q) == pytest.approx(0.3)
    q[5] = 3.0
    assert h.margin(q) == pytest.approx(math.pi - 3.0)


def test_escape_velocity_points_outward_and_shrinks(robot):
    q = robot.posture_from_handle((0.2, 0.05), math.radians(20.0))
    robot.update(q)
    prox = robot.distance_pairs(("machine",), model="paper")[0].compute(robot)
    assert prox.distance < 0.15
    esc = v7.EscapeVelocity(0.15)
    v = esc.velocity(prox)
    np.testing.assert_allclose(v, prox.normal * (0.15 - prox.distance) / 0.15)
    # the q2 entry is 0 in exact arithmetic (q2 turns link 4 about the column axis, normal to n)
    np.testing.assert_allclose(esc.joint_velocity(prox), prox.jacobian.T @ v, rtol=1e-12, atol=1e-12)
    # moving along H_CA increases the distance (it is a gradient-like direction)
    assert prox.distance_rate_row() @ esc.joint_velocity(prox) > 0.0
    far = prox._replace(distance=0.2)
    assert not esc.velocity(far).any()
    assert esc.joint_velocity(far).shape == (7,) and not esc.joint_velocity(far).any()


def test_preferred_velocity_blends_with_weights(robot):
    config = v7.Config()
    q = robot.posture_from_handle((0.2, 0.05), math.radians(20.0), q6=1.2)
    robot.update(q)
    prox = tuple(p.compute(robot) for p in robot.distance_pairs(model="paper"))
    gp = make_preference(robot, config, "gp").compute(q, prox)
    c_expected = tuple(collision_weight(p.distance, D_m, D_M) for p in prox)
    assert gp.c_ca == pytest.approx(c_expected)
    assert gp.c_sa == pytest.approx(1.0 - max(c_expected))
    grad = (2 * 1.2 - math.pi) / math.pi
    assert gp.singularity_term[5] == pytest.approx(config.criteria.k_sa * gp.c_sa * grad)
    esc = v7.EscapeVelocity(config.criteria.escape_radius)
    expected_ca = sum(config.criteria.k_ca * c * esc.joint_velocity(p) for c, p in zip(c_expected, prox))
    # entries are O(1); the q2 column cancels to ~1e-18, where only an absolute bound makes sense
    np.testing.assert_allclose(gp.collision_term, expected_ca, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(gp.qdot0, gp.singularity_term + gp.collision_term)
    # the former scheme: C_SA = 1, no collision term
    sa = make_preference(robot, config, "gp-sa").compute(q, prox)
    assert sa.c_sa == 1.0 and not sa.collision_term.any()
    assert sa.singularity_term[5] == pytest.approx(config.criteria.k_sa * grad)
