"""The scaled task, where the hard task is infeasible or damped: J q̇ = (s_v v, s_w w),
s ∈ [0, 1], relaxed level by level (docs/formulation.md §6): the handle moves less,
never elsewhere.

Python side: :class:`~vishard7_qp.resolvers.qp.QPResolver`'s diagnostics (``relaxation``).
"""

from __future__ import annotations

import math

import numpy as np

from .common import (
    ACCEPT_TOL, CODE_NEED_SOFT, I_ALPHA_ANG, I_ALPHA_LIN, I_BND, I_CODE, I_DROPPED, I_EQ, I_INEQ, I_RATEBOX,
    I_STILL, LEVEL_EASE, LEVEL_FOLLOW, LEVEL_HOLD, LEVEL_NO_RATEBOX, LEVEL_RECOVER, LEVEL_SMOOTH, P_CHANGE,
    P_DGAIN, P_DSAFE, P_DT, P_LGAIN, P_MAXCHANGE, P_RECOVER, P_SOFT, V_HIGH, V_LASTQD, V_LB, V_LOW, V_N,
    V_QDOT, V_QP0, V_UB, V_VMAX, V_W, V_WINV, V_WORK, _kernel,
)
from .constraints import _pair_clearance_rows, _rate_box, limit_bounds
from .projection import _chol_solve, _gram, residuals, task_point
from .active_set import dual_active_set, giveway_solve, soft_solve

#: LEVEL_EASE: the shares of the violated rows' recovery demand tried, largest first,
#: under the per-tick bound before it is dropped (0: held at "no worse").
EASE_SHARES = (0.5, 0.25, 0.0)

#: LEVEL_SMOOTH: the largest handle motion off the command [m/s, rad/s] (off the
#: segment from 0 to the commanded linear / angular velocity) that the give-way solve
#: (:func:`giveway_solve`) may leave to keep the per-tick bound, where the scaled task
#: cannot keep it.
SMOOTH_TOL_LIN, SMOOTH_TOL_ANG = 1e-3, 4e-3
#: Weight ρ_way of the handle's deviation from the shortened command in
#: :func:`giveway_solve` (LEVEL_SMOOTH, LEVEL_RECOVER): ≫ any ρ of the scaled task.
GIVEWAY_RHO = 1e6

#: How far [in the rows' own units, after scaling] the compiled solves may step over a
#: row while solving (their results are still checked against ACCEPT_TOL).
FEAS_MARGIN = 1e-9


@_kernel
def _scaled(q, twist, jac, FE, offsets, prm, V, GH, info, Lf, rho, code):
    """The scaled task (:func:`_scaled_levels`) with, within one motion, the least-change
    term ½μ|q̇ − q̇_last|²_W (μ = ``qp.change_weight``): the cost ½|q̇ − q̇₀|²_W +
    ½μ|q̇ − q̇_last|²_W + ½ρ(shortfall) is ½(1 + μ)|q̇ − q̂|²_W + ½ρ(shortfall) + const with
    q̂ = (q̇₀ + μ q̇_last)/(1 + μ), so q̇₀ is replaced by q̂ and ρ by ρ/(1 + μ) for the
    solve and restored after it."""
    mu = prm[P_CHANGE]
    if mu <= 0.0 or info[I_RATEBOX] == 0.0:
        _scaled_levels(q, twist, jac, FE, offsets, prm, V, GH, info, Lf, rho, code)
        return
    nv = V.shape[1]
    keep = V[V_QP0].copy()
    for k in range(nv):
        V[V_QP0, k] = (keep[k] + mu * V[V_LASTQD, k]) / (1.0 + mu)
    _scaled_levels(q, twist, jac, FE, offsets, prm, V, GH, info, Lf, rho / (1.0 + mu), code)
    V[V_QP0] = keep


@_kernel
def _scaled_levels(q, twist, jac, FE, offsets, prm, V, GH, info, Lf, rho, code):
    """The scaled task in the tick (:func:`scaled_task_solve`), relaxed step by step
    until it is feasible (I_DROPPED says how far):

    * LEVEL_AS_BUILT: the rows and bounds as built; LEVEL_SMOOTH (standing still
      allowed): the scaled task with a give-way term (:func:`giveway_solve`) under the
      per-tick bound, kept only if the handle's motion off the command stays within
      SMOOTH_TOL_LIN / SMOOTH_TOL_ANG — a bound or row that the scaled task's 3-D
      family meets only with a jump (a joint outside its range whose velocity the task
      nearly fixes) costs micrometres of handle motion instead; LEVEL_NO_RATEBOX: the
      scaled task without the per-tick bound (dampers and limits first, then
      smoothness);
    * where standing still breaks a row (a clearance inside d_s, the wrist inside its
      margin), LEVEL_FOLLOW: a command whose exact q̇ increases every such clearance
      is followed: those rows ask for no more separation than it gives;
      LEVEL_RECOVER: else the give-way solve recovers them (the handle deviates only
      as far as the rows demand, each linear component at most at the largest
      separation speed a violated row asks for (≤ ``damper.recovery_speed`` + the
      approach speed of the obstacle) from the shortened command: safety before
      faithfulness); LEVEL_EASE (:func:`_eased`): else the violated rows ask for a
      share of their recovery, under the per-tick bound only (where the wrist's row is
      the only violated one, before RECOVER: it is met by self-motion and rotation,
      never by giving way). Here every attempt under the per-tick bound comes before
      any without it (giving way is allowed, so smoothness before the command's
      direction): AS_BUILT, FOLLOW, RECOVER, EASE with it; NO_RATEBOX (as built),
      FOLLOW, RECOVER without it; LEVEL_HOLD: else they are held at "no worse", which
      q̇ = 0 always meets.

    A pair's clearance is its closest feature's: in FOLLOW and HOLD another feature
    inside d_s (a vertex of an overlapping body) may approach, within the tick, no
    closer than the pair's clearance.

    info[I_CODE] = ``code`` when solved, else CODE_NEED_SOFT for the caller."""
    lb, ub = V[V_LB], V[V_UB]
    nv = V.shape[1]
    rows = GH.shape[0]
    floor = np.full(rows, -math.inf)
    info[I_CODE] = CODE_NEED_SOFT
    for level in range(LEVEL_FOLLOW):
        if level == LEVEL_SMOOTH:  # (where standing still is allowed: else FOLLOW .. HOLD)
            if info[I_RATEBOX] == 0.0 or prm[P_SOFT] == 0.0 or info[I_STILL] == 0.0:
                continue
            ok, eq, ineq, bnd, s_lin, s_ang = giveway_solve(jac, twist, V, GH, lb, ub, rho, GIVEWAY_RHO, math.inf,
                                                            V[V_WORK])
            if ok and _off_command(jac, twist, V[V_WORK], 0) <= SMOOTH_TOL_LIN and \
                    _off_command(jac, twist, V[V_WORK], 3) <= SMOOTH_TOL_ANG:
                V[V_QDOT] = V[V_WORK]
                info[I_DROPPED] = level
                info[I_EQ], info[I_INEQ], info[I_BND] = eq, ineq, bnd
                info[I_ALPHA_LIN], info[I_ALPHA_ANG] = s_lin, s_ang
                info[I_CODE] = code
                return
            continue
        if level == LEVEL_NO_RATEBOX:
            if info[I_RATEBOX] == 0.0 or info[I_STILL] == 0.0:  # (standing still breaks a row: below)
                continue
            limit_bounds(q, V[V_LOW], V[V_HIGH], V[V_VMAX], prm[P_LGAIN], lb, ub)
        info[I_DROPPED] = level
        if _scaled_attempt(jac, twist, V, GH, floor, lb, ub, Lf, rho, info, code, False):
            return
    if info[I_STILL] != 0.0:
        return
    # standing still breaks a row: FOLLOW, (EASE,) RECOVER, EASE with the per-tick bound,
    # then NO_RATEBOX, FOLLOW, RECOVER without it; then HOLD
    closest, allow = _pair_clearance_rows(FE, offsets, rows, prm[P_DT])
    qgp = V[V_WORK]
    task_point(jac, twist, V[V_QP0], V[V_WINV], Lf, 1.0, 1.0, qgp)
    follows = True
    ffloor = np.full(rows, -math.inf)  # FOLLOW's rows (floor stays −inf: the rows as built)
    for r in range(rows):
        h = GH[r, nv]
        if h < 0.0:
            if not closest[r]:
                ffloor[r] = allow[r]
                continue
            g = 0.0
            for k in range(nv):
                g += GH[r, k] * qgp[k]
            if not g < 0.0:  # the command does not increase this clearance
                follows = False
            ffloor[r] = g
    # the handle gives way, per linear component of its deviation from the (shortened)
    # command, at most at the largest separation speed a violated row asks for (≤ the
    # recovery speed plus the approach speed of an obstacle, which it may have to
    # outrun): → 0 as the rows' demand ends, so that the give-way fades out. Only the
    # clearance rows [m/s] count: the wrist's row [rad/s] is met by rotation and
    # self-motion, never by moving the handle aside
    cap = 0.0
    for r in range(offsets[offsets.shape[0] - 1]):
        if GH[r, nv] < 0.0:
            cap = max(cap, -GH[r, nv])
    for boxed in range(1 if info[I_RATEBOX] == 0.0 else 0, 2):  # with the per-tick bound first
        limit_bounds(q, V[V_LOW], V[V_HIGH], V[V_VMAX], prm[P_LGAIN], lb, ub)
        if boxed == 0:
            _rate_box(V, prm[P_MAXCHANGE], lb, ub)
        elif info[I_RATEBOX] != 0.0:  # the rows as built without the per-tick bound
            info[I_DROPPED] = LEVEL_NO_RATEBOX
            if _scaled_attempt(jac, twist, V, GH, floor, lb, ub, Lf, rho, info, code, False):
                return
        if follows:
            info[I_DROPPED] = LEVEL_FOLLOW
            if _scaled_attempt(jac, twist, V, GH, ffloor, lb, ub, Lf, rho, info, code, True):
                return
        if boxed == 0 and cap == 0.0 and _eased(jac, twist, FE, offsets, closest, allow, prm, V, GH, lb, ub, Lf, rho,
                                                info, code):
            return
        info[I_DROPPED] = LEVEL_RECOVER
        if prm[P_SOFT] != 0.0:
            ok, eq, ineq, bnd, s_lin, s_ang = giveway_solve(jac, twist, V, GH, lb, ub, rho, GIVEWAY_RHO, cap,
                                                            V[V_WORK])
            if ok:
                V[V_QDOT] = V[V_WORK]
                info[I_EQ], info[I_INEQ], info[I_BND] = eq, ineq, bnd
                info[I_ALPHA_LIN] = info[I_ALPHA_ANG] = math.nan
                info[I_CODE] = code
                return
        if boxed == 0 and cap != 0.0 and _eased(jac, twist, FE, offsets, closest, allow, prm, V, GH, lb, ub, Lf, rho,
                                                info, code):
            return
    limit_bounds(q, V[V_LOW], V[V_HIGH], V[V_VMAX], prm[P_LGAIN], lb, ub)
    for r in range(rows):
        floor[r] = 0.0 if closest[r] else max(0.0, allow[r])
    info[I_DROPPED] = LEVEL_HOLD
    _scaled_attempt(jac, twist, V, GH, floor, lb, ub, Lf, rho, info, code, True)


@_kernel
def _eased(jac, twist, FE, offsets, closest, allow, prm, V, GH, lb, ub, Lf, rho, info, code):
    """LEVEL_EASE: where standing still breaks a row and the rows as built cannot be
    met under the per-tick bound, the scaled task under that bound with the violated
    rows asking for only a share β of their recovery (β ∈ EASE_SHARES, largest first;
    β = 0 holds them at "no worse"): the recovery slows down instead of q̇ jumping.
    A violated row whose demand only a large self-motion meets (the wrist inside its
    margin where the self-motion hardly turns q6) otherwise costs a jump of the size of
    that self-motion — and, as its effect changes sign along the motion, alternating
    jumps. Only the recovery part max(gain (d − d_s), −recover) of a damper row's h is
    shared, never the obstacle's rate: safety is kept (no violated clearance shrinks, no
    other row is relaxed), the handle stays on its command (the scaled task), only the
    recovery is slower. closest, allow: :func:`_pair_clearance_rows`."""
    nv = V.shape[1]
    rows = GH.shape[0]
    features = offsets[offsets.shape[0] - 1]
    floor = np.full(rows, -math.inf)
    for beta in EASE_SHARES:
        for r in range(rows):
            h = GH[r, nv]
            if h < 0.0:
                # the recovery part of h only: a damper row's obstacle rate (h − that
                # part) is kept whole, so that a moving obstacle is still outrun
                part = h if r >= features else max(prm[P_DGAIN] * (FE[r, 0] - prm[P_DSAFE]), -prm[P_RECOVER])
                eased = h - (1.0 - beta) * min(part, 0.0)
                floor[r] = eased if closest[r] else max(eased, allow[r])
        info[I_DROPPED] = LEVEL_EASE
        if _scaled_attempt(jac, twist, V, GH, floor, lb, ub, Lf, rho, info, code, True):
            return True
    return False


@_kernel
def _scaled_attempt(jac, twist, V, GH, floor, lb, ub, Lf, rho, info, code, floored):
    """One scaled solve of :func:`_scaled`; on success q̇ into V[V_QDOT], its residuals
    (against the floored rows it was solved with when ``floored``) and scales into
    info, info[I_CODE] = ``code``, and True."""
    ok, s_lin, s_ang = scaled_task_solve(jac, twist, V, GH, floor, lb, ub, Lf, rho, V[V_WORK])
    if not ok:
        return False
    V[V_QDOT] = V[V_WORK]
    eq, ineq, bnd = residuals(jac, twist, GH, lb, ub, V[V_QDOT])
    if floored:
        ineq = _floored_violation(GH, floor, V[V_QDOT])
    info[I_EQ], info[I_INEQ], info[I_BND] = eq, ineq, bnd
    info[I_ALPHA_LIN], info[I_ALPHA_ANG] = s_lin, s_ang
    info[I_CODE] = code
    return True


@_kernel
def _off_command(jac, twist, x, lo):
    """The distance [m/s or rad/s] of the handle's velocity part (J x)[lo:lo+3] from
    the segment from 0 to twist[lo:lo+3] (0 for a part the task does not have)."""
    m, nv = jac.shape
    if lo + 3 > m:
        return 0.0
    y = np.empty(3)
    yy, yc, cc = 0.0, 0.0, 0.0
    for i in range(3):
        s = 0.0
        for k in range(nv):
            s += jac[lo + i, k] * x[k]
        y[i] = s
        c = twist[lo + i]
        yc += s * c
        cc += c * c
    a = min(1.0, max(0.0, yc / cc)) if cc > 0.0 else 0.0
    for i in range(3):
        e = y[i] - a * twist[lo + i]
        yy += e * e
    return math.sqrt(yy)


@_kernel
def _floored_violation(GH, floor, x):
    """max(G x − max(h, floor)) over the active rows."""
    nv = GH.shape[1] - 1
    worst = -math.inf
    for r in range(GH.shape[0]):
        h = GH[r, nv]
        if h < math.inf:
            s = -max(h, floor[r])
            for k in range(nv):
                s += GH[r, k] * x[k]
            worst = max(worst, s)
    return worst


@_kernel
def scaled_task_solve(jac, twist, V, GH, floor, lb, ub, Lf, rho, out):
    """The task scaled, never turned: J q̇ = (s_v v, s_w w) with s_v, s_w ∈ [0, 1], the
    command's linear part v and angular part w each shortened by its own factor
    (a position task has s_v only), under the damper rows G q̇ ≤ h (``hold``: h
    replaced by max(h, 0)) and lb ≤ q̇ ≤ ub:

        min ½|q̇ − q̇₀|²_W + ½ρ((1 − s_v)²|v|² + (1 − s_w)²|w|²).

    With a one-dimensional null space (n, J n = 0) every such q̇ is
    q̇ = c₀ + s_v a + s_w b + t n, c₀ = q̇₀ − W⁻¹JᵀMJq̇₀, a = W⁻¹JᵀM(v, 0),
    b = W⁻¹JᵀM(0, w), M = (JW⁻¹Jᵀ)⁻¹: a QP in (s_v, s_w, t) solved by
    :func:`dual_active_set`. The residual it leaves, (1 − s_v) v and (1 − s_w) w, lies
    along the command: the handle moves less, never elsewhere. ρ|v|² is ½|Jq̇ − ω|²'s
    weight of the soft task it replaces (ρ = 1/λ² on damped ticks, so that it shortens
    the motion as damped least squares does, without turning it).

    V[V_N] must hold n and Lf the factor of JW⁻¹Jᵀ. Returns (solved, s_v, s_w); ``out``
    gets q̇."""
    m, nv = jac.shape
    parts = 2 if m == 6 else 1
    nx = parts + 1
    qd0, w, w_inv, n = V[V_QP0], V[V_W], V[V_WINV], V[V_N]
    B = np.zeros((nx, nv))  # columns of q̇ per variable: a, b, n
    c0 = np.empty(nv)
    task_point(jac, twist, qd0, w_inv, Lf, 0.0, 0.0, c0)
    norms = np.zeros(2)
    for p in range(parts):
        lo, hi = (3 * p, 3 * p + 3) if m == 6 else (0, m)
        rhs = np.zeros(m)
        for i in range(lo, hi):
            rhs[i] = twist[i]
            norms[p] += twist[i] * twist[i]
        y = np.empty(m)
        _chol_solve(Lf, rhs, y)
        for k in range(nv):
            s = 0.0
            for i in range(m):
                s += jac[i, k] * y[i]
            B[p, k] = w_inv[k] * s
    for k in range(nv):
        B[parts, k] = n[k]
    H = np.empty((nx, nx))
    f = np.empty(nx)
    _gram(B, w, H)  # BᵀWB: the cost's Hessian in (s_v, s_w, t)
    for i in range(nx):
        s = 0.0
        for k in range(nv):
            s += B[i, k] * w[k] * (c0[k] - qd0[k])
        f[i] = s
    for p in range(parts):
        if norms[p] > 1e-24:
            H[p, p] += rho * norms[p]
            f[p] -= rho * norms[p]
        else:  # no command in this part: its factor is moot, pin it at 1
            for k in range(nv):
                B[p, k] = 0.0
            for j in range(nx):
                H[p, j] = H[j, p] = 0.0
            H[p, p] = 1.0
            f[p] = -1.0
    rows = GH.shape[0]
    C = np.empty((rows + 2 * nv + 2 * parts, nx))
    b = np.empty(rows + 2 * nv + 2 * parts)
    nc = 0
    for r in range(rows):
        h = GH[r, nv]
        if h < math.inf:  # G (c0 + B x) ≤ h as −(G B) x ≥ −(h − G c0)
            h = max(h, floor[r])
            g0 = 0.0
            for k in range(nv):
                g0 += GH[r, k] * c0[k]
            for i in range(nx):
                s = 0.0
                for k in range(nv):
                    s += GH[r, k] * B[i, k]
                C[nc, i] = -s
            b[nc] = g0 - h
            nc += 1
    for k in range(nv):
        for i in range(nx):
            C[nc, i] = B[i, k]
            C[nc + 1, i] = -B[i, k]
        b[nc] = lb[k] - c0[k]
        b[nc + 1] = c0[k] - ub[k]
        nc += 2
    for p in range(parts):
        for i in range(nx):
            C[nc, i] = 0.0
            C[nc + 1, i] = 0.0
        C[nc, p] = 1.0
        b[nc] = 0.0
        C[nc + 1, p] = -1.0
        b[nc + 1] = -1.0
        nc += 2
    # Jacobi scaling (x = y/d, d_i = sqrt(H_ii)) and unit constraint rows: near a singular
    # posture a and b are ~1/σ long and H spans many decades, which made the active set
    # report infeasibility on problems that have q̇ = 0 as a solution
    d = np.empty(nx)
    for i in range(nx):
        d[i] = math.sqrt(H[i, i]) if H[i, i] > 0.0 else 1.0
    for i in range(nx):
        f[i] /= d[i]
        for j in range(nx):
            H[i, j] /= d[i] * d[j]
    for r in range(nc):
        norm = 0.0
        for i in range(nx):
            C[r, i] /= d[i]
            norm += C[r, i] * C[r, i]
        if norm > 0.0:
            norm = math.sqrt(norm)
            for i in range(nx):
                C[r, i] /= norm
            b[r] /= norm
    x = np.empty(nx)
    u = np.zeros(nx + 1)
    active = np.zeros(nx + 1, dtype=np.int64)
    work = np.empty(nx)
    H0 = H.copy()
    status, _ = dual_active_set(H, f, C, b, nc, x, u, active, work)
    if status == 1:
        # once more with a feasibility margin far inside ACCEPT_TOL: two bounds that
        # leave a single point (q̇ = 0 with two joints held) are otherwise
        # "inconsistent" by rounding
        for r in range(nc):
            b[r] -= FEAS_MARGIN
        H[:, :] = H0
        u[:] = 0.0
        active[:] = 0
        status, _ = dual_active_set(H, f, C, b, nc, x, u, active, work)
    for i in range(nx):
        x[i] /= d[i]
    for k in range(nv):
        s = c0[k]
        for i in range(nx):
            s += B[i, k] * x[i]
        out[k] = s
    # status 1 or 2 (infeasibility "proved" or the iteration cap, both seen on ill-scaled
    # damped ticks with the iterate already feasible): the point is kept if it meets every
    # row and bound below; 3 (H not positive definite) never is
    ok = status == 0 or status == 2
    for k in range(nv):
        ok = ok and math.isfinite(out[k])
    s_lin = min(1.0, max(0.0, x[0]))
    s_ang = min(1.0, max(0.0, x[1])) if parts == 2 else 1.0
    if not ok:
        return False, s_lin, s_ang
    # accept only what meets the rows and bounds it was solved under
    worst = _floored_violation(GH, floor, out)
    for k in range(nv):
        worst = max(worst, lb[k] - out[k], out[k] - ub[k])
    return worst <= ACCEPT_TOL, s_lin, s_ang


@_kernel
def _soft(q, twist, jac, prm, V, GH, info, rho, code):
    """The soft problem in the tick, when the built-in solver is configured: with the
    per-tick bound, then without it (dampers and limits come first, then smoothness);
    info[I_CODE] = ``code`` when solved, else left at CODE_NEED_SOFT for the caller."""
    if prm[P_SOFT] == 0.0:
        return
    lb, ub = V[V_LB], V[V_UB]
    for attempt in range(2):
        if attempt == 1:
            if info[I_RATEBOX] == 0.0:
                return
            limit_bounds(q, V[V_LOW], V[V_HIGH], V[V_VMAX], prm[P_LGAIN], lb, ub)
            info[I_DROPPED] = LEVEL_NO_RATEBOX
        ok, eq, ineq, bnd = soft_solve(jac, twist, V, GH, lb, ub, rho, V[V_WORK])
        if ok:
            V[V_QDOT] = V[V_WORK]
            info[I_EQ], info[I_INEQ], info[I_BND] = eq, ineq, bnd
            info[I_CODE] = code
            return
