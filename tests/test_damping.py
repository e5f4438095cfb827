"""The discrete-time damping bound (kernels.damping): near a singularity one control
period must not step over the singular posture, else q̇ reverses tick after tick."""

from __future__ import annotations

import math

import numpy as np
import pytest
from oracles import projector

import vishard7_qp as v7

DT = 1e-3
LENGTH = v7.Config().resolver.damping_length

#: Postures and twists of the 10,000-run sweep (seed 31) where the QP's q̇ reversed by
#: up to 0.25 rad/s every tick before the bound: link 2 and 3 aligned (q3 ≈ 0), the
#: handle out of reach, with link 4 folded back, with the wrist held at its 0.1 rad
#: margin by its damper row, and with q6 at its limit (relaxed, |ω| = 25 rad/s).
STATES = {
    "stretched_folded": ([0, 0.30457, 6e-5, 3.03386, 0, 3.28516, 0], [1.22418, 0.28635, 0, 0, 0, 7.4e-5]),
    "stretched_wrist_at_margin": ([0, 0.67682, -3.3e-4, -2.98620, 0, 0.10024, 0],
                                  [2.15110, 1.72769, 0, 0, 0, -0.14085]),
    "stretched_wrist_at_limit": ([0, 0.67109, 5.9e-5, 2.22221, 0, -0.3, 0],
                                 [-1.37414, -5.90520, 0, 0, 0, -25.01471]),
}


def _need(twist: np.ndarray) -> float:
    return DT * (LENGTH * float(np.linalg.norm(twist[:3])) + float(np.linalg.norm(twist[3:])))


def _sigma2_min(jac: np.ndarray) -> float:
    return float(np.linalg.eigvalsh(jac @ jac.T)[0])


def test_damping_keeps_sigma2_plus_lambda2_above_the_twist_per_tick(robot):
    rng = np.random.default_rng(3)
    resolver = v7.make_resolver(robot, kind="gp")
    damped = 0
    for _ in range(400):
        q = rng.uniform(robot.q_min, robot.q_max)
        if rng.random() < 0.5:  # close to a rank loss: the arm stretched, or the wrist
            q[2] = rng.normal(scale=0.01)
            q[3] = rng.choice([0.0, math.pi]) + rng.normal(scale=0.05)
        else:
            q[5] = rng.normal(scale=0.02)
        robot.update(q)
        jac = robot.jacobian()
        twist = rng.normal(size=6) * 10.0 ** rng.uniform(-2, 1)
        _, lam = projector(resolver)(jac, twist, np.zeros(7))
        # σ²_min + λ² ≥ dt (ℓ|v| + |ω|), less the smallest λ applied (1e-4)²
        assert _sigma2_min(jac) + lam**2 >= _need(twist) - 1e-8
        damped += lam > 0.0
    assert damped > 100  # the bound was exercised


def test_slow_twists_far_from_singularities_are_not_damped(robot, rng):
    from conftest import random_posture

    resolver = v7.make_resolver(robot, kind="gp")
    for _ in range(100):
        q = random_posture(robot, rng)
        robot.update(q)
        jac = robot.jacobian()
        twist = rng.normal(size=6)
        twist *= 0.05 / np.linalg.norm(twist)  # 5 cm/s
        _, lam = projector(resolver)(jac, twist, np.zeros(7))
        assert lam == 0.0


def test_damping_is_continuous_through_the_stretched_arm(robot):
    resolver = v7.make_resolver(robot, kind="gp")
    twist = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    lams = []
    for q3 in np.linspace(-0.02, 0.02, 801):
        q = np.array([0.0, 0.3, q3, 0.02, 0.0, 1.5, 0.0])
        robot.update(q)
        lams.append(projector(resolver)(robot.jacobian(), twist, np.zeros(7))[1])
    lams = np.array(lams)
    assert lams.max() > 0.01  # damped at the singularity
    assert np.abs(np.diff(lams)).max() < 2e-3  # no jump between postures 5e-5 rad apart


@pytest.mark.parametrize("name", sorted(STATES))
def test_no_reversals_at_the_stretched_arm_with_the_handle_out_of_reach(robot, name):
    q, twist = (np.array(v, dtype=float) for v in STATES[name])
    resolver = v7.make_resolver(robot, kind="qp")
    qdots = []
    for _ in range(500):
        out = resolver.step(q, twist)
        assert not out.fallback
        qdots.append(out.qdot.copy())
        q = q + DT * out.qdot
    d = np.diff(np.array(qdots), axis=0)
    flips = (np.abs(d[1:]) > 0.05) & (np.abs(d[:-1]) > 0.05) & (np.sign(d[1:]) != np.sign(d[:-1]))
    assert not flips.any()  # without the bound: 106-498 of 500 ticks
    assert np.abs(d).max() <= 0.05  # without it: 0.25 (the per-tick bound) on ~every tick


def test_damping_length_is_validated():
    with pytest.raises(v7.ConfigError, match="damping_length"):
        v7.Config.from_dict({"resolver": {"damping_length": -0.1}})
    with pytest.raises(v7.ConfigError, match="damping_length"):
        v7.Config.from_dict({"resolver": {"damping_length": math.inf}})


def test_a_negligible_damping_is_not_applied(robot):
    # q7 outside its range: the availability leaves q7 out, the remaining six joints are
    # rank deficient (s² = 0), and a twist of 1e-16 asked λ = 6e-10: ρ = 1/λ² made the
    # soft problem unsolvable and the tick fell back (10 of 400 sweep runs, first tick)
    q = np.array([0.0, -2.10790075, 2.33287291, 0.71531297, 0.0, 1.57079633, 3.11367527])
    twist = np.array([0.0, 0.0, 0.0, 9.7e-18, 3.5e-18, -3.7e-16])
    out = v7.make_resolver(robot, kind="qp").step(q, twist)
    assert not out.fallback and out.damping == 0.0
    assert out.qdot[6] <= 0.0  # never further out
