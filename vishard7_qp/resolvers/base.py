"""What every resolver shares: input checks, one kinematics update, the criteria,
and the typed result of a tick."""

from __future__ import annotations

import math
import threading
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import FrozenInstanceError
from typing import NoReturn

import numpy as np
import pinocchio as pin

from .. import kernels as K
from ..config import TASKS, Config
from ..distances.features import FeatureSet, Snapshot
from ..distances.pair import DistancePair, Proximity
from ..errors import ConcurrentUseError, ConfigError, InputError
from ..kernels import limbs as KL
from ..kernels import shapes as S
from ..robot import MAX_INPUT, Robot, check_vector, task_model
from .criteria import Preference, PreferredVelocity
from .status import Status

__all__ = ["StepResult", "Resolver", "MAX_WEIGHT_RATIO"]

#: Largest ratio between two entries of W: beyond it the metric is numerically singular.
MAX_WEIGHT_RATIO = 1e12


# Slots of StepResult._lazy (a list: one object to make and set on every tick, the
# cheapest way to build a result in CPython): the five public fields, the record (a copy of
# the tick's arrays), the resolver's (feature set, layout), the extras, and the preference
# and the feature snapshot, made when first read.
_QDOT, _STATUS, _DETAIL, _RESIDUAL, _CHANGE, _REC, _CTX, _EXTRA, _PREF, _SNAP = range(10)


class StepResult:
    """The output of one resolver tick (frozen).

    Attributes:
        qdot: Joint velocities q̇ (nv,) [rad/s or m/s], always finite.
        status: How the tick was settled (:class:`~vishard7_qp.resolvers.status.Status`).
        detail: The same in words: the solve, the active row, the levels that gave way
            ("solved (nullspace, active: damper:human)", "relaxed (scaled task; gave way:
            hand)", ...).
        task_residual: |J q̇ − ω|∞ [m/s or rad/s].
        qdot_change: max |q̇ − q̇ of the previous step| [rad/s or m/s], the per-tick
            change; None on a resolver's first step, or after :meth:`Resolver.reset`.
        damped, relaxed, fallback: the status as flags: DLS near a rank loss; the task
            relaxed (scaled or soft, the fallback too); the fallback q̇.
        damping: The damping factor λ used (0 when not damped).
        gave_way: The levels of the priority order that gave way, in order (``()`` when
            none did).
        solve_time_s: Wall time of the QP's part of the tick [s]: the compiled tick for
            the structural solve, the backend calls for the others; None for gradient
            projection.
        constraint_violation: Largest violation of the QP's built damper rows and bounds
            by q̇ (≤ 0: all hold); None for gradient projection, which has none.
        preference: q̇₀ and its parts (C weights, criteria terms).
        proximities: the distance pairs' closest approaches at this posture.

    Every attribute is a read-only property over one internal list, which the resolver
    fills in one assignment per tick (setting six slotted fields cost more than the rest
    of the result). ``preference`` and ``proximities`` are made when first read, from the
    copy of the tick's arrays that the result keeps: a control loop that reads only
    ``qdot`` does not pay for them. Two results are equal when their q̇ and every
    attribute above are, but for ``solve_time_s`` (a wall time).
    """

    #: internal: the fields, the record and what the properties are made from (_QDOT .. _SNAP)
    __slots__ = ("_lazy",)
    _lazy: list

    def __setattr__(self, name: str, value: object) -> None:
        raise FrozenInstanceError(f"cannot assign to field {name!r}: a StepResult is frozen")

    def __delattr__(self, name: str) -> None:
        raise FrozenInstanceError(f"cannot delete field {name!r}: a StepResult is frozen")

    @property
    def qdot(self) -> np.ndarray:
        return self._lazy[_QDOT]

    @property
    def status(self) -> Status:
        return self._lazy[_STATUS]

    @property
    def detail(self) -> str:
        return self._lazy[_DETAIL]

    @property
    def task_residual(self) -> float:
        return self._lazy[_RESIDUAL]

    @property
    def qdot_change(self) -> float | None:
        return self._lazy[_CHANGE]

    @property
    def damped(self) -> bool:
        return self.status is Status.DAMPED

    @property
    def relaxed(self) -> bool:
        return self.status is Status.RELAXED or self.status is Status.FALLBACK

    @property
    def fallback(self) -> bool:
        return self.status is Status.FALLBACK

    @property
    def damping(self) -> float:
        return self._lazy[_EXTRA][0]

    @property
    def solve_time_s(self) -> float | None:
        return self._lazy[_EXTRA][1]

    @property
    def constraint_violation(self) -> float | None:
        return self._lazy[_EXTRA][2]

    @property
    def gave_way(self) -> tuple[str, ...]:
        return self._lazy[_EXTRA][3]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, StepResult):
            return NotImplemented
        return (self.status is other.status and self.detail == other.detail
                and np.array_equal(self.qdot, other.qdot) and self.task_residual == other.task_residual
                and self.qdot_change == other.qdot_change and self.damping == other.damping
                and self.constraint_violation == other.constraint_violation and self.gave_way == other.gave_way)

    __hash__ = None  # type: ignore[assignment]

    @property
    def preference(self) -> Preference:
        """q̇₀ and its parts (:class:`~vishard7_qp.resolvers.criteria.Preference`)."""
        lazy = self._lazy
        if lazy[_PREF] is None:  # type: ignore[index]
            lazy[_PREF] = _preference(lazy)  # type: ignore[index]
        return lazy[_PREF]  # type: ignore[index]

    @property
    def proximities(self) -> tuple[Proximity, ...]:
        """Each pair's closest approach, in pair order."""
        return _features(self._lazy).proximities

    @property
    def task_scale(self) -> tuple[float, float]:
        """(s_v, s_w) ∈ [0, 1]²: the shares of the commanded linear and angular velocity
        that the handle was given, J q̇ = (s_v v, s_w w) (1, 1: exact; NaN: the soft task,
        which may turn the motion, recovered a clearance; see docs/formulation.md §6)."""
        info = self._info_row()
        return float(info[K.I_ALPHA_LIN]), float(info[K.I_ALPHA_ANG])

    @property
    def task_weight(self) -> float:
        """ρ of the tick's scaled task (docs/formulation.md §6): the weight of the
        shortfall ½ρ((1 − s_v)²|v|² + (1 − s_w)²|w|²) against ½|q̇ − q̇₀|²_W —
        ``qp.shortfall_weight``, or less on a damped tick where the discrete-time bound
        asks for it (smaller near a singular posture); +inf where the tick had none
        (gradient projection, a general backend)."""
        return float(self._info_row()[K.I_RHO])

    @property
    def standstill_allowed(self) -> bool:
        """True when q̇ = 0 met every damper row and limit bound of the tick (the ticks
        on which the handle must never move where it was not pushed)."""
        return bool(self._info_row()[K.I_STILL] != 0.0)

    @property
    def hard_feasible(self) -> bool | None:
        """Whether the tick's hard QP (the task exact, with its rows and bounds) was
        feasible by the structural solve; None where it was not tried (gradient
        projection, a general backend, ``qp.exact_when_feasible`` false on a damped
        tick)."""
        x = float(self._info_row()[K.I_HARD])
        return None if math.isnan(x) else x != 0.0

    def _info_row(self) -> np.ndarray:
        record, lay = self._lazy[_REC], self._lazy[_CTX][1]  # type: ignore[index]
        return record[lay[K.L_INFO]:lay[K.L_GH]]

    @property
    def qdot0(self) -> np.ndarray:
        """The preferred joint velocity q̇₀ (nv,)."""
        return self.preference.qdot0

    @property
    def distances(self) -> tuple[float, ...]:
        """Distance [m] of each pair, in pair order."""
        return _features(self._lazy).distances

    def __repr__(self) -> str:
        return (f"StepResult(qdot={self.qdot!r}, status={self.status!r}, detail={self.detail!r}, "
                f"task_residual={self.task_residual:.3g})")


def _features(lazy: list) -> Snapshot:
    """The features of a step result's record (made once)."""
    if lazy[_SNAP] is None:
        fs = lazy[_CTX][0]
        lazy[_SNAP] = fs.snapshot(lazy[_REC][:fs.size])
    return lazy[_SNAP]


def _preference(lazy: list) -> Preference:
    record, lay = lazy[_REC], lazy[_CTX][1]
    V = record[lay[K.L_V]:lay[K.L_CCA]].reshape(K.NV_ROWS, -1)
    c_ca, info = record[lay[K.L_CCA]:lay[K.L_INFO]], record[lay[K.L_INFO]:lay[K.L_GH]]
    return Preference(V[K.V_QDOT0], V[K.V_SING], V[K.V_COLL], tuple(c_ca.tolist()), float(info[K.I_CSA]))


_new_result = object.__new__
_set_lazy = StepResult.__dict__["_lazy"].__set__
_frame_jacobian = pin.computeFrameJacobian
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_run_tick, _run_tick_strict = K.run_tick, K.run_tick_strict
_put_limbs_strict = KL.put_limbs_strict
_put_shoulder_strict = K.put_shoulder_strict
_put_point_strict = K.put_point_strict
_HAS_LAST = int(K.I_HAS_LAST)


class _Unchecked(Exception):
    """The compiled tick did not take the caller's q or twist as given (a type it was
    not compiled for, a wrong length, a refused entry): :meth:`Resolver.step` checks
    and copies them and runs the tick again."""


def _plain_arrays(pos: object, vel: object, shape: tuple[int, ...]) -> bool:
    """True when ``pos`` and ``vel`` are C-contiguous float64 arrays of ``shape``: what
    the compiled obstacle kernels take as they are."""
    return (type(pos) is np.ndarray and type(vel) is np.ndarray and pos.dtype == np.float64
            and vel.dtype == np.float64 and pos.shape == shape and vel.shape == shape
            and pos.flags.c_contiguous and vel.flags.c_contiguous)


class Resolver(ABC):
    """Maps a commanded end-effector twist to joint velocities, one tick at a time.

    A resolver computes with kinematic state of its own (:meth:`Robot.fork`), so two
    resolvers on one robot may run in two threads; ``robot`` itself is not touched.

    Args:
        robot: The robot.
        preferred: The criteria that make q̇₀.
        pairs: Distance pairs watched (and, for the QP, damped); a resolver's own
            (do not share pair objects between resolvers that run concurrently).
        joint_weights: Diagonal of W (nv,), positive; None for the identity. Only the
            ratios matter: W is scaled to a geometric mean of 1 (``weights``), which
            leaves every optimum unchanged and makes the damping threshold and the
            relaxation weight independent of the scale of W.
        dt: Control period [s].
    """

    kind: str = ""

    def __init__(self, robot: Robot, preferred: PreferredVelocity,
                 pairs: Sequence[DistancePair] = (),
                 joint_weights: Sequence[float] | None = None, dt: float = 0.001, *, task: str = "pose") -> None:
        nv = robot.nv
        if task not in TASKS:
            raise ConfigError("resolver.task", f"unknown task {task!r}", ", ".join(repr(t) for t in TASKS))
        if TASKS[task] >= nv:
            raise ConfigError("resolver.task", f"{task!r} has {TASKS[task]} rows, the robot {nv} joints",
                              "a task with fewer rows than the robot has joints (a redundant arm)")
        #: "pose" (a twist of 6: linear [m/s], angular [rad/s]) or "position" (3: linear).
        self.task = task
        #: Rows of the commanded twist (6 or 3).
        self.task_size = TASKS[task]
        if preferred.nv != nv:
            raise ConfigError("criteria", f"built for {preferred.nv} joints, robot has {nv}")
        if joint_weights is None or len(joint_weights) == 0:
            weights = np.ones(nv)
        else:
            if len(joint_weights) != nv:
                raise ConfigError("resolver.joint_weights",
                                  f"has {len(joint_weights)} entries, the robot has {nv} joints",
                                  f"a list of {nv} positive numbers")
            weights = check_vector("resolver.joint_weights", joint_weights, nv, math.inf).copy()
            if not np.all(weights > 0):
                raise ConfigError("resolver.joint_weights", f"got {weights.tolist()}", "positive numbers")
            if weights.max() > MAX_WEIGHT_RATIO * weights.min():
                raise ConfigError("resolver.joint_weights",
                                  f"ratio largest/smallest = {weights.max() / weights.min():.3g}",
                                  f"positive weights within a ratio of {MAX_WEIGHT_RATIO:g}")
            weights = weights / math.exp(float(np.mean(np.log(weights))))
            if weights.max() - weights.min() <= 1e-12:  # c·I: exactly the identity
                weights = np.ones(nv)
        if not dt > 0.0:
            raise ConfigError("simulation.dt", f"got {dt!r}", "a positive period [s]")
        self.robot = robot
        self._kin = robot.fork()
        self.preferred = preferred
        self._pairs = tuple(pairs)
        self.weights = weights
        self.dt = float(dt)
        #: The configuration the resolver was made from (None when built by hand).
        self.config: Config | None = None
        #: The task Jacobian of the tick (6, nv), and its commanded rows (a view)
        self._jac6 = np.zeros((6, nv))
        self._jac = self._jac6[:self.task_size]
        #: The chain and task frame the compiled tick computes the Jacobian from
        #: (:func:`~vishard7_qp.robot.task_model`); empty: pinocchio's, given to the tick.
        chain = task_model(robot.model, robot.frame_id)
        self._jmodel = chain if chain is not None else np.zeros((0, K.PACK_COLS))
        self._no_jmodel = np.zeros((0, K.PACK_COLS))
        #: False inside :meth:`step_into`: the tick makes no StepResult (nor its record)
        self._keep_record = True
        self._no_record = np.empty(0)
        #: name -> (position, velocity) of each moving obstacle given to :meth:`step`
        self._obstacle_state: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._busy = threading.Lock()
        self._allocate()
        #: Seconds the first (compiling or cache-loading) call of the kernels took in
        #: this process (0.0 when they were already warm).
        self.warm_up_s = _warm_kernels()

    @property
    def pairs(self) -> tuple[DistancePair, ...]:
        """The watched distance pairs (assigning new ones remakes the tick's arrays)."""
        return self._pairs

    @pairs.setter
    def pairs(self, value: Sequence[DistancePair]) -> None:
        self._pairs = tuple(value)
        self._allocate()
        self._allocate_rows()
        self.reset()

    def _extra_rows(self) -> int:
        """Damper rows beyond one per feature (the QP's wrist damper); none here."""
        return 0

    def _allocate(self) -> None:
        """The tick's arrays in the kernels' layout (:func:`vishard7_qp.kernels.layout`),
        made once per set of pairs in one workspace; its first part (features, V, C_CA,
        info) is the record that a step result keeps a copy of."""
        nv = self.robot.nv
        old = getattr(self, "_ws", None)
        old_V, old_prm = (None, None) if old is None else (self._V.copy(), self._prm.copy())
        counts = [int(p.witness_count) for p in self._pairs]
        self._lay = K.layout(counts, nv, sum(counts) + self._extra_rows(), self.task_size)
        self._ws = np.zeros(int(self._lay[K.L_END]))
        lay = self._lay
        self._record_size = int(lay[K.L_GH])
        self._features = FeatureSet(self._pairs, nv, self._ws[:int(lay[K.L_V])], robot=self._kin)
        #: What the compiled tick computes the Jacobian from (empty: it is given)
        self._tick_jmodel = self._jmodel if self._features.compiled else self._no_jmodel
        prim = self._features.primitive
        if prim is not None:  # one chain: the tick places it once, for the Jacobian and the features
            chain = S.unpack(prim.packed)[0]
            jm = self._tick_jmodel
            prim.packed[0, S.H_TASK_CHAIN] = float(jm.shape[0] > 0 and np.array_equal(jm[:-1], chain))
        v = K.views(self._ws, lay)
        self._V, self._c_ca, self._info, self._GH, self._Lf, self._prm = v.V, v.c_ca, v.info, v.GH, v.Lf, v.prm
        #: The tick's q and twist, in the workspace: the compiled tick copies the caller's there
        self._q, self._twist = v.q, v.twist
        self._qdot_at = int(lay[K.L_V]) + K.V_QDOT * nv  # where q̇ sits in the record
        self._qdot_end = self._qdot_at + nv
        self._nv = nv
        self._kinds, self._params = self._features.kinds, self._features.params
        #: The arrays above as the compiled tick takes them: one table of addresses
        #: (kernels.tick_table; it keeps them alive; rebuilt with them, here only)
        self._tick_table = K.tick_table(self._jac6, self._tick_jmodel, self._kinds, self._params, self._ws, self._lay)
        self._result_context = (self._features, self._lay)  # StepResult._lazy[_CTX]
        self._obstacle_slots = self._obstacle_registry()
        #: lengths of (position, velocity) each name accepts
        self._obstacle_sizes = {name: ((2, 3) if slots[0][0] == "shoulder" else (3,))
                                for name, slots in self._obstacle_slots.items() if slots[0][0] != "body"}
        self._coal_moves: dict[int, np.ndarray] = {}
        #: per obstacle name, what :meth:`_apply_obstacle` writes: (the pairs whose
        #: shoulder columns, the coal pairs, the distinct obstacle geometries)
        self._obstacle_targets = {
            name: (tuple(j for how, j, _ in slots if how == "shoulder"),
                   tuple(j for how, j, _ in slots if how == "coal"),
                   tuple(dict.fromkeys(g for how, _, g in slots if how == "coal")))
            for name, slots in self._obstacle_slots.items()}
        #: Per tracked body watched by compiled pairs: the table of the arrays
        #: kernels.limbs.put_limbs places its limbs with (kernels.limbs.limbs_table).
        self._body_fast: dict[str, np.ndarray] = {}
        #: The handle's position at the last tick [m] (NaN: unknown) and its velocity
        #: over it [m/s] (kernels.limbs.last_hand): what a held limb's end moves with.
        self._hand_state = np.zeros(6)
        self._tick_hands = K.tick_hands(self._tick_table)
        #: Bodies placed on every step from the shoulder and the handle (ArmEstimate), each
        #: with the first row of its block in the params (the compiled tick places it:
        #: kernels.limbs.place_estimates), or None (placed in Python, from its estimate).
        self._estimated: list[tuple] = []
        first = self._params.shape[0] - prim.packed.shape[0] if prim is not None else 0
        for name, body in self._bodies.items():
            found = prim.limbs_of(body) if prim is not None else None
            if body.estimate is not None:
                row = prim.estimate_rows.get(id(body)) if found is not None and self._jmodel.shape[0] > 0 else None
                self._estimated.append((body, None if row is None else first + row))
            elif found is not None:
                kept = self._obstacle_state.setdefault(name, (body.points.copy(), body.velocities.copy()))
                self._body_fast[name] = KL.limbs_table(found[0], prim.packed, found[1], np.zeros((KL.WORK_ROWS, 3)),
                                                       *kept, self._jac6, self._V[K.V_LASTQD], self._info,
                                                       self._hand_state, self._tick_hands).table
        self._hand, self._keys = np.zeros(3), (np.zeros((3, 3)), np.zeros((3, 3)))
        shoulder = [s for s in self._obstacle_slots.get("shoulder", []) if s[0] == "shoulder"]
        self._shoulder_rows = np.array([j for _, j, _ in shoulder], dtype=np.int64)
        self._estimate_rows = np.array([row for _, row in self._estimated if row is not None], dtype=np.int64)
        #: The shoulder's compiled fast path writes the planar arm pairs' rows and the
        #: estimated arms' blocks; an arm placed in Python takes it on the checked path
        self._shoulder_fast = (bool(shoulder) or bool(self._estimated)) and all(
            row is not None for _, row in self._estimated)
        self._bind_shoulder()
        for name, state in getattr(self, "_obstacle_state", {}).items():
            if name in self._obstacle_slots and self._obstacle_slots[name][0][0] == "estimate":
                self._shoulder_to_estimates(*state)
            elif name in self._bodies:
                self._place_body(name, self._bodies[name], state)
            elif name in self._obstacle_slots:
                self._apply_obstacle(name, *state)
        #: Per world sphere whose pairs are all compiled, once a state is kept: the table
        #: of its compiled fast path (kernels.put_point)
        self._point_fast: dict[str, np.ndarray] = {}
        for name in getattr(self, "_obstacle_state", {}):
            self._bind_point(name)
        if old_V is not None:
            self._V[:] = old_V
            self._prm[:] = old_prm
        else:
            self.preferred.fill_params(self._prm)
            self._V[K.V_W] = self.weights
            self._V[K.V_WINV] = 1.0 / self.weights
            robot = self.robot
            self._V[K.V_LOW], self._V[K.V_HIGH], self._V[K.V_VMAX] = robot.q_min, robot.q_max, robot.v_max
        #: A step gives the caller's q and twist to the compiled tick as they are (it
        #: checks and copies them; obstacles are set first): where it computes the
        #: Jacobian and the features and places every estimated arm
        self._hot = self._features.compiled and self._tick_jmodel.shape[0] > 0 and all(
            row is not None for _, row in self._estimated)

    def _allocate_rows(self) -> None:
        """Remake what depends on the number of rows (the QP's); nothing here."""

    def _obstacle_registry(self) -> dict[str, list[tuple[str, int, int]]]:
        """Which obstacles :meth:`step`'s ``obstacles`` may move: name -> [(how, pair
        index, slot)]. VISHARD7's arm pairs (compiled) answer to ``"shoulder"`` (slot:
        the first column of the shoulder's velocity in the pair's kernel parameters);
        a coal pair to its obstacle geometry's name (slot: the geometry's index)."""
        slots: dict[str, list[tuple[str, int, int]]] = {}
        fs = self._features
        self._bodies = {}
        for j, pair in enumerate(self._pairs):
            body = getattr(pair, "body", None)
            if body is not None:  # a person's limbs (distances.limbs): one entry moves them all
                if self._bodies.setdefault(body.name, body) is not body:
                    raise InputError("pairs", f"two bodies are named {body.name!r}; give each its own name")
                slots.setdefault(body.name, []).append(("body", j, -1))
                if body.estimate is not None:  # placed from the shoulder and the handle
                    slots.setdefault("shoulder", []).append(("estimate", j, -1))
            if fs.compiled and int(fs.kinds[j]) in (K.PAIR_ARM, K.PAIR_ARM_POINT):
                slots.setdefault("shoulder", []).append(("shoulder", j, -1))  # columns K.PP_SHOULDER_*
            geometry = getattr(pair, "obstacle_geometry", None)
            if geometry is not None:
                slots.setdefault(geometry, []).append(("coal", j, int(pair.obstacle_id)))
        return slots

    def obstacle_shape(self, name: str) -> tuple[int, ...]:
        """The shape of the position that ``obstacles[name]`` takes: (k, 3) for a body's
        keypoints, (3,) for a point, (2,) or (3,) for VISHARD7's planar shoulder (the
        largest allowed)."""
        if name in self._bodies and self._bodies[name].estimate is None:
            return self._bodies[name].shape
        if name not in self._obstacle_slots:
            known = ", ".join(repr(n) for n in self._obstacle_slots) or "none for these pairs"
            raise InputError(f"obstacle {name!r}", f"unknown; known: {known}")
        return (max(self._obstacle_sizes.get(name, (3,))),)

    @property
    def obstacle_names(self) -> tuple[str, ...]:
        """Names that :meth:`step`'s ``obstacles`` accepts for these pairs."""
        return tuple(self._obstacle_slots)

    @property
    def obstacles(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """The obstacle states last given to :meth:`step` (copies): name -> (position
        [m], velocity [m/s])."""
        return {k: (p.copy(), v.copy()) for k, (p, v) in self._obstacle_state.items()}

    def _set_obstacles(self, obstacles: Mapping[str, object]) -> None:
        """Check and keep the states of moving obstacles (see :meth:`step`). Float64
        arrays of the right length take a fast path (one compiled finiteness check, no
        allocation); anything else is converted and checked entry by entry."""
        if type(obstacles) is not dict and not isinstance(obstacles, Mapping):
            raise InputError("obstacles", f"expected a mapping name -> (position, velocity), got "
                                          f"{type(obstacles).__name__}")
        for name, value in obstacles.items():
            fast = self._body_fast.get(name)
            if fast is not None and type(value) is tuple and len(value) == 2:
                pos, vel = value  # the hot path of a tracked body: one compiled call checks, places, keeps
                try:
                    if _put_limbs_strict(pos, vel, fast, MAX_INPUT, _HAS_LAST):
                        continue
                except TypeError:  # not float64 C arrays (a list, read-only, strided, ints): checked below
                    pass
            point = self._point_fast.get(name)
            if point is not None and type(value) is tuple and len(value) == 2:
                pos, vel = value  # the hot path of a moving sphere: one compiled call checks and writes
                try:
                    if _put_point_strict(pos, vel, point, MAX_INPUT):
                        continue
                except TypeError:  # not float64 C vectors: checked below
                    pass
            slots = self._obstacle_slots.get(name)
            if name == "shoulder" and self._shoulder_fast and type(value) is tuple and len(value) == 2:
                pos, vel = value  # the hot path: one compiled call checks shapes and entries, writes
                table = self._shoulder_table
                try:
                    if table is not None and _put_shoulder_strict(pos, vel, table, MAX_INPUT):
                        continue
                except TypeError:  # not float64 C vectors (a list, read-only, strided, ints): checked below
                    pass
            if slots is None:
                known = ", ".join(repr(n) for n in self._obstacle_slots) or "none for these pairs"
                raise InputError(f"obstacles[{name!r}]", f"unknown obstacle; known: {known}")
            body = self._bodies.get(name)
            if body is not None:
                if body.estimate is not None:
                    raise InputError(f"obstacles[{name!r}]", "this operator's arm is estimated from the "
                                     "shoulder: give obstacles={'shoulder': ((x, y, z), (vx, vy, vz))}")
                self._place_body(name, body, value)
                continue
            if slots[0][0] == "estimate":
                pos, vel = self._checked_obstacle(name, value)
                if pos.shape[0] != 3:
                    raise InputError(f"obstacles[{name!r}] position", "has 2 entries; the estimated arm "
                                     "needs the shoulder in 3-D, (x, y, z) [m]")
                self._shoulder_to_estimates(pos, vel)
                self._keep_state(name, pos, vel)
                continue
            pos = vel = None
            if type(value) is tuple and len(value) == 2:
                pos, vel = value
                if not (type(pos) is np.ndarray and type(vel) is np.ndarray and pos.dtype == np.float64
                        and vel.dtype == np.float64 and pos.ndim == 1 and pos.shape == vel.shape
                        and pos.shape[0] in self._obstacle_sizes[name] and pos.flags.c_contiguous
                        and vel.flags.c_contiguous and K.inputs_ok(pos, vel, MAX_INPUT)):
                    pos = None
            if pos is None:
                pos, vel = self._checked_obstacle(name, value)
            self._apply_obstacle(name, pos, vel)
            self._keep_state(name, pos, vel)

    def _keep_state(self, name: str, pos: np.ndarray, vel: np.ndarray) -> None:
        """Keep an obstacle's checked state (copies; into the kept arrays where they
        have its shape); a new shoulder state gets the shoulder's fast path a new table."""
        state = self._obstacle_state.get(name)
        if state is not None and state[0].shape == pos.shape:
            state[0][:] = pos
            state[1][:] = vel
            return
        self._obstacle_state[name] = (pos.copy(), vel.copy())
        if name == "shoulder":
            self._bind_shoulder()
        self._bind_point(name)

    def _bind_point(self, name: str) -> None:
        """The table of a world sphere's fast path (kernels.put_point): its rows of the
        compiled primitives and its kept state; none where a pair of it is not compiled,
        the name also moves a shoulder, or no state is kept yet."""
        fs, kept = self._features, self._obstacle_state.get(name)
        shoulder, _pairs, geometries = self._obstacle_targets.get(name, ((), (), ()))
        if kept is None or shoulder or not geometries or not fs.compiled or fs.primitive is None \
                or kept[0].shape != (3,):
            self._point_fast.pop(name, None)
            return
        rows = np.array([fs.primitive.obstacle_rows[g] for g in geometries], dtype=np.int64)
        self._point_fast[name] = K.point_table(fs.primitive.packed, rows, *kept).table

    def _bind_shoulder(self) -> None:
        """The table of the shoulder's fast path (kernels.put_shoulder): this
        resolver's pair parameters, the rows the shoulder goes to and its kept state;
        None until a shoulder is kept, or where the fast path does not write everything."""
        kept = self._obstacle_state.get("shoulder")
        self._shoulder_table = None if kept is None or not self._shoulder_fast else K.shoulder_table(
            self._params, self._shoulder_rows, self._estimate_rows, *kept).table

    def _place_body(self, name: str, body, value: object) -> None:
        """Check a body's keypoints (points, velocities), (k, 3) each, place its limbs
        and keep them."""
        kept = self._obstacle_state.get(name)
        if type(value) is tuple and len(value) == 2:
            pos, vel = value
            if not (_plain_arrays(pos, vel, body.shape) and KL.limbs_ok(pos, vel, MAX_INPUT)):
                pos, vel = body.check(pos, vel, name)
        else:
            try:
                pos, vel = value  # type: ignore[misc]
            except (TypeError, ValueError):
                raise InputError(f"obstacles[{name!r}]", "expected (points, velocities), "
                                 f"arrays of shape {body.shape} [m, m/s]") from None
            pos, vel = body.check(pos, vel, name)
        prim = self._features.primitive
        hand = self._last_hand()
        if prim is None or not prim.place(body, pos, vel, hand):
            body.place(pos, vel, hand)
        if kept is None:
            self._obstacle_state[name] = (pos.copy(), vel.copy())
        else:
            kept[0][:] = pos
            kept[1][:] = vel

    def _last_hand(self) -> np.ndarray:
        """The handle's position at the last tick [m] (NaN before one, or where the tick
        does not place it) and its velocity over it [m/s] (0 before one): what a held
        limb's end moves with (:func:`~vishard7_qp.kernels.limbs.place_limbs`)."""
        KL.last_hand(self._jac6, self._V[K.V_LASTQD], self._info[K.I_HAS_LAST], self._tick_hands, self._hand_state)
        return self._hand_state

    def _checked_obstacle(self, name: str, value: object) -> tuple[np.ndarray, np.ndarray]:
        """(position, velocity) of ``value`` as float arrays, or InputError naming it."""
        try:
            position, velocity = value  # type: ignore[misc]
        except (TypeError, ValueError):
            raise InputError(f"obstacles[{name!r}]", "expected (position, velocity)") from None
        sizes = self._obstacle_sizes[name]
        size = int(np.size(position))
        if size not in sizes:
            raise InputError(f"obstacles[{name!r}] position",
                             f"has {size} entries; allowed: {' or '.join(map(str, sizes))} [m]")
        pos = check_vector(f"obstacles[{name!r}] position", position, size)
        vel = check_vector(f"obstacles[{name!r}] velocity", velocity, size)
        return pos.copy(), vel.copy()

    def _apply_obstacle(self, name: str, pos: np.ndarray, vel: np.ndarray) -> None:
        """Write a checked obstacle state where the pairs read it: VISHARD7's arm pairs'
        shoulder columns; for a coal obstacle, once however many pairs watch it (the
        Panda's sphere: 33), its placement, its row of the compiled primitives and, where
        the pairs are computed in Python, its velocity for each of them."""
        shoulder, pairs, geometries = self._obstacle_targets[name]
        for j in shoulder:  # the kernel's pair parameters: P_op (x, y) and its velocity
            self._params[j, K.PP_SHOULDER_X:K.PP_SHOULDER_Y + 1] = pos[:2]
            self._params[j, K.PP_SHOULDER_VX:K.PP_SHOULDER_VY + 1] = vel[:2]
        if not geometries:
            return
        fs = self._features
        pos, vel = pos.copy(), vel.copy()  # (one copy each, shared: they are only read)
        for slot in geometries:
            self._coal_moves[slot] = pos
            if fs.primitive is not None:
                fs.primitive.move(slot, pos, vel)
        if not fs.compiled:  # (the compiled pairs read the primitives' rows)
            for j in pairs:
                fs.obstacle_velocity[j] = vel

    @property
    def pair_names(self) -> tuple[str, ...]:
        """Names of the watched distance pairs, in order."""
        return tuple(p.name for p in self.pairs)

    def reset(self) -> None:
        """Forget the previous step (the next ``qdot_change`` is NaN): call it when a new
        motion starts."""
        self._info[K.I_HAS_LAST] = 0.0

    def step(self, q: np.ndarray, twist: np.ndarray,
             obstacles: Mapping[str, tuple[Sequence[float], Sequence[float]]] | None = None) -> StepResult:
        """One tick: joint velocities for posture ``q`` (nq,) and the commanded
        end-effector twist ``twist`` (6,) = (linear [m/s], angular [rad/s]) in the base
        frame (LOCAL_WORLD_ALIGNED).

        ``obstacles`` moves obstacles: name -> (position [m], velocity [m/s]) in the base
        frame. For VISHARD7 ``"shoulder"`` is the operator's shoulder P_op, (x, y) or
        (x, y, z) (z is not used: the model is planar); for a coal pair, the name of its
        world-attached obstacle geometry, (x, y, z). The resolver keeps the last state
        given (its own copy: the robot is not touched) until another call gives a new
        one; the dampers count the obstacle's velocity at each witness point,
        ḋ = nᵀ(J_p q̇ − v_o). ``obstacle_names`` lists the names these pairs accept.
        Obstacle states that pass their checks are kept even when q or the twist is
        then refused.

        Raises:
            InputError: ``q``, ``twist`` or an obstacle state has the wrong shape or
                non-finite entries, or an obstacle name is unknown.
            ConcurrentUseError: another thread is inside ``step`` of this resolver.
        """
        if not self._busy.acquire(False):  # (the thread guard, inline: once per tick)
            self._refuse_thread()
        try:
            return self._step(q, twist, obstacles)
        finally:
            self._busy.release()

    def _enter(self) -> None:
        """Take the thread guard of a step, or raise ConcurrentUseError."""
        if not self._busy.acquire(False):
            self._refuse_thread()

    @staticmethod
    def _refuse_thread() -> NoReturn:
        raise ConcurrentUseError("this resolver is already running a step in another thread; "
                                 "use one resolver per thread (they may share the robot)")

    def step_into(self, q: np.ndarray, twist: np.ndarray, qdot: np.ndarray,
                  obstacles: Mapping[str, tuple[Sequence[float], Sequence[float]]] | None = None) -> Status:
        """:meth:`step` for loops that read q̇ alone: the same tick (the same q̇, bit for
        bit, the same checks and thread guard), its q̇ written into ``qdot`` (a writable
        float64 array of shape (nv,)), its :class:`Status` returned, and no
        :class:`StepResult` made (nor the copy of the tick's arrays it keeps).

        Raises:
            InputError: as :meth:`step`, and when ``qdot`` is not such an array.
        """
        if not (type(qdot) is np.ndarray and qdot.shape == self._q.shape and qdot.dtype == np.float64
                and qdot.flags.writeable):
            raise InputError("qdot", f"expected a writable float64 array of shape {self._q.shape}, got "
                                     f"{type(qdot).__name__} {getattr(qdot, 'shape', '')} "
                                     f"{getattr(qdot, 'dtype', '')}".rstrip())
        self._enter()
        self._keep_record = False
        try:
            status = self._step(q, twist, obstacles)
            qdot[:] = self._V[K.V_QDOT]
            return status  # type: ignore[return-value]
        finally:
            self._keep_record = True
            self._busy.release()

    def _step(self, q: np.ndarray, twist: np.ndarray, obstacles: Mapping | None) -> StepResult:
        if self._hot:
            if obstacles is not None:  # checked and kept first (they stay if q is refused)
                self._set_obstacles(obstacles)
                obstacles = None
            try:  # the caller's arrays as they are: the compiled tick checks and copies them
                return self._resolve(q, twist, self._jac)
            except _Unchecked:  # (nothing was written): checked and copied, the tick again
                pass
        kin = self._kin
        # into the kernels' own buffers: a caller's read-only or strided array would make
        # numba compile another version in the middle of the loop
        if type(q) is np.ndarray and q.shape == self._q.shape and q.dtype == np.float64:
            self._q[:] = q
        else:
            self._q[:] = check_vector("q", q, kin.nq)
        m = self.task_size
        if type(twist) is np.ndarray and twist.shape == (m,) and twist.dtype == np.float64:
            self._twist[:] = twist
        else:
            self._twist[:] = check_vector("twist", twist, m)
        q, twist = self._q, self._twist
        if obstacles is not None:
            self._set_obstacles(obstacles)
        if self._estimated:
            self._check(q, twist)  # (refused by name before an arm is placed from them)
            self._place_estimates(q, twist)
        fs = self._features
        if fs.compiled:  # the compiled tick checks q and twist, computes the Jacobian
            if self._tick_jmodel.shape[0] == 0:  # (a chain it cannot take: pinocchio's)
                self._jac6[:] = _frame_jacobian(kin.model, kin.data, q, kin.frame_id, _LWA)
        else:
            self._check(q, twist)
            kin.update(q)
            if self._coal_moves:  # this resolver's obstacle placements (the robot's stay)
                oMg = kin.geometry_data.oMg
                for gid, pos in self._coal_moves.items():
                    oMg[gid].translation = pos
            self._jac6[:] = kin.jacobian()
            fs.evaluate(q, kin)
        return self._resolve(q, twist, self._jac)

    def _shoulder_to_estimates(self, pos: np.ndarray, vel: np.ndarray) -> None:
        """A checked 3-D shoulder [m] and its velocity [m/s] to every estimated arm: the
        blocks the compiled tick places from, the ArmEstimate of an arm placed in Python."""
        for body, row in self._estimated:
            if row is None:
                body.estimate.shoulder[:] = pos
                body.estimate.shoulder_velocity[:] = vel
            else:
                self._params[row, KL.E_SHOULDER:KL.E_SHOULDER + 3] = pos
                self._params[row, KL.E_VSHOULDER:KL.E_VSHOULDER + 3] = vel

    def _place_estimates(self, q: np.ndarray, twist: np.ndarray) -> None:
        """Place the estimated arms that the compiled tick does not (those of coal pairs
        or of a chain it has no model of) from the shoulder and the handle at q (moving
        at the twist's linear part: the hand goes where the handle is commanded).
        (``_step`` checks q and the twist first: a refused one places nothing.)"""
        points, vels = self._keys
        for body, row in self._estimated:
            if row is not None:  # (the compiled tick's: kernels.limbs.place_estimates)
                continue
            if self._jmodel.shape[0] > 0:
                K.frame_position(q, self._jmodel, self._hand)
            else:
                self._kin.update(q)
                self._hand[:] = self._kin.position()
            body.estimate.keypoints(self._hand, twist[:3], points, vels)
            hand = self._last_hand()
            hand[:3] = self._hand  # (the estimate's handle: at this tick's q)
            body.place(points, vels, hand)

    def _check(self, q: np.ndarray, twist: np.ndarray) -> None:
        """Raise InputError unless every entry of q and twist is finite and within
        ±MAX_INPUT (the compiled tick's :func:`~vishard7_qp.kernels.inputs_ok`)."""
        if not K.inputs_ok(q, twist, MAX_INPUT):
            check_vector("q", q, q.shape[0])  # raises, naming the entries
            check_vector("twist", twist, twist.shape[0])
            raise InputError("q, twist", f"an entry is non-finite or beyond ±{MAX_INPUT:g}")

    def _tick(self, q: np.ndarray, twist: np.ndarray, record: np.ndarray) -> tuple[float, ...]:
        """:func:`~vishard7_qp.kernels.run_tick` on this resolver's arrays: by the
        dispatcher that compiles nothing (:data:`~vishard7_qp.kernels.run_tick_strict`),
        so that a caller's array of another type raises :class:`_Unchecked` rather than
        compiling a tick; the resolver's own arrays always pass (by the compiling one
        should a type differ)."""
        try:
            return _run_tick_strict(q, twist, self._tick_table.table, record)
        except TypeError:
            if q is not self._q or twist is not self._twist:
                raise _Unchecked from None
            return _run_tick(q, twist, self._tick_table.table, record)

    def _refuse_input(self, q: np.ndarray, twist: np.ndarray) -> NoReturn:
        """The compiled tick refused q or twist (CODE_BAD_INPUT): raise in every case,
        naming the entries where :meth:`_check` can (:class:`_Unchecked` when they were the
        caller's arrays, not yet checked)."""
        if q is not self._q or twist is not self._twist:
            raise _Unchecked
        self._check(q, twist)
        raise InputError("q, twist", f"refused by the compiled tick: an entry is non-finite or beyond ±{MAX_INPUT:g}")

    def _result(self, qdot: np.ndarray | None, task_residual: float, status: Status, detail: str,
                damping: float = 0.0, solve_time_s: float | None = None, constraint_violation: float | None = None,
                change: float | None = None, gave_way: tuple[str, ...] = (),
                record: np.ndarray | None = None) -> StepResult:
        """The step result of this tick. ``qdot`` None: the kernel's (already kept for
        the next tick, ``change`` its change when known, ``record`` the kernel's copy of
        the record when it made one); else it is put in the record and kept. The result
        holds a copy of the record (its q̇ a view of it)."""
        if qdot is not None:
            self._V[K.V_QDOT] = qdot
            K.remember(self._q, self._V, self._info)
            change = record = None
        if not self._keep_record:  # step_into: q̇ is in V[V_QDOT]; the status is all it returns
            return status  # type: ignore[return-value]
        if change is None:
            change = self._info.item(K.I_CHANGE)
        if record is None:
            record = self._ws[:self._record_size].copy()
        out = _new_result(StepResult)
        _set_lazy(out, [record[self._qdot_at:self._qdot_end], status, detail, task_residual,  # _QDOT .. _CHANGE
                        None if change != change else change,  # NaN (no previous step): None
                        record, self._result_context, (damping, solve_time_s, constraint_violation, gave_way),
                        None, None])  # _REC, _CTX, _EXTRA, _PREF, _SNAP
        return out

    @abstractmethod
    def _resolve(self, q: np.ndarray, twist: np.ndarray, jac: np.ndarray) -> StepResult:
        """Resolve one tick from the updated kinematics and features."""


_WARM: list[float] = []


def _warm_kernels() -> float:
    """Compile or load the kernels once per process; the time it took [s] (0 after)."""
    if _WARM:
        return 0.0
    _WARM.append(K.warm_up())
    return _WARM[0]
