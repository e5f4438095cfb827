"""The QP reduced to the null space of the task: q̇ = q̇_gp + N t, t ∈ R^k, a problem in k
variables with no equality (solved here by :mod:`.active_set` for k > 1, handed to the
general backends as it is). Its scaled form is the priority order's levels 4-5
(:func:`.relaxation.scaled_task_solve`, on :func:`null_basis`).

Python side: :mod:`vishard7_qp.qp.problem`, :mod:`vishard7_qp.qp.backends`.
"""

from __future__ import annotations

import math

import numpy as np

from .common import V_GP, V_LB, V_UB, V_W, V_WINV, _kernel, copy_into
from .projection import _column_solve
from .active_set import _scaled_qp, das_work_size, dual_active_set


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
