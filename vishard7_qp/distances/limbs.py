"""A person's limbs as moving capsules, and the pairs of robot shapes against them.

A :class:`Body` is a set of :class:`Limb` capsules placed by tracked keypoints (an
operator's shoulders, elbows and wrists, in the base frame): each end of a limb's axis is
a weighted sum of keypoints plus a fixed offset (the torso below the shoulders), and may
be moved inwards along the axis (``trim_a``, ``trim_b``: the part of the hand that holds
the handle, left out). A :class:`LimbPair` is one primitive collision shape of the robot
(sphere, capsule, cylinder or box on one joint) against one limb; the compiled tick
computes its signed distance in closed form (:func:`~vishard7_qp.kernels.shapes.
segment_closest`) and counts the limb's velocity at the witness point, the axis point's
(1 − t) v_A + t v_B. ``Resolver.step(q, twist, obstacles={"operator": (points,
velocities)})`` moves every limb of the body; :meth:`LimbPair.compute` (coal) is the
independent check of the closed form (tests/test_limbs.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..errors import InputError, ModelError
from ..kernels import limbs as KL
from ..kernels import shapes as S
from ..robot import MAX_INPUT, Robot
from .pair import DistancePair, Proximity

__all__ = ["Limb", "Body", "ArmEstimate", "LimbPair", "limb_pairs"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class Limb:
    """One capsule of a body: ``radius`` [m]; its axis from A to B, each a weighted sum
    of the body's keypoints plus an offset [m] (``a`` = ((keypoint index, weight), ...),
    ``a_offset`` (3,)), moved ``trim_a`` / ``trim_b`` [m] inwards along the axis.
    ``held_by``: the robot joint whose link the hand holds (the handle's; 0: none): the
    limb then moves with the robot where it ends at the holding arm's wrist or elbow
    (:class:`Body`'s ``holding``), that part of its velocity J q̇ in the damper's row,
    not the tracker's, which lags a tick behind the robot's own motion."""

    name: str
    radius: float
    a: tuple[tuple[int, float], ...]
    b: tuple[tuple[int, float], ...]
    a_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    b_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    trim_a: float = 0.0
    trim_b: float = 0.0
    held_by: int = 0


_NO_HEAD = np.full(3, np.nan)
_NO_HEAD.setflags(write=False)


@dataclass
class ArmEstimate:
    """The keypoints of the arm that holds the handle, estimated where no tracker is:
    from the shoulder (given) and the hand (the handle, from q), the wrist
    ``hand_length`` [m] from the hand towards the shoulder, the elbow where the upper arm
    (``upper`` [m]) and the forearm (``fore`` [m]) meet at swivel angle ``swivel`` [rad]
    about the shoulder-wrist axis (0: the point of the elbow's circle farthest along
    ``down``, by default down and out to −y, away from a body standing at +y of the
    arm: a reference no arm that holds a handle in front points along, where straight
    down would spin the elbow when the arm hangs; :func:`~vishard7_qp.kernels.limbs.
    elbow_position`). With ``head`` (the head's centre relative to the shoulder [m],
    base frame) the swivel is measured instead from the palm-to-head posture (Kim,
    Miller, Al-Refai, Brand and Rosen, IEEE EMBS 2011: the arm's plane through the head,
    the elbow away from it; :func:`~vishard7_qp.kernels.limbs.palm_to_head`), so swivel
    0 is that criterion's elbow. The hand moves
    as the handle is commanded to, the twist's linear part; the keypoints' velocities
    are the estimate's derivative along the shoulder's and the hand's velocities."""

    upper: float = 0.30
    fore: float = 0.27
    hand_length: float = 0.08
    swivel: float = 0.0
    shoulder: np.ndarray = field(default_factory=lambda: np.array((0.70, 0.0, 0.80)))
    shoulder_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    down: np.ndarray = field(default_factory=lambda: np.array((0.0, -1.0, -1.0)) / math.sqrt(2.0))
    head: np.ndarray | None = None

    @property
    def head_reference(self) -> np.ndarray:
        """``head`` as the kernels take it: NaN (3,) for none (the fixed reference ``down``)."""
        return _NO_HEAD if self.head is None else self.head

    def keypoints(self, hand: np.ndarray, hand_velocity: np.ndarray,
                  points: np.ndarray | None = None, vels: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(points, velocities) (3, 3): shoulder, elbow, wrist [m, m/s] for the hand at
        ``hand`` moving at ``hand_velocity``."""
        points = np.empty((3, 3)) if points is None else points
        vels = np.empty((3, 3)) if vels is None else vels
        KL.estimate_arm(self.shoulder, self.shoulder_velocity, hand, hand_velocity, self.upper, self.fore,
                        self.hand_length, self.swivel, self.down, self.head_reference, points, vels)
        return points, vels


class Body:
    """Limbs placed by ``keypoints`` tracked points (names in order); ``name``: the key
    of ``Resolver.step``'s ``obstacles`` that moves it. With ``estimate`` (an
    :class:`ArmEstimate`, three keypoints: shoulder, elbow, wrist) the resolver places
    it itself on every step, from the shoulder given as ``obstacles={"shoulder": ((x,
    y, z), (vx, vy, vz))}`` and the handle.

    ``holding``: the keypoint indices (shoulder, elbow, wrist) of the arm whose hand holds
    the handle: its wrist moves with the handle, its elbow with it at the same swivel
    (:func:`~vishard7_qp.kernels.limbs.elbow_coupling`), for every limb ``held_by`` the
    hand's joint. Default: the wrist is end B of the held limbs, the elbow is not
    coupled.

    Raises:
        InputError: a limb names a keypoint that is not there, has a radius < 0 or a
            negative trim; ``holding`` is not three distinct keypoint indices.
    """

    def __init__(self, keypoints: Sequence[str], limbs: Sequence[Limb], name: str = "operator",
                 estimate: ArmEstimate | None = None, initial: np.ndarray | None = None,
                 holding: tuple[int, int, int] | None = None) -> None:
        self.name = name
        self.estimate = estimate
        if estimate is not None and len(keypoints) != 3:
            raise InputError("keypoints", f"an estimated arm has 3 (shoulder, elbow, wrist), got {len(keypoints)}")
        self.keypoints = tuple(keypoints)
        self.limbs = tuple(limbs)
        k = len(self.keypoints)
        if not 1 <= k <= KL.N_KEYPOINTS:
            raise InputError("keypoints", f"got {k}; allowed: 1 to {KL.N_KEYPOINTS} keypoints")
        self.spec = np.zeros((len(self.limbs), KL.LIMB_COLS))
        for i, limb in enumerate(self.limbs):
            if not (limb.radius >= 0.0 and limb.trim_a >= 0.0 and limb.trim_b >= 0.0):
                raise InputError(f"limb {limb.name!r}", f"radius {limb.radius!r}, trims {limb.trim_a!r}, "
                                 f"{limb.trim_b!r}; allowed: numbers >= 0 [m]")
            self.spec[i, KL.LS_RADIUS] = limb.radius
            for col, end in ((KL.LS_WA, limb.a), (KL.LS_WB, limb.b)):
                for index, weight in end:
                    if not 0 <= index < k:
                        raise InputError(f"limb {limb.name!r}", f"keypoint {index} of {k}; allowed: 0 to {k - 1}")
                    self.spec[i, col + index] += weight
            self.spec[i, KL.LS_OFFA:KL.LS_OFFA + 3] = limb.a_offset
            self.spec[i, KL.LS_OFFB:KL.LS_OFFB + 3] = limb.b_offset
            self.spec[i, KL.LS_TRIMA], self.spec[i, KL.LS_TRIMB] = limb.trim_a, limb.trim_b
            self.spec[i, KL.LS_HELD] = limb.held_by
        self.holding = self._holding(holding)
        self.spec[:, KL.LS_SHOULDER:KL.LS_WRIST + 1] = self.holding
        #: The capsules as packed obstacle rows (A, radius, v_A, B, v_B): placed by
        #: :meth:`place`; a resolver's packed rows are filled the same way.
        self.capsules = np.zeros((len(self.limbs), S.PACK_COLS))
        self._rows = np.arange(len(self.limbs), dtype=np.int64)
        self._work = np.zeros((KL.WORK_ROWS, 3))
        #: The keypoints last placed [m] and their velocities [m/s]; ``initial`` (default
        #: all at the origin) until a step gives some.
        self.points, self.velocities = np.zeros((k, 3)), np.zeros((k, 3))
        if initial is not None:
            self.points[:] = self.check(initial, np.zeros((k, 3)), "initial")[0]
        self.place(self.points.copy(), self.velocities.copy())

    def _holding(self, holding: tuple[int, int, int] | None) -> tuple[int, int, int]:
        """(shoulder, elbow, wrist) keypoint indices of the holding arm, -1 for none."""
        k = len(self.keypoints)
        if holding is None:
            ends = {int(np.flatnonzero(self.spec[i, KL.LS_WB:KL.LS_WB + k])[0]) for i, limb in enumerate(self.limbs)
                    if limb.held_by > 0 and np.count_nonzero(self.spec[i, KL.LS_WB:KL.LS_WB + k]) == 1}
            return (-1, -1, ends.pop()) if len(ends) == 1 else (-1, -1, -1)
        try:
            out = tuple(int(v) for v in holding)
        except (TypeError, ValueError):
            out = ()
        if len(out) != 3 or len(set(out)) != 3 or not all(0 <= v < k for v in out):
            raise InputError("holding", f"got {holding!r}; allowed: three distinct keypoint indices "
                             f"(shoulder, elbow, wrist) from 0 to {k - 1}")
        return out  # type: ignore[return-value]

    def grips(self, i: int) -> bool:
        """True when limb i moves with the robot and ends at the holding wrist (the
        forearm whose hand holds the handle)."""
        wrist = self.holding[2]
        limb = self.limbs[i]
        return limb.held_by > 0 and wrist >= 0 and any(index == wrist for index, _ in limb.b)

    @property
    def shape(self) -> tuple[int, int]:
        """The shape of the keypoint arrays, (keypoints, 3)."""
        return (len(self.keypoints), 3)

    def check(self, points: object, velocities: object, name: str = "operator") -> tuple[np.ndarray, np.ndarray]:
        """``points`` [m] and ``velocities`` [m/s] as float (k, 3) arrays, or InputError
        naming the wrong shape or the first non-finite entry."""
        out = []
        for what, value in (("points", points), ("velocities", velocities)):
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                raise InputError(f"obstacles[{name!r}] {what}", "expected numbers") from None
            if arr.shape != self.shape:
                rows = ", ".join(self.keypoints)
                raise InputError(f"obstacles[{name!r}] {what}",
                                 f"has shape {arr.shape}; allowed: {self.shape} (rows {rows}) [m or m/s]")
            bad = np.argwhere(~(np.abs(arr) <= MAX_INPUT))
            if bad.size:
                i, r = (int(v) for v in bad[0])
                raise InputError(f"obstacles[{name!r}] {what}[{i}, {r}] ({self.keypoints[i]})",
                                 f"is {arr[i, r]!r}; allowed: finite, within ±{MAX_INPUT:g}")
            out.append(np.ascontiguousarray(arr))
        return out[0], out[1]

    def place(self, points: np.ndarray, velocities: np.ndarray, hand: np.ndarray | None = None) -> np.ndarray:
        """The capsules (:attr:`capsules`) for checked keypoints; returns them.
        ``hand`` (6,): the handle's position [m] (NaN: unknown) and its velocity over the
        last tick [m/s], what a held end moves with (:func:`~vishard7_qp.kernels.limbs.place_limbs`;
        default unknown and still)."""
        self.points[:] = points
        self.velocities[:] = velocities
        KL.place_limbs(points, velocities, self.spec, self.capsules, self._rows, self._work,
                       KL.NO_HAND if hand is None else hand)
        return self.capsules

    def segment(self, i: int) -> tuple[np.ndarray, np.ndarray, float]:
        """(A, B, radius) of limb i as last placed [m]."""
        row = self.capsules[i]
        return row[S.O_POS:S.O_POS + 3].copy(), row[S.O_END:S.O_END + 3].copy(), float(row[S.O_RADIUS])


_SHAPES = {"Sphere", "Capsule", "Cylinder", "Box"}


class LimbPair(DistancePair):
    """A robot's primitive collision shape against one limb of a :class:`Body`.

    Args:
        name: Pair name, e.g. ``"link4_box/upper_arm"``.
        shape: The robot's collision object (a ``pin.GeometryObject`` of a sphere,
            capsule, cylinder or box on a joint of the robot's model).
        body: The body whose limb it watches; ``limb``: the limb's index.
    """

    def __init__(self, name: str, shape: pin.GeometryObject, body: Body, limb: int) -> None:
        if type(shape.geometry).__name__ not in _SHAPES:
            raise ModelError(f"pair {name!r}: shape {shape.name!r} is a {type(shape.geometry).__name__}; "
                             f"allowed: {', '.join(sorted(_SHAPES))}")
        if not 0 <= limb < len(body.limbs):
            raise InputError("limb", f"got {limb}; the body has {len(body.limbs)} limbs")
        self.name = name
        self.shape = shape
        self.body = body
        self.limb = int(limb)
        self.joint = int(shape.parentJoint)

    def compute(self, robot: Robot) -> Proximity:
        """The closest approach by coal (the robot updated to its posture), the limb as
        last placed by its body: the independent check of the compiled closed form."""
        import coal

        a, b, radius = self.body.segment(self.limb)
        oMg = robot.data.oMi[self.joint] * self.shape.placement
        axis = b - a
        length = float(np.linalg.norm(axis))
        rot = _rotation_to(axis / length if length > 1e-12 else np.array((0.0, 0.0, 1.0)))
        capsule = coal.Capsule(radius, length) if length > 1e-12 else coal.Sphere(radius)
        request, result = coal.DistanceRequest(), coal.DistanceResult()
        request.enable_signed_distance = True
        coal.distance(self.shape.geometry, coal.Transform3s(oMg.rotation, oMg.translation), capsule,
                      coal.Transform3s(rot, 0.5 * (a + b)), request, result)
        p_link, p_obs = np.array(result.getNearestPoint1()), np.array(result.getNearestPoint2())
        d = float(result.min_distance)
        diff = p_link - p_obs
        norm = math.sqrt(float(diff @ diff))
        normal = (diff / norm if d >= 0.0 else -diff / norm) if norm > 1e-12 else -np.array(result.normal)
        jac = pin.getJointJacobian(robot.model, robot.data, self.joint, _LWA)
        r = p_link - robot.data.oMi[self.joint].translation
        skew = np.array(((0.0, -r[2], r[1]), (r[2], 0.0, -r[0]), (-r[1], r[0], 0.0)))
        return Proximity(self.name, d, p_link, p_obs, normal, math.nan, jac[:3] - skew @ jac[3:], None)


def _rotation_to(z: np.ndarray) -> np.ndarray:
    """A rotation whose third column is the unit vector z."""
    helper = np.array((1.0, 0.0, 0.0)) if abs(z[0]) < 0.9 else np.array((0.0, 1.0, 0.0))
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack((x, np.cross(z, x), z))


def limb_pairs(shapes: Sequence[pin.GeometryObject], body: Body) -> list[LimbPair]:
    """Every shape against every limb, named ``"<shape>/<limb>"``, shape by shape."""
    return [LimbPair(f"{s.name}/{limb.name}", s, body, i) for s in shapes for i, limb in enumerate(body.limbs)]
