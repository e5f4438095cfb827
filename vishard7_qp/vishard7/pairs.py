"""VISHARD7's planar distance pairs, as in the paper (section III): link 4 is the
segment from P4 to P5 = P_EE (paper eq. 3), the obstacle a point or the operator's arm.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np

from .. import kernels
from ..distances.features import evaluate_one
from ..distances.pair import DistancePair, Proximity, Witnesses
from ..errors import ModelError
from ..robot import Robot

__all__ = [
    "Segment",
    "PlanarSegment",
    "PointObstaclePair",
    "OperatorArmPair",
    "closest_point_on_segment",
    "arm_direction",
]


def pair_row(l2: float, l3: float, length: float, half_width: float = 0.0, disc: float = 0.0,
             **own: float) -> list[float]:
    """A compiled pair's parameter row (``kernels.N_PP`` columns): link 4's, then the
    pair's own by their ``kernels.PP_*`` names without the prefix (``POINT_X=...``)."""
    row = [0.0] * kernels.N_PP
    row[kernels.PP_L2], row[kernels.PP_L3], row[kernels.PP_LENGTH] = l2, l3, length
    row[kernels.PP_HALF_WIDTH], row[kernels.PP_DISC] = half_width, disc
    for name, value in own.items():
        row[getattr(kernels, f"PP_{name}")] = float(value)
    return row


def closest_point_on_segment(ax: float, ay: float, bx: float, by: float,
                             ox: float, oy: float) -> tuple[float, float, float]:
    """Closest point to (ox, oy) on the planar segment a-b (paper eqs. 4-6).

    The foot of the perpendicular is used when it lies on the link; otherwise the
    nearest end (paper Fig. 7). Returns (s, x, y) with s in [0, 1]: the compiled
    tick's own :func:`vishard7_qp.kernels.segment_point`.
    """
    return kernels.segment_point(float(ax), float(ay), float(bx), float(by), float(ox), float(oy))


class Segment(ABC):
    """A robot link taken as a planar segment from end a to end b, refreshed once per
    posture; pairs on the same link share one.

    Attributes:
        a, b: Planar end points (x, y) [m] at the last refresh.
    """

    a: tuple[float, float]
    b: tuple[float, float]

    @abstractmethod
    def refresh(self, robot: Robot) -> None:
        """Recompute end points and Jacobians if the robot moved since the last call."""

    @abstractmethod
    def point_jacobian(self, s: float) -> np.ndarray:
        """2 x nv planar Jacobian of the segment point at parameter s."""

    def closest(self, ox: float, oy: float) -> tuple[float, float, float]:
        """(s, x, y) of the point of the segment closest to (ox, oy)."""
        return closest_point_on_segment(*self.a, *self.b, ox, oy)


class PlanarSegment(Segment):
    """A link taken as the planar segment between two frames of the same body.

    Caches the end points and their planar Jacobians for one posture, so that several
    pairs on the same link cost one evaluation per tick. The velocity of the point at
    parameter s is (1 − s) J_a + s J_b, exact for a rigid body; for VISHARD7's link 4
    it equals the paper's J42(s) (eq. 17, checked in the tests).
    """

    def __init__(self, robot: Robot, start_frame: str, end_frame: str) -> None:
        self.start_id = robot.frame_index(start_frame)
        self.end_id = robot.frame_index(end_frame)
        start_joint = robot.model.frames[self.start_id].parentJoint
        end_joint = robot.model.frames[self.end_id].parentJoint
        if start_joint != end_joint:
            raise ModelError(f"frames {start_frame!r} and {end_frame!r} are not on the same body")
        self._key: object = None
        self.a = (0.0, 0.0)
        self.b = (0.0, 0.0)
        self.jac_a = self.jac_ab = np.zeros((2, robot.nv))

    def refresh(self, robot: Robot) -> None:
        """Read end points and Jacobians from the robot's last update (once per posture)."""
        key = (id(robot), robot.revision)
        if key == self._key:
            return
        pa = robot.position(self.start_id)
        pb = robot.position(self.end_id)
        self.a = (float(pa[0]), float(pa[1]))
        self.b = (float(pb[0]), float(pb[1]))
        self.jac_a = robot.jacobian(self.start_id)[:2]
        self.jac_ab = robot.jacobian(self.end_id)[:2] - self.jac_a
        self._key = key

    def point_jacobian(self, s: float) -> np.ndarray:
        return self.jac_a + s * self.jac_ab


def _planar_proximity(name: str, segment: Segment, ox: float, oy: float,
                      obstacle_jacobian: np.ndarray | None) -> Proximity:
    s, px, py = segment.closest(ox, oy)
    dx, dy = px - ox, py - oy
    d = math.hypot(dx, dy)
    if d > 1e-12:
        nx, ny = dx / d, dy / d
    else:  # touching: push along the segment's left normal
        ux, uy = segment.b[0] - segment.a[0], segment.b[1] - segment.a[1]
        norm = math.hypot(ux, uy) or 1.0
        nx, ny = -uy / norm, ux / norm
    return Proximity(name, d, np.array((px, py)), np.array((ox, oy)), np.array((nx, ny)), s,
                     segment.point_jacobian(s), obstacle_jacobian)


def _closed_form_geometry(segment: Segment) -> object | None:
    """The link lengths of a closed-form VISHARD7 link 4 (compiled path), else None."""
    return getattr(segment, "geometry", None) if getattr(segment, "closed_form", False) else None


class _PlanarPair(DistancePair):
    """A pair on a planar segment: computed by the compiled tick where the segment is the
    closed-form link 4, else from the segment's pinocchio frames (``compute``)."""

    segment: Segment

    def evaluate(self, robot: Robot) -> tuple[Proximity, Witnesses]:
        if _closed_form_geometry(self.segment) is not None:
            return evaluate_one(self, robot)
        return super().evaluate(robot)


class PointObstaclePair(_PlanarPair):
    """A planar segment against a fixed point, e.g. link 4 against the column axis P1
    (machine-machine collision, paper section III-A)."""

    def __init__(self, name: str, segment: Segment, point: Sequence[float]) -> None:
        self.name = name
        self.segment = segment
        self.point = (float(point[0]), float(point[1]))

    def kernel_spec(self) -> tuple[int, list[float]] | None:
        """(kind, parameters) of :func:`vishard7_qp.kernels.pair_features` when the
        segment is VISHARD7's closed-form link 4, else None (generic path)."""
        g = _closed_form_geometry(self.segment)
        if g is None:
            return None

        return kernels.PAIR_POINT, pair_row(g.l2, g.l3, g.l4h, POINT_X=self.point[0], POINT_Y=self.point[1])

    def compute(self, robot: Robot) -> Proximity:
        if _closed_form_geometry(self.segment) is not None:
            return self.evaluate(robot)[0]
        self.segment.refresh(robot)
        return _planar_proximity(self.name, self.segment, *self.point, None)


#: Below this hand-shoulder distance [m] the arm's direction is taken as +x.
ARM_MIN_LENGTH = kernels.ARM_MIN_LENGTH


def arm_direction(hand_x: float, hand_y: float, shoulder_x: float,
                  shoulder_y: float) -> tuple[float, float, float]:
    """(e_x, e_y, r): unit direction from the hand to the shoulder and their distance
    r [m]; e = (1, 0) when r < :data:`ARM_MIN_LENGTH` (hand on the shoulder): the compiled
    tick's own :func:`vishard7_qp.kernels.arm_direction`."""
    return kernels.arm_direction(float(hand_x), float(hand_y), float(shoulder_x), float(shoulder_y))


class OperatorArmPair(_PlanarPair):
    """A planar segment against the point P_h of the operator's arm (paper section III-B).

    The arm is straight from the hand, held at the segment's end b (for VISHARD7 the
    end of link 4, P5 = P_EE), to the shoulder P_op; P_h lies ``reach`` metres from the
    hand along it (paper eqs. 7-8): P_h = P_EE + reach (P_op − P_EE) / |P_op − P_EE|.
    P_h moves with the handle, so its Jacobian is dP_h/dP_EE · J_EE (planar rows).
    """

    def __init__(self, name: str, segment: Segment, shoulder: Sequence[float],
                 reach: float) -> None:
        self.name = name
        self.segment = segment
        self.shoulder = (float(shoulder[0]), float(shoulder[1]))
        self.reach = float(reach)

    def arm_point(self, hand_x: float, hand_y: float) -> tuple[float, float, float, float, float]:
        """(P_h x, P_h y, e_x, e_y, r): the arm point, the unit direction hand→shoulder
        and the hand-shoulder distance r [m]. With the hand on the shoulder (r = 0) the
        arm's direction is undefined: e = +x (towards the operator) is taken."""
        ex, ey, r = arm_direction(hand_x, hand_y, *self.shoulder)
        return hand_x + self.reach * ex, hand_y + self.reach * ey, ex, ey, r

    def kernel_spec(self) -> tuple[int, list[float]] | None:
        """(kind, parameters) of :func:`vishard7_qp.kernels.pair_features` when the
        segment is VISHARD7's closed-form link 4, else None (generic path)."""
        g = _closed_form_geometry(self.segment)
        if g is None:
            return None

        return kernels.PAIR_ARM_POINT, pair_row(g.l2, g.l3, g.l4h, SHOULDER_X=self.shoulder[0],
                                                SHOULDER_Y=self.shoulder[1], REACH=self.reach)

    def compute(self, robot: Robot) -> Proximity:
        if _closed_form_geometry(self.segment) is not None:
            return self.evaluate(robot)[0]
        segment = self.segment
        segment.refresh(robot)
        hx, hy, ex, ey, r = self.arm_point(*segment.b)
        # dP_h/dP_EE = (1 − k) I + k e eᵀ, k = reach / r (symmetric: its rows are the
        # kernel's m for n = x, y); a fixed direction when r is degenerate
        k = self.reach / r if r > ARM_MIN_LENGTH else 0.0
        dpdh = np.array((kernels.arm_point_motion(1.0, 0.0, ex, ey, k, 0.0),
                         kernels.arm_point_motion(0.0, 1.0, ex, ey, k, 0.0)))
        return _planar_proximity(self.name, segment, hx, hy, dpdh @ segment.point_jacobian(1.0))
