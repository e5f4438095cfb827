"""The URDF against the closed forms of SPEC.md section 1 and paper eq. 17."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from conftest import random_posture

from vishard7_qp.vishard7.model import link4_point_jacobian


def test_forward_kinematics_matches_closed_form(robot, rng):
    for _ in range(50):
        q = rng.uniform(robot.q_min, robot.q_max)
        robot.update(q)
        np.testing.assert_allclose(robot.position(), robot.closed_form_handle_position(q), atol=1e-12)
        np.testing.assert_allclose(robot.rotation(), robot.closed_form_handle_rotation(q), atol=1e-12)


def test_handle_position_depends_on_q1_to_q4_only(robot, rng):
    q = random_posture(robot, rng)
    robot.update(q)
    p = robot.position().copy()
    q2 = q.copy()
    q2[4:] = rng.uniform(robot.q_min[4:], robot.q_max[4:])
    robot.update(q2)
    np.testing.assert_allclose(robot.position(), p, atol=1e-12)


def test_yaw_is_heading_plus_q6_when_q5_is_zero(robot, rng):
    q = random_posture(robot, rng)
    q[4] = 0.0
    q[6] = 0.0
    robot.update(q)
    R = robot.rotation()
    yaw = math.atan2(R[1, 0], R[0, 0])
    expected = robot.heading(q) + q[5]
    assert math.isclose(math.remainder(yaw - expected, 2 * math.pi), 0.0, abs_tol=1e-12)


def test_jacobian_matches_finite_differences(robot, rng):
    eps = 1e-6
    for _ in range(10):
        q = random_posture(robot, rng)
        robot.update(q)
        J = robot.jacobian().copy()
        p0, R0 = robot.position().copy(), robot.rotation().copy()
        num = np.empty((6, 7))
        for j in range(7):
            dq = np.zeros(7)
            dq[j] = eps
            robot.update(q + dq)
            num[:3, j] = (robot.position() - p0) / eps
            num[3:, j] = pin.log3(robot.rotation() @ R0.T) / eps
        np.testing.assert_allclose(J, num, atol=1e-5)


@pytest.mark.parametrize("s", [0.0, 0.25, 0.5, 0.9, 1.0])
def test_j42_matches_pinocchio_point_jacobian(robot, rng, s):
    # An independent frame at parameter s on link 4, added to a copy of the model.
    model = pin.Model(robot.model)
    joint4 = model.getJointId("q4")
    fid = model.addFrame(pin.Frame("cp", joint4, pin.SE3(np.eye(3), np.array([s * 0.33, 0.0, 0.0])),
                                   pin.FrameType.OP_FRAME))
    data = model.createData()
    for _ in range(10):
        q = rng.uniform(robot.q_min, robot.q_max)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J_pin = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:2]
        np.testing.assert_allclose(link4_point_jacobian(q, s), J_pin, atol=1e-12)
        robot.update(q)
        robot.link4.refresh(robot)
        np.testing.assert_allclose(robot.link4.point_jacobian(s), J_pin, atol=1e-12)


@pytest.mark.parametrize("q6, singular", [(0.0, True), (math.pi, True), (math.pi / 2, False), (1.0, False)])
def test_wrist_singularity(robot, q6, singular):
    q = robot.posture_from_handle((0.3, 0.1), -1.2, q6=q6)  # q5 = 0 as in the scenarios
    robot.update(q)
    sv = np.linalg.svd(robot.jacobian(), compute_uv=False)
    assert (sv[-1] < 1e-10) == singular
    if not singular:
        assert sv[-1] > 0.05
    # whatever q5, the wrist's own three columns lose rank where the q5 and q7 axes align
    q[4] = 0.4
    robot.update(q)
    wrist = robot.jacobian()[3:, 4:]
    assert (np.linalg.svd(wrist, compute_uv=False)[-1] < 1e-10) == singular


def test_null_space_is_one_dimensional_and_is_link4_swinging_about_the_handle(robot, rng):
    q = random_posture(robot, rng)
    robot.update(q)
    J = robot.jacobian()
    _, sv, vt = np.linalg.svd(J)
    assert sv[-1] > 1e-3
    n = vt[-1]  # the null-space direction
    assert abs(n[0]) < 1e-12  # q1 does not take part
    theta_rate = n[1] + n[2] + n[3]
    # q6 compensates the heading change of link 4 (yaw = θ + q6 with q5 = 0 is held)
    assert abs(theta_rate) > 1e-6


def test_posture_from_handle_round_trip(robot):
    q = robot.posture_from_handle((0.2, -0.4), math.radians(10.0))
    robot.update(q)
    np.testing.assert_allclose(robot.position()[:2], (0.2, -0.4), atol=1e-12)
    assert math.isclose(robot.heading(q), math.radians(10.0), abs_tol=1e-12)
    assert q[2] > 0.0


def test_closed_form_link4_equals_pinocchio_frames(robot, rng):
    closed, frames = robot.link4_closed_form, robot.link4
    for _ in range(50):
        q = rng.uniform(robot.q_min, robot.q_max)
        robot.update(q)
        closed.refresh(robot)
        frames.refresh(robot)
        np.testing.assert_allclose(closed.a, frames.a, atol=1e-12)
        np.testing.assert_allclose(closed.b, frames.b, atol=1e-12)
        for s in (0.0, 0.37, 1.0):
            np.testing.assert_allclose(closed.point_jacobian(s), frames.point_jacobian(s), atol=1e-12)


def test_pairs_agree_between_closed_form_and_frames(robot, rng):
    fast = robot.distance_pairs(model="paper")
    slow = robot.distance_pairs(model="paper", closed_form=False)
    for _ in range(30):
        robot.update(rng.uniform(robot.q_min, robot.q_max))
        for a, b in zip(fast, slow):
            pa, pb = a.compute(robot), b.compute(robot)
            assert pa.distance == pytest.approx(pb.distance, abs=1e-12)
            np.testing.assert_allclose(pa.distance_rate_row(), pb.distance_rate_row(), atol=1e-12)


def _urdf_with(tmp_path, old: str, new: str, nth: int):
    """The packaged URDF with the nth occurrence (0-based) of ``old`` replaced."""
    from vishard7_qp.vishard7 import urdf_path

    text = urdf_path().read_text()
    parts = text.split(old)
    assert len(parts) > nth + 1, old
    path = tmp_path / "vishard7_changed.urdf"
    path.write_text(old.join(parts[:nth + 1]) + new + old.join(parts[nth + 1:]))
    return path


def test_the_closed_form_takes_its_lengths_from_the_urdf(tmp_path, rng):
    """A URDF with a longer link 3 (0.40 m): the closed form, the compiled link 4 and the
    pairs follow it instead of disagreeing with pinocchio."""
    import vishard7_qp as v7

    robot = v7.Vishard7(_urdf_with(tmp_path, '<origin xyz="0.35 0 0"/><axis xyz="0 0 1"/>',
                                   '<origin xyz="0.40 0 0"/><axis xyz="0 0 1"/>', 1))
    assert robot.geometry.l3 == 0.40 and robot.geometry.l2 == 0.35
    closed, frames = robot.link4_closed_form, robot.link4
    for _ in range(20):
        q = rng.uniform(robot.q_min, robot.q_max)
        robot.update(q)
        np.testing.assert_allclose(robot.position(), robot.closed_form_handle_position(q), atol=1e-12)
        closed.refresh(robot)
        frames.refresh(robot)
        np.testing.assert_allclose(closed.b, frames.b, atol=1e-12)


def test_a_urdf_the_closed_form_cannot_follow_is_refused(tmp_path):
    import vishard7_qp as v7

    path = _urdf_with(tmp_path, '<origin xyz="0.35 0 0"/><axis xyz="0 0 1"/>',
                      '<origin xyz="0.35 0.02 0"/><axis xyz="0 0 1"/>', 1)
    with pytest.raises(v7.ModelError, match="q4"):
        v7.Vishard7(path)


@pytest.mark.parametrize("arm", ["vishard7", "panda"])
def test_the_compiled_task_jacobian_equals_pinocchios(arm, rng):
    """The tick's own Jacobian (kernels.task_jacobian on robot.task_model) against
    pinocchio's computeFrameJacobian (LOCAL_WORLD_ALIGNED), on random postures."""
    import vishard7_qp as v7
    from vishard7_qp import kernels as K
    from vishard7_qp.robot import task_model

    if arm == "vishard7":
        robot = v7.Vishard7()
    else:
        from vishard7_qp.arms.panda import load_panda

        robot = load_panda()
    model = task_model(robot.model, robot.frame_id)
    assert model is not None
    data = robot.model.createData()
    J = np.zeros((6, robot.nv))
    for _ in range(100):
        q = rng.uniform(np.maximum(robot.q_min, -3.0), np.minimum(robot.q_max, 3.0))
        K.task_jacobian(q, model, J)
        ref = pin.computeFrameJacobian(robot.model, data, q, robot.frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(J, ref, atol=1e-12)
