"""Distances of SPEC.md section 2 against brute force, and their Jacobians."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import random_posture
from hypothesis import given, settings
from hypothesis import strategies as st

from vishard7_qp.vishard7.pairs import closest_point_on_segment

SAMPLES = np.linspace(0.0, 1.0, 200001)


def brute_force(a, b, o):
    pts = a[None, :] + SAMPLES[:, None] * (b - a)[None, :]
    d = np.hypot(*(pts - o).T)
    i = int(np.argmin(d))
    return d[i], SAMPLES[i]


coords = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(coords, coords, coords, coords, coords, coords)
def test_segment_distance_equals_brute_force(ax, ay, bx, by, ox, oy):
    a, b, o = np.array((ax, ay)), np.array((bx, by)), np.array((ox, oy))
    if np.hypot(*(b - a)) < 1e-3:
        return
    s, x, y = closest_point_on_segment(ax, ay, bx, by, ox, oy)
    d_bf, _ = brute_force(a, b, o)
    d = math.hypot(x - ox, y - oy)
    assert 0.0 <= s <= 1.0
    assert d <= d_bf + 1e-12
    assert d >= d_bf - 2e-5 * np.hypot(*(b - a))  # sampling resolution of the brute force


@pytest.mark.parametrize("o, s_expected", [((-0.5, 0.2), 0.0), ((2.0, -0.3), 1.0), ((0.4, 0.5), 0.4)])
def test_perpendicular_outside_the_link_uses_the_nearest_end(o, s_expected):
    s, x, y = closest_point_on_segment(0.0, 0.0, 1.0, 0.0, *o)
    assert s == pytest.approx(s_expected)
    d_bf, s_bf = brute_force(np.zeros(2), np.array((1.0, 0.0)), np.array(o))
    assert math.hypot(x - o[0], y - o[1]) == pytest.approx(d_bf, abs=1e-9)


def test_pairs_against_brute_force_on_random_postures(robot, rng):
    machine, human = robot.distance_pairs(model="paper")
    g = robot.geometry
    for _ in range(100):
        q = rng.uniform(robot.q_min, robot.q_max)
        robot.update(q)
        p4 = robot.position(robot.frame_index("q4"))[:2]
        p5 = robot.position()[:2]
        pm = machine.compute(robot)
        d_bf, _ = brute_force(p4, p5, np.zeros(2))
        assert pm.distance == pytest.approx(d_bf, abs=1e-5)
        # P_h: l4h from the hand along the straight arm to the shoulder (eqs. 7-8)
        to_shoulder = np.array(g.shoulder) - p5
        ph = p5 + g.l4h * to_shoulder / np.linalg.norm(to_shoulder)
        pr = human.compute(robot)
        np.testing.assert_allclose(pr.obstacle_point, ph, atol=1e-12)
        d_bf, _ = brute_force(p4, p5, ph)
        assert pr.distance == pytest.approx(d_bf, abs=1e-5)
        for p in (pm, pr):
            assert np.linalg.norm(p.normal) == pytest.approx(1.0)
            np.testing.assert_allclose(p.point - p.obstacle_point, p.distance * p.normal, atol=1e-12)


def test_distance_rate_matches_finite_differences(robot, rng):
    eps = 1e-7
    for pair in robot.distance_pairs(model="paper"):
        checked = 0
        while checked < 20:
            q = random_posture(robot, rng)
            robot.update(q)
            p = pair.compute(robot)
            if p.distance < 1e-3 or 1e-4 < p.s < 1e-3 or 1 - 1e-3 < p.s < 1 - 1e-4:
                continue
            qdot = rng.normal(size=7)
            robot.update(q + eps * qdot)
            d1 = pair.compute(robot).distance
            assert (d1 - p.distance) / eps == pytest.approx(p.distance_rate_row() @ qdot, abs=1e-5)
            checked += 1


def test_arm_point_jacobian_matches_finite_differences(robot, rng):
    human = robot.distance_pairs(("human",), model="paper")[0]
    eps = 1e-7
    for _ in range(10):
        q = random_posture(robot, rng)
        robot.update(q)
        p = human.compute(robot)
        qdot = rng.normal(size=7)
        robot.update(q + eps * qdot)
        p1 = human.compute(robot)
        np.testing.assert_allclose((p1.obstacle_point - p.obstacle_point) / eps,
                                   p.obstacle_jacobian @ qdot, atol=1e-5)


def test_unknown_pair_name_is_refused(robot):
    with pytest.raises(ValueError, match="unknown distance pair 'elbow'.*machine"):
        robot.distance_pairs(("elbow",))
