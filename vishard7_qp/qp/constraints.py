"""Constraints of the QP resolver, as objects that make rows from the current state.

Each constraint returns a typed :class:`Constraint` (rows G q̇ ≤ h) or :class:`Bounds`
(lb ≤ q̇ ≤ ub). The compiled tick builds its rows with the kernels' own functions
(``kernels.damper_rows``, ``limit_bounds``, ``singularity_row``); these objects call the
same functions, and carry the settings the resolver copies into the kernel's
parameters (gains, distances), for the tests, the diagnostics and problems built
outside the tick — one formula each. (The tests check the formulas against values
computed by hand, not against these objects, so a wrong formula cannot pass by being
wrong in both.) Inactive rows stay in the problem with h = +inf, which keeps the
problem size constant from tick to tick (for warm-started solvers).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from .. import kernels
from ..distances.features import feature_array
from ..distances.pair import Proximity, Witnesses, as_witnesses
from ..errors import ConfigError
from ..robot import Robot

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
    """ḋ ≥ −ξ (d − d_s) / (d_inf − d_s) (Faverjon & Tournassoud; docs/formulation.md §5), with
    ḋ = nᵀ (J_cp − J_o) q̇, for every feature of every pair.

    As a row: −nᵀ (J_cp − J_o) q̇ ≤ ξ (d − d_s) / (d_inf − d_s). The allowed approach
    speed is ξ at the influence distance d_inf and falls to 0 at d_s; beyond d_inf the
    row stays, its bound growing on linearly, so that it never switches on abruptly (a
    row that appeared at d_inf with bound ξ against a faster approach made the task
    infeasible within one tick and q̇ jump by 2.3 rad/s in the random sweep). Only a
    feature that is unused this tick (d = +inf) gives an inactive row.

    Inside d_s the row asks for separation at gain (d_s − d), but never faster than
    ``recovery``: the resolver comes back at a bounded speed.

    Args:
        influence: d_inf [m]. safety: d_s [m], 0 ≤ d_s < d_inf. xi: ξ [m/s] > 0.
        recovery: Largest speed of separation asked for inside d_s [m/s] > 0.
    """

    def __init__(self, influence: float, safety: float, xi: float, recovery: float = math.inf) -> None:
        if not 0.0 <= safety < influence:
            raise ConfigError("damper.safety", f"d_s={safety!r}, d_inf={influence!r}", "0 <= d_s < d_inf [m]")
        if not xi > 0.0:
            raise ConfigError("damper.xi", f"got {xi!r}", "a positive speed [m/s]")
        self.influence = float(influence)
        self.safety = float(safety)
        self.xi = float(xi)
        if not recovery > 0.0:
            raise ConfigError("damper.recovery_speed", f"got {recovery!r}", "a positive speed [m/s]")
        self.recovery = float(recovery)
        #: ξ/(d_inf − d_s) [1/s]: the row's gain (the kernel's P_DGAIN).
        self.gain = self.xi / (self.influence - self.safety)
        self._names: dict[tuple, tuple[str, ...]] = {}

    def rows(self, witnesses: Sequence[Witnesses | Proximity], nv: int,
             names: Sequence[str] | None = None) -> Constraint:
        """One row per feature of every pair (a :class:`Proximity` is one feature),
        inactive (h = +inf, G = 0) only for an unused feature (d = +inf).

        Args:
            witnesses: Each pair's features, in pair order.
            nv: Number of joints.
            names: Pair names for the row labels (default: the proximities' names, or
                "pair0", "pair1", ...).
        """

        blocks = [as_witnesses(w) for w in witnesses]
        FE, _ = feature_array(blocks, nv)
        GH = np.empty((FE.shape[0], nv + 1))
        drift = np.zeros((FE.shape[0], kernels.FEAT_COLS))  # static obstacles: no ḋ of their own
        kernels.damper_rows(FE, drift, self.gain, self.safety, self.recovery, GH, 0)
        G, h = GH[:, :nv].copy(), GH[:, nv].copy()
        if names is None:
            names = [getattr(w, "name", f"pair{j}") for j, w in enumerate(witnesses)]
        return Constraint(G, h, self.labels(names, [b.distance.shape[0] for b in blocks]))

    def labels(self, names: Sequence[str], counts: Sequence[int]) -> tuple[str, ...]:
        """Row labels: ``damper:NAME`` for a one-feature pair, ``damper:NAME[j]`` else."""
        key = (tuple(names), tuple(counts))
        labels = self._names.get(key)
        if labels is None:
            labels = self._names[key] = tuple(
                f"damper:{n}" if k == 1 else f"damper:{n}[{j}]" for n, k in zip(names, counts) for j in range(k))
        return labels


class SingularityDamper:
    """The QP's counterpart of H_SA: a damper on the wrist's singularity margin, the
    distance m = |q_j − s| of q_j to the nearest singular value s ∈ {0, π},
    ṁ ≥ −ξ (m − m_s) / (m_inf − m_s): the approach speed allowed is ξ at m_inf and 0 at
    m_s, and grows on linearly beyond m_inf (one row, always active, so that it never
    switches on abruptly).

    q_j is kept on its side of s: with q6's range [−0.3, 3.44] rad a wrist that starts
    at q6 = −0.2 stays below 0 rather than being pushed through the singularity.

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
        GH = np.empty((1, self.nv + 1))
        kernels.singularity_row(np.asarray(q, dtype=float), self.joint, self.influence, self.safety, self.xi, GH, 0)
        return Constraint(GH[:, :self.nv].copy(), GH[:, self.nv].copy(), ("damper:singularity",))


class JointLimits:
    """Joint speed limits, and joint position limits as dampers (docs/formulation.md §5).

    With d_lo = q − (q_min + margin) and d_hi = (q_max − margin) − q, the distances to
    the kept range, the bounds of q̇ are

        lb = max(−v, min(0, −gain d_lo)),   ub = min(v, max(0, gain d_hi)):

    inside the range a joint approaches a limit no faster than ``gain`` times its
    distance to it (exponentially, never crossing it while gain dt < 1), a bound that
    is continuous in q (no flip between full speed and zero); outside, it is never
    driven further out (lb = 0 or ub = 0). The way back is a preference, not a bound:
    :meth:`return_velocity` pulls such a joint in at min(return_rate, gain x excess),
    as far as the handle task leaves room in the null space. lb ≤ 0 ≤ ub always, so
    standing still is always within the bounds.

    Args:
        robot: Source of q_min, q_max and v (speed limits).
        gain: [1/s] > 0. margin: [rad or m] ≥ 0, less than half of each range.
        return_rate: Largest pull back into range [rad/s or m/s] > 0.
    """

    def __init__(self, robot: Robot, gain: float = 10.0, margin: float = 0.0,
                 return_rate: float = 0.5) -> None:
        if not gain > 0.0:
            raise ConfigError("limits.gain", f"got {gain!r}", "a positive gain [1/s]")
        if not return_rate > 0.0:
            raise ConfigError("limits.return_rate", f"got {return_rate!r}", "a positive speed [rad/s or m/s]")
        if not 0.0 <= margin < 0.5 * float(np.min(robot.q_max - robot.q_min)):
            raise ConfigError("limits.margin", f"got {margin!r}",
                              "0 <= margin < half of the smallest joint range [rad or m]")
        self.v_max = robot.v_max
        self.low = robot.q_min + margin
        self.high = robot.q_max - margin
        self.gain = float(gain)
        self.return_rate = float(return_rate)

    def bounds(self, q: np.ndarray) -> Bounds:
        """The box for posture q (lb ≤ 0 ≤ ub)."""
        lb, ub = np.empty_like(self.low), np.empty_like(self.low)
        kernels.limit_bounds(np.asarray(q, dtype=float), self.low, self.high, self.v_max, self.gain, lb, ub)
        return Bounds(lb, ub)

    def return_velocity(self, q: np.ndarray) -> np.ndarray | None:
        """The pull back into range, (nv,) [rad/s or m/s], or None when every joint is
        within its range (the common case: nothing to add)."""
        pull = np.empty_like(self.low)
        outside = kernels.return_velocity(np.asarray(q, dtype=float), self.low, self.high, self.gain,
                                          self.return_rate, pull)
        return pull if outside else None
