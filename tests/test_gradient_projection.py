"""Gradient projection (paper eqs. 1 and 19): the null-space term never disturbs the task."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import random_posture
from oracles import projector

import vishard7_qp as v7


def test_null_space_term_never_changes_the_twist(robot, rng):
    # eq. 1 as it stands: without the discrete-time damping, which N(0, 1) twists (up to
    # ~3 m/s) trigger at the few random postures close to a singularity (test_damping.py)
    config = v7.Config.from_dict({"resolver": {"damping_length": 0.0}})
    resolver = v7.make_resolver(robot, config, kind="gp")
    for _ in range(200):
        q = random_posture(robot, rng)
        robot.update(q)
        J = robot.jacobian()
        twist = rng.normal(size=6)
        base, _ = projector(resolver)(J, twist, np.zeros(7))
        for scale in (1e-3, 1.0, 1e3):
            qdot0 = scale * rng.normal(size=7)
            qdot, lam = projector(resolver)(J, twist, qdot0)
            assert lam == 0.0
            np.testing.assert_allclose(J @ qdot, twist, atol=1e-9 * max(1.0, scale))
            # the difference lies in the null space of J
            np.testing.assert_allclose(J @ (qdot - base), 0.0, atol=1e-9 * max(1.0, scale))


def test_equals_textbook_formula_with_moore_penrose_inverse(robot, rng):
    resolver = v7.make_resolver(robot, kind="gp")
    for _ in range(20):
        q = random_posture(robot, rng)
        robot.update(q)
        J = robot.jacobian()
        twist, qdot0 = rng.normal(size=6), rng.normal(size=7)
        Jp = np.linalg.pinv(J)
        expected = Jp @ twist + (np.eye(7) - Jp @ J) @ qdot0  # eq. 1
        np.testing.assert_allclose(projector(resolver)(J, twist, qdot0)[0], expected, atol=1e-10)


def test_weighted_pseudoinverse(robot, rng):
    w = np.array([4.0, 1.0, 2.0, 1.0, 0.5, 1.0, 3.0])
    config = v7.Config().with_overrides(resolver={"joint_weights": w.tolist()})
    resolver = v7.make_resolver(robot, config, kind="gp")
    q = random_posture(robot, rng)
    robot.update(q)
    J = robot.jacobian()
    twist, qdot0 = rng.normal(size=6), rng.normal(size=7)
    Winv = np.diag(1 / w)
    Jw = Winv @ J.T @ np.linalg.inv(J @ Winv @ J.T)
    expected = Jw @ twist + (np.eye(7) - Jw @ J) @ qdot0
    np.testing.assert_allclose(projector(resolver)(J, twist, qdot0)[0], expected, atol=1e-10)


@pytest.mark.parametrize("q6", [0.0, 1e-4, math.pi])
def test_damped_near_the_wrist_singularity(robot, q6):
    resolver = v7.make_resolver(robot, kind="gp")
    q = robot.posture_from_handle((0.3, 0.1), -1.2, q6=q6)
    out = resolver.step(q, np.array([0.0, 0.0, 0.0, 0.0, 0.5, 0.0]))  # rotation about the lost axis
    assert out.damped and out.damping > 0.0
    assert np.all(np.isfinite(out.qdot))
    assert np.abs(out.qdot).max() < 100.0
    assert out.status is v7.Status.DAMPED


def test_not_damped_far_from_singularities(robot, rng):
    resolver = v7.make_resolver(robot, kind="gp")
    q = robot.posture_from_handle((0.3, 0.1), -1.2)
    out = resolver.step(q, rng.normal(size=6))
    assert not out.damped and out.status is v7.Status.SOLVED
    assert out.task_residual < 1e-10


def test_gp_sa_only_uses_the_singularity_criterion(robot):
    resolver = v7.make_resolver(robot, kind="gp-sa")
    q = robot.posture_from_handle((0.2, 0.05), math.radians(20.0), q6=1.0)
    out = resolver.step(q, np.zeros(6))
    assert out.preference.c_sa == 1.0
    assert not out.preference.collision_term.any()
    assert out.preference.singularity_term[5] > 0.0  # pulls q6 up towards π/2
    assert min(out.distances) < 0.15  # although the column is close
