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
from ..proximity import DistancePair, Proximity
from ..robot import Robot, check_vector

__all__ = ["StepResult", "Resolver"]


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

    Args:
        robot: The robot (its kinematics are updated by every :meth:`step`).
        preferred: The criteria that make q̇₀.
        pairs: Distance pairs watched (and, for the QP, damped).
        joint_weights: Diagonal of W (nv,), positive; None for the identity.
        dt: Control period [s] (the QP bounds joint positions over one tick).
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
            weights = check_vector("resolver.joint_weights", joint_weights, nv).copy()
            if not np.all(weights > 0):
                raise ConfigError("resolver.joint_weights", f"got {weights.tolist()}", "positive numbers")
        if not dt > 0.0:
            raise ConfigError("simulation.dt", f"got {dt!r}", "a positive period [s]")
        self.robot = robot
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

    def step(self, q: np.ndarray, twist: np.ndarray) -> StepResult:
        """One tick: joint velocities for posture ``q`` (nq,) and the commanded
        end-effector twist ``twist`` (6,) = (linear [m/s], angular [rad/s]) in the base
        frame (LOCAL_WORLD_ALIGNED).

        Raises:
            InputError: ``q`` or ``twist`` has the wrong shape or non-finite entries.
        """
        robot = self.robot
        q = check_vector("q", q, robot.nq)
        twist = check_vector("twist", twist, 6)
        robot.update(q)
        jac = robot.jacobian()
        proximities = tuple([pair.compute(robot) for pair in self.pairs])
        preference = self.preferred.compute(q, proximities)
        return self._solve(q, twist, jac, preference, proximities)

    @abstractmethod
    def _solve(self, q: np.ndarray, twist: np.ndarray, jac: np.ndarray,
               preference: Preference, proximities: tuple[Proximity, ...]) -> StepResult:
        """Resolve one tick from the updated kinematics."""
