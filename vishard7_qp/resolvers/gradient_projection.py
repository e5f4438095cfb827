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
from ..config import Config
from ..distances.pair import DistancePair
from ..robot import Robot
from .base import Resolver, StepResult
from .criteria import PreferredVelocity
from .status import Status, detail

_GP, _DAMPED = detail("gp"), detail("damped")

__all__ = ["GradientProjectionResolver"]

_LAM, _EQ, _CHANGE, _CODE, _BAD_INPUT = (kernels.I_LAM, kernels.I_EQ, kernels.I_CHANGE, kernels.I_CODE,
                                         kernels.CODE_BAD_INPUT)


def discrete_time_rates(dt: float, damping_length: float) -> tuple[float, float]:
    """(dt ℓ, dt) of the discrete-time damping bound σ² + λ² ≥ dt(ℓ|v| + |ω|)
    (:func:`vishard7_qp.kernels.damping`); both 0 when ℓ = 0 (the bound is off)."""
    return float(dt * damping_length), float(dt) if damping_length > 0.0 else 0.0


def least_squares(jac: np.ndarray, twist: np.ndarray, qdot0: np.ndarray, w_inv: np.ndarray) -> np.ndarray:
    """q̇₀ + W⁻¹Jᵀ y with y the least-squares solution of (JW⁻¹Jᵀ) y = ω − J q̇₀: the
    projection when J W⁻¹ Jᵀ is exactly singular and no damping is allowed."""
    wjt = w_inv[:, None] * jac.T
    y = np.linalg.lstsq(jac @ wjt, twist - jac @ qdot0, rcond=None)[0]
    return qdot0 + wjt @ y


class GradientProjectionResolver(Resolver):
    """The paper's scheme; ``kind`` is "gp" (both criteria) or "gp-sa" (former scheme).

    Built as :class:`~vishard7_qp.resolvers.qp.QPResolver` is, from a config:
    ``resolver.joint_weights`` (W), ``resolver.damping_threshold`` (w₀, below which the
    inverse is damped), ``resolver.damping_max`` (λ_max), ``resolver.damping_length`` (ℓ
    [m] of the discrete-time damping bound; 0 disables it), ``resolver.task`` and
    ``simulation.dt`` [s].

    Args:
        robot: The robot (see :class:`Resolver`).
        preferred: The criteria making q̇₀.
        pairs: Distance pairs.
        config: The configuration (default: ``Config()``).
        kind: Label reported in results ("gp" or "gp-sa").
    """

    def __init__(self, robot: Robot, preferred: PreferredVelocity, pairs: Sequence[DistancePair] = (),
                 config: Config | None = None, *, kind: str = "gp") -> None:
        config = config or Config()
        r = config.resolver
        super().__init__(robot, preferred, pairs, r.joint_weights or None, config.simulation.dt, task=r.task)
        self.config = config
        self.kind = kind
        rate_lin, rate_ang = discrete_time_rates(self.dt, r.damping_length)
        self._prm[kernels.P_THRESH] = r.damping_threshold
        self._prm[kernels.P_LAMMAX] = r.damping_max
        self._prm[kernels.P_RATE_LIN] = rate_lin
        self._prm[kernels.P_RATE_ANG] = rate_ang

    def _resolve(self, q: np.ndarray, twist: np.ndarray, jac: np.ndarray) -> StepResult:
        record = np.empty(self._record_size) if self._keep_record else self._no_record
        code, eq, _violation, _active, change = self._tick(q, twist, record)
        if code == _BAD_INPUT:
            self._refuse_input(q, twist)
        twist = self._twist  # (the tick's copy)
        lam = self._info[_LAM]
        if lam == 0.0:
            return self._result(None, eq, Status.SOLVED, _GP, change=change, record=record)
        if math.isnan(lam):  # even the damped matrix was singular (λ_max = 0): least squares
            qdot = least_squares(jac, twist, self._V[kernels.V_QDOT0], self._V[kernels.V_WINV])
            return self._result(qdot, float(np.abs(jac @ qdot - twist).max()), Status.DAMPED, detail("least squares"))
        return self._result(None, eq, Status.DAMPED, _DAMPED, float(lam), change=change, record=record)
