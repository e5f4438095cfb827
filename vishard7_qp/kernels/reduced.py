"""The QP reduced to the null space of the task: q̇ = q̇_gp + N t, t ∈ R^k, a problem in k
variables with no equality (solved here by :mod:`.active_set` for k > 1, handed to the
general backends as it is), and its scaled form.

Python side: :mod:`vishard7_qp.qp.problem`, :mod:`vishard7_qp.qp.backends`.
"""

from __future__ import annotations

import math

import numpy as np

from .common import ACCEPT_TOL, V_GP, V_LB, V_QP0, V_UB, V_W, V_WINV, _kernel, copy_into
from .projection import _column_solve, residuals, task_point
from .active_set import _scaled_qp, das_work_size, dual_active_set

@_kernel
def scaled_reduced_solve(jac, twist, V, GH, lb, ub, Lf, rho, out):
    """The scaled task (docs/formulation.md §6) for a null space of k > 1 dimensions:
    J q̇ = S ω with S scaling the linear part (and the angular part, for a pose task)
    by s ∈ [0, 1]; every such q̇ is c₀ + A s + N t (c₀ the task-only optimum for ω = 0,
    A's columns the optimum's change per unit of each scale, N a W-orthonormal basis of
    the null space), and the cost ½|q̇ − q̇₀|²_W + ½ρ Σ (1 − s_i)²|ω_i|² is
    ½|c₀ − q̇₀ + A s|²_W + ½|t|² + ½ρ Σ (1 − s_i)²|ω_i|² (c₀ − q̇₀ and A are
    W-orthogonal to N): a QP in (s, t) with the rows, the bounds and 0 ≤ s ≤ 1, by
    :func:`dual_active_set`. Standing still (s = 0) is in it whenever it meets every row
    and bound. Returns (solved, s_lin, s_ang); ``out`` gets q̇."""
    m, nv = jac.shape
    k = nv - m
    parts = 2 if m == 6 else 1
    n = parts + k
    N = np.empty((nv, k))
    null_basis(jac, V[V_WINV], V[V_W], Lf, N)
    c0 = np.empty(nv)
    zero = np.zeros(m)
    task_point(jac, zero, V[V_QP0], V[V_WINV], Lf, 1.0, 1.0, c0)
    A = np.zeros((nv, parts))
    norms = np.zeros(parts)
    part = np.zeros(m)
    col = np.empty(nv)
    still = np.zeros(nv)
    for p in range(parts):  # a_p = W⁻¹JᵀM ω_p: the task-only optimum's change per unit of s_p
        for i in range(m):
            inside = parts == 1 or ((i < 3) if p == 0 else (i >= 3))
            part[i] = twist[i] if inside else 0.0
            if inside:
                norms[p] += twist[i] * twist[i]
        task_point(jac, part, still, V[V_WINV], Lf, 1.0, 1.0, col)
        for c in range(nv):
            A[c, p] = col[c]
    # H = [AᵀWA + diag(ρ|ω_i|²), 0; 0, I], f = [Aᵀ W (c₀ − q̇₀) − ρ|ω_i|², 0]
    H = np.zeros((n, n))
    f = np.zeros(n)
    for a in range(parts):
        for b in range(parts):
            s = 0.0
            for c in range(nv):
                s += A[c, a] * V[V_W, c] * A[c, b]
            H[a, b] = s
        H[a, a] += rho * norms[a] + 1e-12
        s = 0.0
        for c in range(nv):
            s += A[c, a] * V[V_W, c] * (c0[c] - V[V_QP0, c])
        f[a] = s - rho * norms[a]
    for j in range(k):
        H[parts + j, parts + j] = 1.0
    # q̇(x) = c₀ + B x, B = [A N]: the rows and bounds in x, and 0 ≤ s ≤ 1
    B = np.empty((nv, n))
    for c in range(nv):
        for a in range(parts):
            B[c, a] = A[c, a]
        for j in range(k):
            B[c, parts + j] = N[c, j]
    x = np.zeros(n)
    status = _affine_qp(H, f, c0, B, GH, lb, ub, parts, x, out, False)
    ok = status == 0
    for c in range(nv):
        ok = ok and math.isfinite(out[c])
    if ok:
        _g, ineq, bnd = residuals(jac, twist, GH, lb, ub, out)
        ok = ineq <= ACCEPT_TOL and bnd <= ACCEPT_TOL
    return ok, x[0], (x[1] if parts == 2 else 1.0)


@_kernel
def null_basis(jac, w_inv, w, Lf, N):
    """N (nv x k, k = nv − m): a W-orthonormal basis of the null space of J (full row
    rank; Lf the factor of JW⁻¹Jᵀ): the columns of the W-orthogonal projector
    P = I − W⁻¹JᵀM J (M = (JW⁻¹Jᵀ)⁻¹) by Gram-Schmidt in the metric W, the largest
    remaining column first."""
    m, nv = jac.shape
    k = nv - m
    P = np.empty((nv, nv))
    rhs = np.empty(m)
    y = np.empty(m)
    for i in range(nv):
        _column_solve(Lf, jac, i, rhs, y)
        for c in range(nv):
            s = 0.0
            for r in range(m):
                s += jac[r, c] * y[r]
            P[c, i] = (1.0 if c == i else 0.0) - w_inv[c] * s
    used = np.zeros(nv, dtype=np.bool_)
    for j in range(k):
        best, bi = -1.0, 0
        for i in range(nv):
            if not used[i]:
                s = 0.0
                for c in range(nv):
                    s += w[c] * P[c, i] * P[c, i]
                if s > best:
                    best, bi = s, i
        used[bi] = True
        norm = math.sqrt(best)
        for c in range(nv):
            N[c, j] = P[c, bi] / norm
        for i in range(nv):  # the other columns W-orthogonal to this one
            if not used[i]:
                s = 0.0
                for c in range(nv):
                    s += w[c] * N[c, j] * P[c, i]
                for c in range(nv):
                    P[c, i] -= s * N[c, j]


@_kernel
def reduced_rows(GH, lb, ub, qgp, N, Gt, ht):
    """The hard QP's rows and bounds in t, q̇ = q̇_gp + N t: Gt t ≤ ht with the damper rows
    first (G N t ≤ h − G q̇_gp; an inactive row keeps h = +inf and a zero row), then the
    bounds (N t ≤ ub − q̇_gp, −N t ≤ q̇_gp − lb). Gt (m + 2 nv, k), ht (m + 2 nv,)."""
    nv, k = N.shape
    rows = GH.shape[0]
    for r in range(rows):
        h = GH[r, nv]
        if h < math.inf:
            g = h
            for c in range(nv):
                g -= GH[r, c] * qgp[c]
            ht[r] = g
            for j in range(k):
                s = 0.0
                for c in range(nv):
                    s += GH[r, c] * N[c, j]
                Gt[r, j] = s
        else:
            ht[r] = math.inf
            for j in range(k):
                Gt[r, j] = 0.0
    for c in range(nv):
        for j in range(k):
            Gt[rows + c, j] = N[c, j]
            Gt[rows + nv + c, j] = -N[c, j]
        ht[rows + c] = ub[c] - qgp[c]
        ht[rows + nv + c] = qgp[c] - lb[c]


@_kernel
def reduced_problem(jac, V, Lf, GH, N, Gt, ht):
    """The tick's hard QP in t for a general backend, in one call: N (:func:`null_basis`),
    the rows Gt t ≤ ht (:func:`reduced_rows`, about q̇_gp = V[V_GP]) and the box on t
    (:func:`reduced_box`, returned)."""
    null_basis(jac, V[V_WINV], V[V_W], Lf, N)
    reduced_rows(GH, V[V_LB], V[V_UB], V[V_GP], N, Gt, ht)
    return reduced_box(V[V_W], V[V_LB], V[V_UB], V[V_GP])


@_kernel
def reduced_box(w, lb, ub, qgp):
    """A bound on |t| that no feasible t reaches (N W-orthonormal: |t| = |N t|_W, and
    |N t| within the bounds' widths), for the backends that want finite bounds."""
    s = 0.0
    for c in range(qgp.shape[0]):
        reach = max(abs(ub[c] - qgp[c]), abs(lb[c] - qgp[c]))
        s += w[c] * reach * reach
    return 2.0 * math.sqrt(s) + 1.0


@_kernel
def _affine_qp(H, f, base, B, GH, lb, ub, parts, x, out, scaled):
    """min ½ xᵀHx + fᵀx over q̇ = base + B x subject to the rows and bounds
    (:func:`reduced_rows`) and 0 ≤ x_p ≤ 1 for the first ``parts`` variables (the task's
    scales), by :func:`dual_active_set` — with Jacobi scaling and unit rows where
    ``scaled`` (:func:`.active_set._scaled_qp`) — (H, f are overwritten); out = base + B x.
    Returns the solver's status (0: solved)."""
    nv, n = B.shape
    total = GH.shape[0] + 2 * nv
    rows = total + 2 * parts
    buf = np.zeros(total * n + total + rows * n + rows)  # (one allocation for Gt, ht, C, b)
    a = total * n
    Gt, ht = buf[:a].reshape((total, n)), buf[a:a + total]
    a += total
    C, b = buf[a:a + rows * n].reshape((rows, n)), buf[a + rows * n:]
    reduced_rows(GH, lb, ub, base, B, Gt, ht)
    nc = 0
    for r in range(total):
        if ht[r] < math.inf:  # C x ≥ b: −Gt x ≥ −ht
            for j in range(n):
                C[nc, j] = -Gt[r, j]
            b[nc] = -ht[r]
            nc += 1
    for p in range(parts):  # s ≥ 0, −s ≥ −1
        C[nc, p], b[nc] = 1.0, 0.0
        C[nc + 1, p], b[nc + 1] = -1.0, -1.0
        nc += 2
    if scaled:
        status = _scaled_qp(H, f, C, b, nc, x)
    else:
        u = np.zeros(n + 1)
        active = np.zeros(n + 1, dtype=np.int64)
        work = np.empty(das_work_size(n, nc))
        status, _ = dual_active_set(H, f, C, b, nc, x, u, active, work)
    for c in range(nv):
        s = base[c]
        for j in range(n):
            s += B[c, j] * x[j]
        out[c] = s
    return status


@_kernel
def _meets(GH, lb, ub, x):
    """Whether x meets every active row (G x ≤ h) and bound exactly."""
    nv = x.shape[0]
    for c in range(nv):
        if x[c] < lb[c] or x[c] > ub[c]:
            return False
    for r in range(GH.shape[0]):
        h = GH[r, nv]
        if h < math.inf:
            g = 0.0
            for c in range(nv):
                g += GH[r, c] * x[c]
            if g > h:
                return False
    return True


@_kernel
def reduced_solve(jac, qgp, w_inv, w, Lf, GH, lb, ub, out):
    """The hard QP for a null space of k = nv − m > 1 dimensions, reduced to t ∈ R^k:
    every q̇ with J q̇ = ω is q̇_gp + N t (q̇_gp the task-only optimum, N a W-orthonormal
    basis of the null space, :func:`null_basis`), and ½|q̇ − q̇₀|²_W = ½|t|² + const
    (q̇_gp − q̇₀ = W⁻¹Jᵀy is W-orthogonal to N t): min ½|t|² s.t. the rows of
    :func:`reduced_rows` — k variables, no equality, by :func:`dual_active_set`.
    ``out`` gets q̇; returns whether it was solved (False: infeasible)."""
    m, nv = jac.shape
    k = nv - m
    if _meets(GH, lb, ub, qgp):  # t = 0, the unconstrained optimum, is feasible: no basis needed
        copy_into(out, qgp)
        return True
    N = np.empty((nv, k))
    null_basis(jac, w_inv, w, Lf, N)
    t = np.zeros(k)
    status = _affine_qp(np.eye(k), np.zeros(k), qgp, N, GH, lb, ub, 0, t, out, False)
    return status == 0
