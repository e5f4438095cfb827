"""The weighted QP of one tick (SPEC.md section 4), built apart from solving it.

    minimise    ½ (q̇ − q̇₀)ᵀ W (q̇ − q̇₀)
    subject to  J q̇ = ω                  (hard task)
                G q̇ ≤ h                  (velocity dampers; inactive rows h = +inf)
                lb ≤ q̇ ≤ ub              (joint position limits over one tick, speed limits)

The relaxed (soft-task) problem replaces the equality by a slack s = J q̇ − ω of weight
ρ, eliminated: minimise ½ (q̇ − q̇₀)ᵀ W (q̇ − q̇₀) + ½ ρ |J q̇ − ω|², same G, h, bounds.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .constraints import Bounds, Constraint

__all__ = ["QPProblem", "Residuals", "build_qp", "relax"]


class Residuals(NamedTuple):
    """How well a candidate x meets a problem's constraints (all ≤ 0 or small = good).

    Attributes:
        equality: |A x − b|∞ (0 for a problem without equality).
        inequality: max(G x − h) over active rows (−inf if none).
        bounds: max(lb − x, x − ub).
    """

    equality: float
    inequality: float
    bounds: float

    def ok(self, tol: float) -> bool:
        """True when every residual is within ``tol``."""
        return self.equality <= tol and self.inequality <= tol and self.bounds <= tol


class QPProblem(NamedTuple):
    """min ½ xᵀ P x + qᵀ x  s.t.  A x = b, G x ≤ h, lb ≤ x ≤ ub.

    Attributes:
        P: (n, n). q: (n,). A: (6, n) or None (relaxed). b: (6,) or None.
        G: (m, n). h: (m,) with +inf for inactive rows. lb, ub: (n,).
        names: label of each G row. relaxed: True for the soft-task problem.
    """

    P: np.ndarray
    q: np.ndarray
    A: np.ndarray | None
    b: np.ndarray | None
    G: np.ndarray
    h: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    names: tuple[str, ...]
    relaxed: bool = False

    def residuals(self, x: np.ndarray) -> Residuals:
        """Residuals of x against this problem's constraints.

        Inactive rows (h = +inf) give −inf in G x − h and so never count.
        """
        eq = 0.0 if self.A is None else max(map(abs, (self.A @ x - self.b).tolist()))
        ineq = max((self.G @ x - self.h).tolist()) if self.h.size else -math.inf
        bnd = max(max((self.lb - x).tolist()), max((x - self.ub).tolist()))
        return Residuals(eq, ineq, bnd)

    def objective(self, x: np.ndarray) -> float:
        """½ xᵀ P x + qᵀ x."""
        return float(0.5 * x @ self.P @ x + self.q @ x)

    def active_inequalities(self) -> tuple[np.ndarray, np.ndarray]:
        """(G, h) restricted to the active rows (finite h)."""
        mask = np.isfinite(self.h)
        return self.G[mask], self.h[mask]


def build_qp(weights: np.ndarray, qdot0: np.ndarray, jac: np.ndarray, twist: np.ndarray,
             inequalities: Constraint, bounds: Bounds, P: np.ndarray | None = None) -> QPProblem:
    """The hard-task QP: P = W, q = −W q̇₀, A = J, b = ω.

    ``P`` may pass a ready ``np.diag(weights)`` (constant across ticks) to save its
    construction; it is not copied, so it must not be modified afterwards.
    """
    if P is None:
        P = np.diag(weights)
    return QPProblem(P, -weights * qdot0, jac, twist, inequalities.G, inequalities.h,
                     bounds.lb, bounds.ub, inequalities.names)


def relax(problem: QPProblem, slack_weight: float) -> QPProblem:
    """The soft-task version: adds ½ ρ |A x − b|² to the cost and drops A x = b."""
    if problem.A is None:
        return problem
    if not (slack_weight > 0.0 and math.isfinite(slack_weight)):
        raise ValueError(f"slack_weight must be a positive number, got {slack_weight!r}")
    A, b = problem.A, problem.b
    P = problem.P + slack_weight * (A.T @ A)
    q = problem.q - slack_weight * (A.T @ b)
    return problem._replace(P=P, q=q, A=None, b=None, relaxed=True)
