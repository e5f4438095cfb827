"""Gradient projection: q̇ = J⁺_W ω + (I − J⁺_W J) q̇₀ (paper eqs. 1 and 19).

With J⁺_W = W⁻¹ Jᵀ (J W⁻¹ Jᵀ)⁻¹ this is computed as
q̇ = q̇₀ + W⁻¹ Jᵀ y with (J W⁻¹ Jᵀ) y = ω − J q̇₀: one 6 x 6 solve, no SVD. It is the
least-W-norm correction of q̇₀ that satisfies J q̇ = ω, i.e. the QP of SPEC.md section 4
with no inequality.

Near a rank loss the 6 x 6 matrix is damped (damped least squares, Nakamura &
Hanafusa): with the manipulability w = sqrt(det J W⁻¹ Jᵀ) below the threshold w₀,
λ = λ_max (1 − w / w₀) and J W⁻¹ Jᵀ + λ² I is solved instead; the result says so
(``damped``, ``damping``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.linalg.lapack import dposv as _dposv

from ..criteria import Preference, PreferredVelocity
from ..errors import ConfigError
from ..proximity import DistancePair, Proximity, Witnesses
from ..robot import Robot
from .base import Resolver, StepResult

__all__ = ["GradientProjectionResolver", "TaskProjector"]


class TaskProjector:
    """The least-W-norm correction of q̇₀ that meets the task: the core of eq. 19.

    q̇ = q̇₀ + W⁻¹ Jᵀ (J W⁻¹ Jᵀ + λ² I)⁻¹ (ω − J q̇₀), λ = 0 unless the manipulability
    w = sqrt(det J W⁻¹ Jᵀ) is below ``damping_threshold``.

    Args:
        weights: Diagonal of W (nv,), positive.
        damping_threshold: w₀ (≥ 0; 0 disables damping).
        damping_max: λ_max (≥ 0).
    """

    def __init__(self, weights: np.ndarray, damping_threshold: float = 5e-3,
                 damping_max: float = 0.05) -> None:
        if damping_threshold < 0.0 or damping_max < 0.0:
            raise ConfigError("resolver.damping_threshold",
                              f"threshold {damping_threshold!r}, max {damping_max!r}", "numbers >= 0")
        self.w_inv = 1.0 / np.asarray(weights, dtype=float)
        self.uniform = bool(np.all(self.w_inv == self.w_inv[0]))
        self.identity = self.uniform and self.w_inv[0] == 1.0
        self.damping_threshold = float(damping_threshold)
        self.damping_max = float(damping_max)
        self._eye = np.eye(6)

    def __call__(self, jac: np.ndarray, twist: np.ndarray, qdot0: np.ndarray) -> tuple[np.ndarray, float]:
        """Returns (q̇, λ); λ is NaN when even the damped system was singular
        (λ_max = 0) and least squares was used.

        One Cholesky solve (LAPACK dposv); its factor L also gives the manipulability
        w = Π L_ii that decides the damping.
        """
        if self.identity:
            wjt = jac.T
        else:
            wjt = jac.T * self.w_inv[0] if self.uniform else self.w_inv[:, None] * jac.T
        gram = jac @ wjt
        rhs = twist - jac @ qdot0
        factor, y, info = _dposv(gram, rhs)
        manipulability = math.prod(factor.diagonal().tolist()) if info == 0 else 0.0
        lam = 0.0
        if manipulability < self.damping_threshold or info != 0:
            lam = self.damping_max * (1.0 - manipulability / self.damping_threshold) \
                if self.damping_threshold > 0.0 else 0.0
            factor, y, info = _dposv(gram + (lam * lam) * self._eye, rhs)
            if info != 0:  # exactly singular with no damping: least squares
                y = np.linalg.lstsq(gram, rhs, rcond=None)[0]
                lam = math.nan
        return qdot0 + wjt @ y, lam


class GradientProjectionResolver(Resolver):
    """The paper's scheme; ``kind`` is "gp" (both criteria) or "gp-sa" (former scheme).

    Args:
        robot, preferred, pairs, joint_weights, dt: see :class:`Resolver`.
        kind: Label reported in results ("gp" or "gp-sa").
        damping_threshold: Manipulability w₀ below which the inverse is damped (≥ 0).
        damping_max: Largest damping factor λ_max (≥ 0).
    """

    def __init__(self, robot: Robot, preferred: PreferredVelocity,
                 pairs: Sequence[DistancePair] = (), joint_weights: Sequence[float] | None = None,
                 dt: float = 0.001, *, kind: str = "gp", damping_threshold: float = 5e-3,
                 damping_max: float = 0.05) -> None:
        super().__init__(robot, preferred, pairs, joint_weights, dt)
        self.kind = kind
        self.project = TaskProjector(self.weights, damping_threshold, damping_max)

    def _solve(self, q: np.ndarray, twist: np.ndarray, jac: np.ndarray, preference: Preference,
               proximities: tuple[Proximity, ...], witnesses: tuple[Witnesses, ...]) -> StepResult:
        qdot, lam = self.project(jac, twist, preference.qdot0)
        err = jac @ qdot
        err -= twist
        damped = lam != 0.0
        return StepResult(qdot, preference, proximities, max(map(abs, err.tolist())), damped,
                          0.0 if math.isnan(lam) else lam, False, False,
                          "damped" if damped else "ok")
