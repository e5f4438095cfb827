"""The clearance model: distances between the bodies, not between axis and centreline.

The paper's point model (``[geometry] model = "paper"``, :mod:`vishard7_qp.proximity`)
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
the other body. Each pair reports every such feature (:class:`~vishard7_qp.proximity.
Witnesses`): link 4's four corners against the other body, the other body's corners
(or the capsule's two end points) against link 4, the handle's cylinder, and one
penetration feature (separating-axis depth) that is unused while the bodies are apart.
Each feature's distance, normal and witness points move continuously with q, so one
damper row per feature keeps the clearance while q̇ stays continuous where the closest
feature switches (a face of link 4 turning parallel to a face of the column).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .errors import ConfigError, ModelError
from .proximity import ARM_MIN_LENGTH, DistancePair, Proximity, Witnesses, arm_direction
from .robot import Robot

__all__ = ["ClearanceShapes", "ColumnClearancePair", "ArmClearancePair", "CoalClearance", "arm_axis",
           "shapes_from_geometry"]

#: A feature whose two witness points are closer than this [m] has no direction of its
#: own; the pair's fallback normal is used.
_TINY = 1e-12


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


def _box_point(x: float, y: float, lo: tuple[float, float],
               hi: tuple[float, float]) -> tuple[float, float, float, float, float]:
    """Signed distance of the point (x, y) to an axis-aligned box and the unit normal
    from the box towards the point: (d, n_x, n_y, closest x, closest y). Inside, d < 0
    is minus the depth to the nearest face, the normal points out through that face."""
    cx = lo[0] if x < lo[0] else (hi[0] if x > hi[0] else x)
    cy = lo[1] if y < lo[1] else (hi[1] if y > hi[1] else y)
    dx, dy = x - cx, y - cy
    d = math.hypot(dx, dy)
    if d > _TINY:
        return d, dx / d, dy / d, cx, cy
    faces = ((x - lo[0], -1.0, 0.0), (hi[0] - x, 1.0, 0.0), (y - lo[1], 0.0, -1.0), (hi[1] - y, 0.0, 1.0))
    depth, nx, ny = min(faces)
    return -depth, nx, ny, x + nx * depth, y + ny * depth


def _segment_point(ax: float, ay: float, bx: float, by: float,
                   x: float, y: float) -> tuple[float, float, float]:
    """Closest point of the segment a-b to (x, y): (t in [0, 1], x, y)."""
    ux, uy = bx - ax, by - ay
    length2 = ux * ux + uy * uy
    t = ((x - ax) * ux + (y - ay) * uy) / length2 if length2 > 0.0 else 0.0
    t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
    return t, ax + t * ux, ay + t * uy


def _penetration(verts: list[tuple[float, float]], other: list[tuple[float, float]],
                 axes: list[tuple[float, float]]) -> tuple[float, float, float] | None:
    """Separating-axis test of two convex point sets in the plane: None if they are
    apart, else (depth [m], unit normal pointing from ``other`` to ``verts``)."""
    best: tuple[float, float, float] | None = None
    for ax, ay in axes:
        pv = [x * ax + y * ay for x, y in verts]
        po = [x * ax + y * ay for x, y in other]
        hi_v, lo_v, hi_o, lo_o = max(pv), min(pv), max(po), min(po)
        overlap = min(hi_v - lo_o, hi_o - lo_v)
        if overlap <= 0.0:
            return None
        if best is None or overlap < best[0]:
            sign = 1.0 if (hi_v + lo_v) - (hi_o + lo_o) >= 0.0 else -1.0
            best = (overlap, sign * ax, sign * ay)
    return best


def _segments_apart(ax: float, ay: float, bx: float, by: float, cx: float, cy: float,
                    dx: float, dy: float, gap: float) -> bool:
    """True when the segments a-b and c-d are certainly more than ``gap`` apart (a cheap
    test that spares the separating-axis test on almost every tick)."""
    for px, py, sx, sy, tx, ty in ((ax, ay, cx, cy, dx, dy), (bx, by, cx, cy, dx, dy),
                                   (cx, cy, ax, ay, bx, by), (dx, dy, ax, ay, bx, by)):
        _, x, y = _segment_point(sx, sy, tx, ty, px, py)
        if math.hypot(px - x, py - y) <= gap:
            return False
    # the ends are all farther than gap from the other segment: apart unless they cross
    def side(px: float, py: float, qx: float, qy: float, rx: float, ry: float) -> float:
        return (qx - px) * (ry - py) - (qy - py) * (rx - px)
    crosses = side(ax, ay, bx, by, cx, cy) * side(ax, ay, bx, by, dx, dy) < 0.0 \
        and side(cx, cy, dx, dy, ax, ay) * side(cx, cy, dx, dy, bx, by) < 0.0
    return not crosses


def arm_axis(hand_x: float, hand_y: float, shoulder: tuple[float, float],
             shapes: ClearanceShapes) -> tuple[float, float, float, float, float]:
    """(e_x, e_y, r, a, b): the unit vector from the hand to the shoulder, their
    distance r, and where the forearm capsule's axis starts and ends, a and b metres
    from the hand along e (clipped at the shoulder)."""
    ex, ey, r = arm_direction(hand_x, hand_y, *shoulder)
    return ex, ey, r, min(shapes.arm_start, r), min(shapes.arm_end, r)


def _overlapping(features: list[tuple[float, ...]]) -> list[tuple[float, ...]]:
    """The features of bodies that overlap: a vertex's distance to the other body says
    nothing then (link 4 crossing the column has corners on both sides, whose rows
    would push it both ways), so only the penetration feature counts."""
    return [(math.inf,) + f[1:] for f in features]


class _Link4Pair(DistancePair):
    """Shared by both clearance pairs: link 4's box and disc from the closed form."""

    def __init__(self, name: str, segment: object, shapes: ClearanceShapes) -> None:
        self.name = name
        self.segment = segment  # a vishard7.Link4Segment (closed form, eqs. 3, 17)
        self.shapes = shapes

    def _frame(self, robot: Robot) -> tuple[float, float, float, float, list[tuple[float, float]]]:
        """(P4 x, P4 y, u_x, u_y, corners): link 4's axis origin, direction and its
        box's corners (α, β) = (0, −w), (0, w), (L, w), (L, −w): P4 + α u + β v."""
        seg = self.segment
        seg.refresh(robot)  # type: ignore[attr-defined]
        (x4, y4), (ux, uy) = seg.a, seg.u  # type: ignore[attr-defined]
        w, length = self.shapes.link_half_width, self.shapes.link_length
        wx, wy = -uy * w, ux * w
        ex, ey = x4 + length * ux, y4 + length * uy
        return x4, y4, ux, uy, [(x4 - wx, y4 - wy), (x4 + wx, y4 + wy), (ex + wx, ey + wy), (ex - wx, ey - wy)]

    def _link_closest(self, x4: float, y4: float, ux: float, uy: float, x: float, y: float) -> tuple[float, float]:
        """Closest point of link 4's box to (x, y)."""
        rx, ry = x - x4, y - y4
        al, be = rx * ux + ry * uy, -rx * uy + ry * ux
        length, w = self.shapes.link_length, self.shapes.link_half_width
        al = 0.0 if al < 0.0 else (length if al > length else al)
        be = -w if be < -w else (w if be > w else be)
        return x4 + al * ux - be * uy, y4 + al * uy + be * ux

    def _pack(self, features: list[tuple[float, ...]], obstacle: list[tuple[float, float]] | None = None,
              obstacle_jacobian: Callable[[int], np.ndarray] | None = None) -> tuple[Proximity, Witnesses]:
        """Proximity of the closest feature and the Witnesses of all of them.

        ``features``: (d, p_x, p_y, o_x, o_y, n_x, n_y) each, p on link 4, o on the
        obstacle, n from o to p. ``obstacle``: per feature, the vector m with
        nᵀ J_o = mᵀ J_P5 (the obstacle point moves with the handle), or None (fixed);
        ``obstacle_jacobian(i)``: then the 2 x 7 J_o of feature i.
        """
        seg = self.segment
        x4, y4 = seg.a  # type: ignore[attr-defined]
        j2x, j3x, j2y, j3y = seg._ja  # type: ignore[attr-defined]
        link, rate = [], []
        if obstacle is not None:
            x5, y5 = seg.b  # type: ignore[attr-defined]
            r5x, r5y = x5 - x4, y5 - y4
        for k, (_, px, py, _, _, nx, ny) in enumerate(features):
            spin = ny * (px - x4) - nx * (py - y4)  # nᵀ ∂p/∂θ, ∂p/∂θ = ẑ × (p − P4)
            row = (0.0, nx * j2x + ny * j2y + spin, nx * j3x + ny * j3y + spin, spin, 0.0, 0.0, 0.0)
            link.append(row)
            if obstacle is not None:
                mx, my = obstacle[k]
                spin5 = my * r5x - mx * r5y
                rate.append((0.0, row[1] - (mx * j2x + my * j2y + spin5), row[2] - (mx * j3x + my * j3y + spin5),
                             spin - spin5, 0.0, 0.0, 0.0))
        i = min(range(len(features)), key=lambda j: features[j][0])
        d, px, py, ox, oy, nx, ny = features[i]
        ux, uy = seg.u  # type: ignore[attr-defined]
        s = ((px - x4) * ux + (py - y4) * uy) / self.shapes.link_length
        jac_o = None if obstacle_jacobian is None else obstacle_jacobian(i)
        prox = Proximity(self.name, d, np.array((px, py)), np.array((ox, oy)), np.array((nx, ny)), s,
                         seg.body_jacobian((px, py)), jac_o)  # type: ignore[attr-defined]
        link_row = np.array(link)
        return prox, Witnesses(np.array([f[0] for f in features]), link_row,
                               link_row if obstacle is None else np.array(rate))

    def compute(self, robot: Robot) -> Proximity:
        return self.evaluate(robot)[0]


class ColumnClearancePair(_Link4Pair):
    """Link 4's box and cylinder against the column's box (machine-machine).

    Ten features: link 4's 4 corners against the column box, the column's 4 corners
    against link 4's box, the handle's cylinder against the column, and penetration
    (separating-axis depth, unused while the boxes are apart).
    """

    witness_count = 10

    def __init__(self, name: str, segment: object, shapes: ClearanceShapes) -> None:
        super().__init__(name, segment, shapes)
        (cx, cy), (hx, hy) = shapes.column_center, shapes.column_half
        self._lo, self._hi = (cx - hx, cy - hy), (cx + hx, cy + hy)
        self._column = [(cx - hx, cy - hy), (cx + hx, cy - hy), (cx + hx, cy + hy), (cx - hx, cy + hy)]
        self._reach = math.hypot(hx, hy) + shapes.link_half_width  # bounding circle + half width

    def evaluate(self, robot: Robot) -> tuple[Proximity, Witnesses]:
        x4, y4, ux, uy, verts = self._frame(robot)
        lo, hi = self._lo, self._hi
        features = []
        for x, y in verts:
            d, nx, ny, cx, cy = _box_point(x, y, lo, hi)
            features.append((d, x, y, cx, cy, nx, ny))
        for cx, cy in self._column:
            x, y = self._link_closest(x4, y4, ux, uy, cx, cy)
            dx, dy = x - cx, y - cy
            d = math.hypot(dx, dy)
            if d > _TINY:
                features.append((d, x, y, cx, cy, dx / d, dy / d))
            else:  # the corner is inside link 4's box: the penetration feature covers it
                features.append((math.inf, x, y, cx, cy, 0.0, 0.0))
        length, rc = self.shapes.link_length, self.shapes.disc_radius
        x5, y5 = x4 + length * ux, y4 + length * uy
        d, nx, ny, cx, cy = _box_point(x5, y5, lo, hi)
        features.append((d - rc, x5 - rc * nx, y5 - rc * ny, cx, cy, nx, ny))
        (ox, oy), hit = self.shapes.column_center, None
        _, sx, sy = _segment_point(x4, y4, x5, y5, ox, oy)
        if math.hypot(sx - ox, sy - oy) <= self._reach:  # else certainly apart
            hit = _penetration(verts, self._column, [(1.0, 0.0), (0.0, 1.0), (ux, uy), (-uy, ux)])
        if hit is None:
            features.append((math.inf, x5, y5, x5, y5, 0.0, 0.0))
        else:
            depth, nx, ny = hit
            x, y = min(verts, key=lambda v: v[0] * nx + v[1] * ny)  # deepest corner of link 4
            features = _overlapping(features)
            features.append((-depth, x, y, x + depth * nx, y + depth * ny, nx, ny))
        return self._pack(features)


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

    def evaluate(self, robot: Robot) -> tuple[Proximity, Witnesses]:
        sh = self.shapes
        x4, y4, ux, uy, verts = self._frame(robot)
        x5, y5 = x4 + sh.link_length * ux, y4 + sh.link_length * uy
        ex, ey, r, a, b = arm_axis(x5, y5, self.shoulder, sh)
        sx, sy, tx, ty = x5 + a * ex, y5 + a * ey, x5 + b * ex, y5 + b * ey  # axis start S, end T
        ra, rc = sh.arm_radius, sh.disc_radius
        # the normal of a degenerate feature: from the capsule's middle towards link 4
        fx = 0.5 * (verts[0][0] + verts[2][0] - sx - tx)
        fy = 0.5 * (verts[0][1] + verts[2][1] - sy - ty)
        f = math.hypot(fx, fy)
        fx, fy = (fx / f, fy / f) if f > _TINY else (-ey, ex)
        features, along = [], []  # along: the witness's distance from the hand on the arm [m]

        def feature(px: float, py: float, xx: float, xy: float, u: float, extra: float) -> None:
            dx, dy = px - xx, py - xy
            dist = math.hypot(dx, dy)
            nx, ny = (dx / dist, dy / dist) if dist > _TINY else (fx, fy)
            features.append((dist - ra - extra, px - extra * nx, py - extra * ny, xx + ra * nx, xy + ra * ny,
                             nx, ny))
            along.append(u)

        for x, y in verts:
            t, xx, xy = _segment_point(sx, sy, tx, ty, x, y)
            feature(x, y, xx, xy, a + t * (b - a), 0.0)
        for xx, xy, u in ((sx, sy, a), (tx, ty, b)):
            x, y = self._link_closest(x4, y4, ux, uy, xx, xy)
            feature(x, y, xx, xy, u, 0.0)
        t, xx, xy = _segment_point(sx, sy, tx, ty, x5, y5)
        feature(x5, y5, xx, xy, a + t * (b - a), rc)
        hit = None
        if not _segments_apart(x4, y4, x5, y5, sx, sy, tx, ty, sh.link_half_width):
            hit = _penetration(verts, [(sx, sy), (tx, ty)], [(ux, uy), (-uy, ux), (-ey, ex)])
        if hit is None:
            features.append((math.inf, x5, y5, x5, y5, 0.0, 0.0))
            along.append(b)
        else:
            depth, nx, ny = hit
            x, y = min(verts, key=lambda v: v[0] * nx + v[1] * ny)  # deepest corner of link 4
            t, xx, xy = _segment_point(sx, sy, tx, ty, x, y)
            features = _overlapping(features)
            features.append((-depth - ra, x, y, x + depth * nx, y + depth * ny, nx, ny))
            along.append(a + t * (b - a))
        # nᵀ dX/dP_EE = mᵀ with m = (1 − k) n + k (e·n) e, k = u / r; m = 0 at the shoulder
        obstacle = []
        for (_, _, _, _, _, nx, ny), u in zip(features, along):
            if u >= r - ARM_MIN_LENGTH:
                obstacle.append((0.0, 0.0))
            else:
                k = u / r
                en = k * (ex * nx + ey * ny)
                obstacle.append(((1.0 - k) * nx + en * ex, (1.0 - k) * ny + en * ey))

        def obstacle_jacobian(i: int) -> np.ndarray:
            """2 x 7 Jacobian of feature i's point on the arm (zero at the shoulder)."""
            if along[i] >= r - ARM_MIN_LENGTH:
                return np.zeros((2, 7))
            k = along[i] / r
            dxdh = np.array(((1.0 - k + k * ex * ex, k * ex * ey), (k * ex * ey, 1.0 - k + k * ey * ey)))
            return dxdh @ self.segment.body_jacobian(self.segment.b)  # type: ignore[attr-defined]

        return self._pack(features, obstacle, obstacle_jacobian)


class CoalClearance:
    """The clearances of the two pairs computed by coal on the URDF's 3-D collision
    shapes, independent of the planar closed form above (which the tests check against
    it, and the benchmarks report it for).

    The forearm capsule is placed at the height of link 4's box, horizontal, from
    ``arm_start`` to ``arm_end`` along the line from the hand to the shoulder.

    Args:
        robot: A :class:`~vishard7_qp.vishard7.Vishard7`.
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

    def distances(self, q: np.ndarray) -> tuple[float, float]:
        """(machine, human): coal's signed distances [m] at posture q."""
        self._pin.updateGeometryPlacements(self.model, self.data, self.geometry, self.geometry_data, q)
        self._pin.updateFramePlacements(self.model, self.data)
        objs, poses = self.geometry.geometryObjects, self.geometry_data.oMg
        column = self._column
        machine = min(self._distance(objs[column].geometry, poses[column], objs[i].geometry, poses[i])
                      for i in self._link4)
        box = poses[self._link4[0]]
        hand = self.data.oMf[self.model.getFrameId("handle")].translation[:2]
        ex, ey, r, a, b = arm_axis(float(hand[0]), float(hand[1]), self._shoulder, self.shapes)
        centre = hand + 0.5 * (a + b) * np.array((ex, ey))
        # coal's capsule lies along its local z: map z to (e, 0)
        axis = np.array((ex, ey, 0.0))
        up = np.array((0.0, 0.0, 1.0))
        rotation = np.column_stack((up, np.cross(axis, up), axis))
        pose = self._coal.Transform3s(rotation, np.array((centre[0], centre[1], box.translation[2])))
        capsule = self._coal.Capsule(self.shapes.arm_radius, b - a)
        human = min(self._distance(capsule, pose, objs[i].geometry, poses[i]) for i in self._link4)
        return machine, human
