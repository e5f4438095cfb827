"""Shared fixtures: one VISHARD7 model, random postures away from singularities."""

from __future__ import annotations

import math

import numpy as np
import pytest

import vishard7_qp as v7


@pytest.fixture(scope="session")
def robot() -> v7.Vishard7:
    return v7.Vishard7()


def random_posture(robot: v7.Vishard7, rng: np.random.Generator, margin: float = 0.3) -> np.ndarray:
    """A posture inside the joint limits with q6 at least ``margin`` from 0 and π and
    the 3R arm bent (|sin q3| > 0.2), i.e. away from both kinds of rank loss."""
    while True:
        q = rng.uniform(robot.q_min, robot.q_max)
        if margin < q[5] < math.pi - margin and abs(math.sin(q[2])) > 0.2 and abs(math.cos(q[4])) > 0.3:
            return q


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def coal_clearance(robot, pairs, postures) -> float:
    """The smallest distance that coal measures over ``pairs`` at ``postures``, on a
    fork of ``robot`` (independent of any resolver's own features)."""
    meter = robot.fork()
    worst = math.inf
    for q in postures:
        meter.update(q)
        worst = min(worst, min(p.compute(meter).distance for p in pairs))
    return worst
