"""Constraints of the QP resolver, as objects that make rows from the current state.

Each constraint returns a typed :class:`Constraint` (rows G q̇ ≤ h) or :class:`Bounds`
(lb ≤ q̇ ≤ ub). The same objects serve the QP, the tests and the diagnostics, so what
is checked is what was solved. Inactive rows stay in the problem with h = +inf, which
keeps the problem size constant from tick to tick (for warm-started solvers).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from .errors import ConfigError
from .proximity import Proximity
from .robot import Robot

__all__ = ["Constraint", "Bounds", "VelocityDamper", "SingularityDamper", "JointLimits"]


class Constraint(NamedTuple):
    """Linear inequalities G q̇ ≤ h.

    Attributes:
        G: (m, nv) rows. h: (m,) right-hand sides; +inf marks an inactive row.
        names: (m,) label of each row, e.g. ``"damper:machine"``.
    """

    G: np.ndarray
    h: np.ndarray
    names: tuple[str, ...]

    @property
    def active(self) -> np.ndarray:
        """Boolean mask of the rows that constrain (finite h)."""
        return np.isfinite(self.h)

    def violation(self, qdot: np.ndarray) -> float:
        """max(G q̇ − h) over active rows (≤ 0 when satisfied); −inf if none is active."""
        mask = self.active
        if not mask.any():
            return -math.inf
        return float(np.max(self.G[mask] @ qdot - self.h[mask]))


class Bounds(NamedTuple):
    """Box lb ≤ q̇ ≤ ub [rad/s or m/s], each (nv,)."""

    lb: np.ndarray
    ub: np.ndarray

    def violation(self, qdot: np.ndarray) -> float:
        """Largest bound violation (≤ 0 when satisfied)."""
        return float(max(np.max(self.lb - qdot), np.max(qdot - self.ub)))


class VelocityDamper:
    """ḋ ≥ −ξ (d − d_s) / (d_inf − d_s) for each pair with d < d_inf (Faverjon &
    Tournassoud; SPEC.md section 4), with ḋ = nᵀ (J_cp − J_o) q̇.

    As a row: −nᵀ (J_cp − J_o) q̇ ≤ ξ (d − d_s) / (d_inf − d_s).

    Args:
        influence: d_inf [m]. safety: d_s [m], 0 ≤ d_s < d_inf. xi: ξ [m/s] > 0.
    """

    def __init__(self, influence: float, safety: float, xi: float) -> None:
        if not 0.0 <= safety < influence:
            raise ConfigError("damper.safety", f"d_s={safety!r}, d_inf={influence!r}", "0 <= d_s < d_inf [m]")
        if not xi > 0.0:
            raise ConfigError("damper.xi", f"got {xi!r}", "a positive speed [m/s]")
        self.influence = float(influence)
        self.safety = float(safety)
        self.xi = float(xi)
        self._gain = self.xi / (self.influence - self.safety)
        self._names: dict[int, tuple[str, ...]] = {}

    def rows(self, proximities: Sequence[Proximity], nv: int) -> Constraint:
        """One row per pair, inactive (h = +inf, G = 0) beyond the influence distance."""
        m = len(proximities)
        G = np.zeros((m, nv))
        h = np.empty(m)
        h.fill(math.inf)  # 0.3 µs where np.full takes 1.5 µs
        for i, p in enumerate(proximities):
            if p.distance < self.influence:
                G[i] = p.distance_rate_row()
                G[i] *= -1.0
                h[i] = self._gain * (p.distance - self.safety)
        names = self._names.get(m)
        if names is None or len(names) != m:
            names = self._names[m] = tuple(f"damper:{p.name}" for p in proximities)
        return Constraint(G, h, names)


class SingularityDamper:
    """The QP's counterpart of H_SA: a damper on the margin m = min(q_j, π − q_j),
    ṁ ≥ −ξ (m − m_s) / (m_inf − m_s) while m < m_inf (one row, always present).

    Args:
        joint: 0-based index of the wrist joint (q6: 5). nv: number of joints.
        influence: m_inf [rad] ≤ π/2. safety: m_s [rad] < m_inf. xi: [rad/s] > 0.
    """

    def __init__(self, joint: int, nv: int, influence: float, safety: float, xi: float) -> None:
        if not 0.0 <= safety < influence <= math.pi / 2:
            raise ConfigError("damper.singularity_safety", f"m_s={safety!r}, m_inf={influence!r}",
                              "0 <= m_s < m_inf <= pi/2 [rad]")
        if not xi > 0.0:
            raise ConfigError("damper.singularity_xi", f"got {xi!r}", "a positive speed [rad/s]")
        self.joint, self.nv = joint, nv
        self.influence, self.safety, self.xi = float(influence), float(safety), float(xi)

    def rows(self, q: np.ndarray) -> Constraint:
        G = np.zeros((1, self.nv))
        h = np.full(1, math.inf)
        x = float(q[self.joint])
        margin, sign = (x, 1.0) if x <= math.pi / 2 else (math.pi - x, -1.0)
        if margin < self.influence:
            G[0, self.joint] = -sign  # −ṁ ≤ ξ (m − m_s)/(m_inf − m_s)
            h[0] = self.xi * (margin - self.safety) / (self.influence - self.safety)
        return Constraint(G, h, ("damper:singularity",))


class JointLimits:
    """Joint speed limits and joint position limits over the next tick:
    max(−v, (q_min − q)/dt) ≤ q̇ ≤ min(v, (q_max − q)/dt).

    A posture already outside its limits gets bounds that bring it back (never an
    empty box): lb ≤ ub always holds.
    """

    def __init__(self, robot: Robot, dt: float) -> None:
        if not dt > 0.0:
            raise ConfigError("simulation.dt", f"got {dt!r}", "a positive period [s]")
        self.q_min, self.q_max, self.v_max = robot.q_min, robot.q_max, robot.v_max
        self.dt = float(dt)
        self._neg_v = -self.v_max
        self._min_rate = self.q_min / self.dt
        self._max_rate = self.q_max / self.dt

    def bounds(self, q: np.ndarray) -> Bounds:
        """The box for posture q. With q inside its limits lb ≤ 0 ≤ ub; outside, the
        clipping to ±v keeps lb ≤ ub and points back into the range."""
        rate = q / self.dt
        lb = np.maximum(self._neg_v, self._min_rate - rate)
        ub = np.minimum(self.v_max, self._max_rate - rate)
        np.minimum(lb, self.v_max, out=lb)
        np.maximum(ub, self._neg_v, out=ub)
        return Bounds(lb, ub)
