"""What every resolver shares: input checks, one kinematics update, the criteria,
and the typed result of a tick."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from ..config import Config
from ..criteria import Preference, PreferredVelocity
from ..errors import ConfigError
from ..proximity import DistancePair, Proximity, Witnesses
from ..robot import Robot, check_vector

__all__ = ["StepResult", "Resolver", "MAX_WEIGHT_RATIO"]

#: Largest ratio between two entries of W: beyond it the metric is numerically singular.
MAX_WEIGHT_RATIO = 1e12


class StepResult(NamedTuple):
    """The output of one resolver tick.

    Attributes:
        qdot: Joint velocities q̇ (nv,) [rad/s or m/s], always finite.
        preference: The preferred velocity q̇₀ and its parts (C weights, criteria terms).
        proximities: The distance pairs' closest approaches at this posture.
        task_residual: |J q̇ − ω|∞ [m/s or rad/s].
        damped: True when the pseudoinverse was damped near a rank loss (DLS).
        damping: The damping factor λ used (0 when not damped).
        relaxed: True when the QP's task equality had to be relaxed (soft task).
        fallback: True when the QP failed and a safe fallback q̇ was returned.
        status: Short status text ("ok", "damped", solver status, ...).
        solve_time_s: Wall time of the QP backend calls [s] (NaN for gradient projection).
        constraint_violation: Largest violation of the QP's built damper rows and
            bounds by q̇ (≤ 0: all hold; NaN for gradient projection, which has none).
        qdot_change: max |q̇ − q̇ of the previous step| [rad/s or m/s], the per-tick
            change (NaN on a resolver's first step, or after :meth:`Resolver.reset`).
    """

    qdot: np.ndarray
    preference: Preference
    proximities: tuple[Proximity, ...]
    task_residual: float
    damped: bool = False
    damping: float = 0.0
    relaxed: bool = False
    fallback: bool = False
    status: str = "ok"
    solve_time_s: float = math.nan
    constraint_violation: float = math.nan
    qdot_change: float = math.nan

    @property
    def qdot0(self) -> np.ndarray:
        """The preferred joint velocity q̇₀ (nv,)."""
        return self.preference.qdot0

    @property
    def distances(self) -> tuple[float, ...]:
        """Distance [m] of each pair, in pair order."""
        return tuple(p.distance for p in self.proximities)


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
                 joint_weights: Sequence[float] | None = None, dt: float = 0.001) -> None:
        nv = robot.nv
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
        self._last_qdot: np.ndarray | None = None
        self.preferred = preferred
        self.pairs = tuple(pairs)
        self.weights = weights
        self.dt = float(dt)
        #: The configuration the resolver was made from (None when built by hand).
        self.config: Config | None = None

    @property
    def pair_names(self) -> tuple[str, ...]:
        """Names of the watched distance pairs, in order."""
        return tuple(p.name for p in self.pairs)

    def reset(self) -> None:
        """Forget the previous step (the next ``qdot_change`` is NaN): call it when a new
        motion starts."""
        self._last_qdot = None

    def step(self, q: np.ndarray, twist: np.ndarray) -> StepResult:
        """One tick: joint velocities for posture ``q`` (nq,) and the commanded
        end-effector twist ``twist`` (6,) = (linear [m/s], angular [rad/s]) in the base
        frame (LOCAL_WORLD_ALIGNED).

        Raises:
            InputError: ``q`` or ``twist`` has the wrong shape or non-finite entries.
        """
        kin = self._kin
        q = check_vector("q", q, kin.nq)
        twist = check_vector("twist", twist, 6)
        kin.update(q)
        jac = kin.jacobian()
        evaluated = [pair.evaluate(kin) for pair in self.pairs]
        proximities = tuple([e[0] for e in evaluated])
        witnesses = tuple([e[1] for e in evaluated])
        preference = self.preferred.compute(q, witnesses)
        out = self._solve(q, twist, jac, preference, proximities, witnesses)
        last, self._last_qdot = self._last_qdot, out.qdot
        if last is not None:
            out = out._replace(qdot_change=float(np.max(np.abs(out.qdot - last))))
        return out

    @abstractmethod
    def _solve(self, q: np.ndarray, twist: np.ndarray, jac: np.ndarray, preference: Preference,
               proximities: tuple[Proximity, ...], witnesses: tuple[Witnesses, ...]) -> StepResult:
        """Resolve one tick from the updated kinematics."""
