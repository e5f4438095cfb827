"""The clearance model: distances between the bodies, not between axis and centreline.

The paper's point model (``[geometry] model = "paper"``, :mod:`vishard7_qp.distances.pair`)
measures from the column's axis and from the arm point P_h to link 4's centreline: its
d = 0.05 m lets link 4's 0.04 m wide box cut 10-27 mm into the 0.08 m column. The
clearance model (the default) measures the air between collision shapes:

* **machine**: link 4 (its horizontal box, 0.33 x 0.04 m, and the vertical cylinder at
  the handle, r = 0.015 m) against the column's box (0.08 x 0.08 m) — sizes read from
  the URDF's collision geometry;
* **human**: link 4 against the operator's forearm, a capsule of radius ``arm_radius``
  on the paper's line from the hand towards the shoulder, from ``arm_start`` to
  ``arm_end`` metres from the hand (clipped at the shoulder). The hand itself, within
  ``arm_start`` of the handle, holds link 4's end and is not part of it; the paper's
  P_h, l4h = 0.33 m from the hand, lies on it.

All of these stand vertically over each other's height range (the column spans
0-1.2 m, link 4 rides at 0.335-0.865 m, and the arm is taken at link 4's height as in
the paper), so the planar distance of their footprints is the 3-D distance; the tests
check it against coal on the URDF's shapes.

Two convex bodies are as close as their closest *feature*: a vertex of one against
the other body. Each pair reports every such feature (:class:`~vishard7_qp.distances.pair.
Witnesses`): link 4's four corners against the other body, the other body's corners
(or the capsule's two end points) against link 4, the handle's cylinder, and one
penetration feature (separating-axis depth) that is unused while the bodies are apart.
Each feature's distance, normal and witness points move continuously with q, so one
damper row per feature keeps the clearance while q̇ stays continuous where the closest
feature switches (a face of link 4 turning parallel to a face of the column).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import kernels
from ..distances.pair import DistancePair, Proximity, Witnesses
from ..errors import ConfigError, ModelError
from ..robot import Robot
from .pairs import arm_direction, pair_row

__all__ = ["ClearanceShapes", "ColumnClearancePair", "ArmClearancePair", "CoalClearance", "arm_axis",
           "shapes_from_geometry"]

@dataclass(frozen=True)
class ClearanceShapes:
    """Planar footprints of the collision shapes [m].

    Attributes:
        link_length: Length of link 4's box from the q4 axis to the handle (l4h).
        link_half_width: Half of link 4's box width.
        disc_radius: Radius of link 4's vertical cylinder, centred on the handle.
        column_center: Centre of the column's box in the base plane.
        column_half: Half sizes (x, y) of the column's box.
        arm_radius: Radius of the operator's forearm capsule.
        arm_start, arm_end: Where the capsule's axis starts and ends, measured from the
            hand (the handle) along the line to the shoulder; clipped at the shoulder.
    """

    link_length: float = 0.33
    link_half_width: float = 0.02
    disc_radius: float = 0.015
    column_center: tuple[float, float] = (0.0, 0.0)
    column_half: tuple[float, float] = (0.04, 0.04)
    arm_radius: float = 0.04
    arm_start: float = 0.20
    arm_end: float = 0.48

    def __post_init__(self) -> None:
        for key in ("link_length", "link_half_width", "disc_radius"):
            if not getattr(self, key) > 0.0:
                raise ModelError(f"clearance shape {key} must be > 0 m, got {getattr(self, key)!r}")
        if not min(self.column_half) > 0.0:
            raise ModelError(f"column half sizes must be > 0 m, got {self.column_half!r}")
        if not self.arm_radius >= 0.0:
            raise ConfigError("geometry.arm_radius", f"got {self.arm_radius!r}", "a radius >= 0 [m]")
        if not 0.0 <= self.arm_start < self.arm_end:
            raise ConfigError("geometry.arm_start", f"arm_start={self.arm_start!r}, arm_end={self.arm_end!r}",
                              "0 <= arm_start < arm_end [m]")


def shapes_from_geometry(geometry_model: object, link_joint: int, link_length: float,
                         **arm: float) -> ClearanceShapes:
    """Read the column's box and link 4's box and cylinder from a pinocchio collision
    ``GeometryModel`` (the URDF), so the URDF stays the one source of the sizes.

    Raises:
        ModelError: a shape is missing or link 4's box does not run from the q4 axis
            to the handle.
    """
    import coal

    column = box = cylinder = None
    for obj in geometry_model.geometryObjects:  # type: ignore[attr-defined]
        shape, where = obj.geometry, obj.placement.translation
        if obj.parentJoint == 0 and isinstance(shape, coal.Box):
            column = (tuple(float(x) for x in where[:2]), tuple(float(x) for x in shape.halfSide[:2]))
        elif obj.parentJoint == link_joint and isinstance(shape, coal.Box):
            box = (float(where[0]), float(shape.halfSide[0]), float(shape.halfSide[1]))
        elif obj.parentJoint == link_joint and isinstance(shape, coal.Cylinder):
            cylinder = (float(where[0]), float(shape.radius))
    if column is None or box is None or cylinder is None:
        raise ModelError("the URDF needs a column box on the base, and a box and a cylinder on link 4")
    x, half_length, half_width = box
    if abs(x - half_length) > 1e-9 or abs(2.0 * half_length - link_length) > 1e-9 \
            or abs(cylinder[0] - link_length) > 1e-9:
        raise ModelError(f"link 4's box must span 0..{link_length} m along the link with the cylinder at its end")
    return ClearanceShapes(link_length, half_width, cylinder[1], column[0], column[1], **arm)


def arm_axis(hand_x: float, hand_y: float, shoulder: tuple[float, float],
             shapes: ClearanceShapes) -> tuple[float, float, float, float, float]:
    """(e_x, e_y, r, a, b): the unit vector from the hand to the shoulder, their
    distance r, and where the forearm capsule's axis starts and ends, a and b metres
    from the hand along e: min(arm_start, r) and min(arm_end, r), rounded where r
    crosses them (:func:`vishard7_qp.kernels.arm_ends`, the kernel's own ends)."""
    from ..kernels import arm_ends

    ex, ey, r = arm_direction(hand_x, hand_y, *shoulder)
    a, _, b, _ = arm_ends(r, shapes.arm_start, shapes.arm_end)
    return ex, ey, r, a, b


class _Link4Pair(DistancePair):
    """Shared by both clearance pairs: link 4's box and disc on the closed-form link 4
    (paper eqs. 3, 17), computed by :func:`vishard7_qp.kernels.pair_features`."""

    def __init__(self, name: str, segment: object, shapes: ClearanceShapes) -> None:
        self.name = name
        self.segment = segment  # a vishard7.Link4Segment: its geometry gives l2, l3
        self.shapes = shapes

    def _row(self, **own: float) -> list[float]:
        """The pair's parameter row: link 4's columns, then ``own`` (PP_* names)."""
        g = self.segment.geometry  # type: ignore[attr-defined]
        sh = self.shapes
        return pair_row(g.l2, g.l3, sh.link_length, sh.link_half_width, sh.disc_radius, **own)

    def evaluate(self, robot: Robot) -> tuple[Proximity, Witnesses]:
        """The closest feature and every feature at the robot's posture (robot.q)."""
        from ..distances.features import evaluate_one

        return evaluate_one(self, robot)

    def compute(self, robot: Robot) -> Proximity:
        return self.evaluate(robot)[0]


class ColumnClearancePair(_Link4Pair):
    """Link 4's box and cylinder against the column's box (machine-machine).

    Ten features: link 4's 4 corners against the column box, the column's 4 corners
    against link 4's box, the handle's cylinder against the column, and penetration
    (separating-axis depth, unused while the boxes are apart). Where the bodies
    overlap, a vertex's distance says nothing (link 4 crossing the column has corners
    on both sides, whose rows would push it both ways): only penetration counts then.
    """

    witness_count = 10

    def kernel_spec(self) -> tuple[int, list[float]]:
        """(kind, parameters) of :func:`vishard7_qp.kernels.pair_features`."""
        (cx, cy), (hx, hy) = self.shapes.column_center, self.shapes.column_half
        bound_radius = math.hypot(hx, hy) + self.shapes.link_half_width  # bounding circle + half width
        return kernels.PAIR_COLUMN, self._row(BOX_LO_X=cx - hx, BOX_LO_Y=cy - hy, BOX_HI_X=cx + hx,
                                              BOX_HI_Y=cy + hy, BOUND=bound_radius, CENTER_X=cx, CENTER_Y=cy)


class ArmClearancePair(_Link4Pair):
    """Link 4's box and cylinder against the operator's forearm capsule (man-machine).

    Eight features: link 4's 4 corners against the capsule, the capsule's 2 end points
    against link 4's box, the handle's cylinder against the capsule, and penetration.
    A point of the arm at distance u from the hand, X = P_EE + u e with e the unit
    vector to the shoulder P_op at distance r, moves with the handle:
    dX/dP_EE = I − (u/r)(I − e eᵀ) (the shoulder itself is fixed).
    """

    witness_count = 8

    def __init__(self, name: str, segment: object, shapes: ClearanceShapes,
                 shoulder: tuple[float, float]) -> None:
        super().__init__(name, segment, shapes)
        self.shoulder = (float(shoulder[0]), float(shoulder[1]))

    def kernel_spec(self) -> tuple[int, list[float]]:
        """(kind, parameters) of :func:`vishard7_qp.kernels.pair_features`."""
        sh = self.shapes
        return kernels.PAIR_ARM, self._row(SHOULDER_X=self.shoulder[0], SHOULDER_Y=self.shoulder[1],
                                           RADIUS=sh.arm_radius, ARM_START=sh.arm_start, ARM_END=sh.arm_end)


class CoalClearance:
    """The clearances of the two pairs computed by coal on the URDF's 3-D collision
    shapes, independent of the planar closed form above (which the tests check against
    it, and the benchmarks report it for).

    The forearm capsule is placed at the height of link 4's box, horizontal, from
    ``arm_start`` to ``arm_end`` along the line from the hand to the shoulder.

    Args:
        robot: A :class:`~vishard7_qp.vishard7.model.Vishard7`.
        shapes: The forearm's capsule (default: the robot's clearance shapes).
    """

    def __init__(self, robot: Robot, shapes: ClearanceShapes | None = None) -> None:
        import coal
        import pinocchio as pin

        self._coal, self._pin = coal, pin
        self.robot = robot
        self.shapes = shapes or robot.clearance_shapes  # type: ignore[attr-defined]
        self.model = robot.model
        self.data = robot.model.createData()
        self.geometry = robot.collision_geometry  # type: ignore[attr-defined]
        self.geometry_data = self.geometry.createData()
        joint4 = robot.model.getJointId("q4")
        objs = list(self.geometry.geometryObjects)
        self._column = next(i for i, g in enumerate(objs) if g.parentJoint == 0)
        self._link4 = [i for i, g in enumerate(objs) if g.parentJoint == joint4]
        self._shoulder = robot.geometry.shoulder  # type: ignore[attr-defined]

    def _distance(self, shape_a: object, pose_a: object, shape_b: object, pose_b: object) -> float:
        coal = self._coal
        return float(coal.distance(shape_a, pose_a, shape_b, pose_b, coal.DistanceRequest(), coal.DistanceResult()))

    def distances(self, q: np.ndarray, shoulder: tuple[float, float] | None = None) -> tuple[float, float]:
        """(machine, human): coal's signed distances [m] at posture q (``shoulder``: the
        operator's shoulder P_op [m], default the robot's)."""
        self._pin.updateGeometryPlacements(self.model, self.data, self.geometry, self.geometry_data, q)
        self._pin.updateFramePlacements(self.model, self.data)
        objs, poses = self.geometry.geometryObjects, self.geometry_data.oMg
        column = self._column
        machine = min(self._distance(objs[column].geometry, poses[column], objs[i].geometry, poses[i])
                      for i in self._link4)
        box = poses[self._link4[0]]
        hand = self.data.oMf[self.model.getFrameId("handle")].translation[:2]
        where = self._shoulder if shoulder is None else (float(shoulder[0]), float(shoulder[1]))
        ex, ey, r, a, b = arm_axis(float(hand[0]), float(hand[1]), where, self.shapes)
        centre = hand + 0.5 * (a + b) * np.array((ex, ey))
        # coal's capsule lies along its local z: map z to (e, 0)
        # columns: ẑ, e × ẑ = (e_y, −e_x, 0), e (np.cross cost 40 µs a call here)
        rotation = np.array(((0.0, ey, ex), (0.0, -ex, ey), (1.0, 0.0, 0.0)))
        pose = self._coal.Transform3s(rotation, np.array((centre[0], centre[1], box.translation[2])))
        capsule = self._coal.Capsule(self.shapes.arm_radius, b - a)
        human = min(self._distance(capsule, pose, objs[i].geometry, poses[i]) for i in self._link4)
        return machine, human
