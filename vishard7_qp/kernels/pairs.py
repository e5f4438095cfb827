"""VISHARD7's link 4 in closed form and the features of its distance pairs (paper eqs. 3-8
and 17; the clearance model of ``docs/formulation.md``). The primitive shapes of any other
arm are in :mod:`.shapes`.

Python side: :mod:`vishard7_qp.vishard7.clearance`, :mod:`vishard7_qp.distances.features`.
"""

from __future__ import annotations

import math

from .common import (
    _inline,
    copy_into,
    F_DRIFT,
    F_DU,
    F_K,
    PAIR_ARM,
    PAIR_ARM_POINT,
    PAIR_COLUMN,
    PAIR_POINT,
    PP_ARM_END,
    PP_ARM_START,
    PP_BOUND,
    PP_BOX_HI_X,
    PP_BOX_HI_Y,
    PP_BOX_LO_X,
    PP_BOX_LO_Y,
    PP_CENTER_X,
    PP_CENTER_Y,
    PP_DISC,
    PP_HALF_WIDTH,
    PP_L2,
    PP_L3,
    PP_LENGTH,
    PP_POINT_X,
    PP_POINT_Y,
    PP_RADIUS,
    PP_REACH,
    PP_SHOULDER_VX,
    PP_SHOULDER_VY,
    PP_SHOULDER_X,
    PP_SHOULDER_Y,
    _kernel,
)

_TINY = 1e-12
_ARM_MIN = 1e-9

#: Half width [m] over which the forearm capsule's ends, min(arm_start, r) and
#: min(arm_end, r), are rounded (C¹) where the hand comes within arm_start of the
#: shoulder: the hard clip gave the damper row a jump of its gradient (a seam).
ARM_BLEND = 0.02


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


@_inline
def _body_row(L, px, py, nx, ny, row):
    """nᵀ J_p of the link-4 material point p into ``row`` (nv,): v_p = v_P4 + θ̇ ẑ × (p − P4)."""
    spin = ny * (px - L[0]) - nx * (py - L[1])
    row[:] = 0.0
    row[1] = nx * L[6] + ny * L[8] + spin
    row[2] = nx * L[7] + ny * L[9] + spin
    row[3] = spin


@_inline
def _obstacle_rate(L, mx, my, nv, FE, i):
    """rate row = link row − mᵀ J_P5 (the obstacle point moves with the handle)."""
    r5x, r5y = L[2] - L[0], L[3] - L[1]
    spin5 = my * r5x - mx * r5y
    copy_into(FE[i, 1 + nv:], FE[i, 1:1 + nv])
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


@_inline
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


@_inline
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


@_inline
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
    length, w, rc = p[PP_LENGTH], p[PP_HALF_WIDTH], p[PP_DISC]
    lox, loy, hix, hiy = p[PP_BOX_LO_X], p[PP_BOX_LO_Y], p[PP_BOX_HI_X], p[PP_BOX_HI_Y]
    bound_radius, ccx, ccy = p[PP_BOUND], p[PP_CENTER_X], p[PP_CENTER_Y]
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
        copy_into(FE[i, 1 + nv:], FE[i, 1:1 + nv])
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


@_inline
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
def arm_point_motion(nx, ny, ex, ey, k, du):
    """m = (dX/dP_EE)ᵀ n for the arm point X = P_EE + u(r) e: dX/dP_EE = (1 − k) I +
    (k − u') e eᵀ, k = u/r, u' = du/dr (the paper's P_h: u = reach, u' = 0)."""
    en = ex * nx + ey * ny
    return (1.0 - k) * nx + (k - du) * en * ex, (1.0 - k) * ny + (k - du) * en * ey


@_inline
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
        copy_into(FE[i, 1 + nv:], FE[i, 1:1 + nv])
        feat[i, F_K] = -1.0
        feat[i, F_DRIFT] = -(nx * vx + ny * vy)
        return
    kk = u / r
    mx, my = arm_point_motion(nx, ny, ex, ey, kk, du)
    _obstacle_rate(L, mx, my, nv, FE, i)
    # nᵀ dX/dP_op = n − m (dX/dP_EE + dX/dP_op = I)
    feat[i, F_K] = kk
    feat[i, F_DRIFT] = -((nx - mx) * vx + (ny - my) * vy)


@_kernel
def _arm_pair(L, p, FE, feat, aux, o):
    """Link 4's box and cylinder against the forearm capsule: 8 features from row ``o``
    (4 link corners, the capsule's 2 axis ends, the handle's cylinder, penetration).
    p: the row's PP_* columns (the shoulder, the capsule, the shoulder's velocity)."""
    length, w, rc = p[PP_LENGTH], p[PP_HALF_WIDTH], p[PP_DISC]
    shx, shy, ra, a0, b0 = p[PP_SHOULDER_X], p[PP_SHOULDER_Y], p[PP_RADIUS], p[PP_ARM_START], p[PP_ARM_END]
    vx, vy = p[PP_SHOULDER_VX], p[PP_SHOULDER_VY]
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
    copy_into(FE[i, 1 + nv:], FE[i, 1:1 + nv])


@_kernel
def _arm_point_pair(L, p, FE, feat, aux, i):
    """Link 4's axis against the paper's arm point P_h = P_EE + reach e (eqs. 7-8);
    p: the row's PP_* columns (the shoulder, the reach, the shoulder's velocity)."""
    ex, ey, r = _arm_direction(L[2], L[3], p[PP_SHOULDER_X], p[PP_SHOULDER_Y])
    reach = p[PP_REACH]
    _point_feature(L, L[2] + reach * ex, L[3] + reach * ey, FE, feat, i)
    feat[i, F_K] = reach
    feat[i, F_DU] = 0.0
    if r > _ARM_MIN:
        _arm_rates(L, FE, feat, i, ex, ey, r, p[PP_SHOULDER_VX], p[PP_SHOULDER_VY])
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

    kinds (npairs,) int: PAIR_*; params (npairs, N_PP): the PP_* columns (link 4, then the
    pair's own: column box, capsule, point, arm point); offsets
    (npairs + 1,): first feature row of each pair. Writes FE, feat, aux (npairs, 4:
    e_x, e_y, r of the arm, index of the closest feature) and L (link 4).
    """
    if kinds.shape[0] == 0:
        return
    link4_state(q, params[0, PP_L2], params[0, PP_L3], params[0, PP_LENGTH], L)
    for j in range(kinds.shape[0]):
        o = offsets[j]
        kind = kinds[j]
        p = params[j]
        if kind == PAIR_COLUMN:
            _column_pair(L, p, FE, feat, o)
        elif kind == PAIR_ARM:
            _arm_pair(L, p, FE, feat, aux[j], o)
        elif kind == PAIR_POINT:
            _point_feature(L, p[PP_POINT_X], p[PP_POINT_Y], FE, feat, o)
        elif kind == PAIR_ARM_POINT:
            _arm_point_pair(L, p, FE, feat, aux[j], o)
        else:  # PAIR_PRIMITIVE: computed by shapes.primitive_features
            continue
        best, k = math.inf, o
        for i in range(o, offsets[j + 1]):
            if FE[i, 0] < best:
                best, k = FE[i, 0], i
        aux[j, 3] = k
