"""Test oracles: the textbook forms that the compiled tick must agree with, written
plainly (not used by the library)."""

from __future__ import annotations

import math

import numpy as np

from vishard7_qp import kernels
from vishard7_qp.errors import ConfigError, InputError
from vishard7_qp.qp.problem import QPProblem, bound_row_names
from vishard7_qp.resolvers.gradient_projection import discrete_time_rates, least_squares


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


def projector(resolver) -> TaskProjector:
    """The task projection with a gradient-projection resolver's own W, damping and dt."""
    r = resolver.config.resolver
    return TaskProjector(resolver.weights, r.damping_threshold, r.damping_max, r.damping_length, resolver.dt)


def reduce_to_nullspace(problem: QPProblem, basis: np.ndarray, particular: np.ndarray) -> QPProblem:
    """The hard problem in t ∈ R^k, x = ``particular`` + ``basis`` t (A particular = b,
    A basis = 0; docs/formulation.md §5.1): P_t = NᵀPN, q_t = Nᵀ(P x_p + q), no
    equality, the rows G N t ≤ h − G x_p and the bounds on x as rows ±N t ≤ ...; t is
    bounded by a box that no feasible t reaches (|t|² ≤ |N t|²_P / λ_min(NᵀPN), |N t|
    within the bounds' widths), so that every backend gets finite bounds. Smaller than
    the problem in x (k variables instead of n, no equality) and better conditioned."""
    if problem.A is None:
        raise InputError("problem", "has no task equality to reduce (already relaxed)")
    N = np.asarray(basis, dtype=float)
    xp = np.asarray(particular, dtype=float)
    n, k = N.shape
    if n != problem.P.shape[0] or xp.shape != (n,):
        raise InputError("basis", f"expected ({problem.P.shape[0]}, k) and a particular solution of "
                                  f"{problem.P.shape[0]}, got {N.shape} and {xp.shape}")
    P = N.T @ problem.P @ N
    q = N.T @ (problem.P @ xp + problem.q)
    G = np.vstack([problem.G @ N, N, -N])
    h = np.concatenate([problem.h - problem.G @ xp, problem.ub - xp, xp - problem.lb])
    reach = float(np.sqrt(np.sum(np.maximum(np.abs(problem.ub - xp), np.abs(problem.lb - xp)) ** 2)))
    smallest = float(P[0, 0]) if k == 1 else float(np.linalg.eigvalsh(P)[0])
    bound = 2.0 * reach * math.sqrt(float(np.max(np.diag(problem.P))) / max(smallest, 1e-300)) + 1.0
    return QPProblem(P, q, None, None, G, h, np.full(k, -bound), np.full(k, bound),
                     problem.names + bound_row_names(n))
