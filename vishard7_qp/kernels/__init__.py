"""The compiled numerics of one tick (numba, cached on disk, warmed at construction).

This module is the *one* implementation of the per-tick mathematics; the Python
classes (:mod:`~vishard7_qp.clearance`, :mod:`~vishard7_qp.criteria`,
:mod:`~vishard7_qp.constraints`, the resolvers) call these functions, so what a
test checks through a class is what the control loop runs.

* VISHARD7's link 4 in closed form and the features of its distance pairs
  (paper eqs. 3-8 and 17; the clearance model of ``docs/formulation.md``).
* The preferred velocity q̇₀ (paper eqs. 16-22).
* The QP's rows: velocity dampers, the wrist-margin damper, joint-limit bounds.
* The task projection q̇ = q̇₀ + W⁻¹Jᵀ(JW⁻¹Jᵀ + λ²I)⁻¹(ω − Jq̇₀) (paper eqs. 1, 19).
* The structural solve of the QP: for a 6-D task on 7 joints the feasible set is the
  line q̇ = q̇_gp + t·n (n spanning the null space of J) and the optimum of
  ½|q̇ − q̇₀|²_W on it is q̇_gp + clamp(0, t_lo, t_hi)·n, exactly.
* The scaled task, where the hard task is infeasible or damped: J q̇ = (s_v v, s_w w),
  s ∈ [0, 1], a QP in (s_v, s_w, t) (:func:`scaled_task_solve`): the handle moves less,
  never elsewhere (docs/formulation.md §6).

Array layouts (float64, C order) shared with the Python side:

* ``FE`` (K, 1 + 2 nv), one row per feature: distance [m], link row nᵀJ_p (nv), rate
  row nᵀ(J_p − J_o) (nv).
* ``feat`` (K, FEAT_COLS = 10): for VISHARD7's pairs witness point on link 4 (x, y), on the obstacle (x, y),
  unit normal (x, y), parameter s along link 4, obstacle-Jacobian factor k = u/r (−1:
  static), du/dr of the arm point's distance u from the hand (``F_DU``), and the
  obstacle's own rate ḋ_o = −nᵀ v_o [m/s] (``F_DRIFT``: the part of ḋ that q̇ does not
  make, from the obstacle's velocity); for primitive pairs (:mod:`.shapes`) the 3-D
  witness points on the link and the obstacle, the normal, and ḋ_o in the same column.
* ``link4`` (10,): P4 (x, y), P5 (x, y), u = (cos θ, sin θ), ∂P4/∂(q2, q3) as
  (x2, x3, y2, y3).
* ``V`` (NV_ROWS, nv): per-joint vectors, rows named by the ``V_*`` indices.
* ``GH`` (m, nv + 1): damper rows G and right-hand sides h (+inf: inactive).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = [
    "PAIR_COLUMN", "PAIR_ARM", "PAIR_POINT", "PAIR_ARM_POINT", "pair_features", "preferred_velocity",
    "damper_rows", "limit_bounds", "return_velocity", "project", "nullspace_solve", "tick", "warm_up",
]

from .common import _kernel, FEAT_COLS, F_K, F_DU, F_DRIFT  # noqa: F401  (re-exported)
from .common import PAIR_COLUMN, PAIR_ARM, PAIR_POINT, PAIR_ARM_POINT, PAIR_PRIMITIVE  # noqa: F401
from .shapes import primitive_features

_TINY = 1e-12
_ARM_MIN = 1e-9

#: Half width [m] over which the forearm capsule's ends, min(arm_start, r) and
#: min(arm_end, r), are rounded (C¹) where the hand comes within arm_start of the
#: shoulder: the hard clip gave the damper row a jump of its gradient (a seam).
ARM_BLEND = 0.02

# Index families: each is unpacked from one range, whose last name is the family's size
# (a name added or dropped without changing the count raises at import).

# rows of V
(V_W, V_WINV, V_LOW, V_HIGH, V_VMAX, V_LASTQ, V_LASTQD, V_QDOT, V_QDOT0, V_QP0, V_SING, V_COLL, V_LB, V_UB,
 V_GP, V_N, V_WORK, V_AVAIL, NV_ROWS) = range(19)

# prm (constant parameters of a resolver; P_SAME_MOTION: the largest |Δq| of a joint
# between two ticks of one motion [rad or m], beyond which the least-change term and the
# per-tick bound do not apply)
(P_SING_JOINT, P_K_SA, P_ESCAPE, P_RADIUS, P_K_CA, P_DMIN, P_DMAX, P_THRESH, P_LAMMAX, P_DGAIN, P_DSAFE,
 P_SDAMP, P_SINF, P_SSAFE, P_SXI, P_LGAIN, P_RETURN, P_MAXCHANGE, P_SAME_MOTION, P_NULLSPACE, P_SOFT,
 P_SHORTFALL, P_RATE_LIN, P_RATE_ANG, P_RECOVER, P_EXACT, P_DT, P_CHANGE, P_MANIP, N_PRM) = range(30)

# info (outputs of a tick)
(I_CSA, I_LAM, I_MANIP, I_CODE, I_EQ, I_INEQ, I_BND, I_RATEBOX, I_ACTIVE,
 I_HAS_LAST, I_CHANGE, I_DROPPED, I_ALPHA_LIN, I_ALPHA_ANG, I_STILL, I_HARD, I_RHO, N_INFO) = range(18)

# I_DROPPED values: which relaxation of the scaled task was needed (see :func:`_scaled`)
LEVEL_AS_BUILT, LEVEL_SMOOTH, LEVEL_NO_RATEBOX, LEVEL_FOLLOW, LEVEL_RECOVER, LEVEL_HOLD, LEVEL_EASE = range(7)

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

# I_CODE values
(CODE_GP, CODE_SOLVED, CODE_DAMPED, CODE_NEED_SOFT, CODE_NEED_GENERAL, CODE_SINGULAR, CODE_RELAXED,
 CODE_DAMPED_SOFT, CODE_BAD_INPUT) = range(9)

#: A solution is accepted when the equality, damper and bound residuals are within this.
ACCEPT_TOL = 1e-6

#: How far [in the rows' own units, after scaling] the compiled solves may step over a
#: row while solving (their results are still checked against ACCEPT_TOL).
FEAS_MARGIN = 1e-9

#: Smallest DLS factor λ that is applied (see :func:`damping`).
LAMBDA_MIN = 1e-4

#: Smallest weight ρ of the scaled task on a damped tick (see :func:`damping`): at a
#: singular posture (σ = 0) its bound 4σ²/need² is 0. At 1 (before) the floor undid the
#: bound where joints held by their bounds leave the rest singular (a joint outside its
#: range, the wrist aligned): s_w swung 0.27 ↔ 0.77 and q̇7 ±0.15 rad/s tick to tick
#: (docs/formulation.md §6, item 2).
RHO_MIN = 0.01

#: Largest |entry| of q or of a twist (as :data:`vishard7_qp.robot.MAX_INPUT`).
MAX_INPUT = 1e6


# --- VISHARD7's link 4 (paper eqs. 3, 17) -------------------------------------------

@_kernel
def link4_state(q, l2, l3, l4h, out):
    """P4, P5, u and ∂P4/∂(q2, q3) of link 4 from q alone, into ``out`` (10,)."""
    t2 = q[1]
    t23 = t2 + q[2]
    t234 = t23 + q[3]
    c2, s2, c23, s23 = math.cos(t2), math.sin(t2), math.cos(t23), math.sin(t23)
    c234, s234 = math.cos(t234), math.sin(t234)
    x4 = l2 * c2 + l3 * c23
    y4 = l2 * s2 + l3 * s23
    out[0] = x4
    out[1] = y4
    out[2] = x4 + l4h * c234
    out[3] = y4 + l4h * s234
    out[4] = c234
    out[5] = s234
    out[6] = -l2 * s2 - l3 * s23
    out[7] = -l3 * s23
    out[8] = x4
    out[9] = l3 * c23


@_kernel
def _body_row(L, px, py, nx, ny, row):
    """nᵀ J_p of the link-4 material point p into ``row`` (nv,): v_p = v_P4 + θ̇ ẑ × (p − P4)."""
    spin = ny * (px - L[0]) - nx * (py - L[1])
    row[:] = 0.0
    row[1] = nx * L[6] + ny * L[8] + spin
    row[2] = nx * L[7] + ny * L[9] + spin
    row[3] = spin


@_kernel
def _obstacle_rate(L, mx, my, nv, FE, i):
    """rate row = link row − mᵀ J_P5 (the obstacle point moves with the handle)."""
    r5x, r5y = L[2] - L[0], L[3] - L[1]
    spin5 = my * r5x - mx * r5y
    FE[i, 1 + nv:] = FE[i, 1:1 + nv]
    FE[i, 2 + nv] -= mx * L[6] + my * L[8] + spin5
    FE[i, 3 + nv] -= mx * L[7] + my * L[9] + spin5
    FE[i, 4 + nv] -= spin5


@_kernel
def _segment_point(ax, ay, bx, by, x, y):
    ux, uy = bx - ax, by - ay
    length2 = ux * ux + uy * uy
    t = ((x - ax) * ux + (y - ay) * uy) / length2 if length2 > 0.0 else 0.0
    t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
    return t, ax + t * ux, ay + t * uy


@_kernel
def _box_point(x, y, lox, loy, hix, hiy):
    """(d, n_x, n_y, c_x, c_y): signed distance of a point to an axis-aligned box, the
    unit normal from the box to the point and the box's closest point. Inside: minus
    the depth to the nearest face, normal out through it."""
    cx = lox if x < lox else (hix if x > hix else x)
    cy = loy if y < loy else (hiy if y > hiy else y)
    dx, dy = x - cx, y - cy
    d = math.sqrt(dx * dx + dy * dy)
    if d > _TINY:
        return d, dx / d, dy / d, cx, cy
    best, bnx, bny = x - lox, -1.0, 0.0
    for depth, nx, ny in ((hix - x, 1.0, 0.0), (y - loy, 0.0, -1.0), (hiy - y, 0.0, 1.0)):
        if depth < best or (depth == best and (nx < bnx or (nx == bnx and ny < bny))):
            best, bnx, bny = depth, nx, ny
    return -best, bnx, bny, x + bnx * best, y + bny * best


@_kernel
def _link_closest(L, length, w, x, y):
    """Closest point of link 4's box (length × 2w from P4 along u) to (x, y)."""
    ux, uy = L[4], L[5]
    rx, ry = x - L[0], y - L[1]
    al, be = rx * ux + ry * uy, -rx * uy + ry * ux
    al = 0.0 if al < 0.0 else (length if al > length else al)
    be = -w if be < -w else (w if be > w else be)
    return L[0] + al * ux - be * uy, L[1] + al * uy + be * ux


@_kernel
def _penetration(verts, other, axes):
    """Separating-axis test of two convex point sets (tuples of (x, y)): (found,
    depth [m], n_x, n_y), the normal pointing from ``other`` to ``verts``."""
    best, bx, by = math.inf, 0.0, 0.0
    for ax, ay in axes:
        hv, lv, ho, lo = -math.inf, math.inf, -math.inf, math.inf
        for x, y in verts:
            p = x * ax + y * ay
            hv = max(hv, p)
            lv = min(lv, p)
        for x, y in other:
            p = x * ax + y * ay
            ho = max(ho, p)
            lo = min(lo, p)
        overlap = min(hv - lo, ho - lv)
        if overlap <= 0.0:
            return False, 0.0, 0.0, 0.0
        if overlap < best:
            sign = 1.0 if (hv + lv) - (ho + lo) >= 0.0 else -1.0
            best, bx, by = overlap, sign * ax, sign * ay
    return True, best, bx, by


@_kernel
def _segments_apart(ax, ay, bx, by, cx, cy, dx, dy, gap):
    """True when the segments a-b and c-d are certainly more than ``gap`` apart."""
    pts = ((ax, ay, cx, cy, dx, dy), (bx, by, cx, cy, dx, dy), (cx, cy, ax, ay, bx, by), (dx, dy, ax, ay, bx, by))
    for px, py, sx, sy, tx, ty in pts:
        _, x, y = _segment_point(sx, sy, tx, ty, px, py)
        if math.sqrt((px - x) ** 2 + (py - y) ** 2) <= gap:
            return False
    s1 = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    s2 = (bx - ax) * (dy - ay) - (by - ay) * (dx - ax)
    s3 = (dx - cx) * (ay - cy) - (dy - cy) * (ax - cx)
    s4 = (dx - cx) * (by - cy) - (dy - cy) * (bx - cx)
    return not (s1 * s2 < 0.0 and s3 * s4 < 0.0)


@_kernel
def _put(feat, FE, i, d, px, py, ox, oy, nx, ny):
    FE[i, 0] = d
    feat[i, 0] = px
    feat[i, 1] = py
    feat[i, 2] = ox
    feat[i, 3] = oy
    feat[i, 4] = nx
    feat[i, 5] = ny
    feat[i, 7] = -1.0
    feat[i, 8] = 0.0
    feat[i, 9] = 0.0


@_kernel
def _corners(L, length, w):
    """Link 4's box corners ((x, y) x 4): P4 ∓ w v, then P5 ± w v (v ⟂ u)."""
    ux, uy = L[4], L[5]
    wx, wy = -uy * w, ux * w
    ex, ey = L[0] + length * ux, L[1] + length * uy
    return ((L[0] - wx, L[1] - wy), (L[0] + wx, L[1] + wy), (ex + wx, ey + wy), (ex - wx, ey - wy))


@_kernel
def _deepest(verts, nx, ny):
    best, bx, by = math.inf, 0.0, 0.0
    for x, y in verts:
        p = x * nx + y * ny
        if p < best:
            best, bx, by = p, x, y
    return bx, by


@_kernel
def _column_pair(L, p, FE, feat, o):
    """Link 4's box and cylinder against the column's box: 10 features from row ``o``
    (4 link corners, 4 column corners, the handle's cylinder, penetration)."""
    length, w, rc = p[2], p[3], p[4]
    lox, loy, hix, hiy, bound_radius, ccx, ccy = p[5], p[6], p[7], p[8], p[9], p[10], p[11]
    verts = _corners(L, length, w)
    k = 0
    for x, y in verts:
        d, nx, ny, cx, cy = _box_point(x, y, lox, loy, hix, hiy)
        _put(feat, FE, o + k, d, x, y, cx, cy, nx, ny)
        k += 1
    col = ((lox, loy), (hix, loy), (hix, hiy), (lox, hiy))
    k = 4
    for cx, cy in col:
        x, y = _link_closest(L, length, w, cx, cy)
        dx, dy = x - cx, y - cy
        d = math.sqrt(dx * dx + dy * dy)
        if d > _TINY:
            _put(feat, FE, o + k, d, x, y, cx, cy, dx / d, dy / d)
        else:  # the corner is inside link 4's box: the penetration feature covers it
            _put(feat, FE, o + k, math.inf, x, y, cx, cy, 0.0, 0.0)
        k += 1
    x5, y5 = L[0] + length * L[4], L[1] + length * L[5]
    d, nx, ny, cx, cy = _box_point(x5, y5, lox, loy, hix, hiy)
    _put(feat, FE, o + 8, d - rc, x5 - rc * nx, y5 - rc * ny, cx, cy, nx, ny)
    _, sx, sy = _segment_point(L[0], L[1], x5, y5, ccx, ccy)
    hit = False
    nx, ny = 0.0, 0.0
    depth = 0.0
    if math.sqrt((sx - ccx) ** 2 + (sy - ccy) ** 2) <= bound_radius:  # else certainly apart
        axes = ((1.0, 0.0), (0.0, 1.0), (L[4], L[5]), (-L[5], L[4]))
        hit, depth, nx, ny = _penetration(verts, col, axes)
    if not hit:
        _put(feat, FE, o + 9, math.inf, x5, y5, x5, y5, 0.0, 0.0)
    else:
        x, y = _deepest(verts, nx, ny)
        for k in range(9):  # overlapping bodies: only the penetration feature counts
            FE[o + k, 0] = math.inf
        _put(feat, FE, o + 9, -depth, x, y, x + depth * nx, y + depth * ny, nx, ny)
    nv = (FE.shape[1] - 1) // 2
    for k in range(10):
        i = o + k
        _body_row(L, feat[i, 0], feat[i, 1], feat[i, 4], feat[i, 5], FE[i, 1:1 + nv])
        FE[i, 1 + nv:] = FE[i, 1:1 + nv]
        feat[i, 6] = ((feat[i, 0] - L[0]) * L[4] + (feat[i, 1] - L[1]) * L[5]) / length


@_kernel
def _arm_direction(hx, hy, sx, sy):
    ux, uy = sx - hx, sy - hy
    r = math.sqrt(ux * ux + uy * uy)
    if r < _ARM_MIN:
        return 1.0, 0.0, r
    return ux / r, uy / r, r


@_kernel
def smooth_clip(limit, r, width):
    """(c, dc/dr): c = min(limit, r) [m] rounded (C¹) over r ∈ [limit − width,
    limit + width] by c = r − x²/(4 width), x = r − limit + width; c ≤ min(limit, r)."""
    if width <= 0.0:
        return (r, 1.0) if r < limit else (limit, 0.0)
    x = r - (limit - width)
    if x <= 0.0:
        return r, 1.0
    if x >= 2.0 * width:
        return limit, 0.0
    return r - x * x / (4.0 * width), 1.0 - x / (2.0 * width)


@_kernel
def arm_ends(r, start, end):
    """(a, da/dr, b, db/dr): where the forearm capsule's axis starts and ends [m from
    the hand] for a hand-shoulder distance r: min(start, r) and min(end, r), rounded
    over ±min(ARM_BLEND, half the end's distance) so that the damper rows stay
    continuous in q where r crosses them."""
    a, da = smooth_clip(start, r, min(ARM_BLEND, 0.5 * start))
    b, db = smooth_clip(end, r, min(ARM_BLEND, 0.5 * end))
    if b < a:
        b, db = a, da
    return a, da, b, db


@_kernel
def _arm_feature(feat, FE, i, px, py, xx, xy, u, du, extra, ra, fx, fy):
    dx, dy = px - xx, py - xy
    dist = math.sqrt(dx * dx + dy * dy)
    if dist > _TINY:
        nx, ny = dx / dist, dy / dist
    else:
        nx, ny = fx, fy
    _put(feat, FE, i, dist - ra - extra, px - extra * nx, py - extra * ny, xx + ra * nx, xy + ra * ny, nx, ny)
    feat[i, F_K] = u
    feat[i, F_DU] = du


@_kernel
def _arm_rates(L, FE, feat, i, ex, ey, r, vx, vy):
    """The rate row and the obstacle's own rate of feature i on the arm: the obstacle
    point X = P_EE + u(r) e (e the unit vector to the shoulder P_op, r = |P_op − P_EE|)
    moves as dX = (I − u' eeᵀ − k (I − eeᵀ)) dP_EE + (u' eeᵀ + k (I − eeᵀ)) dP_op,
    k = u/r, u' = du/dr: ḋ = nᵀ(J_p − dX/dP_EE J_EE) q̇ − nᵀ dX/dP_op v_op. feat[i, F_K]
    holds u on entry, k on exit (−1 where X is the shoulder itself, r ≈ 0)."""
    nv = (FE.shape[1] - 1) // 2
    nx, ny = feat[i, 4], feat[i, 5]
    u, du = feat[i, F_K], feat[i, F_DU]
    if r < _ARM_MIN:  # hand on the shoulder: X is P_op
        FE[i, 1 + nv:] = FE[i, 1:1 + nv]
        feat[i, F_K] = -1.0
        feat[i, F_DRIFT] = -(nx * vx + ny * vy)
        return
    kk = u / r
    en = ex * nx + ey * ny
    mx = (1.0 - kk) * nx + (kk - du) * en * ex
    my = (1.0 - kk) * ny + (kk - du) * en * ey
    _obstacle_rate(L, mx, my, nv, FE, i)
    # nᵀ dX/dP_op = n − m (dX/dP_EE + dX/dP_op = I)
    feat[i, F_K] = kk
    feat[i, F_DRIFT] = -((nx - mx) * vx + (ny - my) * vy)


@_kernel
def _arm_pair(L, p, FE, feat, aux, o):
    """Link 4's box and cylinder against the forearm capsule: 8 features from row ``o``
    (4 link corners, the capsule's 2 axis ends, the handle's cylinder, penetration).
    p[5:7] the shoulder P_op, p[7] the radius, p[8:10] arm_start and arm_end, p[10:12]
    the shoulder's velocity [m/s]."""
    length, w, rc = p[2], p[3], p[4]
    shx, shy, ra, a0, b0, vx, vy = p[5], p[6], p[7], p[8], p[9], p[10], p[11]
    verts = _corners(L, length, w)
    x4, y4 = L[0], L[1]
    x5, y5 = x4 + length * L[4], y4 + length * L[5]
    ex, ey, r = _arm_direction(x5, y5, shx, shy)
    a, da, b, db = arm_ends(r, a0, b0)
    sx, sy, tx, ty = x5 + a * ex, y5 + a * ey, x5 + b * ex, y5 + b * ey
    fx = 0.5 * (verts[0][0] + verts[2][0] - sx - tx)
    fy = 0.5 * (verts[0][1] + verts[2][1] - sy - ty)
    f = math.sqrt(fx * fx + fy * fy)
    if f > _TINY:
        fx, fy = fx / f, fy / f
    else:
        fx, fy = -ey, ex
    # feat[i, F_K] holds the witness's distance u from the hand along the arm until
    # _arm_rates replaces it by the obstacle factor k = u / r
    k = 0
    for x, y in verts:
        t, xx, xy = _segment_point(sx, sy, tx, ty, x, y)
        _arm_feature(feat, FE, o + k, x, y, xx, xy, a + t * (b - a), da + t * (db - da), 0.0, ra, fx, fy)
        k += 1
    x, y = _link_closest(L, length, w, sx, sy)
    _arm_feature(feat, FE, o + 4, x, y, sx, sy, a, da, 0.0, ra, fx, fy)
    x, y = _link_closest(L, length, w, tx, ty)
    _arm_feature(feat, FE, o + 5, x, y, tx, ty, b, db, 0.0, ra, fx, fy)
    t, xx, xy = _segment_point(sx, sy, tx, ty, x5, y5)
    _arm_feature(feat, FE, o + 6, x5, y5, xx, xy, a + t * (b - a), da + t * (db - da), rc, ra, fx, fy)
    hit, depth, nx, ny = False, 0.0, 0.0, 0.0
    if not _segments_apart(x4, y4, x5, y5, sx, sy, tx, ty, w):
        axes = ((L[4], L[5]), (-L[5], L[4]), (-ey, ex))
        hit, depth, nx, ny = _penetration(verts, ((sx, sy), (tx, ty)), axes)
    if not hit:
        _put(feat, FE, o + 7, math.inf, x5, y5, x5, y5, 0.0, 0.0)
        feat[o + 7, F_K] = b
        feat[o + 7, F_DU] = db
    else:
        x, y = _deepest(verts, nx, ny)
        t, xx, xy = _segment_point(sx, sy, tx, ty, x, y)
        for k in range(7):
            FE[o + k, 0] = math.inf
        _put(feat, FE, o + 7, -depth - ra, x, y, x + depth * nx, y + depth * ny, nx, ny)
        feat[o + 7, F_K] = a + t * (b - a)
        feat[o + 7, F_DU] = da + t * (db - da)
    nv = (FE.shape[1] - 1) // 2
    for k in range(8):
        i = o + k
        _body_row(L, feat[i, 0], feat[i, 1], feat[i, 4], feat[i, 5], FE[i, 1:1 + nv])
        feat[i, 6] = ((feat[i, 0] - x4) * L[4] + (feat[i, 1] - y4) * L[5]) / length
        _arm_rates(L, FE, feat, i, ex, ey, r, vx, vy)
    aux[0], aux[1], aux[2] = ex, ey, r


@_kernel
def _point_feature(L, ox, oy, FE, feat, i):
    """Link 4's axis P4-P5 against the point (o_x, o_y) (paper eqs. 4-6)."""
    ax, ay, bx, by = L[0], L[1], L[2], L[3]
    s, px, py = _segment_point(ax, ay, bx, by, ox, oy)
    dx, dy = px - ox, py - oy
    d = math.sqrt(dx * dx + dy * dy)
    if d > _TINY:
        nx, ny = dx / d, dy / d
    else:  # touching: push along the segment's left normal
        ux, uy = bx - ax, by - ay
        norm = math.sqrt(ux * ux + uy * uy)
        norm = norm if norm > 0.0 else 1.0
        nx, ny = -uy / norm, ux / norm
    _put(feat, FE, i, d, px, py, ox, oy, nx, ny)
    feat[i, 6] = s
    nv = (FE.shape[1] - 1) // 2
    _body_row(L, px, py, nx, ny, FE[i, 1:1 + nv])
    FE[i, 1 + nv:] = FE[i, 1:1 + nv]


@_kernel
def _arm_point_pair(L, p, FE, feat, aux, i):
    """Link 4's axis against the paper's arm point P_h = P_EE + reach e (eqs. 7-8);
    p[5:7] the shoulder, p[7] the reach, p[8:10] the shoulder's velocity [m/s]."""
    ex, ey, r = _arm_direction(L[2], L[3], p[5], p[6])
    reach = p[7]
    _point_feature(L, L[2] + reach * ex, L[3] + reach * ey, FE, feat, i)
    feat[i, F_K] = reach
    feat[i, F_DU] = 0.0
    if r > _ARM_MIN:
        _arm_rates(L, FE, feat, i, ex, ey, r, p[8], p[9])
    else:  # hand on the shoulder: the arm's direction is fixed (+x), P_h moves with both
        nx, ny = feat[i, 4], feat[i, 5]
        nv = (FE.shape[1] - 1) // 2
        _obstacle_rate(L, nx, ny, nv, FE, i)
        feat[i, F_K] = 0.0
        feat[i, F_DRIFT] = 0.0
    aux[0], aux[1], aux[2] = ex, ey, r


@_kernel
def pair_features(q, kinds, params, offsets, FE, feat, aux, L):
    """Every feature of VISHARD7's pairs at posture q.

    kinds (npairs,) int: PAIR_*; params (npairs, 12): l2, l3, link length, half width,
    disc radius, then the pair's own (column box: lo, hi, bounding radius, centre; capsule:
    shoulder, radius, start, end; point: o; arm point: shoulder, reach); offsets
    (npairs + 1,): first feature row of each pair. Writes FE, feat, aux (npairs, 4:
    e_x, e_y, r of the arm, index of the closest feature) and L (link 4).
    """
    if kinds.shape[0] == 0:
        return
    link4_state(q, params[0, 0], params[0, 1], params[0, 2], L)
    for j in range(kinds.shape[0]):
        o = offsets[j]
        kind = kinds[j]
        p = params[j]
        if kind == PAIR_COLUMN:
            _column_pair(L, p, FE, feat, o)
        elif kind == PAIR_ARM:
            _arm_pair(L, p, FE, feat, aux[j], o)
        elif kind == PAIR_POINT:
            _point_feature(L, p[5], p[6], FE, feat, o)
        else:
            _arm_point_pair(L, p, FE, feat, aux[j], o)
        best, k = math.inf, o
        for i in range(o, offsets[j + 1]):
            if FE[i, 0] < best:
                best, k = FE[i, 0], i
        aux[j, 3] = k


# --- criteria (paper eqs. 16-22) -------------------------------------------------

@_kernel
def collision_weight(d, d_min, d_max):
    """C_CA(d) (paper eq. 21)."""
    if d >= d_max:
        return 0.0
    if d <= d_min:
        return 1.0
    return (d_max - d) / (d_max - d_min)


@_kernel
def preferred_velocity(q, jac, FE, offsets, prm, V, c_ca):
    """q̇₀ = k_SA C_SA ∇H_SA + k_CA Σ_i C_CA,i H_CA,i (eq. 19 with eqs. 16-18, 20-22) into
    V[V_QDOT0] with its parts V[V_SING], V[V_COLL]; C_CA per pair into ``c_ca``.
    Returns C_SA. Every feature i adds k_CA C_CA(d_i) J_p,iᵀn_i (d_f − d_i)/d_f; a
    pair's C_CA is that of its closest feature; C_SA = 1 − max C_CA. H_SA is VISHARD7's
    wrist term (eq. 20) on joint P_SING_JOINT, or with P_MANIP set H_SA = −w, Yoshikawa's
    manipulability of ``jac`` (:func:`manipulability_gradient`; ascended, as k_SA ≤ 0)."""
    nv = V.shape[1]
    coll = V[V_COLL]
    coll[:] = 0.0
    npairs = offsets.shape[0] - 1
    c_sa = 1.0
    if prm[P_ESCAPE] != 0.0:
        d_min, d_max, radius, k_ca = prm[P_DMIN], prm[P_DMAX], prm[P_RADIUS], prm[P_K_CA]
        near = min(d_max, radius)
        top = 0.0
        for j in range(npairs):
            closest = math.inf
            for i in range(offsets[j], offsets[j + 1]):
                d = FE[i, 0]
                closest = min(closest, d)
                if d < near:  # C_CA > 0 and the escape velocity is not 0
                    c = min((d_max - d) / (d_max - d_min), 1.0)
                    g = k_ca * (c * (radius - d) / radius)
                    for k in range(nv):
                        coll[k] += g * FE[i, 1 + k]
            c_ca[j] = collision_weight(closest, d_min, d_max)
            top = max(top, c_ca[j])
        if npairs > 0:
            c_sa = 1.0 - top
    else:
        c_ca[:] = 0.0
    sing = V[V_SING]
    sing[:] = 0.0
    joint = int(prm[P_SING_JOINT])
    if joint >= 0:  # k_SA C_SA ∇H_SA (eq. 20)
        sing[joint] = prm[P_K_SA] * c_sa * (2.0 * q[joint] - math.pi) / math.pi
    elif prm[P_MANIP] != 0.0 and jac.shape[0] == 6:  # H_SA = −w: k_SA C_SA (−∇w)
        manipulability_gradient(jac, V[V_WORK])
        for k in range(nv):
            sing[k] = -prm[P_K_SA] * c_sa * V[V_WORK, k]
    for k in range(nv):
        V[V_QDOT0, k] = sing[k] + coll[k]
    return c_sa


@_kernel
def manipulability_gradient(jac, out):
    """w = sqrt(det(J Jᵀ)) (Yoshikawa) of a 6 x nv Jacobian (linear rows first, at the
    task point, base-aligned) of a serial chain of revolute joints in chain order, and
    ∂w/∂q into ``out``: ∂w/∂q_k = w tr(J⁺ ∂J/∂q_k), J⁺ = Jᵀ(JJᵀ)⁻¹, with the geometric
    Hessian of such a chain from J alone (column i = (a_i × (p − o_i), a_i)): for
    j ≤ i, ∂J_i/∂q_j = (a_j × J_v,i, a_j × a_i); for j > i, (a_i × J_v,j, 0).
    Returns w (0 and out = 0 where J J ᵀ is singular)."""
    m, nv = jac.shape
    A = np.empty((m, m))
    for r in range(m):
        for c in range(r + 1):
            s = 0.0
            for k in range(nv):
                s += jac[r, k] * jac[c, k]
            A[r, c] = s
            A[c, r] = s
    Lw = np.empty((m, m))
    out[:] = 0.0
    if not _cholesky(A, Lw):
        return 0.0
    w = 1.0
    for r in range(m):
        w *= Lw[r, r]
    # Y = (JJᵀ)⁻¹ J, column by column
    Y = np.empty((m, nv))
    col = np.empty(m)
    y = np.empty(m)
    for i in range(nv):
        for r in range(m):
            col[r] = jac[r, i]
        _chol_solve(Lw, col, y)
        for r in range(m):
            Y[r, i] = y[r]
    for k in range(nv):  # tr(J⁺ ∂J/∂q_k) = Σ_i Y[:, i] · ∂J_i/∂q_k
        ak0, ak1, ak2 = jac[3, k], jac[4, k], jac[5, k]
        total = 0.0
        for i in range(nv):
            if k <= i:  # joint k moves column i rigidly
                v0, v1, v2 = jac[0, i], jac[1, i], jac[2, i]
                a0, a1, a2 = jac[3, i], jac[4, i], jac[5, i]
                d0, d1, d2 = ak1 * v2 - ak2 * v1, ak2 * v0 - ak0 * v2, ak0 * v1 - ak1 * v0
                e0, e1, e2 = ak1 * a2 - ak2 * a1, ak2 * a0 - ak0 * a2, ak0 * a1 - ak1 * a0
            else:  # joint k moves only the task point
                a0, a1, a2 = jac[3, i], jac[4, i], jac[5, i]
                v0, v1, v2 = jac[0, k], jac[1, k], jac[2, k]
                d0, d1, d2 = a1 * v2 - a2 * v1, a2 * v0 - a0 * v2, a0 * v1 - a1 * v0
                e0 = e1 = e2 = 0.0
            total += Y[0, i] * d0 + Y[1, i] * d1 + Y[2, i] * d2 + Y[3, i] * e0 + Y[4, i] * e1 + Y[5, i] * e2
        out[k] = w * total
    return w


# --- rows of the QP (docs/formulation.md §5) ------------------------------------------

@_kernel
def damper_rows(FE, feat, gain, safety, recover, GH, start):
    """The velocity dampers (Faverjon and Tournassoud) per feature into
    GH[start:start + K]: ḋ = nᵀ(J_p − J_o) q̇ + ḋ_o ≥ −min(gain (d − d_s), ...) as
    G = −rate row, h = max(gain (d − d_s), −recover) + ḋ_o, with ḋ_o = feat[:, F_DRIFT]
    the obstacle's own rate [m/s] (−nᵀ v_o) and ``recover`` [m/s] the largest speed of
    separation asked for inside d_s; an unused feature (d = +inf) gives G = 0, h = +inf."""
    nv = GH.shape[1] - 1
    for i in range(FE.shape[0]):
        r = start + i
        d = FE[i, 0]
        if d < math.inf:
            for k in range(nv):
                GH[r, k] = -FE[i, 1 + nv + k]
            GH[r, nv] = max(gain * (d - safety), -recover) + feat[i, F_DRIFT]
        else:
            GH[r, :nv] = 0.0
            GH[r, nv] = math.inf


@_kernel
def singularity_row(q, joint, influence, safety, xi, GH, r):
    """−ṁ ≤ ξ (m − m_s)/(m_inf − m_s), m = |q_j − nearest of 0, π| (kept on its side)."""
    nv = GH.shape[1] - 1
    x = q[joint]
    nearest = 0.0 if x <= math.pi / 2 else math.pi
    margin = abs(x - nearest)
    sign = 1.0 if x >= nearest else -1.0
    GH[r, :nv] = 0.0
    GH[r, joint] = -sign
    GH[r, nv] = xi * (margin - safety) / (influence - safety)


@_kernel
def limit_bounds(q, low, high, vmax, gain, lb, ub):
    """lb = max(−v, min(0, −gain (q − low))), ub = min(v, max(0, gain (high − q)))."""
    for k in range(q.shape[0]):
        lb[k] = max(-vmax[k], min(gain * (low[k] - q[k]), 0.0))
        ub[k] = min(vmax[k], max(gain * (high[k] - q[k]), 0.0))


@_kernel
def return_velocity(q, low, high, gain, rate, out):
    """The pull back into range of joints outside it into ``out``; False (and ``out``
    zero) when every joint is within its range."""
    any_out = False
    for k in range(q.shape[0]):
        below = low[k] - q[k]
        above = q[k] - high[k]
        out[k] = min(gain * max(below, 0.0), rate) - min(gain * max(above, 0.0), rate)
        if below > 0.0 or above > 0.0:
            any_out = True
    return any_out


# --- task projection (paper eqs. 1, 19) ------------------------------------------

@_kernel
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


@_kernel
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


@_kernel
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


@_kernel
def _inverse_trace(Lf, col):
    """tr (L Lᵀ)⁻¹ = |L⁻¹|²_F, column by column (``col``: m floats of work space)."""
    m = Lf.shape[0]
    total = 0.0
    for j in range(m):
        for i in range(j, m):
            s = 1.0 if i == j else 0.0
            for k in range(j, i):
                s -= Lf[i, k] * col[k]
            col[i] = s / Lf[i, i]
            total += col[i] * col[i]
    return total


@_kernel
def damping(jac, twist, w_inv, avail, manip, ok, Lf, threshold, lam_max, rate_lin, rate_ang, col):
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
    or λ_r from s² = 0). ``col``: m floats of work space.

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
        s2 = 1.0 / _inverse_trace(Lf, col) if ok else 0.0
        # J diag(a²) W⁻¹ Jᵀ ⪰ a_min² JW⁻¹Jᵀ, so its s² ≥ a_min² s²: when that already
        # exceeds the need, the reduced matrix cannot ask for damping (most ticks)
        if a_min < 1.0 and need > a_min * a_min * s2:
            gram = np.empty((m, m))
            _gram(jac, w_inv * avail * avail, gram)
            Le = np.empty((m, m))
            s2 = 1.0 / _inverse_trace(Le, col) if _cholesky(gram, Le) else 0.0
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
    m² + 2m floats of work space."""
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
    # (Lf holds a 6 x 6 factor; a task of m < 6 rows uses its leading m x m block)
    lam, rho = damping(jac, twist, w_inv, avail, manip, ok, Lf[:m, :m], threshold, lam_max, rate_lin, rate_ang, y)
    if lam > 0.0 or not ok:
        damped = gram.copy()
        for i in range(m):
            damped[i, i] += lam * lam
        Ld = np.empty((m, m))
        if not _cholesky(damped, Ld):
            return math.nan, manip, rho
        _chol_solve(Ld, rhs, y)
    else:
        _chol_solve(Lf, rhs, y)
    for k in range(nv):
        s = 0.0
        for i in range(m):
            s += jac[i, k] * y[i]
        out[k] = qdot0[k] + w_inv[k] * s
    return lam, manip, rho


@_kernel
def null_vector(jac, w_inv, Lf, n, scratch):
    """Unit vector spanning the null space of J (6 x 7, full rank; Lf: factor of
    JW⁻¹Jᵀ): the largest column of the W-projector I − W⁻¹Jᵀ(JW⁻¹Jᵀ)⁻¹J, projected
    once more to clean its task component (|J n| ~ 1e-16)."""
    m, nv = jac.shape
    Z = scratch[:m * nv].reshape((m, nv))  # L⁻¹ J
    for c in range(nv):
        for i in range(m):
            s = jac[i, c]
            for k in range(i):
                s -= Lf[i, k] * Z[k, c]
            Z[i, c] = s / Lf[i, i]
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


# --- the whole tick --------------------------------------------------------------

@_kernel
def structural_solve(jac, twist, qgp, n, GH, lb, ub, out):
    """The hard QP of a 6-D task on 7 joints (formulation §5) on its solution line
    q̇ = q̇_gp + t n (q̇_gp from :func:`project`, n from :func:`null_vector`):
    :func:`nullspace_solve`, then the residuals of its q̇ (into ``out``). The one
    structural path of the tick and of :class:`~vishard7_qp.backends.NullspaceBackend`.

    Returns (accepted: every residual ≤ ACCEPT_TOL, feasible, active, eq, ineq, bnd)."""
    feasible, _t, _t_lo, _t_hi, active = nullspace_solve(qgp, n, GH, lb, ub, out)
    eq, ineq, bnd = residuals(jac, twist, GH, lb, ub, out)
    return eq <= ACCEPT_TOL and ineq <= ACCEPT_TOL and bnd <= ACCEPT_TOL, feasible, active, eq, ineq, bnd


@_kernel
def tick(qp, q, twist, jac, FE, feat, offsets, prm, V, GH, c_ca, info, Lf, scratch):
    """One tick after the kinematics and the features: q̇₀, the task projection and,
    for the QP (``qp`` True), its rows, bounds and the structural solve.

    Writes V (rows V_QDOT0 .. V_N), GH, c_ca, Lf and info; info[I_CODE] says what is
    left to the caller: CODE_GP (gradient projection done), CODE_SOLVED (the QP's
    optimum in V[V_QDOT]), CODE_RELAXED and CODE_DAMPED_SOFT (the scaled or soft task
    solved in the tick, q̇ in V[V_QDOT]; info[I_DROPPED] the LEVEL_* it needed),
    CODE_DAMPED (no 1-D structure: the DLS q̇ meets every row, done), CODE_NEED_SOFT
    (no solve in the tick succeeded, or another relaxed solver is configured: solve the
    soft problem), CODE_NEED_GENERAL (no 1-D structure, or the general backend was asked
    for: solve the hard problem), CODE_SINGULAR (even the damped system was singular),
    CODE_BAD_INPUT (from :func:`run_tick`: q or the twist is non-finite or too large).
    """
    nv = V.shape[1]
    c_sa = preferred_velocity(q, jac, FE, offsets, prm, V, c_ca)
    info[I_CSA] = c_sa
    info[I_ALPHA_LIN] = info[I_ALPHA_ANG] = info[I_STILL] = 1.0
    info[I_HARD] = math.nan
    qp0 = V[V_QP0]
    qp0[:] = V[V_QDOT0]
    if qp:
        joint = int(prm[P_SING_JOINT])
        if prm[P_SDAMP] != 0.0 and joint >= 0 and not (0.0 <= q[joint] <= math.pi):
            # past a singular value H_SA's pull towards π/2 leads through it
            for k in range(nv):
                qp0[k] -= V[V_SING, k]
        if return_velocity(q, V[V_LOW], V[V_HIGH], prm[P_LGAIN], prm[P_RETURN], V[V_WORK]):
            for k in range(nv):
                qp0[k] += V[V_WORK, k]
    if qp:  # the limit bounds and the wrist margin's row: the availability reads them
        limit_bounds(q, V[V_LOW], V[V_HIGH], V[V_VMAX], prm[P_LGAIN], V[V_LB], V[V_UB])
        if prm[P_SDAMP] != 0.0:
            singularity_row(q, int(prm[P_SING_JOINT]), prm[P_SINF], prm[P_SSAFE], prm[P_SXI], GH,
                            FE.shape[0])
    availability(qp, prm, V, GH, FE.shape[0])
    lam, manip, rho = project(jac, twist, qp0, V[V_WINV], V[V_AVAIL], prm[P_THRESH], prm[P_LAMMAX], prm[P_RATE_LIN],
                         prm[P_RATE_ANG], V[V_GP], Lf, scratch)
    info[I_LAM] = lam
    info[I_MANIP] = manip
    info[I_RHO] = rho
    V[V_QDOT] = V[V_GP]
    if not qp:
        info[I_CODE] = CODE_SINGULAR if math.isnan(lam) else CODE_GP
        info[I_EQ] = task_residual(jac, twist, V[V_QDOT])
        return
    _qp_tick(q, twist, jac, FE, feat, offsets, prm, V, GH, info, Lf, lam, scratch)


@_kernel
def availability(qp, prm, V, GH, row):
    """V[V_AVAIL]: the share a_k ∈ [0, 1] of its speed limit joint k may use both ways
    under the QP's limit bounds (V_LB, V_UB) and the wrist margin's row (GH[row], when
    on), continuous in q (see :func:`damping`); all 1 for gradient projection, which
    has neither."""
    a = V[V_AVAIL]
    nv = a.shape[0]
    if not qp:
        a[:] = 1.0
        return
    lb, ub = V[V_LB], V[V_UB]
    for k in range(nv):
        a[k] = min(1.0, max(0.0, min(ub[k], -lb[k]) / V[V_VMAX, k]))
    if prm[P_SDAMP] != 0.0:  # the row allows the joint h towards the singularity
        joint = int(prm[P_SING_JOINT])
        a[joint] = min(a[joint], max(0.0, GH[row, nv] / V[V_VMAX, joint]))


@_kernel
def remember(q, V, info):
    """The step's q and q̇ kept for the next (the per-tick bound, the change of q̇):
    info[I_CHANGE] = max |q̇ − previous q̇| (NaN after a reset)."""
    info[I_CHANGE] = max_abs_diff(V[V_QDOT], V[V_LASTQD]) if info[I_HAS_LAST] != 0.0 else math.nan
    V[V_LASTQ] = q
    V[V_LASTQD] = V[V_QDOT]
    info[I_HAS_LAST] = 1.0


@_kernel
def _qp_tick(q, twist, jac, FE, feat, offsets, prm, V, GH, info, Lf, lam, scratch):
    """The QP part of :func:`tick`: damper rows, per-tick bound, structural solve (the
    limit bounds and the wrist margin's row are already in V and GH)."""
    nv = V.shape[1]
    damper_rows(FE, feat, prm[P_DGAIN], prm[P_DSAFE], prm[P_RECOVER], GH, 0)
    lb, ub = V[V_LB], V[V_UB]
    # the per-tick bound: only within one motion (q moved at most two ticks of speed limit)
    info[I_RATEBOX] = 0.0
    c = prm[P_MAXCHANGE]
    if info[I_HAS_LAST] != 0.0 and c > 0.0:
        same = True
        for k in range(nv):
            if abs(q[k] - V[V_LASTQ, k]) > prm[P_SAME_MOTION]:
                same = False
        if same:
            fits = True
            for k in range(nv):
                if max(lb[k], V[V_LASTQD, k] - c) > min(ub[k], V[V_LASTQD, k] + c):
                    fits = False
            if fits:
                info[I_RATEBOX] = 1.0
                _rate_box(V, c, lb, ub)
    info[I_DROPPED] = 0.0
    # may the handle stand still? every built row (not the per-tick bound) holds at q̇ = 0
    still = 1.0
    for r in range(GH.shape[0]):
        if GH[r, nv] < 0.0:
            still = 0.0
    info[I_STILL] = still
    info[I_ALPHA_LIN] = info[I_ALPHA_ANG] = 1.0
    info[I_HARD] = math.nan  # whether the hard QP is feasible (NaN: not tried)
    if math.isnan(lam):
        info[I_CODE] = CODE_SINGULAR
        return
    structural = prm[P_NULLSPACE] != 0.0 and nv == jac.shape[0] + 1 and info[I_MANIP] > 0.0
    if not structural:
        if prm[P_NULLSPACE] != 0.0 and nv > jac.shape[0] + 1 and info[I_MANIP] > 0.0:
            _reduced_tick(q, twist, jac, prm, V, GH, info, Lf, lam)
            return
        if lam != 0.0:  # DLS: the soft problem with ρ = 1/λ², whose free optimum is V_GP
            eq, ineq, bnd = residuals(jac, twist, GH, lb, ub, V[V_QDOT])
            info[I_EQ], info[I_INEQ], info[I_BND] = eq, ineq, bnd
            if ineq <= 0.0 and bnd <= 0.0:
                info[I_CODE] = CODE_DAMPED
            else:
                info[I_CODE] = CODE_NEED_SOFT
                _soft(q, twist, jac, prm, V, GH, info, min(1.0 / (lam * lam), 1e12), CODE_DAMPED_SOFT)
            return
        info[I_CODE] = CODE_NEED_GENERAL
        return
    null_vector(jac, V[V_WINV], Lf, V[V_N], scratch)
    # the scaled task's weight: qp.shortfall_weight, or on a damped tick the damping's
    rho = min(info[I_RHO], prm[P_SHORTFALL])
    info[I_RHO] = rho
    if lam == 0.0 or prm[P_EXACT] != 0.0:
        qgp = V[V_GP]
        if lam != 0.0:  # V_GP is the damped q̇: the exact task-only optimum into V_WORK
            qgp = V[V_WORK]
            task_point(jac, twist, V[V_QP0], V[V_WINV], Lf, 1.0, 1.0, qgp)
        accepted, feasible, active, eq, ineq, bnd = structural_solve(jac, twist, qgp, V[V_N], GH, lb, ub, V[V_QDOT])
        info[I_ACTIVE] = active
        info[I_HARD] = 1.0 if feasible else 0.0
        info[I_EQ], info[I_INEQ], info[I_BND] = eq, ineq, bnd
        if accepted:
            info[I_CODE] = CODE_SOLVED  # feasible within tolerance: KKT holds on the line
            return
    # the task cannot be met exactly (or the numerics forbid it: λ > 0): scale it
    if prm[P_SOFT] == 0.0:  # another relaxed solver was configured: the caller's soft task
        info[I_CODE] = CODE_NEED_SOFT
        return
    _scaled(q, twist, jac, FE, offsets, prm, V, GH, info, Lf, rho, CODE_DAMPED_SOFT if lam != 0.0 else CODE_RELAXED)


@_kernel
def _reduced_tick(q, twist, jac, prm, V, GH, info, Lf, lam):
    """The QP part of a tick whose null space has k > 1 dimensions (a position task, an
    arm of more joints): the hard QP reduced to t ∈ R^k (:func:`reduced_solve`) unless
    damped; else the scaled task in reduced form (:func:`scaled_reduced_solve`, with the
    least-change term within a motion), under the per-tick bound, then without it; else
    CODE_NEED_GENERAL for the caller."""
    lb, ub = V[V_LB], V[V_UB]
    if lam == 0.0:
        feasible = reduced_solve(jac, V[V_GP], V[V_WINV], V[V_W], Lf, GH, lb, ub, V[V_QDOT])
        info[I_HARD] = 1.0 if feasible else 0.0
        if feasible:
            eq, ineq, bnd = residuals(jac, twist, GH, lb, ub, V[V_QDOT])
            info[I_EQ], info[I_INEQ], info[I_BND] = eq, ineq, bnd
            if eq <= ACCEPT_TOL and ineq <= ACCEPT_TOL and bnd <= ACCEPT_TOL:
                info[I_ACTIVE] = -1.0  # (which rows are active is not reported here)
                info[I_CODE] = CODE_SOLVED
                return
    rho = min(info[I_RHO], prm[P_SHORTFALL])
    info[I_RHO] = rho
    code = CODE_DAMPED_SOFT if lam != 0.0 else CODE_RELAXED
    # within one motion the least-change term ½μ|q̇ − q̇_last|²_W, as in :func:`_scaled`:
    # q̇₀ → q̂ = (q̇₀ + μ q̇_last)/(1 + μ), ρ → ρ/(1 + μ) for the solve, restored after it
    mu = prm[P_CHANGE]
    blend = mu > 0.0 and info[I_RATEBOX] != 0.0
    nv = V.shape[1]
    keep = V[V_QP0].copy() if blend else V[V_QP0]
    rho_solve = rho
    if blend:
        for k in range(nv):
            V[V_QP0, k] = (keep[k] + mu * V[V_LASTQD, k]) / (1.0 + mu)
        rho_solve = rho / (1.0 + mu)
    for level in range(2):
        if level == 1:
            if info[I_RATEBOX] == 0.0:
                break
            limit_bounds(q, V[V_LOW], V[V_HIGH], V[V_VMAX], prm[P_LGAIN], lb, ub)
        ok, s_lin, s_ang = scaled_reduced_solve(jac, twist, V, GH, lb, ub, Lf, rho_solve, V[V_WORK])
        if ok:
            if blend:
                V[V_QP0] = keep
            V[V_QDOT] = V[V_WORK]
            eq, ineq, bnd = residuals(jac, twist, GH, lb, ub, V[V_QDOT])
            info[I_EQ], info[I_INEQ], info[I_BND] = eq, ineq, bnd
            info[I_ALPHA_LIN], info[I_ALPHA_ANG] = s_lin, s_ang
            info[I_DROPPED] = LEVEL_AS_BUILT if level == 0 else LEVEL_NO_RATEBOX
            info[I_CODE] = code
            return
    if blend:
        V[V_QP0] = keep
    V[V_QDOT] = V[V_GP]
    info[I_CODE] = CODE_NEED_GENERAL  # neither: the caller's general and relaxed backends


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
    C_s = np.zeros((2 * parts, n))
    b_s = np.zeros(2 * parts)
    for a in range(parts):
        C_s[2 * a, a] = 1.0  # s ≥ 0
        C_s[2 * a + 1, a] = -1.0  # −s ≥ −1
        b_s[2 * a + 1] = -1.0
    x = np.zeros(n)
    status = _affine_qp(H, f, c0, B, GH, lb, ub, C_s, b_s, x, out)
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
        for r in range(m):
            rhs[r] = jac[r, i]
        _chol_solve(Lf, rhs, y)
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
def _affine_qp(H, f, base, B, GH, lb, ub, C_extra, b_extra, x, out):
    """min ½ xᵀHx + fᵀx over q̇ = base + B x subject to the rows and bounds
    (:func:`reduced_rows`) and C_extra x ≥ b_extra, by :func:`dual_active_set` (H is
    overwritten); out = base + B x. Returns the solver's status (0: solved)."""
    nv, n = B.shape
    total = GH.shape[0] + 2 * nv
    Gt = np.empty((total, n))
    ht = np.empty(total)
    reduced_rows(GH, lb, ub, base, B, Gt, ht)
    C = np.empty((total + C_extra.shape[0], n))
    b = np.empty(total + C_extra.shape[0])
    nc = 0
    for r in range(total):
        if ht[r] < math.inf:  # C x ≥ b: −Gt x ≥ −ht
            for j in range(n):
                C[nc, j] = -Gt[r, j]
            b[nc] = -ht[r]
            nc += 1
    for r in range(C_extra.shape[0]):
        for j in range(n):
            C[nc, j] = C_extra[r, j]
        b[nc] = b_extra[r]
        nc += 1
    u = np.zeros(n + 1)
    active = np.zeros(n + 1, dtype=np.int64)
    work = np.empty(n)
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
        out[:] = qgp
        return True
    N = np.empty((nv, k))
    null_basis(jac, w_inv, w, Lf, N)
    t = np.zeros(k)
    status = _affine_qp(np.eye(k), np.zeros(k), qgp, N, GH, lb, ub, np.zeros((0, k)), np.zeros(0), t, out)
    return status == 0


@_kernel
def task_point(jac, twist, qdot0, w_inv, Lf, s_lin, s_ang, out):
    """out = q̇₀ + W⁻¹JᵀM(S ω − J q̇₀), M = (JW⁻¹Jᵀ)⁻¹ (Lf its factor), S ω the twist
    with its linear part scaled by ``s_lin`` and its angular part by ``s_ang``: the
    task-only optimum for the scaled twist."""
    m, nv = jac.shape
    rhs = np.empty(m)
    y = np.empty(m)
    for i in range(m):
        s = (s_lin if i < 3 else s_ang) * twist[i]
        for k in range(nv):
            s -= jac[i, k] * qdot0[k]
        rhs[i] = s
    _chol_solve(Lf, rhs, y)
    for k in range(nv):
        s = 0.0
        for i in range(m):
            s += jac[i, k] * y[i]
        out[k] = qdot0[k] + w_inv[k] * s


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
def _rate_box(V, c, lb, ub):
    """The per-tick bound: lb, ub narrowed to within c of the last tick's q̇."""
    for k in range(lb.shape[0]):
        lb[k] = max(lb[k], V[V_LASTQD, k] - c)
        ub[k] = min(ub[k], V[V_LASTQD, k] + c)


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
def _pair_clearance_rows(FE, offsets, rows, dt):
    """(closest, allow) per damper row: whether the row is its pair's clearance (its
    closest feature; rows past the features, the wrist's, are their own), and for the
    other features the approach they may make in one tick, (d_i − d_pair)/dt [m/s]."""
    closest = np.ones(rows, dtype=np.bool_)
    allow = np.full(rows, -math.inf)
    for j in range(offsets.shape[0] - 1):
        best, kb = math.inf, -1
        for i in range(offsets[j], offsets[j + 1]):
            if FE[i, 0] < best:
                best, kb = FE[i, 0], i
        for i in range(offsets[j], offsets[j + 1]):
            if i != kb and FE[i, 0] < math.inf:
                closest[i] = False
                allow[i] = (FE[i, 0] - best) / dt if dt > 0.0 else math.inf
    return closest, allow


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


@_kernel
def inputs_ok(q, twist, limit):
    """True when every entry of q and twist is finite and within ±limit."""
    for x in q:
        if not abs(x) <= limit:
            return False
    for x in twist:
        if not abs(x) <= limit:
            return False
    return True


@_kernel
def put_shoulder(pos, vel, params, rows, slots, keep_pos, keep_vel, limit):
    """The operator's shoulder (position [m], velocity [m/s], 2 or 3 entries, z unused)
    into the pair parameters ``params[rows[i], 5:7]`` and ``params[rows[i],
    slots[i]:slots[i] + 2]``, and into the kept state; False (nothing written) unless
    every entry is finite and within ±limit."""
    for k in range(pos.shape[0]):
        if not (abs(pos[k]) <= limit and abs(vel[k]) <= limit):
            return False
    for i in range(rows.shape[0]):
        params[rows[i], 5] = pos[0]
        params[rows[i], 6] = pos[1]
        params[rows[i], slots[i]] = vel[0]
        params[rows[i], slots[i] + 1] = vel[1]
    if keep_pos.shape[0] == pos.shape[0]:
        keep_pos[:] = pos
        keep_vel[:] = vel
    return True


@_kernel
def max_abs_diff(a, b):
    """max |a − b| (the per-tick change of q̇)."""
    m = 0.0
    for k in range(a.shape[0]):
        m = max(m, abs(a[k] - b[k]))
    return m


# --- the soft-task problem: a compiled dual active-set solver ----------------------

@_kernel
def _givens(a, b):
    """(c, s, r) with [c s; -s c] [a; b] = [r; 0]."""
    if b == 0.0:
        return 1.0, 0.0, a
    r = math.sqrt(a * a + b * b)
    return a / r, b / r, r

@_kernel
def dual_active_set(Hf, f, C, b, nc, x, u, active, work):
    """min ½ xᵀHx + fᵀx s.t. C[i]·x ≥ b[i] (i < nc), H symmetric positive definite
    (n x n): the dual active-set method of Goldfarb and Idnani (Math. Prog. 27, 1983),
    as in quadprog. It starts at the unconstrained minimum and adds the most violated
    constraint, dropping those whose multiplier would turn negative, with J = L⁻ᵀQ and
    the upper triangular R kept by Givens rotations; it ends in finitely many steps and
    proves infeasibility when a violated constraint can be met by no step. Hf: H,
    overwritten by its Cholesky factor; u, active (n + 1,): multipliers and indices of
    the active constraints; work (n,). Returns (status, iterations): 0 solved,
    1 infeasible, 2 iteration limit, 3 H not positive definite."""
    n = x.shape[0]
    if not _cholesky(Hf, Hf):  # H = L Lᵀ in place (it reads only what it has not yet written)
        return 3, 0
    # J = L^-T (upper triangular): solve Lᵀ J = I
    J = np.zeros((n, n))
    for c in range(n):
        for i in range(n - 1, -1, -1):
            s = 1.0 if i == c else 0.0
            for k in range(i + 1, n):
                s -= Hf[k, i] * J[k, c]
            J[i, c] = s / Hf[i, i]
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
    R = np.zeros((n, n))
    q = 0
    d = np.zeros(n)
    z = np.zeros(n)
    r = np.zeros(n)
    iters = 0
    inactive = np.ones(nc, dtype=np.bool_)
    while True:
        # most violated constraint
        p, worst = -1, 0.0
        for i in range(nc):
            if inactive[i]:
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
                inactive[p] = False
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
    inactive[active[l]] = True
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
    work = np.empty(nv)
    status, _ = dual_active_set(H, f, C, b, nc, out, u, active, work)
    eq, ineq, bnd = residuals(jac, twist, GH, lb, ub, out)
    ok = status == 0 and ineq <= ACCEPT_TOL and bnd <= ACCEPT_TOL
    for k in range(nv):
        ok = ok and math.isfinite(out[k])
    return ok, eq, ineq, bnd


@_kernel
def giveway_solve(jac, twist, V, GH, lb, ub, rho, rho_way, cap, out):
    """The scaled task with a give-way term: the handle's velocity is the shortened
    command plus a deviation δ that the rows may need,

        J q̇ = S ω + δ,   S = diag(s_v I₃, s_w I₃), s ∈ [0, 1]²,
        min ½|q̇ − q̇₀|²_W + ½ρ((1 − s_v)²|v|² + (1 − s_w)²|w|²) + ½ρ_way|δ|²

    under G q̇ ≤ h, lb ≤ q̇ ≤ ub and |δ_i| ≤ ``cap`` [m/s] for each linear component
    (+inf: none; the handle then moves at most |v| + √3 cap), a QP in (q̇, s) (δ
    eliminated) by
    :func:`dual_active_set`. With ρ_way ≫ ρ the handle gives way only as far as a row
    or bound demands, so δ → 0 continuously where the demand ends (as the clearance
    reaches d_s): the soft task ½ρ|Jq̇ − ω|² would instead let q̇₀ leak into the
    handle. Returns (solved, |Jq̇ − ω|∞, max(Gq̇ − h), max(lb − q̇, q̇ − ub), s_v,
    s_w); ``out`` gets q̇."""
    m, nv = jac.shape
    parts = 2 if m == 6 else 1
    nx = nv + parts
    norms = np.zeros(2)
    for i in range(m):
        norms[0 if (m != 6 or i < 3) else 1] += twist[i] * twist[i]
    H = np.zeros((nx, nx))
    f = np.zeros(nx)
    _task_block(jac, V, rho_way, H, f)
    for i in range(nv):
        for p in range(parts):  # −ρ_way (J_pᵀ ω_p) s_p
            lo, hi = (3 * p, 3 * p + 3) if m == 6 else (0, m)
            acc = 0.0
            for k in range(lo, hi):
                acc += jac[k, i] * twist[k]
            H[i, nv + p] = -rho_way * acc
            H[nv + p, i] = -rho_way * acc
    for p in range(parts):
        if norms[p] > 1e-24:
            H[nv + p, nv + p] = (rho_way + rho) * norms[p]
            f[nv + p] = -rho * norms[p]
        else:  # no command in this part: its factor is moot, pinned at 1
            for i in range(nv):
                H[i, nv + p] = H[nv + p, i] = 0.0
            H[nv + p, nv + p] = 1.0
            f[nv + p] = -1.0
    rows = GH.shape[0]
    C = np.zeros((rows + 2 * nv + 2 * parts + 6, nx))
    b = np.empty(rows + 2 * nv + 2 * parts + 6)
    nc = _put_rows(GH, C, b, 0)
    if cap < math.inf:  # −cap ≤ J_i q̇ − s_v v_i ≤ cap
        for i in range(min(3, m)):
            for k in range(nv):
                C[nc, k] = jac[i, k]
                C[nc + 1, k] = -jac[i, k]
            if norms[0] > 1e-24:
                C[nc, nv] = -twist[i]
                C[nc + 1, nv] = twist[i]
            b[nc] = -cap
            b[nc + 1] = -cap
            nc += 2
    nc = _put_bounds(lb, ub, C, b, nc)
    for p in range(parts):
        C[nc, nv + p] = 1.0
        b[nc] = 0.0
        C[nc + 1, nv + p] = -1.0
        b[nc + 1] = -1.0
        nc += 2
    x = np.empty(nx)
    u = np.zeros(nx + 1)
    active = np.zeros(nx + 1, dtype=np.int64)
    work = np.empty(nx)
    status, _ = dual_active_set(H, f, C, b, nc, x, u, active, work)
    for k in range(nv):
        out[k] = x[k]
    eq, ineq, bnd = residuals(jac, twist, GH, lb, ub, out)
    ok = status == 0 and ineq <= ACCEPT_TOL and bnd <= ACCEPT_TOL
    for k in range(nv):
        ok = ok and math.isfinite(out[k])
    s_lin = min(1.0, max(0.0, x[nv]))
    s_ang = min(1.0, max(0.0, x[nv + 1])) if parts == 2 else 1.0
    return ok, eq, ineq, bnd, s_lin, s_ang


# layout of a resolver's workspace (``lay``, int64)
(L_K, L_NPAIRS, L_NV, L_M, L_FE, L_FEAT, L_AUX, L_LINK4, L_V, L_CCA, L_INFO, L_GH, L_LF, L_SCRATCH, L_PRM,
 L_END, L_OFFSETS) = range(17)
#: Floats of work space of :func:`project` and :func:`null_vector` (6-D task, ≤ 9 joints).
N_SCRATCH = 72


def link_state_size(nv: int) -> int:
    """Floats of the record's link state: VISHARD7's link 4 (10), or the posture q of
    the primitive pairs (:mod:`~vishard7_qp.primitives`), whichever is larger."""
    return max(10, nv)


def layout(counts: list[int], nv: int, m: int) -> np.ndarray:
    """The workspace layout for pairs of ``counts`` features, ``nv`` joints and ``m``
    damper rows: offsets of each array in one float64 buffer; the record a step result
    copies is ``ws[:lay[L_GH]]`` (features, V, C_CA, info)."""
    k, npairs = sum(counts), len(counts)
    sizes = [k * (1 + 2 * nv), FEAT_COLS * k, 4 * npairs, link_state_size(nv), NV_ROWS * nv, npairs, N_INFO, m * (nv + 1), 36,
             max(N_SCRATCH, 6 * nv + 12), N_PRM]
    offsets = np.concatenate(([0], np.cumsum(sizes)))
    pair_offsets = np.concatenate(([0], np.cumsum(counts))).astype(np.int64)
    return np.array([k, npairs, nv, m, *offsets, *pair_offsets], dtype=np.int64)


class Views(NamedTuple):
    """The arrays of a resolver's workspace (views of one float64 buffer, :func:`views`)."""

    FE: np.ndarray  #: (K, 1 + 2 nv): per feature d, its row ∂d/∂q, the obstacle's part
    feat: np.ndarray  #: (K, FEAT_COLS): witness points, normal, s, k, du, ḋ_o
    aux: np.ndarray  #: (pairs, 4): per pair its arm direction and factors
    link: np.ndarray  #: link state: link 4's (:func:`link4_state`) or the posture q
    V: np.ndarray  #: (NV_ROWS, nv): the per-joint rows V_*
    c_ca: np.ndarray  #: (pairs,): C_CA of each pair
    info: np.ndarray  #: (N_INFO,): the tick's outputs I_*
    GH: np.ndarray  #: (m, nv + 1): damper rows G and their h
    Lf: np.ndarray  #: (6, 6): Cholesky factor of JW⁻¹Jᵀ
    scratch: np.ndarray  #: work space
    prm: np.ndarray  #: (N_PRM,): the resolver's parameters P_*
    offsets: np.ndarray  #: (pairs + 1,) int64: first feature of each pair


@_kernel
def views(ws, lay):
    """The arrays of a workspace (:class:`Views`)."""
    k, npairs, nv, m = lay[L_K], lay[L_NPAIRS], lay[L_NV], lay[L_M]
    FE = ws[lay[L_FE]:lay[L_FEAT]].reshape((k, 1 + 2 * nv))
    feat = ws[lay[L_FEAT]:lay[L_AUX]].reshape((k, FEAT_COLS))
    aux = ws[lay[L_AUX]:lay[L_LINK4]].reshape((npairs, 4))
    L = ws[lay[L_LINK4]:lay[L_V]]
    V = ws[lay[L_V]:lay[L_CCA]].reshape((NV_ROWS, nv))
    c_ca = ws[lay[L_CCA]:lay[L_INFO]]
    info = ws[lay[L_INFO]:lay[L_GH]]
    GH = ws[lay[L_GH]:lay[L_LF]].reshape((m, nv + 1))
    Lf = ws[lay[L_LF]:lay[L_SCRATCH]].reshape((6, 6))
    scratch = ws[lay[L_SCRATCH]:lay[L_PRM]]
    prm = ws[lay[L_PRM]:lay[L_END]]
    offsets = lay[L_OFFSETS:L_OFFSETS + npairs + 1]
    return Views(FE, feat, aux, L, V, c_ca, info, GH, Lf, scratch, prm, offsets)


@_kernel
def features(q, kinds, params, offsets, FE, feat, aux, L):
    """The compiled pairs' features: VISHARD7's (:func:`pair_features`), or the
    primitive shapes of any serial arm (kinds all PAIR_PRIMITIVE, params packed by
    :class:`~vishard7_qp.primitives.PrimitiveSet`: :func:`.shapes.primitive_features`)."""
    if kinds[0] == PAIR_PRIMITIVE:
        primitive_features(q, params, FE, feat, aux, L)
    else:
        pair_features(q, kinds, params, offsets, FE, feat, aux, L)


@_kernel
def run_tick(qp, q, twist, jac, kinds, params, ws, lay):
    """One whole tick after pinocchio's kinematics, in one call: the compiled pairs'
    features (when ``kinds`` is not empty; else FE was filled by the caller),
    :func:`tick`, and the q and q̇ kept for the next tick when it is settled here."""
    FE, feat, aux, L, V, c_ca, info, GH, Lf, scratch, prm, offsets = views(ws, lay)
    if not inputs_ok(q, twist, MAX_INPUT):
        info[I_CODE] = CODE_BAD_INPUT  # the caller raises, naming the entries
        return
    if kinds.shape[0] > 0:
        features(q, kinds, params, offsets, FE, feat, aux, L)
    tick(qp, q, twist, jac, FE, feat, offsets, prm, V, GH, c_ca, info, Lf, scratch)
    code = info[I_CODE]
    if code == CODE_GP or code == CODE_SOLVED or code == CODE_DAMPED or code == CODE_RELAXED \
            or code == CODE_DAMPED_SOFT:
        remember(q, V, info)


def warm_up() -> float:
    """Compile (or load from numba's cache) every kernel once; returns the time [s]."""
    import time

    t0 = time.perf_counter()
    nv = 7
    kinds = np.array([PAIR_COLUMN, PAIR_ARM, PAIR_POINT, PAIR_ARM_POINT], dtype=np.int64)
    offsets = np.array([0, 10, 18, 19, 20], dtype=np.int64)
    params = np.zeros((4, 12))
    params[:, 0] = params[:, 1] = 0.35
    params[:, 2] = 0.33
    params[:, 3], params[:, 4] = 0.02, 0.015
    params[0, 5:12] = (-0.04, -0.04, 0.04, 0.04, 0.1, 0.0, 0.0)
    params[1, 5:10] = (0.7, 0.0, 0.04, 0.2, 0.48)
    params[3, 5:8] = (0.7, 0.0, 0.33)
    FE = np.zeros((20, 1 + 2 * nv))
    feat = np.zeros((20, FEAT_COLS))
    aux = np.zeros((4, 4))
    L = np.zeros(10)
    q = np.array((0.0, -0.5, 1.5, 0.5, 0.0, 1.5, 0.0))
    pair_features(q, kinds, params, offsets, FE, feat, aux, L)
    prm = np.zeros(N_PRM)
    prm[P_SING_JOINT], prm[P_K_SA], prm[P_ESCAPE], prm[P_RADIUS], prm[P_K_CA] = 5, -2.0, 1.0, 0.2, 20.0
    prm[P_DMIN], prm[P_DMAX], prm[P_THRESH], prm[P_LAMMAX] = 0.05, 0.15, 5e-3, 0.05
    prm[P_DGAIN], prm[P_DSAFE], prm[P_SDAMP], prm[P_SINF], prm[P_SSAFE], prm[P_SXI] = 1, 0.05, 1, 0.5, 0.1, 1
    prm[P_LGAIN], prm[P_RETURN], prm[P_MAXCHANGE], prm[P_SAME_MOTION], prm[P_NULLSPACE] = 10, 0.5, 0.25, 1e-2, 1
    prm[P_SOFT], prm[P_SHORTFALL], prm[P_RATE_LIN], prm[P_RATE_ANG] = 1.0, 400.0, 3.5e-4, 1e-3
    prm[P_RECOVER], prm[P_EXACT], prm[P_DT] = 0.1, 1.0, 1e-3
    V = np.zeros((NV_ROWS, nv))
    V[V_W] = V[V_WINV] = 1.0
    V[V_LOW], V[V_HIGH], V[V_VMAX] = -3.0, 3.0, 3.0
    jac = np.eye(6, nv) + 0.1
    GH = np.zeros((21, nv + 1))
    info = np.zeros(N_INFO)
    Lf = np.zeros((6, 6))
    c_ca = np.zeros(4)
    scratch = np.zeros(N_SCRATCH)
    tick(True, q, np.zeros(6), jac, FE, feat, offsets, prm, V, GH, c_ca, info, Lf, scratch)
    tick(False, q, np.zeros(6), jac, FE, feat, offsets, prm, V, GH, c_ca, info, Lf, scratch)
    inputs_ok(q, np.zeros(6), 1e6)
    max_abs_diff(q, q)
    one = np.zeros(1, dtype=np.int64)
    put_shoulder(np.zeros(2), np.zeros(2), params, one, one + 10, np.zeros(2), np.zeros(2), 1e6)
    remember(q, V, info)
    for qp in (True, False):
        lay = layout([10, 8], nv, 19)
        ws = np.zeros(int(lay[L_END]))
        ws[lay[L_V] + V_W * nv:lay[L_V] + (V_WINV + 1) * nv] = 1.0
        run_tick(qp, q, np.zeros(6), jac, kinds[:2], params[:2], ws, lay)
        run_tick(qp, q, np.zeros(6), jac, kinds[:0], params[:0], ws, lay)
    # what the Python side calls directly: features (FeatureSet.evaluate), the reduced
    # problem for the general backends, a primitive pair's Jacobian (its proximity)
    features(q, kinds, params, offsets, FE, feat, aux, L)
    N = np.zeros((nv, 1))
    Lf[:6, :6] = np.eye(6)
    Gt = np.zeros((GH.shape[0] + 2 * nv, 1))
    ht = np.zeros(GH.shape[0] + 2 * nv)
    reduced_problem(jac, V, Lf, GH, N, Gt, ht)
    from .shapes import chain_placements, point_jacobian

    chain = np.zeros((2, 18))
    R, p = np.zeros((2, 3, 3)), np.zeros((2, 3))
    chain_placements(q, chain, R, p)
    point_jacobian(chain, R, p, 1, np.zeros(3), np.zeros((3, nv)))
    return time.perf_counter() - t0
