"""A compiled dual active-set solver (Goldfarb-Idnani) for the small QPs of a tick, and
the soft-task solve built on it.
"""

from __future__ import annotations

import math

import numpy as np

from .common import ACCEPT_TOL, V_QP0, V_W, _kernel, copy_into
from .projection import _cholesky, residuals

#: How far [in the rows' own units, after scaling] a retried solve may step over a row.
FEAS_MARGIN = 1e-9

# --- the soft-task problem: a compiled dual active-set solver ----------------------

@_kernel
def _givens(a, b):
    """(c, s, r) with [c s; -s c] [a; b] = [r; 0]."""
    if b == 0.0:
        return 1.0, 0.0, a
    r = math.sqrt(a * a + b * b)
    return a / r, b / r, r

@_kernel
def das_work_size(n, nc):
    """Floats of ``work`` with which :func:`dual_active_set` of n variables and nc
    constraints allocates nothing: its own n, then J and R (n x n each), d, z, r (n
    each) and the constraints' inactive marks (nc)."""
    return 4 * n + 2 * n * n + nc


@_kernel
def dual_active_set(Hf, f, C, b, nc, x, u, active, work):
    """min ½ xᵀHx + fᵀx s.t. C[i]·x ≥ b[i] (i < nc), H symmetric positive definite
    (n x n): the dual active-set method of Goldfarb and Idnani (Math. Prog. 27, 1983),
    as in quadprog. It starts at the unconstrained minimum and adds the most violated
    constraint, dropping those whose multiplier would turn negative, with J = L⁻ᵀQ and
    the upper triangular R kept by Givens rotations; it ends in finitely many steps and
    proves infeasibility when a violated constraint can be met by no step. Hf: H,
    overwritten by its Cholesky factor; u, active (n + 1,): multipliers and indices of
    the active constraints; work (n,) at least, and with :func:`das_work_size` floats
    the method's other arrays are views of it (no allocation: ~45 ns each here, five
    of them a call otherwise). Returns (status, iterations): 0 solved, 1 infeasible,
    2 iteration limit, 3 H not positive definite."""
    n = x.shape[0]
    if not _cholesky(Hf, Hf):  # H = L Lᵀ in place (it reads only what it has not yet written)
        return 3, 0
    if work.shape[0] >= das_work_size(n, nc):
        a = 4 * n + 2 * n * n
        J, R = work[n:n + n * n].reshape((n, n)), work[n + n * n:n + 2 * n * n].reshape((n, n))
        d, z, r, inactive = work[a - 3 * n:a - 2 * n], work[a - 2 * n:a - n], work[a - n:a], work[a:a + nc]
    else:
        J, R = np.empty((n, n)), np.empty((n, n))
        d, z, r, inactive = np.empty(n), np.empty(n), np.empty(n), np.empty(nc)
    J[:, :] = 0.0
    R[:, :] = 0.0
    d[:] = 0.0
    z[:] = 0.0
    r[:] = 0.0
    inactive[:] = 1.0  # 1: not in the active set
    # J = L^-T (upper triangular): solve Lᵀ J = I, row by row from the last (a row's
    # divisions are independent and overlap; the same operations as column by column)
    for i in range(n - 1, -1, -1):
        dii = Hf[i, i]
        for c in range(n):
            s = 1.0 if i == c else 0.0
            for k in range(i + 1, n):
                s -= Hf[k, i] * J[k, c]
            J[i, c] = s / dii
    # unconstrained minimum x = −H⁻¹ f = −J Jᵀ f
    for i in range(n):
        s = 0.0
        for k in range(n):
            s += J[k, i] * f[k]
        work[i] = s
    for i in range(n):
        s = 0.0
        for k in range(n):
            s += J[i, k] * work[k]
        x[i] = -s
    q = 0
    iters = 0
    while True:
        # most violated constraint
        p, worst = -1, 0.0
        for i in range(nc):
            if inactive[i] != 0.0:
                s = -b[i]
                for k in range(n):
                    s += C[i, k] * x[k]
                scale = 1.0 + abs(b[i])
                if s < -1e-12 * scale and s / scale < worst:
                    worst, p = s / scale, i
        if p < 0:
            return 0, iters
        sp = -b[p]
        for k in range(n):
            sp += C[p, k] * x[k]
        u[q] = 0.0  # multiplier of p (slot q)
        while True:
            iters += 1
            if iters > 10 * (nc + n) + 50:
                return 2, iters
            # d = Jᵀ n_p
            for i in range(n):
                s = 0.0
                for k in range(n):
                    s += J[k, i] * C[p, k]
                d[i] = s
            # z = J[:, q:] d[q:]
            for i in range(n):
                s = 0.0
                for k in range(q, n):
                    s += J[i, k] * d[k]
                z[i] = s
            # r = R⁻¹ d[:q]
            for i in range(q - 1, -1, -1):
                s = d[i]
                for k in range(i + 1, q):
                    s -= R[i, k] * r[k]
                r[i] = s / R[i, i]
            # partial (dual) step
            t1, l = math.inf, -1
            for j in range(q):
                if r[j] > 0.0 and u[j] / r[j] < t1:
                    t1, l = u[j] / r[j], j
            zn = 0.0
            for k in range(n):
                zn += z[k] * C[p, k]
            zz = 0.0
            for k in range(n):
                zz += z[k] * z[k]
            t2 = -sp / zn if zz > 1e-24 and zn > 0.0 else math.inf
            t = min(t1, t2)
            if t == math.inf:
                return 1, iters
            if t2 == math.inf:  # dual step only: drop l, keep p (its multiplier moves down a slot)
                for j in range(q):
                    u[j] -= t * r[j]
                u[q] += t
                ul = u[q]
                _drop(J, R, u, active, inactive, l, q, n)
                q -= 1
                u[q] = ul
                continue
            for k in range(n):
                x[k] += t * z[k]
            for j in range(q):
                u[j] -= t * r[j]
            u[q] += t
            sp += t * zn
            if t == t2:  # full step: p joins the active set
                # Givens on d[q:] so that only d[q] stays, applied to J's columns
                for j in range(n - 1, q, -1):
                    c, s, rr = _givens(d[j - 1], d[j])
                    d[j - 1], d[j] = rr, 0.0
                    for i in range(n):
                        a1, a2 = J[i, j - 1], J[i, j]
                        J[i, j - 1] = c * a1 + s * a2
                        J[i, j] = -s * a1 + c * a2
                for i in range(q + 1):
                    R[i, q] = d[i]
                active[q] = p
                inactive[p] = 0.0
                q += 1
                break
            # partial step: drop l, keep p
            ul = u[q]
            _drop(J, R, u, active, inactive, l, q, n)
            q -= 1
            u[q] = ul


@_kernel
def _drop(J, R, u, active, inactive, l, q, n):
    """Remove active constraint l (of q) from the factorisation (R upper q x q, J)."""
    inactive[active[l]] = 1.0
    for j in range(l, q - 1):
        active[j] = active[j + 1]
        u[j] = u[j + 1]
        for i in range(q):
            R[i, j] = R[i, j + 1]
    for i in range(q):
        R[i, q - 1] = 0.0
    # restore upper triangular: rows j, j+1 for columns j..q-2
    for j in range(l, q - 1):
        c, s, rr = _givens(R[j, j], R[j + 1, j])
        R[j, j], R[j + 1, j] = rr, 0.0
        for k in range(j + 1, q - 1):
            a1, a2 = R[j, k], R[j + 1, k]
            R[j, k] = c * a1 + s * a2
            R[j + 1, k] = -s * a1 + c * a2
        for i in range(n):
            a1, a2 = J[i, j], J[i, j + 1]
            J[i, j] = c * a1 + s * a2
            J[i, j + 1] = -s * a1 + c * a2


@_kernel
def _put_rows(GH, C, b, nc):
    """The active rows G q̇ ≤ h of GH (finite h) as −G q̇ ≥ −h into C[nc:], b[nc:]
    (the first nv columns of C, which must be zero beyond them); returns the next
    free row."""
    nv = GH.shape[1] - 1
    for r in range(GH.shape[0]):
        if GH[r, nv] < math.inf:
            for k in range(nv):
                C[nc, k] = -GH[r, k]
            b[nc] = -GH[r, nv]
            nc += 1
    return nc


@_kernel
def _put_bounds(lb, ub, C, b, nc):
    """lb ≤ q̇ ≤ ub as q̇_k ≥ lb_k, −q̇_k ≥ −ub_k into C[nc:], b[nc:] (rows of C zero
    on entry); returns the next free row."""
    for k in range(lb.shape[0]):
        C[nc, k] = 1.0
        b[nc] = lb[k]
        C[nc + 1, k] = -1.0
        b[nc + 1] = -ub[k]
        nc += 2
    return nc


@_kernel
def _task_block(jac, V, rho, H, f):
    """The q̇ block of a soft or give-way task's cost ½|q̇ − q̇₀|²_W + ½ρ|J q̇ − …|²:
    H[:nv, :nv] = ρ JᵀJ + W and f[:nv] = −W q̇₀ (W = V[V_W], q̇₀ = V[V_QP0]); the
    terms in the task's target are the caller's."""
    m, nv = jac.shape
    for i in range(nv):
        for j in range(i + 1):
            s = 0.0
            for k in range(m):
                s += jac[k, i] * jac[k, j]
            H[i, j] = rho * s
            H[j, i] = rho * s
        H[i, i] += V[V_W, i]
        f[i] = -V[V_W, i] * V[V_QP0, i]


@_kernel
def soft_solve(jac, twist, V, GH, lb, ub, rho, out):
    """The relaxed (soft-task) QP: min ½|q̇ − q̇₀|²_W + ½ρ|Jq̇ − ω|² s.t. Gq̇ ≤ h (active
    rows), lb ≤ q̇ ≤ ub, q̇₀ = V[V_QP0], W = V[V_W], by :func:`dual_active_set`.
    Returns (solved, |Jq̇ − ω|∞, max(Gq̇ − h), max(lb − q̇, q̇ − ub)); ``out`` gets q̇."""
    m, nv = jac.shape
    H = np.empty((nv, nv))
    f = np.empty(nv)
    _task_block(jac, V, rho, H, f)
    for i in range(nv):
        s = 0.0
        for k in range(m):
            s += jac[k, i] * twist[k]
        f[i] -= rho * s
    rows = GH.shape[0]
    C = np.zeros((rows + 2 * nv, nv))
    b = np.empty(rows + 2 * nv)
    nc = _put_rows(GH, C, b, 0)
    nc = _put_bounds(lb, ub, C, b, nc)
    u = np.zeros(nv + 1)
    active = np.zeros(nv + 1, dtype=np.int64)
    work = np.empty(das_work_size(nv, nc))
    status, _ = dual_active_set(H, f, C, b, nc, out, u, active, work)
    eq, ineq, bnd = residuals(jac, twist, GH, lb, ub, out)
    ok = status == 0 and ineq <= ACCEPT_TOL and bnd <= ACCEPT_TOL
    for k in range(nv):
        ok = ok and math.isfinite(out[k])
    return ok, eq, ineq, bnd


@_kernel
def _scaled_qp(H, f, C, b, nc, x):
    """min ½xᵀHx + fᵀx s.t. C[:nc] x ≥ b[:nc] by :func:`dual_active_set`, with Jacobi
    scaling (d_i = √H_ii) and unit rows — near a singular posture H spans many decades,
    which otherwise reads as infeasible — and once more with FEAS_MARGIN where it does
    (two bounds leaving one point). H, f, C, b are overwritten. Returns the status."""
    n = x.shape[0]
    # one buffer: the scaling d, the copy H0, the multipliers u and dual_active_set's work
    buf = np.empty(n + n * n + n + 1 + das_work_size(n, nc))
    d, H0, u, work = buf[:n], buf[n:n + n * n].reshape((n, n)), buf[n + n * n:2 * n + n * n + 1], buf[2 * n + n * n + 1:]
    for i in range(n):
        d[i] = math.sqrt(H[i, i]) if H[i, i] > 0.0 else 1.0
    # (zero entries are skipped: ±0 divided stays ±0 and adds 0 to a norm, so the result
    # is the same bit for bit; most of a level's rows are sparse — a bound has one entry,
    # a link-4 damper row three or four of seven — and the divisions are most of the cost)
    for i in range(n):
        f[i] /= d[i]
        for j in range(n):
            if H[i, j] != 0.0:
                H[i, j] /= d[i] * d[j]
    for r in range(nc):
        norm = 0.0
        for i in range(n):
            c = C[r, i]
            if c != 0.0:
                c /= d[i]
                C[r, i] = c
                norm += c * c
        if norm > 0.0:
            norm = math.sqrt(norm)
            for i in range(n):
                if C[r, i] != 0.0:
                    C[r, i] /= norm
            b[r] /= norm
    for i in range(n):
        copy_into(H0[i], H[i])
    u[:] = 0.0
    active = np.zeros(n + 1, dtype=np.int64)
    status, _ = dual_active_set(H, f, C, b, nc, x, u, active, work)
    if status == 1:
        for r in range(nc):
            b[r] -= FEAS_MARGIN
        for i in range(n):
            copy_into(H[i], H0[i])
        u[:] = 0.0
        active[:] = 0
        status, _ = dual_active_set(H, f, C, b, nc, x, u, active, work)
    for i in range(n):
        x[i] /= d[i]
    return status
