"""The relaxation: a tick whose hard problem has no solution (or which the damping rule
marks) is solved in one strict priority order, a lexicographic QP (Kanoun, Lamiraux and
Wieber 2011; Escande, Mansard and Wieber 2014): each level a small QP solved exactly by
the compiled dual active set, its optimum kept as a constraint of every level below
(docs/formulation.md §6, :data:`PRIORITY_ORDER`).

Python side: :class:`~vishard7_qp.resolvers.qp.QPResolver`'s status texts.
"""

from __future__ import annotations

import math

import numpy as np

from .common import (
    ACCEPT_TOL,
    copy_into,
    I_ALPHA_ANG,
    I_ALPHA_LIN,
    I_BND,
    I_CODE,
    I_DROPPED,
    I_EQ,
    I_INEQ,
    I_MOTION,
    I_RATEBOX,
    P_CHANGE,
    P_LGAIN,
    P_MAXCHANGE,
    P_MAXJUMP,
    P_SDAMP,
    P_SOFT,
    V_HIGH,
    V_LASTQD,
    V_LB,
    V_LOW,
    V_N,
    V_QDOT,
    V_QP0,
    V_UB,
    V_VMAX,
    V_W,
    V_WINV,
    V_WORK,
    _kernel,
)
from .constraints import limit_bounds
from .projection import _gram, residuals, scaled_task_points
from .active_set import _put_bounds, _put_rows, _scaled_qp, _task_block, soft_solve
from .reduced import _affine_qp, null_basis

#: The strict priority order, highest first: (level, what it keeps, how it gives way).
#: No level relaxes what a level above it met; bit i of info[I_DROPPED] is set when level
#: i gave way (the status names it).
PRIORITY_ORDER = (
    ("safety", "every clearance row G q̇ ≤ h (h counts the obstacle's own rate at its witness point) "
     "and the joint-limit bounds within the speed limits and, within one motion, the device's reach "
     "in one tick |q̇ − q̇_last| ≤ qp.max_qdot_jump",
     "the least-squares shortfall over the rows the bounds' point nearest q̇ = 0 breaks: the person is "
     "outrun as well as the device can (each such row kept within 1 % + 0.1 mm/s of its least shortfall)"),
    ("smoothness", "|q̇ − q̇_last| ≤ qp.max_qdot_change per joint, within one motion",
     "the least-squares excess per joint"),
    ("wrist margin", "the singularity row of q6", "its least shortfall"),
    ("hand", "J q̇ = (s_v v, s_w ω) with 0 ≤ s ≤ 1: the handle moves along its command, less",
     "the least deviation δ off that segment the levels above leave (δ = J q̇ − S ω), kept for level 5 "
     "to within DEVIATION_TOL per component"),
    ("criteria", "q̇₀ (C_CA, C_SA, the least-change term) in W's metric, with the scale's shortfall "
     "weighted by ρ", "—"),
)
GAVE_SAFETY, GAVE_SMOOTH, GAVE_WRIST, GAVE_HAND = 1, 2, 4, 8

#: Weight of the regularizer ½ε|q̇ − q̇_ref|²_W that makes a level's slack QP strictly
#: convex (its slack optimum is within O(ε|q̇|²) of the exact one; the Hessian is
#: diagonal, so the Jacobi scaling makes it the identity whatever ε).
EPS = 1e-10
#: Weight of level 5 as the tail of the deviation's QP (:func:`_deviation_solve`), whose
#: Hessian JᵀJ + εW is not diagonal: its condition number is about 1/EPS_TAIL.
EPS_TAIL = 1e-6
#: How far [m/s, rad/s per component] level 5 may move the handle's deviation off
#: level 4's least (:func:`_kept_deviation`): the room that lets the criteria choose a
#: smooth q̇ instead of the one that buys the last 1e-6 of deviation at a speed limit.
#: Each tick level 5 may give back up to this much of what level 4 gained; where level 4
#: gains less per tick (braking a stretched arm within the per-tick bound), the deviation
#: stalls where the two balance: at 1e-3 the handle stayed 21 mm/s off its command for
#: 1,300 ticks of a bench_moving run that 1e-4 brings back onto it (docs/results.md).
DEVIATION_TOL = 1e-4
#: A level's slack [the row's unit] above which it counts as having given way.
GAVE_TOL = 1e-7
#: What a level's kept optimum is widened by, so that rounding never makes it infeasible.
FIX_TOL = 1e-9
#: Level 1's kept shortfall: a row that safety could not meet is kept at its least-squares
#: shortfall y plus SHORTFALL_REL·y + SHORTFALL_ABS [m/s]. Where the least shortfall is
#: reached on a wide set of q̇, the exact optimum picks the far end of it for a gain of
#: 1e-4 m/s (measured: 0.1334 → 0.1338 m/s, q̇ moved 2.1 rad/s in one tick, the torso at
#: link 4 with q3 at its limit); within this the levels below (smoothness first) choose.
SHORTFALL_REL, SHORTFALL_ABS = 0.01, 1e-4


@_kernel
def _violation(GK, lb, ub, x):
    """max over GK's rows (finite h) and the bounds of how far x breaks them."""
    nv = lb.shape[0]
    worst = -math.inf
    for r in range(GK.shape[0]):
        if GK[r, nv] < math.inf:
            s = -GK[r, nv]
            for k in range(nv):
                s += GK[r, k] * x[k]
            worst = max(worst, s)
    for k in range(nv):
        worst = max(worst, lb[k] - x[k], x[k] - ub[k])
    return worst


@_kernel
def _qp_arrays(n, rows):
    """H (n x n), f (n), C (rows x n), all zero, and b (rows) of a level's QP: views of
    one allocation (four before: ~45 ns each here)."""
    buf = np.zeros(n * n + n + rows * n + rows)
    a, c = n * n, n * n + n + rows * n
    return buf[:a].reshape((n, n)), buf[a:a + n], buf[a + n:c].reshape((rows, n)), buf[c:c + rows]


@_kernel
def _level_qp(GK, lb, ub, SG, sh, W, ref, weight, tol, x, share=1):
    """One level as a QP over (q̇, y), y ∈ R^ns: min ½|y|² + ½·weight·|q̇ − ref|²_W s.t. the
    level's rows SG[j] q̇ ≤ sh[j] + y_{j // share} and what the levels above keep (GK's
    rows with finite h, lb ≤ q̇ ≤ ub): ns = rows / ``share``, one slack for each ``share``
    consecutive rows (2: the two sides of a joint's box, of which at most one is broken).
    weight = EPS: the slack QP (:data:`EPS`); no rows (ns = 0)
    and weight 1: a level met without slack, the point nearest ref of what is kept (nv
    variables: the slack QP's optimum where its slack is zero, within O(ε)). x (nv + ns)
    gets (q̇, y); True when solved (:func:`_accepted`, within ``tol``); False too where
    what is kept is empty: then the slack QP says by how much."""
    nv, rows = lb.shape[0], SG.shape[0]
    ns = rows // share
    n = nv + ns
    H, f, C, b = _qp_arrays(n, GK.shape[0] + rows + 2 * nv)
    for k in range(nv):
        H[k, k] = weight * W[k]
        f[k] = -weight * W[k] * ref[k]
    for j in range(ns):
        H[nv + j, nv + j] = 1.0
    nc = _put_rows(GK, C, b, 0)
    for j in range(rows):  # −SG q̇ + y ≥ −sh
        for k in range(nv):
            C[nc, k] = -SG[j, k]
        C[nc, nv + j // share] = 1.0
        b[nc] = -sh[j]
        nc += 1
    nc = _put_bounds(lb, ub, C, b, nc)
    return _accepted(_scaled_qp(H, f, C, b, nc, x), x, GK, lb, ub, tol)


@_kernel
def _accepted(status, x, GK, lb, ub, tol):
    """A solve kept: status 0, or 2 (the iteration cap, seen on ill-scaled damped ticks
    with the iterate feasible; 1 and 3 never are), every entry of x finite, and x's first
    nv entries within ``tol`` of GK's rows (finite h) and lb ≤ q̇ ≤ ub."""
    ok = status == 0 or status == 2
    for i in range(x.shape[0]):
        ok = ok and math.isfinite(x[i])
    return ok and _violation(GK, lb, ub, x[:lb.shape[0]]) <= tol


@_kernel
def _keep_rows(GH, rows, GK, w, rel, tol):
    """Level 1 or 3's optimum kept in GK: each of ``rows`` at its h, or, where the witness
    q̇ ``w`` gives more, at that (FIX_TOL beyond), and where that is more than GAVE_TOL
    (the level gave way: returns True), ``rel`` times the shortfall plus ``tol`` beyond."""
    nv = w.shape[0]
    gave = False
    for r in rows:
        g = 0.0
        for k in range(nv):
            g += GH[r, k] * w[k]
        short = g - GH[r, nv]
        if short <= 0.0:
            GK[r, nv] = GH[r, nv]
        elif short <= GAVE_TOL:  # met, to rounding
            GK[r, nv] = g + FIX_TOL
        else:
            GK[r, nv] = g + FIX_TOL + rel * short + tol
            gave = True
    return gave


@_kernel
def _reach(last, c, lb, ub, w):
    """lb, ub narrowed to the device's reach in one tick, |q̇ − last| ≤ c
    (qp.max_qdot_jump), on every joint where the two overlap (elsewhere the limit bounds
    win: a joint beyond its limit is driven back). Returns whether w is outside them."""
    out = False
    for k in range(lb.shape[0]):
        lo, hi = max(lb[k], last[k] - c), min(ub[k], last[k] + c)
        if lo <= hi:
            lb[k], ub[k] = lo, hi
            out = out or w[k] < lo or w[k] > hi
    return out


@_kernel
def _safety(GH, nfeat, GK, lb, ub, W, ref, w):
    """Level 1 into GK (the clearance rows kept) and the witness w: the rows that the
    bounds' point nearest q̇ = 0 breaks get a slack, minimized in least squares; the
    others and the bounds hold. (That point is q̇ = 0 but where the device's reach in one
    tick, :func:`_reach`, keeps q̇ from stopping.)"""
    nv = w.shape[0]
    for r in range(nfeat):  # (what a solve of this level before kept goes)
        GK[r, nv] = math.inf
    moved = False
    for k in range(nv):  # w: the bounds' point nearest 0, which meets every row it does not break
        w[k] = min(ub[k], max(lb[k], 0.0))
        moved = moved or w[k] != 0.0
    viol = np.empty(nfeat, dtype=np.int64)
    nviol = 0
    for r in range(nfeat):
        g = 0.0
        if moved:
            for k in range(nv):
                g += GH[r, k] * w[k]
        if GH[r, nv] < g:
            viol[nviol] = r
            nviol += 1
        else:
            GK[r, nv] = GH[r, nv]
    if nviol == 0:
        return False
    rows = viol[:nviol]
    x = np.empty(nv + nviol)
    if _level_qp(GK, lb, ub, GH[rows, :nv], GH[rows, nv], W, ref, EPS, ACCEPT_TOL, x):
        copy_into(w, x[:nv])
    # (unsolved: w as it was, each violated row held no worse)
    return _keep_rows(GH, rows, GK, w, SHORTFALL_REL, SHORTFALL_ABS)


@_kernel
def _smoothness(GK, lb, ub, last, c, W, w):
    """Level 2: lb, ub narrowed to the per-tick box |q̇ − last| ≤ c, widened per joint by
    the least-squares excess the levels above need (w: their witness, moved onto the
    box's kept part). Returns whether it gave way."""
    nv = w.shape[0]
    p, lo, hi = np.empty(nv), np.empty(nv), np.empty(nv)
    fits = True
    for k in range(nv):
        lo[k], hi[k] = max(lb[k], last[k] - c), min(ub[k], last[k] + c)
        fits = fits and lo[k] <= hi[k]
        p[k] = min(hi[k], max(lo[k], last[k]))
    if fits and _violation(GK, lb, ub, p) <= 0.0:
        copy_into(w, p)  # the box's point nearest the last q̇ meets level 1: no excess
    elif np.abs(w - last).max() > c:
        if fits and (_box_one_row(GK, lo, hi, W, last, p)
                     or _level_qp(GK, lo, hi, np.empty((0, nv)), np.empty(0), W, last, 1.0, FIX_TOL, p)):
            copy_into(w, p)  # the box meets level 1 elsewhere: no excess (nv variables)
        else:
            SG = np.zeros((2 * nv, nv))
            sh = np.empty(2 * nv)
            for k in range(nv):
                SG[2 * k, k], sh[2 * k] = 1.0, last[k] + c
                SG[2 * k + 1, k], sh[2 * k + 1] = -1.0, c - last[k]
            x = np.empty(2 * nv)  # (q̇, one slack per joint: |q̇_k − last_k| ≤ c + y_k)
            if _level_qp(GK, lb, ub, SG, sh, W, last, EPS, ACCEPT_TOL, x, 2):
                copy_into(w, x[:nv])
    gave = False
    for k in range(nv):  # the box, widened to the witness where it must be
        box_lo, box_hi = last[k] - c, last[k] + c
        gave = gave or w[k] < box_lo - GAVE_TOL or w[k] > box_hi + GAVE_TOL
        lb[k] = max(lb[k], box_lo if w[k] >= box_lo else w[k] - FIX_TOL)
        ub[k] = min(ub[k], box_hi if w[k] <= box_hi else w[k] + FIX_TOL)
    return gave


@_kernel
def _clamped_rate(g, h, lo, hi, W, ref, lam):
    """g·q̇(λ) − h for q̇(λ) = clamp(ref − λ W⁻¹g, lo, hi) (:func:`_box_one_row`)."""
    s = -h
    for k in range(lo.shape[0]):
        s += g[k] * min(hi[k], max(lo[k], ref[k] - lam * g[k] / W[k]))
    return s


@_kernel
def _box_one_row(GK, lo, hi, W, ref, x):
    """Level 2's box QP in closed form where one kept row is broken at the box's point
    nearest ref (99 % of the ticks that need the QP on the hard sweep): min
    ½|q̇ − ref|²_W over lo ≤ q̇ ≤ hi and the kept rows (GK, finite h) has, with that row
    g q̇ ≤ h alone, the KKT point q̇(λ) = clamp(ref − λ W⁻¹gᵀ, lo, hi), λ ≥ 0 the root of
    φ(λ) = g·q̇(λ) − h. φ is non-increasing and linear between the breakpoints where a
    joint meets a bound, so the root lies between the largest breakpoint (or 0) where
    φ > 0 and the smallest where φ ≤ 0, and is found by one interpolation. Accepted (x
    gets q̇) where q̇ then meets every kept row and the box within FIX_TOL, as the QP's
    optimum is; False (x unspecified) where another row is broken too, no λ meets the
    row within the box, or the root breaks another row: then the QP."""
    nv = x.shape[0]
    for k in range(nv):
        x[k] = min(hi[k], max(lo[k], ref[k]))
    row = -1
    for r in range(GK.shape[0]):
        if GK[r, nv] < math.inf:
            s = -GK[r, nv]
            for k in range(nv):
                s += GK[r, k] * x[k]
            if s > 0.0:
                if row >= 0:
                    return False
                row = r
    if row < 0:
        return False
    g, h = GK[row, :nv], GK[row, nv]
    lam_a, phi_a = 0.0, _clamped_rate(g, h, lo, hi, W, ref, 0.0)  # φ(0) > 0: broken
    lam_b, phi_b = math.inf, 0.0
    for k in range(nv):
        a = g[k] / W[k]
        if a == 0.0:
            continue
        for bound in (lo[k], hi[k]):  # where joint k's clamp meets a bound
            lam = (ref[k] - bound) / a
            if not lam > 0.0:
                continue
            phi = _clamped_rate(g, h, lo, hi, W, ref, lam)
            if phi > 0.0:
                if lam > lam_a:
                    lam_a, phi_a = lam, phi
            elif lam < lam_b:
                lam_b, phi_b = lam, phi
    if lam_b == math.inf:
        return False  # no q̇ in the box meets the row
    lam = lam_a + phi_a * (lam_b - lam_a) / (phi_a - phi_b)
    for k in range(nv):
        x[k] = min(hi[k], max(lo[k], ref[k] - lam * g[k] / W[k]))
    return _violation(GK, lo, hi, x) <= FIX_TOL


@_kernel
def _wrist(GH, r, GK, lb, ub, W, ref, w):
    """Level 3: the wrist margin's row r kept, or its least shortfall (w: the witness).
    Where no row kept above involves the row's one joint (VISHARD7's link-4 pairs: the
    wrist comes after link 4), the level is that joint's alone (:func:`_one_joint`);
    else a slack QP over every joint."""
    nv = w.shape[0]
    rows = np.full(1, r)
    g = 0.0
    for k in range(nv):
        g += GH[r, k] * w[k]
    if g > GH[r, nv] and not _one_joint(GH, r, GK, lb, ub, ref, w):
        x = np.empty(nv + 1)
        if _level_qp(GK, lb, ub, GH[rows, :nv], GH[rows, nv], W, ref, EPS, ACCEPT_TOL, x):
            copy_into(w, x[:nv])
    return _keep_rows(GH, rows, GK, w, 0.0, 0.0)


@_kernel
def _one_joint(GH, r, GK, lb, ub, ref, w):
    """Level 3 in closed form, where it separates: row r is a G_j q̇_j ≤ h on one joint j
    and no row kept in GK (finite h) involves q̇_j. Then the slack QP's least shortfall
    is q̇_j's alone: the point of [lb_j, ub_j] that meets the row nearest ref_j (the slack
    QP's ε-term), or, where none does, the bound that comes closest (the slack QP's
    optimum: its ε-term never moves q̇_j off that bound against a shortfall); the other
    joints keep w's values, which meet every level above (the kept rows and bounds after
    this level are the slack QP's). w_j is set; False (nothing written) where the level
    does not separate."""
    nv = w.shape[0]
    j = -1
    for k in range(nv):
        if GH[r, k] != 0.0:
            if j >= 0:
                return False
            j = k
    if j < 0:
        return False
    for i in range(GK.shape[0]):
        if i != r and GK[i, nv] < math.inf and GK[i, j] != 0.0:
            return False
    a, h = GH[r, j], GH[r, nv]
    lo, hi = lb[j], ub[j]
    if a > 0.0:  # a x ≤ h: x ≤ h / a
        hi = min(hi, h / a)
        x = lb[j] if hi < lo else min(max(ref[j], lo), hi)
    else:  # x ≥ h / a
        lo = max(lo, h / a)
        x = ub[j] if lo > hi else min(max(ref[j], lo), hi)
    w[j] = x
    return True


@_kernel
def kept_levels(GH, nfeat, prm, V, GK, lb, ub, ref, motion, w, upto):
    """Levels 1 to ``upto`` (≤ 3) of :func:`prioritized`, each kept in GK, lb, ub for those
    below, w a q̇ meeting all that is kept; returns the bits of the levels that gave way.
    (One piece for the tick and the probe that times each level, order_levels.py.)"""
    gave = 0
    if upto >= 1:
        gave = GAVE_SAFETY if _safety(GH, nfeat, GK, lb, ub, V[V_W], ref, w) else 0
        # within one motion every level keeps to the device's reach in one tick; level 1
        # is solved again within it where its witness lies beyond (an optimum inside the
        # reach is the optimum within it: nothing to solve again)
        if motion and prm[P_MAXJUMP] > 0.0 and _reach(V[V_LASTQD], prm[P_MAXJUMP], lb, ub, w):
            gave = GAVE_SAFETY if _safety(GH, nfeat, GK, lb, ub, V[V_W], ref, w) else 0
    if (upto >= 2 and motion and prm[P_MAXCHANGE] > 0.0
            and _smoothness(GK, lb, ub, V[V_LASTQD], prm[P_MAXCHANGE], V[V_W], w)):
        gave |= GAVE_SMOOTH
    if upto >= 3 and prm[P_SDAMP] != 0.0 and GH.shape[0] > nfeat and _wrist(GH, nfeat, GK, lb, ub, V[V_W], ref, w):
        gave |= GAVE_WRIST
    return gave


@_kernel
def prioritized(q, twist, jac, offsets, prm, V, GH, info, Lf, rho, code):
    """The strict priority order (:data:`PRIORITY_ORDER`) for a tick the hard problem does
    not settle: levels 1-3 as slack QPs, each kept for those below (GK: the rows with
    their kept h, +inf for a row no level has reached; lb/ub: the kept bounds; w: a q̇
    meeting all that is kept); then the scaled task (levels 4-5, :func:`_hand`). V_LB/V_UB
    and GH stay as built. q̇ into V[V_QDOT]; info[I_DROPPED] the levels that gave way
    (bits), info[I_CODE] = ``code``; the residuals are against the rows as built and the
    limit bounds."""
    nv = V.shape[1]
    nfeat = offsets[offsets.shape[0] - 1]
    buf = np.empty(5 * nv)  # (one allocation for lb, ub, their copies and w)
    lb, ub, lb0, ub0, w = buf[:nv], buf[nv:2 * nv], buf[2 * nv:3 * nv], buf[3 * nv:4 * nv], buf[4 * nv:]
    limit_bounds(q, V[V_LOW], V[V_HIGH], V[V_VMAX], prm[P_LGAIN], lb, ub)
    copy_into(lb0, lb)
    copy_into(ub0, ub)
    motion = info[I_MOTION] != 0.0
    ref = V[V_LASTQD] if motion else np.zeros(nv)
    GK = GH.copy()
    GK[:, nv] = math.inf
    gave = kept_levels(GH, nfeat, prm, V, GK, lb, ub, ref, motion, w, 3)
    if _hand(twist, jac, prm, V, GK, lb, ub, Lf, rho, motion, info, w):
        gave |= GAVE_HAND
    eq, ineq, bnd = residuals(jac, twist, GH, lb0, ub0, V[V_QDOT])
    info[I_EQ], info[I_INEQ], info[I_BND] = eq, ineq, bnd
    info[I_DROPPED] = gave
    info[I_CODE] = code


@_kernel
def _hand(twist, jac, prm, V, GK, lb, ub, Lf, rho, motion, info, w):
    """Levels 4-5 under what levels 1-3 keep (GK, lb, ub): the scaled task with the
    least-change term within a motion (:func:`scaled_task_solve`, on V[V_N] for a null
    space of one dimension, on :func:`null_basis` for k > 1); where no q̇ keeps the handle
    on its segment, the least deviation (:func:`_deviation_solve`); else the witness w.
    q̇ into V[V_QDOT], s into info; returns whether the handle left its segment."""
    nv = V.shape[1]
    # ½|q̇ − q̇₀|²_W + ½μ|q̇ − q̇_last|²_W = ½(1 + μ)|q̇ − q̂|²_W + const,
    # q̂ = (q̇₀ + μ q̇_last)/(1 + μ): q̇₀ → q̂ and ρ → ρ/(1 + μ) for the solve
    mu = prm[P_CHANGE] if motion else 0.0
    keep = V[V_QP0].copy()
    for k in range(nv):
        V[V_QP0, k] = (keep[k] + mu * V[V_LASTQD, k]) / (1.0 + mu)
    out = np.empty(nv)
    if nv - jac.shape[0] > 1:
        N = np.empty((nv, nv - jac.shape[0]))
        null_basis(jac, V[V_WINV], V[V_W], Lf, N)
    else:
        N = V[V_N].reshape((nv, 1))
    ok, s_lin, s_ang = scaled_task_solve(jac, twist, V, GK, lb, ub, Lf, rho / (1.0 + mu), out, N)
    off = False
    if not ok:
        ok, s_lin, s_ang = _deviation_solve(jac, twist, V, GK, lb, ub, rho / (1.0 + mu), out)
        if ok:
            off = _off_segment(jac, twist, out, s_lin, s_ang) > GAVE_TOL
    copy_into(V[V_QP0], keep)
    if not ok:  # (no solve succeeded: the witness meets every level above)
        copy_into(out, w)
        s_lin = s_ang = math.nan
        off = _off_segment(jac, twist, out, 0.0, 0.0) > GAVE_TOL
    copy_into(V[V_QDOT], out)
    info[I_ALPHA_LIN], info[I_ALPHA_ANG] = s_lin, s_ang
    return off


@_kernel
def _off_segment(jac, twist, x, s_lin, s_ang):
    """|J x − S ω| [m/s and rad/s together]: the handle's motion off the scaled command."""
    m, nv = jac.shape
    e2 = 0.0
    for i in range(m):
        s = -(s_lin if i < 3 else s_ang) * twist[i]
        for k in range(nv):
            s += jac[i, k] * x[k]
        e2 += s * s
    return math.sqrt(e2)


@_kernel
def _put_kept(GK, lb, ub, parts, C, b):
    """What levels 1-3 keep (GK's rows with finite h, lb ≤ q̇ ≤ ub) and 0 ≤ s_p ≤ 1 for the
    ``parts`` scale variables after q̇, into C, b from row 0; returns the next free row."""
    nv = lb.shape[0]
    nc = _put_bounds(lb, ub, C, b, _put_rows(GK, C, b, 0))
    for p in range(parts):
        C[nc, nv + p], b[nc] = 1.0, 0.0
        C[nc + 1, nv + p], b[nc + 1] = -1.0, -1.0
        nc += 2
    return nc


@_kernel
def _deviation_solve(jac, twist, V, GK, lb, ub, rho, out):
    """Level 4 where the levels above force the handle aside: min ½|J q̇ − S ω|² over
    (q̇, s ∈ [0, 1]²) under what they keep, with level 5 as its ε-weighted tail
    (ε(½|q̇ − q̇₀|²_W + ½Σ(1 − s_p)²|ω_p|²)), so the deviation is the least the rows
    demand; then level 5 with that least kept (:func:`_kept_deviation`, ρ the scale's
    weight as in :func:`scaled_task_solve`). Returns (solved, s_lin, s_ang); ``out``
    gets q̇."""
    m, nv = jac.shape
    parts = 2 if m == 6 else 1
    n = nv + parts
    H, f, C, b = _qp_arrays(n, GK.shape[0] + 2 * nv + 2 * parts)
    big = 1.0 / EPS_TAIL  # the cost divided by ε: (1/ε)½|J q̇ − S ω|² + ½|q̇ − q̇₀|²_W + …
    _task_block(jac, V, big, H, f)
    for p in range(parts):
        lo, hi = (3 * p, 3 * p + 3) if m == 6 else (0, m)
        norm = 0.0
        for r in range(lo, hi):
            norm += twist[r] * twist[r]
        if norm > 1e-24:
            for i in range(nv):
                s = 0.0
                for r in range(lo, hi):
                    s -= jac[r, i] * twist[r]
                H[i, nv + p] = H[nv + p, i] = big * s
            H[nv + p, nv + p] = norm * (big + 1.0)
            f[nv + p] = -norm
        else:  # no command in this part: its factor is moot, pinned at 1
            H[nv + p, nv + p] = 1.0
            f[nv + p] = -1.0
    nc = _put_kept(GK, lb, ub, parts, C, b)
    x = np.empty(n)
    status = _scaled_qp(H, f, C, b, nc, x)
    if _accepted(status, x, GK, lb, ub, ACCEPT_TOL):
        _kept_deviation(jac, twist, V, GK, lb, ub, rho, x)
    copy_into(out, x[:nv])
    s_lin = min(1.0, max(0.0, x[nv]))
    s_ang = min(1.0, max(0.0, x[nv + 1])) if parts == 2 else 1.0
    return _accepted(status, out, GK, lb, ub, ACCEPT_TOL), s_lin, s_ang


@_kernel
def _kept_deviation(jac, twist, V, GK, lb, ub, rho, x):
    """Level 5 under level 4's optimum kept as a constraint, as for every other level:
    min ½|q̇ − q̇₀|²_W + ½ρΣ(1 − s_p)²|ω_p|² (the cost of :func:`scaled_task_solve`) over
    (q̇, s ∈ [0, 1]²) under what levels 1-3 keep and each component of the deviation
    δ = J q̇ − S ω within DEVIATION_TOL of the one the deviation QP found in x (δ at the
    least is unique: the kept set is a box about it). The deviation QP's own ε-tail alone
    lets a self-motion of small effect b on the deviation buy it at a cost b²/ε: q̇ then
    sits at a speed limit and flips side when b changes sign (a bang-bang at the per-tick
    bound, measured). x (nv + parts) is replaced where this QP is solved and accepted;
    else left as it is."""
    m, nv = jac.shape
    parts = x.shape[0] - nv
    n = nv + parts
    H, f, C, b = _qp_arrays(n, GK.shape[0] + 2 * nv + 2 * parts + 2 * m)
    for k in range(nv):
        H[k, k] = V[V_W, k]
        f[k] = -V[V_W, k] * V[V_QP0, k]
    for p in range(parts):
        norm = 0.0
        for r in range(3 * p, min(m, 3 * p + 3)):
            norm += twist[r] * twist[r]
        H[nv + p, nv + p] = rho * norm if norm > 1e-24 else 1.0
        f[nv + p] = -H[nv + p, nv + p]
    nc = _put_kept(GK, lb, ub, parts, C, b)
    for r in range(m):  # δ_r(q̇, s) = J_r q̇ − s_p ω_r within DEVIATION_TOL of δ_r(x)
        p = r // 3 if parts == 2 else 0
        d = -x[nv + p] * twist[r]
        for k in range(nv):
            d += jac[r, k] * x[k]
            C[nc, k], C[nc + 1, k] = jac[r, k], -jac[r, k]
        C[nc, nv + p], C[nc + 1, nv + p] = -twist[r], twist[r]
        b[nc], b[nc + 1] = d - DEVIATION_TOL, -d - DEVIATION_TOL
        nc += 2
    y = np.empty(n)
    if _accepted(_scaled_qp(H, f, C, b, nc, y), y, GK, lb, ub, ACCEPT_TOL):
        copy_into(x, y)


@_kernel
def scaled_task_solve(jac, twist, V, GH, lb, ub, Lf, rho, out, N):
    """Levels 4-5: the task scaled, never turned, J q̇ = (s_v v, s_w w), s ∈ [0, 1] (a
    position task has s_v only), under G q̇ ≤ h and lb ≤ q̇ ≤ ub, min ½|q̇ − q̇₀|²_W +
    ½ρ((1 − s_v)²|v|² + (1 − s_w)²|w|²). Every such q̇ is c₀ + s_v a + s_w b + N t
    (N (nv, k): a basis of the null space of J, V[V_N] for k = 1; c₀ = q̇₀ − W⁻¹JᵀMJq̇₀,
    a = W⁻¹JᵀM(v, 0), b = W⁻¹JᵀM(0, w), M = (JW⁻¹Jᵀ)⁻¹, Lf the factor of JW⁻¹Jᵀ): a QP in
    (s_v, s_w, t). The residual, (1 − s_v) v and (1 − s_w) w, lies along the command.
    ρ|v|² is the weight of the soft task it replaces (≤ 1/λ² on damped ticks: it
    shortens the motion as damped least squares does, without turning it). Returns
    (solved, s_v, s_w); ``out`` gets q̇."""
    m, nv = jac.shape
    parts = 2 if m == 6 else 1
    nx = parts + N.shape[1]
    qd0, w, w_inv = V[V_QP0], V[V_W], V[V_WINV]
    buf = np.zeros(2 * nx * nv + nv + 2 + nx * nx + 2 * nx + 6 * m)  # (one allocation for all below)
    B = buf[:nx * nv].reshape((nx, nv))  # rows of q̇ per variable: a, b, N's columns
    a = nx * nv
    Bt = buf[a:a + nx * nv].reshape((nv, nx))  # (B's transpose, filled below)
    a += nx * nv
    c0, norms = buf[a:a + nv], buf[a + nv:a + nv + 2]
    a += nv + 2
    H, f = buf[a:a + nx * nx].reshape((nx, nx)), buf[a + nx * nx:a + nx * nx + nx]
    a += nx * nx + nx
    x = buf[a:a + nx]
    # c0, and a (p = 0) and b (p = 1): the task-only optimum per unit of s_p
    scaled_task_points(jac, twist, qd0, w_inv, Lf, parts, c0, B, buf[a + nx:])
    for p in range(parts):
        for i in range(3 * p, min(m, 3 * p + 3)):
            norms[p] += twist[i] * twist[i]
    for j in range(N.shape[1]):
        for k in range(nv):
            B[parts + j, k] = N[k, j]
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
    for k in range(nv):
        for j in range(nx):
            Bt[k, j] = B[j, k]
    status = _affine_qp(H, f, c0, Bt, GH, lb, ub, parts, x, out, True)  # x: the rows and bounds, 0 ≤ s ≤ 1
    s_lin = min(1.0, max(0.0, x[0]))
    s_ang = min(1.0, max(0.0, x[1])) if parts == 2 else 1.0
    return _accepted(status, out, GH, lb, ub, ACCEPT_TOL), s_lin, s_ang


@_kernel
def _soft(q, twist, jac, prm, V, GH, info, rho, code):
    """The soft problem in the tick (no null-space structure, damped): with the per-tick
    bound, then without it; info[I_CODE] = ``code`` when solved, else left at
    CODE_NEED_SOFT for the caller."""
    if prm[P_SOFT] == 0.0:
        return
    lb, ub = V[V_LB], V[V_UB]
    for attempt in range(2):
        if attempt == 1:
            if info[I_RATEBOX] == 0.0:
                return
            lb, ub = np.empty(lb.shape[0]), np.empty(lb.shape[0])
            limit_bounds(q, V[V_LOW], V[V_HIGH], V[V_VMAX], prm[P_LGAIN], lb, ub)
            if prm[P_MAXJUMP] > 0.0:  # (the per-tick bound was in: within one motion)
                _reach(V[V_LASTQD], prm[P_MAXJUMP], lb, ub, V[V_LASTQD])
            info[I_DROPPED] = GAVE_SMOOTH
        ok, eq, ineq, bnd = soft_solve(jac, twist, V, GH, lb, ub, rho, V[V_WORK])
        if ok:
            copy_into(V[V_QDOT], V[V_WORK])
            info[I_EQ], info[I_INEQ], info[I_BND] = eq, ineq, bnd
            info[I_CODE] = code
            return
