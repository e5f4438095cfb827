"""The manipulability criterion (``criteria.singularity = "manipulability"``): Yoshikawa's
w = sqrt(det JJᵀ) and its gradient against finite differences of pinocchio's Jacobian;
refused where it cannot apply."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import vishard7_qp as v7
from vishard7_qp import kernels as K
from vishard7_qp.arms.panda import load_panda, panda_obstacle_demo
from vishard7_qp.errors import ConfigError

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _w(robot, q):
    J = pin.computeFrameJacobian(robot.model, robot.data, q, robot.frame_id, _LWA)
    return float(np.sqrt(np.linalg.det(J @ J.T))), np.ascontiguousarray(J)


def test_manipulability_gradient_matches_finite_differences():
    robot = load_panda()
    rng = np.random.default_rng(8)
    eps = 1e-6
    for _ in range(30):
        q = rng.uniform(robot.q_min, robot.q_max)
        w, J = _w(robot, q)
        grad = np.empty(robot.nv)
        assert K.manipulability_gradient(J, grad) == pytest.approx(w, rel=1e-10)
        fd = np.array([(_w(robot, q + eps * e)[0] - _w(robot, q - eps * e)[0]) / (2 * eps) for e in np.eye(robot.nv)])
        np.testing.assert_allclose(grad, fd, atol=1e-7 + 1e-6 * np.abs(fd).max())


def test_manipulability_criterion_raises_w_on_the_panda():
    """Standing still (zero twist), the self-motion of the criterion climbs w (no
    obstacle: C_SA = 1; away from the symmetric "ready" posture, where the elbow's
    self-motion is at a stationary point of w)."""
    from vishard7_qp.arms.panda import PANDA_READY

    robot, pairs = load_panda(), ()
    q0 = PANDA_READY + np.array((0.3, 0.2, -0.4, 0.3, 0.2, -0.2, 0.1))
    config = v7.Config.from_dict({"criteria": {"singularity": "manipulability"}})
    resolver = v7.make_resolver(robot, config, kind="qp", pairs=pairs)
    q = q0.copy()
    ws = [_w(robot, q)[0]]
    for k in range(1, 601):
        out = resolver.step(q, np.zeros(6))
        q = q + 1e-3 * out.qdot
        if k % 100 == 0:
            ws.append(_w(robot, q)[0])
    assert np.abs(out.preference.singularity_term).max() > 0.0
    assert np.all(np.diff(ws) > 0.0) and ws[-1] > ws[0] + 5e-5, ws  # climbs all along
    off = v7.make_resolver(robot, config.with_overrides(criteria={"singularity": "none"}), kind="qp", pairs=pairs)
    assert np.abs(off.step(q0, np.zeros(6)).qdot).max() < 1e-12  # without it, nothing moves


def test_options_that_cannot_apply_are_refused(robot):
    panda, pairs, _, _ = panda_obstacle_demo(capsules=True)
    with pytest.raises(ConfigError, match="criteria.singularity"):
        v7.make_resolver(panda, v7.Config.from_dict({"criteria": {"singularity": "wrist"}}), kind="qp", pairs=pairs)
    with pytest.raises(ConfigError, match="criteria.singularity"):
        v7.make_resolver(panda, v7.Config.from_dict({"criteria": {"singularity": "manipulability"},
                                                      "resolver": {"task": "position"}}), kind="qp", pairs=pairs)
    with pytest.raises(ConfigError, match="criteria.singularity"):
        v7.Config.from_dict({"criteria": {"singularity": "yoshikawa"}})
    # VISHARD7's geometry and wrist-damper keys, set on the Panda
    with pytest.raises(ConfigError, match="geometry.arm_radius"):
        v7.make_resolver(panda, v7.Config.from_dict({"geometry": {"arm_radius": 0.05}}), kind="qp", pairs=pairs)
    with pytest.raises(ConfigError, match="damper.singularity_safety"):
        v7.make_resolver(panda, v7.Config.from_dict({"damper": {"singularity_safety": 0.2}}), kind="qp",
                         pairs=pairs)
    assert v7.make_resolver(panda, v7.Config(), kind="qp", pairs=pairs) is not None  # the defaults apply anywhere
    # VISHARD7 names its wrist: "auto" is the paper's term, "none" drops it
    auto = v7.make_resolver(robot, v7.Config(), kind="gp")
    none = v7.make_resolver(robot, v7.Config.from_dict({"criteria": {"singularity": "none"}}), kind="gp")
    assert auto.preferred.singularity is not None and none.preferred.singularity is None
