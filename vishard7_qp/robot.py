"""A pinocchio robot with one end-effector frame: what every resolver needs.

The resolvers work on any :class:`Robot` (VISHARD7, the Panda, ...). A robot owns its
pinocchio ``data``; :meth:`Robot.update` recomputes the kinematics for a posture once
per tick, and the accessors below read from that cache.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from .errors import InputError, ModelError, UnknownNameError

# the largest magnitude accepted for an entry of q or of a twist: one constant, kept in
# the kernel module because numba freezes globals at compile time
from .kernels import MAX_INPUT, check_cache
from .kernels import shapes as _S

__all__ = ["Robot", "check_vector", "MAX_INPUT"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED




def check_vector(name: str, value: object, size: int, limit: float = MAX_INPUT) -> np.ndarray:
    """Return ``value`` as a float array of shape ``(size,)``, or raise InputError.

    NaN, infinite entries, entries larger than ``limit`` in magnitude and wrong shapes
    are refused with a message naming the argument. Cheap on the hot path: one Python
    sum of squares over the list decides (NaN, inf and overflow all give a
    non-finite or large sum; 0.5 µs for 7 entries).
    """
    arr = value if isinstance(value, np.ndarray) and value.dtype == np.float64 else None
    if arr is None:
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InputError(name, f"cannot be read as a float array ({exc})") from None
    if arr.shape != (size,):
        raise InputError(name, f"expected shape ({size},), got {arr.shape}")
    total = sum([x * x for x in arr.tolist()])
    if not total <= limit * limit:  # False for NaN and inf too
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise InputError(name, f"non-finite entries at indices {bad.tolist()}: {arr[bad].tolist()}")
        big = np.flatnonzero(np.abs(arr) > limit)
        if big.size:
            raise InputError(name, f"entries at indices {big.tolist()} exceed {limit:g} in magnitude: "
                                   f"{arr[big].tolist()} (allowed: finite values with |x| <= {limit:g})")
    return arr


#: pinocchio's one-coordinate joints, as the compiled chain kinematics take them: (kind, axis;
#: None: the joint's own axis).
_JOINTS = {
    "JointModelRX": (_S.JOINT_REVOLUTE, (1.0, 0.0, 0.0)), "JointModelRY": (_S.JOINT_REVOLUTE, (0.0, 1.0, 0.0)),
    "JointModelRZ": (_S.JOINT_REVOLUTE, (0.0, 0.0, 1.0)), "JointModelPX": (_S.JOINT_PRISMATIC, (1.0, 0.0, 0.0)),
    "JointModelPY": (_S.JOINT_PRISMATIC, (0.0, 1.0, 0.0)), "JointModelPZ": (_S.JOINT_PRISMATIC, (0.0, 0.0, 1.0)),
    "JointModelRevoluteUnaligned": (_S.JOINT_REVOLUTE, None),
    "JointModelPrismaticUnaligned": (_S.JOINT_PRISMATIC, None),
}


def placement_row(se3: pin.SE3) -> np.ndarray:
    out = np.empty(12)
    out[:9] = np.asarray(se3.rotation, dtype=float).reshape(9)
    out[9:] = np.asarray(se3.translation, dtype=float)
    return out


def _joint_axis(joint) -> tuple[float, float, float]:
    return tuple(float(a) for a in np.asarray(joint.extract().axis, dtype=float))  # type: ignore[return-value]


def pack_chain(model: pin.Model) -> np.ndarray | None:
    """The model's joints as the compiled kinematics read them (``kernels.shapes``: a row
    per joint, row 0 the universe: parent, kind, velocity index, axis, placement), or
    None when a joint is not a one-coordinate revolute or prismatic one."""
    nj = model.njoints
    chain = np.zeros((nj, _S.PACK_COLS))
    for i in range(1, nj):
        joint = model.joints[i]
        spec = _JOINTS.get(joint.shortname())
        if spec is None or joint.nq != 1 or joint.nv != 1:
            return None
        kind, axis = spec
        chain[i, _S.C_PARENT] = model.parents[i]
        chain[i, _S.C_KIND] = kind
        chain[i, _S.C_IDX] = joint.idx_v
        chain[i, _S.C_AXIS:_S.C_AXIS + 3] = axis if axis is not None else _joint_axis(joint)
        chain[i, _S.C_ROT:_S.C_POS + 3] = placement_row(model.jointPlacements[i])
    return chain


def task_model(model: pin.Model, frame_id: int) -> np.ndarray | None:
    """The chain and the task frame, for :func:`vishard7_qp.kernels.task_jacobian` (the
    compiled tick's own Jacobian), or None where the chain is not one it takes."""
    chain = pack_chain(model)
    if chain is None:
        return None
    frame = model.frames[frame_id]
    row = np.zeros((1, _S.PACK_COLS))
    row[0, _S.C_PARENT] = frame.parentJoint
    row[0, _S.C_ROT:_S.C_POS + 3] = placement_row(frame.placement)
    return np.ascontiguousarray(np.vstack([chain, row]))


class Robot:
    """A fixed-base pinocchio model, an end-effector frame and its joint limits.

    Args:
        model: Pinocchio model with ``nq == nv`` (revolute/prismatic joints).
        frame: Name of the end-effector frame whose twist is commanded.
        geometry_model: Optional collision geometry (pinocchio ``GeometryModel``).
        velocity_limits: Joint speed limits [rad/s or m/s]; default: the model's.

    Raises:
        ModelError: the model has ``nq != nv`` or missing joint limits.
        UnknownNameError: ``frame`` is not a frame of the model.
    """

    def __init__(
        self,
        model: pin.Model,
        frame: str,
        geometry_model: pin.GeometryModel | None = None,
        velocity_limits: Sequence[float] | None = None,
    ) -> None:
        check_cache()  # before any kernel of this process is loaded (not at import)
        if model.nq != model.nv:
            raise ModelError(
                f"model {model.name!r} has nq={model.nq} != nv={model.nv}; only revolute and "
                "prismatic joints are supported (lock or reduce other joints first)"
            )
        if not model.existFrame(frame):
            raise UnknownNameError("frame", frame, [f.name for f in model.frames])
        self.model = model
        self.data = model.createData()
        self.geometry_model = geometry_model
        self.geometry_data = geometry_model.createData() if geometry_model is not None else None
        self.frame_name = frame
        self.frame_id = model.getFrameId(frame)
        self.q_min = np.array(model.lowerPositionLimit, dtype=float)
        self.q_max = np.array(model.upperPositionLimit, dtype=float)
        v = model.velocityLimit if velocity_limits is None else velocity_limits
        self.v_max = check_vector("velocity_limits", v, model.nv).copy()
        if not (np.all(np.isfinite(self.q_min)) and np.all(np.isfinite(self.q_max))
                and np.all(self.q_min < self.q_max)):
            raise ModelError(f"model {model.name!r} needs finite joint limits with lower < upper")
        if not np.all(self.v_max > 0):
            raise ModelError(f"model {model.name!r} needs positive joint speed limits, got {self.v_max}")
        self.joint_names: tuple[str, ...] = tuple(model.names[1:])
        self._q = np.full(model.nq, np.nan)
        #: Incremented by every :meth:`update`; caches compare it to know they are stale.
        self.revision = 0

    @property
    def nq(self) -> int:
        """Number of joint positions."""
        return self.model.nq

    @property
    def nv(self) -> int:
        """Number of joint velocities (= nq)."""
        return self.model.nv

    def fork(self) -> Robot:
        """The same model with kinematic state of its own (pinocchio ``data`` and
        geometry data): what a resolver computes with, so that resolvers on one robot
        can run in different threads."""
        other = copy.copy(self)
        other.data = self.model.createData()
        other.geometry_data = self.geometry_model.createData() if self.geometry_model is not None else None
        other._q = np.full(self.model.nq, np.nan)
        other.revision = 0
        return other

    def frame_index(self, name: str) -> int:
        """Pinocchio index of a frame, or UnknownNameError listing the frames."""
        if not self.model.existFrame(name):
            raise UnknownNameError("frame", name, [f.name for f in self.model.frames])
        return self.model.getFrameId(name)

    def update(self, q: np.ndarray, frames: bool = True) -> None:
        """Forward kinematics, joint Jacobians and frame placements for posture ``q``.

        ``q`` must already be a validated float array (see :func:`check_vector`).
        ``frames=False`` skips the frame placements (and geometry placements): enough
        for :meth:`jacobian`, which pinocchio computes from the joints' placements, not
        for :meth:`position` or :meth:`rotation`.
        """
        pin.computeJointJacobians(self.model, self.data, q)
        self._q = q
        self.revision += 1
        if not frames:
            return
        pin.updateFramePlacements(self.model, self.data)
        gm = self.geometry_model
        if gm is not None:
            gd = self.geometry_data
            if gd is None or len(gd.oMg) != gm.ngeoms or len(gd.distanceResults) != len(gm.collisionPairs):
                # geometries or pairs were added since the data was made (e.g. after a
                # resolver forked this robot): pinocchio would index past its arrays
                self.geometry_data = gd = gm.createData()
            pin.updateGeometryPlacements(self.model, self.data, gm, gd)

    def jacobian_at(self, q: np.ndarray) -> np.ndarray:
        """The end effector's 6 x nv Jacobian (LOCAL_WORLD_ALIGNED) at posture ``q``, in
        one pinocchio call that updates only the joints' placements (what the compiled
        tick needs); :meth:`position` and the other frames are not updated by it."""
        self._q = q
        self.revision += 1
        return pin.computeFrameJacobian(self.model, self.data, q, self.frame_id, _LWA)

    @property
    def q(self) -> np.ndarray:
        """The posture of the last :meth:`update`."""
        return self._q

    def jacobian(self, frame_id: int | None = None) -> np.ndarray:
        """6 x nv Jacobian of a frame (default: the end effector), base-aligned
        (LOCAL_WORLD_ALIGNED): rows are linear [m/s] then angular [rad/s] velocity."""
        fid = self.frame_id if frame_id is None else frame_id
        return pin.getFrameJacobian(self.model, self.data, fid, _LWA)

    def position(self, frame_id: int | None = None) -> np.ndarray:
        """Position [m] of a frame in the base frame (default: the end effector)."""
        fid = self.frame_id if frame_id is None else frame_id
        return self.data.oMf[fid].translation

    def rotation(self, frame_id: int | None = None) -> np.ndarray:
        """Orientation of a frame in the base frame (3 x 3)."""
        fid = self.frame_id if frame_id is None else frame_id
        return self.data.oMf[fid].rotation

    def neutral(self) -> np.ndarray:
        """Middle of the joint ranges."""
        return 0.5 * (self.q_min + self.q_max)

    def integrate(self, q: np.ndarray, qdot: np.ndarray, dt: float) -> np.ndarray:
        """Posture after moving with ``qdot`` for ``dt`` seconds."""
        return pin.integrate(self.model, q, qdot * dt)
