"""Bad arrays are refused with a message that names the argument."""

from __future__ import annotations

import numpy as np
import pytest

import vishard7_qp as v7


@pytest.fixture(scope="module")
def resolver(robot):
    return v7.make_resolver(robot, kind="gp")


@pytest.fixture(scope="module")
def q0(robot):
    return robot.posture_from_handle((0.3, 0.0), -1.5)


@pytest.mark.parametrize("q, fragment", [
    (np.full(7, np.nan), "non-finite entries at indices [0, 1, 2, 3, 4, 5, 6]"),
    (np.array([0, 0, np.inf, 0, 0, 1.5, 0]), "non-finite entries at indices [2]"),
    (np.zeros(6), "expected shape (7,), got (6,)"),
    (np.zeros((7, 1)), "expected shape (7,), got (7, 1)"),
    ("abc", "cannot be read as a float array"),
])
def test_bad_q(resolver, q, fragment):
    with pytest.raises(v7.InputError) as info:
        resolver.step(q, np.zeros(6))
    assert info.value.name == "q"
    assert fragment in str(info.value)


@pytest.mark.parametrize("twist, fragment", [
    (np.array([0, 0, 0, np.nan, 0, 0]), "non-finite entries at indices [3]"),
    (np.zeros(7), "expected shape (6,), got (7,)"),
    ([1.0, 2.0], "expected shape (6,), got (2,)"),
])
def test_bad_twist(resolver, q0, twist, fragment):
    with pytest.raises(v7.InputError) as info:
        resolver.step(q0, twist)
    assert info.value.name == "twist"
    assert fragment in str(info.value)


def test_huge_but_finite_values_are_accepted(resolver, q0):
    out = resolver.step(q0, np.array([1e200, 0, 0, 0, 0, 0]))
    assert out.qdot.shape == (7,)


def test_lists_are_accepted(resolver, q0):
    out = resolver.step(q0.tolist(), [0.0] * 6)
    assert np.all(np.isfinite(out.qdot))


def test_unknown_scenario_lists_names():
    with pytest.raises(v7.UnknownNameError, match="unknown scenario 'nope'.*man_machine_yaw"):
        v7.scenarios.get("nope")


def test_unreachable_start_posture(robot):
    with pytest.raises(v7.InputError, match="out of reach"):
        robot.posture_from_handle((2.0, 0.0), 0.0)


def test_errors_share_one_root():
    for cls in (v7.ConfigError, v7.InputError, v7.UnknownNameError, v7.UnknownSolverError, v7.ModelError):
        assert issubclass(cls, v7.Vishard7QPError) and issubclass(cls, ValueError)
