"""Closed-form distances of primitive collision shapes, all pairs of a tick in one call.

For a robot whose collision geometry is made of primitives — spheres, capsules,
cylinders (flat caps) and boxes, as VISHARD7's links and Robotics Toolbox's and
example-robot-data's capsule models of the Panda — against sphere obstacles, every
coal pair (:class:`~vishard7_qp.distances.coal.CoalDistancePair`) has a closed form: the
distance from the obstacle's centre to the shape, less its radius; and so has every
pair against a person's limb (:class:`~vishard7_qp.distances.limbs.LimbPair`): the
distance from the capsule's axis to the shape, less its radius. :func:`primitive_set`
takes the pairs apart once into one packed array (the joint chain of the pinocchio
model, each shape's placement and size, each obstacle); the compiled tick then
computes, in the same call as the solve (:func:`~vishard7_qp.kernels.shapes.
primitive_features`), the forward kinematics of the chain, every pair's signed distance,
witness points and normal, the damper's row nᵀJ_p and the obstacle's own rate −nᵀv_o.
Checked against coal (distances, witness points, rows) and pinocchio (placements,
Jacobians) in ``tests/test_primitives.py``.

Conventions (as :class:`~vishard7_qp.distances.coal.CoalDistancePair`): d < 0 is the depth
of penetration; the normal n points from the obstacle to the link; ḋ = nᵀ(J_p q̇ − v_o)
with J_p the Jacobian of the link's material point at its witness point. Inside a
shape the depth is exact (the way out through the nearest face); coal's EPA can pick
another face there (measured on the Panda's cylinders: up to 3.5 cm deeper).

The chain's joints must each have one coordinate (nq = nv = 1): revolute about x, y, z
or a fixed axis, prismatic along x, y, z or a fixed axis (what serial arms use);
:func:`primitive_set` returns None for anything else (meshes, another obstacle shape, a
free-flyer or spherical joint), and those pairs are computed by coal one by one.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import InputError
from ..kernels import shapes as S
from ..kernels import limbs as KL
from ..kernels.limbs import place_limbs
from ..robot import pack_chain, placement_row

__all__ = ["PrimitiveSet", "primitive_set"]

class PrimitiveSet:
    """The packed array of :func:`~vishard7_qp.kernels.shapes.primitive_features`
    for coal pairs of primitive shapes (made by :func:`primitive_set`).

    Attributes:
        packed: (rows, PACK_COLS): header, joints, pairs' shapes, obstacles.
        obstacle_rows: obstacle geometry index -> its row in ``packed``.
    """

    def __init__(self, packed: np.ndarray, obstacle_rows: dict[int, int], nv: int,
                 bodies: Sequence[tuple[object, np.ndarray, np.ndarray]] = ()) -> None:
        self.packed = packed
        self.obstacle_rows = obstacle_rows
        self.nv = nv
        #: Per body (:class:`~vishard7_qp.distances.limbs.Body`) whose limbs the pairs
        #: watch: (body, its limbs' spec rows, their packed obstacle rows).
        self.bodies: list[tuple[object, np.ndarray, np.ndarray]] = list(bodies)
        #: id of each estimated body (``body.estimate`` set) -> the first row of its
        #: block in ``packed``, which the compiled tick places it from
        #: (:func:`~vishard7_qp.kernels.limbs.place_estimates`).
        self.estimate_rows: dict[int, int] = {}
        r = int(packed[0, S.H_EST])
        for body, spec, _ in self.bodies:
            if getattr(body, "estimate", None) is not None:
                self.estimate_rows[id(body)] = r
                r += KL.estimate_block_rows(spec.shape[0])
        self._work = np.zeros((KL.WORK_ROWS, 3))

    def place(self, body: object, points: np.ndarray, velocities: np.ndarray,
              hand: np.ndarray | None = None) -> bool:
        """Place the watched limbs of ``body`` from checked keypoints [m] and velocities
        [m/s] (shape (k, 3)); ``hand`` (6,): the handle's position [m] (NaN: unknown) and
        its velocity over the last tick [m/s] (:func:`~vishard7_qp.kernels.limbs.place_limbs`;
        default unknown and still). False when no pair
        of this set watches that body."""
        found = self.limbs_of(body)
        if found is None:
            return False
        place_limbs(points, velocities, found[0], self.packed, found[1], self._work,
                    KL.NO_HAND if hand is None else hand)
        return True

    def limbs_of(self, body: object) -> tuple[np.ndarray, np.ndarray] | None:
        """(spec rows, packed obstacle rows) of the limbs of ``body`` that this set's
        pairs watch, or None when they watch none of it."""
        for owner, spec, rows in self.bodies:
            if owner is body:
                return spec, rows
        return None

    def broad_phase(self, gain: float, safety: float, d_max: float) -> None:
        """Skip the Jacobian of pairs whose damper row cannot bind: the damper's gain
        ξ/(d_inf − d_s) [1/s], d_s [m] and C_CA's d_max [m] (gain 0: off, the default).
        A pair is skipped on a tick where gain (d − d_s) − |v_o| ≥ its shape's largest
        speed within the speed limits and d ≥ d_max (:func:`~vishard7_qp.kernels.shapes.
        primitive_features`); q̇ is the same as without (tests/test_primitives.py)."""
        if not (gain >= 0.0 and safety >= 0.0 and d_max >= 0.0):
            raise InputError("broad_phase", f"got gain {gain!r}, safety {safety!r}, d_max {d_max!r}; "
                                            "allowed: numbers >= 0 (gain 0: off)")
        self.packed[0, S.H_GAIN], self.packed[0, S.H_SAFETY], self.packed[0, S.H_DMAX] = gain, safety, d_max

    def move(self, geometry_id: int, position: np.ndarray, velocity: np.ndarray) -> None:
        """Set an obstacle's centre [m] and velocity [m/s] (world frame)."""
        row = self.packed[self.obstacle_rows[geometry_id]]
        row[S.O_POS:S.O_POS + 3] = row[S.O_END:S.O_END + 3] = position
        row[S.O_VEL:S.O_VEL + 3] = row[S.O_VEND:S.O_VEND + 3] = velocity

    def jacobian(self, j: int, q: np.ndarray, x: np.ndarray) -> np.ndarray:
        """3 x nv Jacobian of pair j's link point at world position x [m], posture q."""
        chain, shapes, _ = S.unpack(self.packed)
        nj = chain.shape[0]
        R, p = np.zeros((nj, 3, 3)), np.zeros((nj, 3))
        S.chain_placements(np.ascontiguousarray(q, dtype=float), chain, R, p)
        out = np.zeros((3, self.nv))
        S.point_jacobian(chain, R, p, int(shapes[j, S.S_JOINT]), np.ascontiguousarray(x, dtype=float), out)
        return out


def _shape(geometry) -> tuple[int, tuple[float, float, float]] | None:
    name = type(geometry).__name__
    if name == "Sphere":
        return S.SHAPE_SPHERE, (float(geometry.radius), 0.0, 0.0)
    if name == "Capsule":
        return S.SHAPE_CAPSULE, (float(geometry.radius), float(geometry.halfLength), 0.0)
    if name == "Cylinder":
        return S.SHAPE_CYLINDER, (float(geometry.radius), float(geometry.halfLength), 0.0)
    if name == "Box":
        h = np.asarray(geometry.halfSide, dtype=float)
        return S.SHAPE_BOX, (float(h[0]), float(h[1]), float(h[2]))
    return None


def _extent(kind: int, dim: tuple[float, float, float]) -> float:
    """The largest distance [m] of a point of the shape from its centre."""
    if kind == S.SHAPE_SPHERE:
        return dim[0]
    if kind == S.SHAPE_CAPSULE:
        return dim[0] + dim[1]
    if kind == S.SHAPE_CYLINDER:
        return float(np.hypot(dim[0], dim[1]))
    return float(np.linalg.norm(dim))


def _speed_bound(chain: np.ndarray, v_max: np.ndarray, joint: int, centre: float) -> float:
    """The largest speed [m/s] of a point within ``centre`` [m] of joint ``joint``'s origin
    when every joint moves within its speed limit: Σ_k v_max,k · |x − o_k| over the
    revolute joints from it to the root, each |x − o_k| bounded by the link offsets between
    them (their distances are constant in a chain of revolute joints), plus v_max,k of
    each prismatic joint; inf when a revolute joint lies below a prismatic one (the
    prismatic stroke is not bounded here). ``chain``: the packed joint rows
    (:mod:`~vishard7_qp.kernels.shapes`)."""
    speed, reach, i = 0.0, centre, joint
    prismatic = False
    while i > 0:
        if int(chain[i, S.C_KIND]) != S.JOINT_REVOLUTE:
            prismatic = True
            speed += float(v_max[int(chain[i, S.C_IDX])])
        elif prismatic:
            return float("inf")
        else:
            speed += float(v_max[int(chain[i, S.C_IDX])]) * reach
        reach += float(np.linalg.norm(chain[i, S.C_POS:S.C_POS + 3]))
        i = int(chain[i, S.C_PARENT])
    return speed


def primitive_set(robot, pairs: Sequence, row0: int = 0, pair0: int = 0) -> PrimitiveSet | None:
    """The :class:`PrimitiveSet` of ``pairs`` on ``robot``, or None when one of them is
    neither a coal pair of a primitive link shape against a sphere obstacle attached to
    the world nor a :class:`~vishard7_qp.distances.limbs.LimbPair`, or the robot's chain
    has a joint of another kind. ``row0``, ``pair0``: the first feature row and pair
    index the pairs take in the tick's arrays (after VISHARD7's closed-form pairs)."""
    from .limbs import LimbPair

    model, gm = robot.model, getattr(robot, "geometry_model", None)
    if not pairs:
        return None
    for pr in pairs:
        if not isinstance(pr, LimbPair) and (gm is None or not hasattr(pr, "pair_index")
                                             or not hasattr(pr, "obstacle_id")):
            return None
    nj = model.njoints
    v_max = np.asarray(getattr(robot, "v_max", model.velocityLimit), dtype=float)
    chain = pack_chain(model)
    if chain is None:
        return None
    shapes = np.zeros((len(pairs), S.PACK_COLS))
    obstacle_index: dict[object, int] = {}
    obstacles: list[np.ndarray] = []
    limb_rows: dict[int, tuple[object, dict[int, int]]] = {}
    placements: dict[tuple, int] = {}
    for j, pr in enumerate(pairs):
        if isinstance(pr, LimbPair):
            link, key = pr.shape, ("limb", id(pr.body), pr.limb)
        else:
            cp = gm.collisionPairs[pr.pair_index]
            link, obst = gm.geometryObjects[cp.first], gm.geometryObjects[cp.second]
            if cp.second != pr.obstacle_id:
                link, obst = obst, link
            if type(obst.geometry).__name__ != "Sphere" or obst.parentJoint != 0:
                return None
            key = int(pr.obstacle_id)
        shape = _shape(link.geometry)
        if shape is None or not 0 < link.parentJoint < nj:
            return None
        shapes[j, S.S_JOINT] = link.parentJoint
        shapes[j, S.S_KIND] = shape[0]
        shapes[j, S.S_DIM:S.S_DIM + 3] = shape[1]
        shapes[j, S.S_ROT:S.S_POS + 3] = placement_row(link.placement)
        shapes[j, S.S_EXTENT] = _extent(shape[0], shape[1])
        shapes[j, S.S_SPEED] = _speed_bound(
            chain, v_max, link.parentJoint,
            float(np.linalg.norm(link.placement.translation)) + _extent(shape[0], shape[1]))
        # 1 + the first pair on this joint and placement (the pairs that share it share its world one)
        shapes[j, S.S_PLACE] = placements.setdefault((link.parentJoint, tuple(shapes[j, S.S_ROT:S.S_POS + 3])), j + 1)
        if key not in obstacle_index:
            obstacle_index[key] = len(obstacles)
            row = np.zeros(S.PACK_COLS)
            if isinstance(pr, LimbPair):
                row[:] = pr.body.capsules[pr.limb]
                limb_rows.setdefault(id(pr.body), (pr.body, {}))[1][pr.limb] = len(obstacles)
            else:
                row[S.O_POS:S.O_POS + 3] = np.asarray(obst.placement.translation, dtype=float)
                row[S.O_END:S.O_END + 3] = row[S.O_POS:S.O_POS + 3]
                row[S.O_RADIUS] = float(obst.geometry.radius)
            obstacles.append(row)
        shapes[j, S.S_OBST] = obstacle_index[key]
    first = 1 + nj + len(pairs)
    watched = []  # (body, its watched limbs' spec rows, their obstacle rows in packed)
    for body, by_limb in limb_rows.values():
        limbs = sorted(by_limb)
        watched.append((body, np.ascontiguousarray(body.spec[limbs]),  # type: ignore[attr-defined]
                        np.array([first + by_limb[i] for i in limbs], dtype=np.int64)))
    blocks = [KL.estimate_block(body.estimate, spec, rows)  # type: ignore[attr-defined]
              for body, spec, rows in watched if getattr(body, "estimate", None) is not None]
    header = np.zeros((1, S.PACK_COLS))
    header[0, :3] = nj, len(pairs), len(obstacles)
    header[0, S.H_ROW0], header[0, S.H_PAIR0] = row0, pair0
    header[0, S.H_EST], header[0, S.H_NEST] = first + len(obstacles), len(blocks)
    packed = np.ascontiguousarray(np.vstack([header, chain, shapes, np.array(obstacles), *blocks]))
    rows = {k: first + r for k, r in obstacle_index.items() if not isinstance(k, tuple)}
    return PrimitiveSet(packed, rows, model.nv, watched)
