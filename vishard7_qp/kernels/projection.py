"""The task projection (paper eqs. 1, 19): q̇ = q̇₀ + W⁻¹Jᵀ(JW⁻¹Jᵀ + λ²I)⁻¹(ω − Jq̇₀),
its damping λ, the null vector of a 6-D task on 7 joints and the structural solve on
the line q̇_gp + t·n, the residuals every solve is checked with.

Python side: :mod:`vishard7_qp.resolvers.gradient_projection`, :class:`~vishard7_qp.qp.backends.NullspaceBackend`.
"""

from __future__ import annotations

import math

import numpy as np

from .common import ACCEPT_TOL, _inline, _kernel

#: Smallest DLS factor λ that is applied (see :func:`damping`).
LAMBDA_MIN = 1e-4

#: Smallest weight ρ of the scaled task on a damped tick (see :func:`damping`): at a
#: singular posture (σ = 0) its bound 4σ²/need² is 0. At 1 (before) the floor undid the
#: bound where joints held by their bounds leave the rest singular (a joint outside its
#: range, the wrist aligned): s_w swung 0.27 ↔ 0.77 and q̇7 ±0.15 rad/s tick to tick
#: (docs/formulation.md §6, item 2).
RHO_MIN = 0.01


# --- task projection (paper eqs. 1, 19) ------------------------------------------

@_inline
def _cholesky(A, Lf):
    """Lower Cholesky factor of A into Lf; False if A is not positive definite."""
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= Lf[j, k] * Lf[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        Lf[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= Lf[i, k] * Lf[j, k]
            Lf[i, j] = s / d
        for i in range(j):
            Lf[i, j] = 0.0
    return True


@_inline
def _chol_solve(Lf, b, x):
    n = b.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= Lf[i, k] * x[k]
        x[i] = s / Lf[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= Lf[k, i] * x[k]
        x[i] = s / Lf[i, i]


@_inline
def _task_step(jac, y, qdot0, w_inv, out):
    """out = q̇₀ + W⁻¹Jᵀ y: the last step of :func:`project` and :func:`task_point`."""
    m, nv = jac.shape
    for k in range(nv):
        s = 0.0
        for i in range(m):
            s += jac[i, k] * y[i]
        out[k] = qdot0[k] + w_inv[k] * s


@_inline
def _column_solve(L, jac, i, rhs, y):
    """y = (L Lᵀ)⁻¹ J[:, i] (L a Cholesky factor, ``rhs`` work space of m floats)."""
    for r in range(jac.shape[0]):
        rhs[r] = jac[r, i]
    _chol_solve(L, rhs, y)


@_inline
def _gram(jac, w, out):
    """out = J diag(w) Jᵀ (m x m)."""
    m, nv = jac.shape
    for i in range(m):
        for j in range(i + 1):
            s = 0.0
            for k in range(nv):
                s += jac[i, k] * w[k] * jac[j, k]
            out[i, j] = s
            out[j, i] = s


@_inline
def _inverse_trace(Lf, X):
    """tr (L Lᵀ)⁻¹ = |L⁻¹|²_F; X (m x m): work space, its lower triangle left holding
    L⁻¹. Row by row (a row's entries are independent, so their divisions overlap), then
    summed column by column: the same operations, in the same order, as one column of
    L⁻¹ at a time."""
    m = Lf.shape[0]
    for i in range(m):
        d = Lf[i, i]
        for j in range(i + 1):
            s = 1.0 if i == j else 0.0
            for k in range(j, i):
                s -= Lf[i, k] * X[k, j]
            X[i, j] = s / d
    total = 0.0
    for j in range(m):
        for i in range(j, m):
            total += X[i, j] * X[i, j]
    return total


@_kernel
def scratch_size(nv):
    """Floats of work space of :func:`project` (a task of ≤ 6 rows) and of
    :func:`null_vector` for nv joints."""
    return max(3 * 36 + 12 + nv, 6 * nv + 12)


@_kernel
def damping(jac, twist, w_inv, avail, manip, ok, Lf, threshold, lam_max, rate_lin, rate_ang, work):
    """The DLS factor λ of a tick: the larger of

    - λ_w = λ_max (1 − w/w₀) while the manipulability w = Π L_ii is below w₀, and
    - λ_r = sqrt(max(0, dt (ℓ |v| + |ω|) − s²)), s² = 1/tr(JW⁻¹Jᵀ)⁻¹ ≤ σ²_min:
      the discrete-time bound. Near a singular direction of J whose singular value
      changes by κ per radian, the projection's q̇ along it has a gain
      κ e/(σ² + λ²) towards the singular posture (e: the twist along that direction);
      one tick of dt steps over it, and q̇ reverses every tick, once that gain
      exceeds 1/dt. σ² + λ² ≥ dt κ e keeps the approach monotone; κ ≤ ℓ for
      translation (``rate_lin`` = dt ℓ) and κ ≤ 1 for rotation (``rate_ang`` = dt).
      Joints that their bounds hold still do not help: s² is that of
      J diag(a²) W⁻¹ Jᵀ, a_k ∈ [0, 1] the share of its speed limit joint k may use
      (``avail``, continuous in q; all 1 gives JW⁻¹Jᵀ's own factor Lf).

    ``ok``: whether Lf is the Cholesky factor of JW⁻¹Jᵀ (False: singular, λ = λ_max
    or λ_r from s² = 0). ``work``: 2 m² + nv floats of work space.

    Returns (λ, ρ): ρ the largest weight of the scaled task (:func:`scaled_task_solve`)
    that the discrete-time bound allows for a task that is shortened but never turned
    (λ_w, a bound on q̇ for damped least squares, does not limit it: the speed limits
    bound the scaled task's q̇): its q̇ along the singular direction is s e/σ with
    s ≈ ρN²/(ρN² + e²/σ²) (N the command's norm), which steps over the singular
    posture unless ρN²(dt κ e − σ²) ≤ e²; the worst e gives ρ ≤ 1/(need − s²) while
    s² ≥ need/2 (then the same as 1/λ_r²) and ρ ≤ 4 s²/need² below it (→ 0 at the
    singular posture: the handle slows down along the whole command instead of
    reversing q̇ every tick). ρ = +inf when λ = 0.
    """
    lam = 0.0
    rho = math.inf
    if not ok or manip < threshold:
        lam = lam_max * (1.0 - manip / threshold) if threshold > 0.0 else 0.0
        if lam > 0.0:
            rho = 1.0 / (lam * lam)
    if rate_lin > 0.0 or rate_ang > 0.0:
        m = twist.shape[0]
        lin, ang = 0.0, 0.0
        if m == 6:
            for i in range(3):
                lin += twist[i] * twist[i]
                ang += twist[3 + i] * twist[3 + i]
            need = rate_lin * math.sqrt(lin) + rate_ang * math.sqrt(ang)
        else:
            for i in range(m):
                lin += twist[i] * twist[i]
            need = rate_lin * math.sqrt(lin)
        a_min = 1.0
        for k in range(avail.shape[0]):
            a_min = min(a_min, avail[k])
        X = work[:m * m].reshape((m, m))
        s2 = 1.0 / _inverse_trace(Lf, X) if ok else 0.0
        # J diag(a²) W⁻¹ Jᵀ ⪰ a_min² JW⁻¹Jᵀ, so its s² ≥ a_min² s²: when that already
        # exceeds the need, the reduced matrix cannot ask for damping (most ticks)
        if a_min < 1.0 and need > a_min * a_min * s2:
            nv = avail.shape[0]
            wa = work[2 * m * m:2 * m * m + nv]
            for k in range(nv):
                wa[k] = w_inv[k] * avail[k] * avail[k]
            Le = work[m * m:2 * m * m].reshape((m, m))
            _gram(jac, wa, Le)
            s2 = 1.0 / _inverse_trace(Le, X) if _cholesky(Le, Le) else 0.0  # (in place: it reads ahead of its writes)
        if need > s2:
            lam = max(lam, math.sqrt(need - s2))
            # the scaled task's weight: its q̇ along a singular direction is s e/σ, and
            # the worst twist component e along it needs ρ ≤ 1/(need − σ²) while
            # σ² ≥ need/2, ρ ≤ 4σ²/need² below (docs/formulation.md §6, item 2)
            rho = min(rho, 1.0 / (need - s2) if 2.0 * s2 >= need else max(4.0 * s2 / (need * need), RHO_MIN))
    # below λ = 1e-4 (ρ = 1/λ² > 1e8) damping changes q̇ by less than the solvers'
    # tolerances but makes the soft problem's Hessian W + ρJᵀJ too ill-conditioned
    if lam < LAMBDA_MIN:
        return 0.0, math.inf
    return lam, rho


@_kernel
def project(jac, twist, qdot0, w_inv, avail, threshold, lam_max, rate_lin, rate_ang, out, Lf, scratch):
    """q̇ = q̇₀ + W⁻¹Jᵀ(JW⁻¹Jᵀ + λ²I)⁻¹(ω − Jq̇₀) into ``out``; Lf: the Cholesky factor
    of JW⁻¹Jᵀ (undamped); λ from :func:`damping` (manipulability w = Π L_ii below w₀,
    or the discrete-time bound). Returns (λ, w); λ = NaN when even the damped matrix
    is singular (the caller then takes least squares). ``scratch``: at least
    :func:`scratch_size` floats of work space (nothing is allocated)."""
    m, nv = jac.shape
    gram = scratch[:m * m].reshape((m, m))
    _gram(jac, w_inv, gram)
    rhs = scratch[m * m:m * m + m]
    for i in range(m):
        s = twist[i]
        for k in range(nv):
            s -= jac[i, k] * qdot0[k]
        rhs[i] = s
    ok = _cholesky(gram, Lf)
    manip = 1.0
    if ok:
        for i in range(m):
            manip *= Lf[i, i]
    else:
        manip = 0.0
    y = scratch[m * m + m:m * m + 2 * m]
    work = scratch[m * m + 2 * m:]
    # (Lf holds a 6 x 6 factor; a task of m < 6 rows uses its leading m x m block)
    lam, rho = damping(jac, twist, w_inv, avail, manip, ok, Lf[:m, :m], threshold, lam_max, rate_lin, rate_ang, work)
    if lam > 0.0 or not ok:
        Ld = work[:m * m].reshape((m, m))  # the damped matrix, factored in place
        for i in range(m):
            for j in range(m):
                Ld[i, j] = gram[i, j]
            Ld[i, i] += lam * lam
        if not _cholesky(Ld, Ld):
            return math.nan, manip, rho
        _chol_solve(Ld, rhs, y)
    else:
        _chol_solve(Lf, rhs, y)
    _task_step(jac, y, qdot0, w_inv, out)
    return lam, manip, rho


@_kernel
def null_vector(jac, w_inv, Lf, n, scratch):
    """Unit vector spanning the null space of J (6 x 7, full rank; Lf: factor of
    JW⁻¹Jᵀ): the largest column of the W-projector I − W⁻¹Jᵀ(JW⁻¹Jᵀ)⁻¹J, projected
    once more to clean its task component (|J n| ~ 1e-16)."""
    m, nv = jac.shape
    Z = scratch[:m * nv].reshape((m, nv))  # L⁻¹ J, row by row: a row's nv divisions are
    for i in range(m):  # independent of each other, so they overlap (column by column
        d = Lf[i, i]  # each waited for the one before; the same operations either way)
        for c in range(nv):
            s = jac[i, c]
            for k in range(i):
                s -= Lf[i, k] * Z[k, c]
            Z[i, c] = s / d
    best, col = -1.0, 0
    for c in range(nv):
        s = 0.0
        for i in range(m):
            s += Z[i, c] * Z[i, c]
        p = 1.0 - w_inv[c] * s
        if p > best:
            best, col = p, c
    for r in range(nv):
        s = 0.0
        for i in range(m):
            s += Z[i, r] * Z[i, col]
        n[r] = (1.0 if r == col else 0.0) - w_inv[r] * s
    jn = scratch[m * nv:m * nv + m]
    y = scratch[m * nv + m:m * nv + 2 * m]
    # n −= W⁻¹Jᵀ(JW⁻¹Jᵀ)⁻¹ J n: the part that still moves the handle, once more
    for i in range(m):
        s = 0.0
        for k in range(nv):
            s += jac[i, k] * n[k]
        jn[i] = s
    _chol_solve(Lf, jn, y)
    for k in range(nv):
        s = 0.0
        for i in range(m):
            s += jac[i, k] * y[i]
        n[k] -= w_inv[k] * s
    norm = 0.0
    for k in range(nv):
        norm += n[k] * n[k]
    norm = math.sqrt(norm)
    for k in range(nv):
        n[k] /= norm


@_kernel
def task_residual(jac, twist, x):
    """|J x − ω|∞."""
    m, nv = jac.shape
    eq = 0.0
    for i in range(m):
        s = -twist[i]
        for k in range(nv):
            s += jac[i, k] * x[k]
        eq = max(eq, abs(s))
    return eq


@_kernel
def residuals(jac, twist, GH, lb, ub, x):
    """(|Jx − ω|∞, max(Gx − h) over active rows, max(lb − x, x − ub))."""
    nv = jac.shape[1]
    eq = task_residual(jac, twist, x)
    ineq = -math.inf
    for r in range(GH.shape[0]):
        h = GH[r, nv]
        if h < math.inf:
            s = -h
            for k in range(nv):
                s += GH[r, k] * x[k]
            ineq = max(ineq, s)
    bnd = -math.inf
    for k in range(nv):
        bnd = max(bnd, lb[k] - x[k], x[k] - ub[k])
    return eq, ineq, bnd


@_kernel
def nullspace_solve(qgp, n, GH, lb, ub, out):
    """The optimum on the task's line q̇ = q̇_gp + t n (q̇_gp the task-only optimum, t = 0):
    t = clamp(0, t_lo, t_hi), t_lo and t_hi from the damper rows and bounds. Returns
    (feasible, t, t_lo, t_hi, active) with ``active`` the constraint that sets t (−1:
    none; r < m: damper row r; m + k: lower bound of joint k; m + nv + k: upper). A
    row along the task (g·n ≈ 0) that q̇_gp breaks makes it infeasible."""
    nv = n.shape[0]
    m = GH.shape[0]
    t_lo, t_hi = -math.inf, math.inf
    i_lo, i_hi = -1, -1
    feasible = True
    for r in range(m):
        h = GH[r, nv]
        if not h < math.inf:
            continue
        a = 0.0
        g0 = 0.0
        gn = 0.0
        for k in range(nv):
            a += GH[r, k] * n[k]
            g0 += GH[r, k] * qgp[k]
            gn += GH[r, k] * GH[r, k]
        rhs = h - g0
        if abs(a) <= 1e-12 * math.sqrt(gn):
            if rhs < -1e-9:
                feasible = False
        elif a > 0.0:
            if rhs / a < t_hi:
                t_hi, i_hi = rhs / a, r
        else:
            if rhs / a > t_lo:
                t_lo, i_lo = rhs / a, r
    for k in range(nv):
        a = n[k]
        lo, hi = lb[k] - qgp[k], ub[k] - qgp[k]
        if abs(a) <= 1e-12:
            if lo > 1e-9 or hi < -1e-9:
                feasible = False
            continue
        if a > 0.0:
            if lo / a > t_lo:
                t_lo, i_lo = lo / a, m + k
            if hi / a < t_hi:
                t_hi, i_hi = hi / a, m + nv + k
        else:
            if hi / a > t_lo:
                t_lo, i_lo = hi / a, m + nv + k
            if lo / a < t_hi:
                t_hi, i_hi = lo / a, m + k
    if t_lo > t_hi:
        feasible = False
    t, active = 0.0, -1
    if t_lo > 0.0:
        t, active = t_lo, i_lo
    elif t_hi < 0.0:
        t, active = t_hi, i_hi
    if not feasible and t_lo > t_hi:  # the least-violating point between them
        t = 0.5 * (t_lo + t_hi)
    for k in range(nv):
        out[k] = qgp[k] + t * n[k]
    return feasible, t, t_lo, t_hi, active


# --- the structural solve of a 6-D task on 7 joints ------------------------------

@_kernel
def structural_solve(jac, twist, qgp, n, GH, lb, ub, out):
    """The hard QP of a 6-D task on 7 joints (formulation §5) on its solution line
    q̇ = q̇_gp + t n (q̇_gp from :func:`project`, n from :func:`null_vector`):
    :func:`nullspace_solve`, then the residuals of its q̇ (into ``out``). The one
    structural path of the tick and of :class:`~vishard7_qp.qp.backends.NullspaceBackend`.

    Returns (accepted: every residual ≤ ACCEPT_TOL, feasible, active, eq, ineq, bnd)."""
    feasible, _t, _t_lo, _t_hi, active = nullspace_solve(qgp, n, GH, lb, ub, out)
    eq, ineq, bnd = residuals(jac, twist, GH, lb, ub, out)
    return eq <= ACCEPT_TOL and ineq <= ACCEPT_TOL and bnd <= ACCEPT_TOL, feasible, active, eq, ineq, bnd


@_kernel
def scaled_task_points(jac, twist, qdot0, w_inv, Lf, parts, c0, B, work):
    """The scaled task's points in one pass: c0 = :func:`task_point` at scales (0, 0) from
    q̇₀, and B[p] at scales (1 − p, p) from q̇₀ = 0 for p < ``parts`` (the linear and the
    angular part's unit of s), each the same operations as its own :func:`task_point`
    call; their triangular solves run side by side (three independent chains of
    divisions that overlap). ``work``: 6 m floats."""
    m, nv = jac.shape
    n = parts + 1
    rhs, y = work[:3 * m].reshape((3, m)), work[3 * m:6 * m].reshape((3, m))
    for i in range(m):
        s = 0.0 * twist[i]
        for k in range(nv):
            s -= jac[i, k] * qdot0[k]
        rhs[0, i] = s
        for p in range(parts):
            s = ((1.0 - p) if i < 3 else float(p)) * twist[i]
            for k in range(nv):
                s -= jac[i, k] * 0.0
            rhs[1 + p, i] = s
    for i in range(m):  # L z = rhs, then Lᵀ y = z (:func:`_chol_solve`'s order)
        d = Lf[i, i]
        for r in range(n):
            s = rhs[r, i]
            for k in range(i):
                s -= Lf[i, k] * y[r, k]
            y[r, i] = s / d
    for i in range(m - 1, -1, -1):
        d = Lf[i, i]
        for r in range(n):
            s = y[r, i]
            for k in range(i + 1, m):
                s -= Lf[k, i] * y[r, k]
            y[r, i] = s / d
    for k in range(nv):
        s = 0.0
        for i in range(m):
            s += jac[i, k] * y[0, i]
        c0[k] = qdot0[k] + w_inv[k] * s
        for p in range(parts):
            s = 0.0
            for i in range(m):
                s += jac[i, k] * y[1 + p, i]
            B[p, k] = 0.0 + w_inv[k] * s


@_kernel
def task_point(jac, twist, qdot0, w_inv, Lf, s_lin, s_ang, out):
    """out = q̇₀ + W⁻¹JᵀM(S ω − J q̇₀), M = (JW⁻¹Jᵀ)⁻¹ (Lf its factor), S ω the twist
    with its linear part scaled by ``s_lin`` and its angular part by ``s_ang``: the
    task-only optimum for the scaled twist."""
    m, nv = jac.shape
    buf = np.empty(2 * m)  # (one allocation for the two)
    rhs, y = buf[:m], buf[m:]
    for i in range(m):
        s = (s_lin if i < 3 else s_ang) * twist[i]
        for k in range(nv):
            s -= jac[i, k] * qdot0[k]
        rhs[i] = s
    _chol_solve(Lf, rhs, y)
    _task_step(jac, y, qdot0, w_inv, out)
