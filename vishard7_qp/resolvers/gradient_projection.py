"""Gradient projection: q̇ = J⁺_W ω + (I − J⁺_W J) q̇₀ (paper eqs. 1 and 19).

With J⁺_W = W⁻¹ Jᵀ (J W⁻¹ Jᵀ)⁻¹ this is computed as
q̇ = q̇₀ + W⁻¹ Jᵀ y with (J W⁻¹ Jᵀ) y = ω − J q̇₀: one 6 x 6 solve, no SVD. It is the
least-W-norm correction of q̇₀ that satisfies J q̇ = ω, i.e. the QP of docs/formulation.md §5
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

from .. import kernels
from ..distances.pair import DistancePair
from ..errors import ConfigError
from ..robot import Robot
from .base import Resolver, StepResult
from .criteria import PreferredVelocity
from .status import Status

__all__ = ["GradientProjectionResolver", "TaskProjector"]

_run_tick = kernels.run_tick
_LAM, _EQ, _CHANGE, _CODE, _BAD_INPUT = (kernels.I_LAM, kernels.I_EQ, kernels.I_CHANGE, kernels.I_CODE,
                                         kernels.CODE_BAD_INPUT)


def discrete_time_rates(dt: float, damping_length: float) -> tuple[float, float]:
    """(dt ℓ, dt) of the discrete-time damping bound σ² + λ² ≥ dt(ℓ|v| + |ω|)
    (:func:`vishard7_qp.kernels.damping`); both 0 when ℓ = 0 (the bound is off)."""
    return float(dt * damping_length), float(dt) if damping_length > 0.0 else 0.0


class TaskProjector:
    """The least-W-norm correction of q̇₀ that meets the task: the core of eq. 19.

    q̇ = q̇₀ + W⁻¹ Jᵀ (J W⁻¹ Jᵀ + λ² I)⁻¹ (ω − J q̇₀), λ = 0 unless the manipulability
    w = sqrt(det J W⁻¹ Jᵀ) is below ``damping_threshold`` or the twist is too fast for
    one control period this close to a singularity (:func:`vishard7_qp.kernels.damping`).

    Args:
        weights: Diagonal of W (nv,), positive.
        damping_threshold: w₀ (≥ 0; 0 disables damping).
        damping_max: λ_max (≥ 0).
        damping_length: ℓ [m], the bound on how fast a singular value of J changes
            per radian (≥ 0; 0 disables the discrete-time bound).
        dt: Control period [s].
    """

    def __init__(self, weights: np.ndarray, damping_threshold: float = 5e-3,
                 damping_max: float = 0.05, damping_length: float = 0.0, dt: float = 0.001) -> None:
        if damping_threshold < 0.0 or damping_max < 0.0:
            raise ConfigError("resolver.damping_threshold",
                              f"threshold {damping_threshold!r}, max {damping_max!r}", "numbers >= 0")
        if not (damping_length >= 0.0 and math.isfinite(damping_length)):
            raise ConfigError("resolver.damping_length", f"got {damping_length!r}", "a length >= 0 [m]")
        self.w_inv = 1.0 / np.asarray(weights, dtype=float)
        self.uniform = bool(np.all(self.w_inv == self.w_inv[0]))
        self.identity = self.uniform and self.w_inv[0] == 1.0
        self.damping_threshold = float(damping_threshold)
        self.damping_max = float(damping_max)
        #: dt ℓ and dt of the discrete-time bound (both 0 when ℓ = 0).
        self.rate_lin, self.rate_ang = discrete_time_rates(dt, damping_length)
        self._factor = np.zeros((6, 6))
        self._scratch = np.zeros(kernels.N_SCRATCH)
        self._avail = np.ones(self.w_inv.shape[0])

    def __call__(self, jac: np.ndarray, twist: np.ndarray, qdot0: np.ndarray) -> tuple[np.ndarray, float]:
        """Returns (q̇, λ); λ is NaN when even the damped system was singular
        (λ_max = 0) and least squares was used.

        One Cholesky solve (:func:`vishard7_qp.kernels.project`); its factor L also
        gives the manipulability w = Π L_ii that decides the damping.
        """
        out = np.empty(jac.shape[1])
        lam, _, _ = kernels.project(np.ascontiguousarray(jac, dtype=float), np.ascontiguousarray(twist, dtype=float),
                                 np.ascontiguousarray(qdot0, dtype=float), self.w_inv, self._avail, self.damping_threshold,
                                 self.damping_max, self.rate_lin, self.rate_ang, out, self._factor, self._scratch)
        if math.isnan(lam):
            return least_squares(jac, twist, qdot0, self.w_inv), lam
        return out, lam


def least_squares(jac: np.ndarray, twist: np.ndarray, qdot0: np.ndarray, w_inv: np.ndarray) -> np.ndarray:
    """q̇₀ + W⁻¹Jᵀ y with y the least-squares solution of (JW⁻¹Jᵀ) y = ω − J q̇₀: the
    projection when J W⁻¹ Jᵀ is exactly singular and no damping is allowed."""
    wjt = w_inv[:, None] * jac.T
    y = np.linalg.lstsq(jac @ wjt, twist - jac @ qdot0, rcond=None)[0]
    return qdot0 + wjt @ y


class GradientProjectionResolver(Resolver):
    """The paper's scheme; ``kind`` is "gp" (both criteria) or "gp-sa" (former scheme).

    Args:
        robot: The robot (see :class:`Resolver`).
        preferred: The criteria making q̇₀.
        pairs: Distance pairs.
        joint_weights: Diagonal of W (None: ones).
        dt: Control period [s].
        kind: Label reported in results ("gp" or "gp-sa").
        damping_threshold: Manipulability w₀ below which the inverse is damped (≥ 0).
        damping_max: Largest damping factor λ_max (≥ 0).
        damping_length: ℓ [m] of the discrete-time damping bound (0 disables it).
        task: "pose" (a twist of 6) or "position" (3).
    """

    def __init__(self, robot: Robot, preferred: PreferredVelocity,
                 pairs: Sequence[DistancePair] = (), joint_weights: Sequence[float] | None = None,
                 dt: float = 0.001, *, kind: str = "gp", damping_threshold: float = 5e-3,
                 damping_max: float = 0.05, damping_length: float = 0.0, task: str = "pose") -> None:
        super().__init__(robot, preferred, pairs, joint_weights, dt, task=task)
        self.kind = kind
        self.project = TaskProjector(self.weights, damping_threshold, damping_max, damping_length, self.dt)
        self._prm[kernels.P_THRESH] = damping_threshold
        self._prm[kernels.P_LAMMAX] = damping_max
        self._prm[kernels.P_RATE_LIN] = self.project.rate_lin
        self._prm[kernels.P_RATE_ANG] = self.project.rate_ang

    def _resolve(self, q: np.ndarray, twist: np.ndarray, jac: np.ndarray) -> StepResult:
        _run_tick(False, q, twist, jac, self._kinds, self._params, self._ws, self._lay)
        i = self._info.tolist()
        if i[_CODE] == _BAD_INPUT:
            self._refuse_input(q, twist)
        lam = i[_LAM]
        if lam == 0.0:
            return self._result(None, i[_EQ], Status.SOLVED, "solved", change=i[_CHANGE])
        if math.isnan(lam):  # even the damped matrix was singular (λ_max = 0): least squares
            qdot = least_squares(jac, twist, self._V[kernels.V_QDOT0], self._V[kernels.V_WINV])
            return self._result(qdot, float(np.abs(jac @ qdot - twist).max()), Status.DAMPED, "damped (least squares)")
        return self._result(None, i[_EQ], Status.DAMPED, "damped", lam, change=i[_CHANGE])
