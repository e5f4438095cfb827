"""The paper's side criteria, their distance-based weights and the preferred velocity.

* Singularity avoidance H_SA (paper eq. 20) and its gradient.
* Collision avoidance by escape velocity, mapped by the transposed Jacobian
  (Lee & Buss; paper eqs. 16-18).
* Weights C_CA(d), C_SA = 1 − max_i C_CA,i (paper eqs. 21-22).
* The preferred joint velocity q̇₀ = k_SA C_SA ∇H_SA + k_CA Σ_i C_CA,i H_CA,i
  (the sum of paper eq. 19), pulled towards by the null space of gradient projection
  and by the cost of the QP.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from .. import kernels as _kernels
from ..distances.features import feature_array
from ..distances.pair import Proximity, Witnesses, as_witnesses
from ..errors import ConfigError, InputError

__all__ = [
    "SingularityCriterion",
    "EscapeVelocity",
    "collision_weight",
    "Preference",
    "PreferredVelocity",
]


class SingularityCriterion:
    """H_SA(q) = (q_j² − π q_j) / π, minimal at q_j = π/2 (paper eq. 20, j = joint 6).

    Args:
        joint: 0-based index of the wrist joint in q (5 for VISHARD7's q6).
        nv: Number of joints.
    """

    def __init__(self, joint: int, nv: int) -> None:
        if not 0 <= joint < nv:
            raise ConfigError("singularity joint", f"index {joint} outside 0..{nv - 1}")
        self.joint = joint
        self.nv = nv
        self._grad = np.zeros(nv)

    def value(self, q: np.ndarray) -> float:
        """H_SA(q) (dimensionless)."""
        x = float(q[self.joint])
        return (x * x - math.pi * x) / math.pi

    def gradient(self, q: np.ndarray) -> np.ndarray:
        """∇H_SA = (0, ..., (2 q_j − π)/π, ..., 0), shape (nv,). A fresh array."""
        g = np.zeros(self.nv)
        g[self.joint] = (2.0 * float(q[self.joint]) - math.pi) / math.pi
        return g

    def margin(self, q: np.ndarray) -> float:
        """min(q_j, π − q_j) [rad], the distance to the singular values 0 and π."""
        x = float(q[self.joint])
        return min(x, math.pi - x)


class EscapeVelocity:
    """Escape velocity of a collision point (paper eqs. 16-18).

    ẋ_esc = n (d_f − d) / d_f for d < d_f, else 0; H_CA = J_cpᵀ ẋ_esc.

    Args:
        radius: Forbidden radius d_f [m] (> 0).
    """

    def __init__(self, radius: float) -> None:
        if not radius > 0.0:
            raise ConfigError("criteria.escape_radius", f"got {radius!r}", "a positive radius [m]")
        self.radius = float(radius)

    def velocity(self, prox: Proximity) -> np.ndarray:
        """ẋ_esc (k,), normalised by 1/d_f (paper eq. 16)."""
        d = prox.distance
        if d >= self.radius:
            return np.zeros_like(prox.normal)
        return prox.normal * ((self.radius - d) / self.radius)

    def joint_velocity(self, prox: Proximity) -> np.ndarray:
        """H_CA = J_cpᵀ ẋ_esc (nv,) (paper eq. 18), as (J_cpᵀ n) (d_f − d)/d_f: one
        product, then a scalar."""
        d = prox.distance
        if d >= self.radius:
            return np.zeros(prox.jacobian.shape[1])
        return (prox.jacobian.T @ prox.normal) * ((self.radius - d) / self.radius)


#: C_CA(d) (paper eq. 21): 0 for d ≥ d_M, (d_M − d)/(d_M − d_m) between, 1 for
#: d ≤ d_m; ``collision_weight(d, d_min, d_max)`` (compiled, as used in the tick).
collision_weight = _kernels.collision_weight


class Preference(NamedTuple):
    """The preferred joint velocity of one tick and its parts.

    Attributes:
        qdot0: q̇₀ (nv,) [joint units/s].
        singularity_term: k_SA C_SA ∇H_SA (nv,).
        collision_term: k_CA Σ C_CA,i H_CA,i (nv,).
        c_ca: C_CA,i per distance pair, in pair order.
        c_sa: C_SA = 1 − max_i C_CA,i.
    """

    qdot0: np.ndarray
    singularity_term: np.ndarray
    collision_term: np.ndarray
    c_ca: tuple[float, ...]
    c_sa: float


class PreferredVelocity:
    """q̇₀ = k_SA C_SA ∇H_SA + k_CA Σ_i C_CA,i H_CA,i (paper eq. 19 with eqs. 18, 20-22).

    Args:
        nv: Number of joints.
        singularity: The singularity criterion, or None for a robot without one.
        k_sa: Gain on ∇H_SA (≤ 0: descent).
        escape: The escape-velocity criterion, or None for the paper's former scheme
            (``gp-sa``: C_SA = 1, no H_CA).
        k_ca: Gain on H_CA [1/s] (≥ 0).
        d_min: d_m [m] of the weights C_CA (eq. 21), 0 ≤ d_m < d_M.
        d_max: d_M [m] of the weights C_CA (eq. 21).
        manipulability: H_SA = −w (Yoshikawa's manipulability of the 6 x nv task
            Jacobian, ascended) instead of a wrist term: any serial arm of revolute
            joints; :meth:`compute` then needs the Jacobian.
    """

    def __init__(self, nv: int, singularity: SingularityCriterion | None, k_sa: float,
                 escape: EscapeVelocity | None = None, k_ca: float = 0.0,
                 d_min: float = 0.05, d_max: float = 0.15, *, manipulability: bool = False) -> None:
        if k_sa > 0.0:
            raise ConfigError("criteria.k_sa", f"got {k_sa!r}", "a number <= 0")
        if k_ca < 0.0:
            raise ConfigError("criteria.k_ca", f"got {k_ca!r}", "a number >= 0 [1/s]")
        if not 0.0 <= d_min < d_max:
            raise ConfigError("criteria.dist_min", f"d_m={d_min!r}, d_M={d_max!r}", "0 <= d_m < d_M [m]")
        self.nv = nv
        self.singularity = singularity
        self.k_sa = float(k_sa)
        self.escape = escape
        self.k_ca = float(k_ca)
        self.d_min = float(d_min)
        self.d_max = float(d_max)
        if manipulability and singularity is not None:
            raise ConfigError("criteria.singularity", "both the wrist term and the manipulability asked for",
                              "one singularity criterion")
        #: H_SA = −w, Yoshikawa's manipulability of the task Jacobian, instead of a wrist
        #: term (``criteria.singularity = "manipulability"``; any serial revolute arm).
        self.manipulability = bool(manipulability)

    def fill_params(self, prm: np.ndarray) -> None:
        """Write the criteria's constants into a kernel parameter vector
        (:mod:`vishard7_qp.kernels`, ``P_*`` indices)."""
        from .. import kernels as K

        prm[K.P_SING_JOINT] = -1 if self.singularity is None else self.singularity.joint
        prm[K.P_K_SA] = self.k_sa
        prm[K.P_ESCAPE] = 0.0 if self.escape is None else 1.0
        prm[K.P_RADIUS] = 1.0 if self.escape is None else self.escape.radius
        prm[K.P_K_CA] = self.k_ca
        prm[K.P_DMIN] = self.d_min
        prm[K.P_DMAX] = self.d_max
        prm[K.P_MANIP] = 1.0 if self.manipulability else 0.0

    def compute(self, q: np.ndarray, witnesses: Sequence[Witnesses | Proximity],
                jacobian: np.ndarray | None = None) -> Preference:
        """Preferred velocity at posture q from each pair's features (a
        :class:`~vishard7_qp.distances.pair.Proximity` counts as one feature).

        Every feature i of every pair adds k_CA C_CA(d_i) H_CA,i with
        H_CA,i = J_cp,iᵀ n_i (d_f − d_i)/d_f (eqs. 16-18, 21); a pair's C_CA is that of
        its closest feature, C_SA = 1 − max C_CA (eq. 22). With one feature per pair
        (the paper's point model) this is the paper's sum over pairs. Computed by
        :func:`vishard7_qp.kernels.preferred_velocity`, as in the resolvers' tick.
        """
        K = _kernels
        if self.manipulability and jacobian is None:
            raise InputError("jacobian", "the manipulability criterion needs the 6 x nv task Jacobian at q")
        jac = np.zeros((6, self.nv)) if jacobian is None else np.ascontiguousarray(jacobian, dtype=float)
        if jac.shape != (6, self.nv):
            raise InputError("jacobian", f"expected shape (6, {self.nv}), got {jac.shape}")
        FE, offsets = feature_array([as_witnesses(w) for w in witnesses], self.nv)
        prm = np.zeros(K.N_PRM)
        self.fill_params(prm)
        V = np.zeros((K.NV_ROWS, self.nv))
        c_ca = np.zeros(len(witnesses))
        c_sa = K.preferred_velocity(np.asarray(q, dtype=float), jac, FE, offsets, prm, V, c_ca)
        return Preference(V[K.V_QDOT0].copy(), V[K.V_SING].copy(), V[K.V_COLL].copy(), tuple(c_ca.tolist()),
                          float(c_sa))
