"""Each formula of the tick against values computed by hand (docs/formulation.md §3-§6),
not against the code that implements it: the damper row at d_inf, d_s and inside it
(eq. of the velocity damper), the joint-limit bounds at a known distance, the return pull
of a joint outside its range, C_SA with two pairs of different C_CA (eqs. 19-22) — and
the wiring of the config's values into the kernel's parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest

import vishard7_qp as v7
from vishard7_qp import kernels as K

NV = 7


@pytest.fixture(scope="module")
def qp(robot):
    return v7.make_resolver(robot, v7.Config().with_overrides(resolver={"kind": "qp"}))


def _features(ds, drift=0.0):
    """FE, feat for features at distances ``ds``: escape direction e_1 (J_pᵀn on q1),
    rate row: ḋ = q̇2 (the row's gradient on q2)."""
    FE = np.zeros((len(ds), 1 + 2 * NV))
    feat = np.zeros((len(ds), K.FEAT_COLS))
    for i, d in enumerate(ds):
        FE[i, 0] = d
        FE[i, 1] = 1.0
        FE[i, 1 + NV + 1] = 1.0
        feat[i, K.F_DRIFT] = drift
    return FE, feat


def test_the_config_reaches_the_kernel_parameters(qp):
    prm = qp._prm
    # ξ/(d_inf − d_s) = 0.5/(0.15 − 0.05)
    assert prm[K.P_DGAIN] == pytest.approx(5.0, rel=1e-12)
    assert (prm[K.P_DSAFE], prm[K.P_RECOVER]) == (0.05, 0.1)
    assert (prm[K.P_LGAIN], prm[K.P_RETURN], prm[K.P_MAXCHANGE]) == (10.0, 0.5, 0.05)
    assert (prm[K.P_DMIN], prm[K.P_DMAX], prm[K.P_RADIUS], prm[K.P_K_CA], prm[K.P_K_SA]) == (
        0.05, 0.15, 0.15, 20.0, -2.0)
    assert (prm[K.P_SHORTFALL], prm[K.P_CHANGE], prm[K.P_DT]) == (1e3, 3.0, 0.001)


def test_damper_rows_by_hand(qp):
    """h = max(ξ (d − d_s)/(d_inf − d_s), −recovery) + ḋ_o, G = −(rate row):
    d = d_inf gives ξ = 0.5 m/s, d = d_s gives 0, 2 cm inside d_s 5 x −0.02 = −0.1,
    3 cm inside −0.15 capped at the recovery speed (−0.1), 5 cm out 0.25; an obstacle
    approaching at 0.2 m/s (ḋ_o = −0.2) takes 0.2 off each."""
    prm = qp._prm
    for drift in (0.0, -0.2):
        FE, feat = _features([0.15, 0.05, 0.03, 0.02, 0.10], drift)
        GH = np.zeros((5, NV + 1))
        K.damper_rows(FE, feat, prm[K.P_DGAIN], prm[K.P_DSAFE], prm[K.P_RECOVER], GH, 0)
        np.testing.assert_allclose(GH[:, NV], np.array([0.5, 0.0, -0.1, -0.1, 0.25]) + drift, atol=1e-15)
        expected = np.zeros(NV)
        expected[1] = -1.0
        for r in range(5):
            np.testing.assert_array_equal(GH[r, :NV], expected)
    FE, feat = _features([math.inf])
    GH = np.zeros((1, NV + 1))
    K.damper_rows(FE, feat, 5.0, 0.05, 0.1, GH, 0)
    assert GH[0, NV] == math.inf and not GH[0, :NV].any()  # an unused feature is no row


def test_limit_bounds_by_hand(robot, qp):
    """lb = max(−v, min(0, −gain (q − low))), ub = min(v, max(0, gain (high − q))) with
    gain 10/s: 2 cm above q2's lower limit −0.2 rad/s; 1 cm below q4's upper limit
    0.1 rad/s; q5 5 cm past its upper limit: never further out (ub 0), back at full speed."""
    low, high = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    vmax = robot.model.velocityLimit
    q = 0.5 * (low + high)
    q[1] = low[1] + 0.02
    q[3] = high[3] - 0.01
    q[4] = high[4] + 0.05
    lb, ub = qp.limits.bounds(q)
    assert lb[1] == pytest.approx(-0.2, abs=1e-12) and ub[1] == vmax[1]
    assert ub[3] == pytest.approx(0.1, abs=1e-12) and lb[3] == -vmax[3]
    assert ub[4] == 0.0 and lb[4] == -vmax[4]
    for k in (0, 2, 5, 6):  # mid-range: the speed limits
        assert (lb[k], ub[k]) == (-vmax[k], vmax[k])


def test_limit_bounds_reach_the_tick_by_hand(robot):
    """The same bounds in the tick's own QP (last_problem's lb, ub on a first tick: no
    per-tick bound yet), with the default gain 10/s and a gain of 5/s by hand: 2 cm above
    q2's lower limit −0.2 (−0.1) rad/s, 1 cm below q4's upper limit 0.1 (0.05) rad/s."""
    low, high = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    vmax = robot.model.velocityLimit
    q = robot.posture_from_handle((0.30, 0.0), -math.pi / 2)
    q[1] = low[1] + 0.02
    q[3] = high[3] - 0.01
    for gain in (10.0, 5.0):
        config = v7.Config().with_overrides(resolver={"kind": "qp"}, limits={"gain": gain})
        resolver = v7.make_resolver(robot, config)
        resolver.step(q, np.zeros(6))
        p = resolver.last_problem
        assert p.lb[1] == pytest.approx(-0.02 * gain, abs=1e-12) and p.ub[1] == vmax[1]
        assert p.ub[3] == pytest.approx(0.01 * gain, abs=1e-12) and p.lb[3] == -vmax[3]


def test_return_pull_by_hand(robot, qp):
    """min(gain x excess, return_rate): 0.14 rad below q4's limit asks 10 x 0.14 = 1.4,
    capped at 0.5 rad/s towards the range; 0.02 rad above q5's asks −0.2; within range 0."""
    low, high = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    q = 0.5 * (low + high)
    q[3] = low[3] - 0.14
    q[4] = high[4] + 0.02
    out = np.empty(NV)
    assert K.return_velocity(q, low, high, qp._prm[K.P_LGAIN], qp._prm[K.P_RETURN], out)
    expected = np.zeros(NV)
    expected[3], expected[4] = 0.5, -0.2
    np.testing.assert_allclose(out, expected, atol=1e-12)
    assert not K.return_velocity(0.5 * (low + high), low, high, 10.0, 0.5, out) and not out.any()


def test_return_pull_reaches_the_qp_preference_capped(robot):
    """The same pull seen from outside, in the tick's own QP: last_problem's q = −W q̇₀
    with q̇₀ = the criteria's velocity (StepResult.preference) + the return pull. q4
    0.30 rad below its limit asks 10 x 0.30 = 3 → capped at return_rate towards the
    range: 0.5 rad/s by default, 0.2 with ``limits.return_rate = 0.2`` (both by hand);
    every joint inside its range gets none."""
    low, high = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    q = robot.posture_from_handle((0.30, 0.0), -math.pi / 2)
    assert np.all(q > low) and np.all(q < high)
    q[3] = low[3] - 0.30
    for rate in (0.5, 0.2):
        config = v7.Config().with_overrides(resolver={"kind": "qp"}, limits={"return_rate": rate})
        resolver = v7.make_resolver(robot, config)
        out = resolver.step(q, np.zeros(6))
        problem = resolver.last_problem
        pull = -problem.q / np.diagonal(problem.P) - out.preference.qdot0
        expected = np.zeros(NV)
        expected[3] = rate
        np.testing.assert_allclose(pull, expected, atol=1e-9)


def test_criteria_weights_with_two_pairs_by_hand(qp):
    """C_CA(d) = (d_M − d)/(d_M − d_m) between d_m = 0.05 and d_M = 0.15 (eq. 21), a
    pair's that of its closest feature; C_SA = 1 − max C_CA (eq. 22): pairs at 0.10 m
    (0.5) and 0.07 m (0.8) give C_SA = 0.2. The escape term (eq. 17-18) per feature
    k_CA C_CA (d_f − d)/d_f along its J_pᵀn (e_1 here): 20 (0.5 x 1/3 + 0.8 x 8/15 + the
    pair's second feature at 0.12 m: 0.3 x 0.2) on q1; the singularity term (eq. 20)
    k_SA C_SA (2 q6 − π)/π on q6."""
    FE, _ = _features([0.10, 0.07, 0.12])
    offsets = np.array([0, 1, 3], dtype=np.int64)  # pair 0: feature 0; pair 1: features 1, 2
    V = np.zeros((K.NV_ROWS, NV))
    c_ca = np.zeros(2)
    q = np.zeros(NV)
    q[5] = 1.0
    c_sa = K.preferred_velocity(q, np.zeros((6, NV)), FE, offsets, qp._prm, V, c_ca)
    np.testing.assert_allclose(c_ca, [0.5, 0.8], atol=1e-12)
    assert c_sa == pytest.approx(0.2, abs=1e-12)
    escape = 20.0 * (0.5 / 3.0 + 0.8 * 8.0 / 15.0 + 0.3 * 0.2)
    assert V[K.V_COLL, 0] == pytest.approx(escape, rel=1e-12)
    assert V[K.V_SING, 5] == pytest.approx(-2.0 * 0.2 * (2.0 - math.pi) / math.pi, rel=1e-12)
    np.testing.assert_allclose(V[K.V_QDOT0], V[K.V_COLL] + V[K.V_SING], atol=0)
