"""The weighted QP of one tick (docs/formulation.md §5), built apart from solving it.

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

from ..errors import InputError

__all__ = ["QPProblem", "Residuals", "bound_row_names", "relax", "scale_task"]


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


def _check_weight(slack_weight: float) -> None:
    if not (slack_weight > 0.0 and math.isfinite(slack_weight)):
        raise InputError("slack_weight", f"must be a positive finite number, got {slack_weight!r}")


_BOUND_ROW_NAMES: dict[int, tuple[str, ...]] = {}


def bound_row_names(n: int) -> tuple[str, ...]:
    """Labels of the rows that carry the bounds of n variables (made once per n)."""
    names = _BOUND_ROW_NAMES.get(n)
    if names is None:
        names = _BOUND_ROW_NAMES[n] = tuple(f"upper bound {i}" for i in range(n)) + tuple(
            f"lower bound {i}" for i in range(n))
    return names


def relax(problem: QPProblem, slack_weight: float) -> QPProblem:
    """The soft-task version: adds ½ ρ |A x − b|² to the cost and drops A x = b."""
    if problem.A is None:
        return problem
    _check_weight(slack_weight)
    A, b = problem.A, problem.b
    P = problem.P + slack_weight * (A.T @ A)
    q = problem.q - slack_weight * (A.T @ b)
    return problem._replace(P=P, q=q, A=None, b=None, relaxed=True)


def scale_task(problem: QPProblem, slack_weight: float, change_weight: float = 0.0,
               last: np.ndarray | None = None) -> QPProblem:
    """The scaled-task version (docs/formulation.md §6), in the variables (q̇, s) with
    s = (s_v, s_w) (or s_v alone for a task of other than 6 rows): A q̇ − S s = 0,
    S = [(v, 0), (0, w)], 0 ≤ s ≤ 1, cost ½ q̇ᵀPq̇ + qᵀq̇ + ½ρ Σ (1 − s_i)² |part_i|² —
    the same rows G q̇ ≤ h. A part with no command gets s_i pinned by ½ s_i² − s_i (it
    moves nothing). With ``last`` (the previous tick's q̇ of the same motion) the
    least-change term ½μ|q̇ − last|²_P, μ = ``change_weight``, is added. The problem the
    compiled tick solves by its structure, posed whole for an independent solver
    (x[:nv] is q̇)."""
    if problem.A is None:
        raise InputError("problem", "has no task equality to scale (already relaxed)")
    _check_weight(slack_weight)
    if not (change_weight >= 0.0 and math.isfinite(change_weight)):
        raise InputError("change_weight", f"must be a finite number >= 0, got {change_weight!r}")
    if last is not None and change_weight > 0.0:
        problem = problem._replace(P=(1.0 + change_weight) * problem.P,
                                   q=problem.q - change_weight * (problem.P @ np.asarray(last, float)))
    A, b = problem.A, problem.b
    m, n = A.shape
    parts = [(0, 3), (3, 6)] if m == 6 else [(0, m)]
    p = len(parts)
    S = np.zeros((m, p))
    P = np.zeros((n + p, n + p))
    q = np.zeros(n + p)
    P[:n, :n] = problem.P
    q[:n] = problem.q
    for i, (lo, hi) in enumerate(parts):
        S[lo:hi, i] = b[lo:hi]
        norm2 = float(b[lo:hi] @ b[lo:hi])
        if norm2 > 1e-24:
            P[n + i, n + i] = slack_weight * norm2
            q[n + i] = -slack_weight * norm2
        else:
            P[n + i, n + i], q[n + i] = 1.0, -1.0
    G = np.hstack((problem.G, np.zeros((problem.G.shape[0], p))))
    return QPProblem(P, q, np.hstack((A, -S)), np.zeros(m), G, problem.h.copy(),
                     np.concatenate((problem.lb, np.zeros(p))), np.concatenate((problem.ub, np.ones(p))),
                     problem.names, relaxed=True)
