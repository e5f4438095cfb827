"""The VISHARD7 operator in 3-D: arm capsules from tracked keypoints, or the holding arm
estimated from the shoulder and the handle (docs/operator.md).

The paper models the operator as a planar segment from the hand to a fixed shoulder
at link 4's height. A real arm is not in that plane: the hand holds the handle
``l4v`` below link 4, the upper arm rises to a shoulder 25-45 cm above the hand and
crosses link 4's height, the elbow swings out when the handle turns. Here the arms are
capsules between keypoints in the base frame, watched against every collision shape of
the device that the hand does not hold:

* the device's shapes (URDF ``<collision>`` elements): link 2's and link 3's boxes,
  link 4's box and its vertical cylinder; not the column (fixed, the operator's own
  business), not the handle's grip (the hand holds it), and not the vertical cylinder
  against the holding forearm (its axis runs through the handle: no motion that keeps
  the handle moves it relative to the hand);
* the operator's limbs (:class:`~vishard7_qp.config.OperatorConfig`): the holding arm's
  upper arm (shoulder-elbow) and forearm (elbow-wrist, its last ``hold_length`` before
  the wrist left out: the hand and wrist that hold the handle touch it by design; the
  wrist moves with the handle, so the damper counts its velocity as the handle link's,
  J q̇, not the tracker's, which lags);
  with ``arms = 2`` the other arm's upper arm and forearm (whole) and the torso, a
  vertical capsule below the shoulders' midpoint.

Keypoint rows: holding shoulder, elbow, wrist; then (``arms = 2``) the other shoulder,
elbow, wrist.
"""

from __future__ import annotations

import numpy as np

from ..config import OperatorConfig
from ..distances.limbs import ArmEstimate, Body, Limb, LimbPair, limb_pairs
from ..errors import ConfigError

__all__ = ["KEYPOINTS", "DEVICE_SHAPES", "operator_body", "operator_pairs", "resting_posture"]

#: Keypoint rows of ``obstacles={"operator": (points, velocities)}``.
KEYPOINTS = ("shoulder", "elbow", "wrist", "other_shoulder", "other_elbow", "other_wrist")
#: The device's collision shapes watched against the operator (URDF names of their links).
DEVICE_SHAPES = ("link2", "link3", "link4")


def operator_body(config: OperatorConfig, hand_joint: int = 0) -> Body:
    """The operator's limbs for ``config`` (model "tracked" or "estimated");
    ``hand_joint``: the robot joint whose link the hand holds (the handle's; 0: the
    holding wrist is a tracked point like the others)."""
    if config.model == "planar":
        raise ConfigError("operator.model", "the planar model has no limbs in 3-D", "'tracked' or 'estimated'")
    limbs = [Limb("upper_arm", config.upper_arm_radius, ((0, 1.0),), ((1, 1.0),), held_by=hand_joint),
             Limb("forearm", config.forearm_radius, ((1, 1.0),), ((2, 1.0),), trim_b=config.hold_length,
                  held_by=hand_joint)]
    if config.arms == 2:
        limbs += [Limb("other_upper_arm", config.upper_arm_radius, ((3, 1.0),), ((4, 1.0),)),
                  Limb("other_forearm", config.forearm_radius, ((4, 1.0),), ((5, 1.0),))]
        if config.torso_radius > 0.0:
            mid = ((0, 0.5), (3, 0.5))
            limbs.append(Limb("torso", config.torso_radius, mid, mid, (0.0, 0.0, -config.torso_top),
                              (0.0, 0.0, -config.torso_top - config.torso_length)))
    estimate = None
    if config.model == "estimated":
        head = np.array(config.head, dtype=float) if config.swivel_law == "palm_to_head" else None
        estimate = ArmEstimate(config.upper_arm_length, config.forearm_length, config.hand_length, config.swivel,
                               np.array(config.shoulder, dtype=float), head=head)
    return Body(KEYPOINTS[:3 * config.arms], limbs, "operator", estimate, resting_posture(config),
                holding=(0, 1, 2))


def resting_posture(config: OperatorConfig) -> np.ndarray:
    """The keypoints before a step gives any: the operator at ``[operator] shoulder``,
    arms hanging (elbow the upper arm's length below the shoulder, wrist the forearm's
    below it), the other shoulder 0.38 m beside the first, away from the column (+y)."""
    s = np.array(config.shoulder, dtype=float)
    down = np.array((0.0, 0.0, -1.0))
    arm = [s, s + config.upper_arm_length * down, s + (config.upper_arm_length + config.forearm_length) * down]
    if config.arms == 2:
        side = np.array((0.0, 0.38, 0.0))
        arm += [p + side for p in arm[:3]]
    return np.array(arm)


def operator_pairs(robot, config: OperatorConfig, body: Body | None = None) -> list[LimbPair]:
    """Every watched device shape of ``robot`` (a :class:`~vishard7_qp.vishard7.model.
    Vishard7`) against every limb of the operator (new objects on every call)."""
    body = operator_body(config, robot.model.frames[robot.frame_id].parentJoint) if body is None else body
    # pinocchio names a link's collision elements <link>_0, <link>_1, ...
    shapes = [g for g in robot.collision_geometry.geometryObjects if g.name.rsplit("_", 1)[0] in DEVICE_SHAPES]
    if not shapes:
        raise ConfigError("operator.model", "the robot's URDF has no collision shapes on links 2-4",
                          "a VISHARD7 URDF with <collision> elements")
    around = {g.name for g in shapes if _around_the_handle(robot, g)}
    return [p for p in limb_pairs(shapes, body)
            if not (p.shape.name in around and body.grips(p.limb))]


def _around_the_handle(robot, shape) -> bool:
    """True for a cylinder or capsule whose axis runs through the handle's origin (link
    4's vertical cylinder): no motion that keeps the handle where it is moves it relative
    to the hand, so its distance to the holding forearm is the grip's, not the
    redundancy's (watched, the damper could only be met by giving up the hand, and its
    row chattered: benchmarks/results/operator/runs_2000_before.md)."""
    import pinocchio as pin

    if type(shape.geometry).__name__ not in ("Cylinder", "Capsule"):
        return False
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.neutral())
    oMg = data.oMi[shape.parentJoint] * shape.placement
    handle = data.oMf[robot.frame_id].translation
    axis = oMg.rotation[:, 2]
    rel = handle - oMg.translation
    return float(np.linalg.norm(rel - (rel @ axis) * axis)) < 1e-6
