"""Compiled closed-form distances of primitive shapes against spheres and capsules, for
any serial arm.

The kernels of :mod:`~vishard7_qp.distances.primitives` (which packs the model into their one
array): forward kinematics of a chain of one-coordinate joints, the signed distance
of a point or a segment to a sphere, capsule, cylinder or box, and every pair's feature
and damper row of a tick in one call (:func:`primitive_features`). An obstacle is a
capsule, a segment A-B swept by a radius (a sphere: A = B), moving with the velocities
of its two ends (the operator's limbs, :mod:`~vishard7_qp.vishard7.operator`).
"""

from __future__ import annotations

import math

import numpy as np

from .common import F_DRIFT, _inline, _kernel

SHAPE_SPHERE, SHAPE_CAPSULE, SHAPE_CYLINDER, SHAPE_BOX = 0, 1, 2, 3
JOINT_REVOLUTE, JOINT_PRISMATIC = 0, 1

#: Width of the packed array: a header row (joints, pairs, obstacles, the broad phase's
#: damper gain, d_s and C_CA's d_max, and the first feature row and pair index the pairs
#: take in the tick's arrays, where the estimated arms' blocks start and how many), then
#: one row per joint of the model (row 0 the universe), per pair (its shape) and per
#: obstacle, then a block of rows per estimated arm (:data:`.limbs.E_SHOULDER`).
PACK_COLS = 32
# columns of the header row after the three counts (:func:`primitive_features`)
H_GAIN, H_SAFETY, H_DMAX, H_ROW0, H_PAIR0 = 3, 4, 5, 6, 7
# the header's first row and count of the estimated arms' blocks (after the obstacles;
# :func:`.limbs.place_estimates`)
H_EST, H_NEST = 8, 9
# the header's flag that the chain rows are the tick's task chain (``model[:-1]`` of
# :func:`task_jacobian`, set by the resolver): the tick computes the placements once
H_TASK_CHAIN = 10
# columns of a joint's row
C_PARENT, C_KIND, C_IDX, C_AXIS, C_ROT, C_POS = 0, 1, 2, 3, 6, 15
# columns of a pair's row (the link shape's joint, kind, sizes, placement in the joint
# frame (rotation row-major, translation), obstacle row, and the largest speed [m/s] a
# point of the shape can have within the joints' speed limits, inf where not bounded,
# its bounding sphere's radius about ps [m], and 1 + the index of the first pair with
# this joint and placement (pairs of one link shape share its world placement in a
# tick; 0: none shared))
S_JOINT, S_KIND, S_DIM, S_ROT, S_POS, S_OBST, S_SPEED, S_EXTENT, S_PLACE = 0, 1, 2, 5, 14, 17, 18, 19, 20
# columns of an obstacle's row: end A [m], radius [m], velocity of A [m/s], end B [m],
# velocity of B [m/s] (a sphere: B = A); then, for a limb that moves with the robot
# (the arm whose hand holds the handle), the joint whose link the hand holds (0: none)
# and each end's coupling E_A, E_B (3 x 3 row-major [m/m]): its velocity per unit of
# that joint origin's, beyond v_A, v_B (:func:`.limbs.place_limbs`)
O_POS, O_RADIUS, O_VEL, O_END, O_VEND, O_ATTACH, O_EA, O_EB = 0, 3, 4, 7, 10, 13, 14, 23
#: Where the posture q sits in the record's link state (after VISHARD7's link 4).
L_Q = 10
#: Iterations and tolerance [m] of the segment's closest point (:func:`segment_closest`).
SEGMENT_ITERATIONS, SEGMENT_TOL = 60, 1e-9


@_kernel
def unpack(packed):
    """(chain, shapes, obstacles): views of the packed array's three blocks."""
    nj, npairs, nobs = int(packed[0, 0]), int(packed[0, 1]), int(packed[0, 2])
    return packed[1:1 + nj], packed[1 + nj:1 + nj + npairs], packed[1 + nj + npairs:1 + nj + npairs + nobs]


@_inline
def _row_times_packed(R, k, r, table, row, col):
    """Row r of R[k] M, M the rotation packed row-major in ``table[row, col:col + 9]``
    (a joint's own placement, C_ROT; a link shape's in its joint's frame, S_ROT)."""
    return (R[k, r, 0] * table[row, col] + R[k, r, 1] * table[row, col + 3] + R[k, r, 2] * table[row, col + 6],
            R[k, r, 0] * table[row, col + 1] + R[k, r, 1] * table[row, col + 4] + R[k, r, 2] * table[row, col + 7],
            R[k, r, 0] * table[row, col + 2] + R[k, r, 1] * table[row, col + 5] + R[k, r, 2] * table[row, col + 8])


@_kernel
def chain_placements(q, chain, R, p):
    """Forward kinematics: R[i], p[i] the world placement of joint i's frame (i = 0 the
    universe), oMi = oMparent · M_i · X(q_i) with X a rotation about, or a translation
    along, the joint's axis (no allocation)."""
    for r in range(3):
        p[0, r] = 0.0
        for c in range(3):
            R[0, r, c] = 1.0 if r == c else 0.0
    for i in range(1, chain.shape[0]):
        par = int(chain[i, C_PARENT])
        qi = q[int(chain[i, C_IDX])]
        ax, ay, az = chain[i, C_AXIS], chain[i, C_AXIS + 1], chain[i, C_AXIS + 2]
        revolute = int(chain[i, C_KIND]) == JOINT_REVOLUTE
        if revolute:  # Rodrigues: X = I + sin θ [a]× + (1 − cos θ) [a]×²
            c, s = math.cos(qi), math.sin(qi)
            t = 1.0 - c
            x00, x01, x02 = c + t * ax * ax, t * ax * ay - s * az, t * ax * az + s * ay
            x10, x11, x12 = t * ax * ay + s * az, c + t * ay * ay, t * ay * az - s * ax
            x20, x21, x22 = t * ax * az - s * ay, t * ay * az + s * ax, c + t * az * az
        else:
            x00, x01, x02, x10, x11, x12, x20, x21, x22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
        for r in range(3):
            # row r of A = R_par M_R, and of the position p_par + R_par M_p
            a0, a1, a2 = _row_times_packed(R, par, r, chain, i, C_ROT)
            pr = p[par, r] + R[par, r, 0] * chain[i, C_POS] + R[par, r, 1] * chain[i, C_POS + 1] + \
                R[par, r, 2] * chain[i, C_POS + 2]
            R[i, r, 0] = a0 * x00 + a1 * x10 + a2 * x20
            R[i, r, 1] = a0 * x01 + a1 * x11 + a2 * x21
            R[i, r, 2] = a0 * x02 + a1 * x12 + a2 * x22
            p[i, r] = pr if revolute else pr + qi * (a0 * ax + a1 * ay + a2 * az)


@_kernel
def task_jacobian(q, model, J):
    """J (6, nv): the LOCAL_WORLD_ALIGNED Jacobian (linear rows, then angular) of the task
    frame of ``model``: a chain packed as :func:`chain_placements` reads it (row 0 the
    universe), then one row for the frame (C_PARENT its joint, C_ROT/C_POS its placement
    in that joint's frame). A revolute joint's column is a × (p_frame − p_joint) and a, a
    prismatic one's a and 0, a the joint's axis in the world (:func:`point_jacobian` for
    the linear rows)."""
    task_frame_jacobian(q, model, J, np.empty(3))


@_kernel
def task_frame_jacobian(q, model, J, fp):
    """:func:`task_jacobian` into J, and the task frame's world origin [m] into fp (3,)
    (:func:`frame_position`'s, from the same placements)."""
    nj = model.shape[0] - 1
    placed_frame_jacobian(q, model, np.empty((nj, 3, 3)), np.empty((nj, 3)), J, fp)


@_kernel
def placed_frame_jacobian(q, model, R, p, J, fp):
    """:func:`task_frame_jacobian` with the chain's placements kept in R (nj, 3, 3)
    and p (nj, 3) (:func:`chain_placements`' of ``model[:nj]``), for the features of
    a packed block of the same chain (:func:`placed_primitive_features`)."""
    nj = model.shape[0] - 1
    chain = model[:nj]
    f = _frame_origin(q, model, R, p, fp)
    point_jacobian(chain, R, p, f, fp, J[:3])  # the linear rows: the frame's origin as a point
    J[3:, :] = 0.0
    i = f
    while i > 0:  # the angular rows: each revolute joint's world axis
        if int(chain[i, C_KIND]) == JOINT_REVOLUTE:
            col = int(chain[i, C_IDX])
            for r in range(3):
                J[3 + r, col] = R[i, r, 0] * chain[i, C_AXIS] + R[i, r, 1] * chain[i, C_AXIS + 1] + \
                    R[i, r, 2] * chain[i, C_AXIS + 2]
        i = int(chain[i, C_PARENT])


@_kernel
def _frame_origin(q, model, R, p, out):
    """The chain's placements into R, p and the task frame's world origin [m] into out
    (3,); returns the frame's joint (``model``: :func:`task_jacobian`'s)."""
    nj = model.shape[0] - 1
    chain_placements(q, model[:nj], R, p)
    frame = model[nj]
    f = int(frame[C_PARENT])
    for r in range(3):
        out[r] = p[f, r] + R[f, r, 0] * frame[C_POS] + R[f, r, 1] * frame[C_POS + 1] + R[f, r, 2] * frame[C_POS + 2]
    return f


@_kernel
def frame_position(q, model, out):
    """out (3,): the world position [m] of the task frame of ``model`` (:func:`task_jacobian`'s)."""
    nj = model.shape[0] - 1
    _frame_origin(q, model, np.empty((nj, 3, 3)), np.empty((nj, 3)), out)


@_kernel
def point_jacobian(chain, R, p, joint, x, out):
    """out (3 x nv): the Jacobian of the material point at world position x [m] that
    moves with ``joint``: a_k × (x − o_k) for each revolute joint k from ``joint`` down
    to the base, a_k for a prismatic one (a_k its world axis, o_k its frame's origin)."""
    out[:, :] = 0.0
    k = joint
    while k > 0:
        v = int(chain[k, C_IDX])
        bx, by, bz = chain[k, C_AXIS], chain[k, C_AXIS + 1], chain[k, C_AXIS + 2]
        a0 = R[k, 0, 0] * bx + R[k, 0, 1] * by + R[k, 0, 2] * bz
        a1 = R[k, 1, 0] * bx + R[k, 1, 1] * by + R[k, 1, 2] * bz
        a2 = R[k, 2, 0] * bx + R[k, 2, 1] * by + R[k, 2, 2] * bz
        if int(chain[k, C_KIND]) == JOINT_REVOLUTE:
            r0, r1, r2 = x[0] - p[k, 0], x[1] - p[k, 1], x[2] - p[k, 2]
            out[0, v] += a1 * r2 - a2 * r1
            out[1, v] += a2 * r0 - a0 * r2
            out[2, v] += a0 * r1 - a1 * r0
        else:
            out[0, v] += a0
            out[1, v] += a1
            out[2, v] += a2
        k = int(chain[k, C_PARENT])


@_kernel
def joint_screws(chain, R, p, S):
    """S (nj, 6): per joint k of the chain at its placements R, p, the (A_k, C_k) with
    which a unit normal n at a world point x of a link that joint k moves has the rate
    row entry nᵀ(∂x/∂q̇_k) = A_k·(x × n) + C_k·n: for a revolute joint A_k = a_k and
    C_k = o_k × a_k (nᵀ(a_k × (x − o_k)) = a_k·(x × n) − a_k·(o_k × n), a triple
    product's cyclic swap), for a prismatic one A_k = 0 and C_k = a_k (a_k its world
    axis, o_k its frame's origin). Once a tick for every pair of the chain
    (:func:`_normal_row`; :func:`point_jacobian` recomputed a_k for each pair)."""
    for k in range(1, chain.shape[0]):
        bx, by, bz = chain[k, C_AXIS], chain[k, C_AXIS + 1], chain[k, C_AXIS + 2]
        a0 = R[k, 0, 0] * bx + R[k, 0, 1] * by + R[k, 0, 2] * bz
        a1 = R[k, 1, 0] * bx + R[k, 1, 1] * by + R[k, 1, 2] * bz
        a2 = R[k, 2, 0] * bx + R[k, 2, 1] * by + R[k, 2, 2] * bz
        if int(chain[k, C_KIND]) == JOINT_REVOLUTE:
            o0, o1, o2 = p[k, 0], p[k, 1], p[k, 2]
            S[k, 0], S[k, 1], S[k, 2] = a0, a1, a2
            S[k, 3], S[k, 4], S[k, 5] = o1 * a2 - o2 * a1, o2 * a0 - o0 * a2, o0 * a1 - o1 * a0
        else:
            S[k, 0], S[k, 1], S[k, 2] = 0.0, 0.0, 0.0
            S[k, 3], S[k, 4], S[k, 5] = a0, a1, a2


@_inline
def _normal_row(chain, S, joint, x, n0, n1, n2, FE, i, nv):
    """FE[i, 1:1 + nv] = FE[i, 1 + nv:1 + 2nv] = nᵀJ_x, the rate row of the unit normal
    (n0, n1, n2) at the world point x (3,) of the link ``joint`` moves, from the chain's
    screws S (:func:`joint_screws`): 6 products a joint where nᵀ(point_jacobian) took
    ~20 (the same row, to rounding: a_k·(x × n) − a_k·(o_k × n) where it was
    nᵀ(a_k × (x − o_k))). Each joint of the chain has its own velocity (one coordinate
    a joint, :func:`~vishard7_qp.robot.pack_chain`): its entry is written once, in both
    halves, with no read back."""
    m0, m1, m2 = x[1] * n2 - x[2] * n1, x[2] * n0 - x[0] * n2, x[0] * n1 - x[1] * n0
    for k in range(nv):
        FE[i, 1 + k] = 0.0
        FE[i, 1 + nv + k] = 0.0
    k = joint
    while k > 0:
        v = int(chain[k, C_IDX])
        e = S[k, 0] * m0 + S[k, 1] * m1 + S[k, 2] * m2 + S[k, 3] * n0 + S[k, 4] * n1 + S[k, 5] * n2
        FE[i, 1 + v] = e
        FE[i, 1 + nv + v] = e
        k = int(chain[k, C_PARENT])


@_kernel
def shape_closest(kind, dim, c, w, n):
    """Signed distance from the point c to a shape in the shape's own frame (sphere of
    radius dim[0]; capsule and cylinder of radius dim[0] and half length dim[1] along
    z; box of half sizes dim[0:3]); w: the closest surface point, n: the outward unit
    normal there (towards c when c is outside)."""
    d, w[0], w[1], w[2], n[0], n[1], n[2] = _closest(kind, dim[0], dim[1], dim[2], c[0], c[1], c[2])
    return d


@_kernel
def _closest(kind, h0, h1, h2, c0, c1, c2):
    """:func:`shape_closest` on scalars: the shape's dim (h0, h1, h2), the point (c0, c1,
    c2); returns (distance, w0, w1, w2, n0, n1, n2). (On scalars: the segment's
    iteration calls it up to a few times a pair, and its arrays' loads and stores made a
    dependent chain of their own.)"""
    if kind == SHAPE_SPHERE or kind == SHAPE_CAPSULE:
        az = 0.0
        if kind == SHAPE_CAPSULE:
            az = min(max(c2, -h1), h1)
        v0, v1, v2 = c0, c1, c2 - az
        rho = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        if rho > 1e-12:
            n0, n1, n2 = v0 / rho, v1 / rho, v2 / rho
        else:
            n0, n1, n2 = 0.0, 0.0, 1.0
        return rho - h0, h0 * n0, h0 * n1, az + h0 * n2, n0, n1, n2
    if kind == SHAPE_CYLINDER:
        rad, hl = h0, h1
        rho = math.sqrt(c0 * c0 + c1 * c1)
        ux, uy = (c0 / rho, c1 / rho) if rho > 1e-12 else (1.0, 0.0)
        sz = 1.0 if c2 >= 0.0 else -1.0
        dr, dz = rho - rad, abs(c2) - hl
        if dr > 0.0 and dz > 0.0:  # beyond the rim
            d = math.sqrt(dr * dr + dz * dz)
            return d, rad * ux, rad * uy, sz * hl, dr * ux / d, dr * uy / d, dz * sz / d
        if dr > dz:  # the side is nearest (outside it, or the shallower way out)
            return dr, rad * ux, rad * uy, c2, ux, uy, 0.0
        return dz, c0, c1, sz * hl, 0.0, 0.0, sz
    # box
    if abs(c0) <= h0 and abs(c1) <= h1 and abs(c2) <= h2:  # inside: the shallowest face
        g0, g1, g2 = abs(c0) - h0, abs(c1) - h1, abs(c2) - h2
        best, kb = g0, 0  # (the first of equal ones, as a loop over k with g > best)
        if g1 > best:
            best, kb = g1, 1
        if g2 > best:
            best, kb = g2, 2
        if kb == 0:
            sk = 1.0 if c0 >= 0.0 else -1.0
            return best, sk * h0, c1, c2, sk, 0.0, 0.0
        if kb == 1:
            sk = 1.0 if c1 >= 0.0 else -1.0
            return best, c0, sk * h1, c2, 0.0, sk, 0.0
        sk = 1.0 if c2 >= 0.0 else -1.0
        return best, c0, c1, sk * h2, 0.0, 0.0, sk
    w0, w1, w2 = min(max(c0, -h0), h0), min(max(c1, -h1), h1), min(max(c2, -h2), h2)
    n0, n1, n2 = c0 - w0, c1 - w1, c2 - w2
    d = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    return d, w0, w1, w2, n0 / d, n1 / d, n2 / d


@_inline
def _slab(h, a, e):
    """The interval [l, u] of t where |a + t e| <= h, one coordinate of a segment against
    a box's slab of half size h (one reciprocal; (0, 0) where the axis' weight e² in
    :func:`_box_slope` is 0, e = 0 or so small that e² underflows: no slab end of
    inf there to make 0 · inf a NaN)."""
    if e * e == 0.0:
        return 0.0, 0.0
    inv = 1.0 / e
    l, u = (-h - a) * inv, (h - a) * inv
    return (l, u) if e > 0.0 else (u, l)


@_inline
def _end_slope(h0, h1, h2, e0, e1, e2, x0, x1, x2):
    """Half the slope of the squared distance to the box of half sizes (h0, h1, h2) at a
    segment's end (x0, x1, x2) as it moves along (e0, e1, e2): Σ_k e_k (x_k − clamp(x_k,
    ±h_k)) (:func:`_box_slope` at t = 0 or 1, from the given point itself: no slab, no
    division, for the ends that settle most pairs)."""
    return e0 * (x0 - min(max(x0, -h0), h0)) + e1 * (x1 - min(max(x1, -h1), h1)) + e2 * (x2 - min(max(x2, -h2), h2))


@_inline
def _in_slab(t, w, l, u, a, h):
    """Whether the point at t of a segment lies within one axis' slab (:func:`_slab`): t in
    [l, u] where the segment moves along the axis (w = e² ≠ 0), |a| <= h where it does not."""
    return l <= t <= u if w != 0.0 else abs(a) <= h


@_inline
def _box_slope(t, w0, l0, u0, w1, l1, u1, w2, l2, u2):
    """Half the slope in t of the squared distance of a + t e to a box, from each axis'
    weight w_k = e_k² and slab [l_k, u_k] (:func:`_slab`): Σ_k w_k (t − clamp(t, l_k, u_k))
    (= Σ_k e_k (x_k − clamp(x_k, ±h_k)) at x = a + t e). Exactly 0 for an axis at either
    end of its slab, and for an axis the segment does not move along."""
    return w0 * (t - min(max(t, l0), u0)) + w1 * (t - min(max(t, l1), u1)) + w2 * (t - min(max(t, l2), u2))


@_inline
def _segment_box(dim, a, b, c, w, n):
    """:func:`segment_closest` for a box the segment a-b stays outside of, in closed form:
    the squared distance f²(t) of c(t) = a + t (b − a) is a convex quadratic between the
    (at most six) values of t where a coordinate crosses a face's plane (the ends of the
    axes' slabs, :func:`_slab`), so its slope is piecewise linear and non-decreasing; its
    zero lies between the last of those points (or 0) where the slope is negative and
    the first (or 1) where it is positive, and on that piece it is found by one linear
    interpolation, exact to rounding. A flat stretch (the segment parallel to a face):
    its least point, every time (the slope is evaluated on the slabs' own ends, where
    it is exactly 0, not at a point recomputed from t, whose rounding made it the
    stretch's far end or a point inside it in 4 % of a torso's parallel pairs). Returns
    (distance, t, True), or (0, 0, False) where an end is inside or on the box, or the
    segment meets it (the signed depth inside: the caller's iteration). On scalars: a
    chain of dependent loads and stores through the arrays costs more here than the
    arithmetic."""
    h0, h1, h2 = dim[0], dim[1], dim[2]
    a0, a1, a2, b0, b1, b2 = a[0], a[1], a[2], b[0], b[1], b[2]
    if (abs(a0) <= h0 and abs(a1) <= h1 and abs(a2) <= h2) or (abs(b0) <= h0 and abs(b1) <= h1 and abs(b2) <= h2):
        return 0.0, 0.0, False
    e0, e1, e2 = b0 - a0, b1 - a1, b2 - a2
    lo, slo = 0.0, _end_slope(h0, h1, h2, e0, e1, e2, a0, a1, a2)
    if slo >= 0.0:  # moving away from a: a is nearest
        t, c0, c1, c2 = 0.0, a0, a1, a2
    else:
        hi, shi = 1.0, _end_slope(h0, h1, h2, e0, e1, e2, b0, b1, b2)
        if shi <= 0.0:  # still approaching at b
            t, c0, c1, c2 = 1.0, b0, b1, b2
        else:
            l0, u0 = _slab(h0, a0, e0)
            l1, u1 = _slab(h1, a1, e1)
            l2, u2 = _slab(h2, a2, e2)
            w0, w1, w2 = e0 * e0, e1 * e1, e2 * e2
            zero = 2.0  # the least breakpoint where the slope is 0
            # the slabs' ends (an axis the segment does not move along has (0, 0): never
            # inside (lo, hi), lo >= 0)
            for tk in (l0, u0, l1, u1, l2, u2):
                if lo < tk < hi:
                    sk = _box_slope(tk, w0, l0, u0, w1, l1, u1, w2, l2, u2)
                    if sk < 0.0:
                        lo, slo = tk, sk
                    elif sk > 0.0:
                        hi, shi = tk, sk
                    else:
                        zero = min(zero, tk)
            if zero < 2.0 and _in_slab(zero, w0, l0, u0, a0, h0) and _in_slab(zero, w1, l1, u1, a1, h1) \
                    and _in_slab(zero, w2, l2, u2, a2, h2):
                return 0.0, 0.0, False  # a flat stretch within every slab: the segment runs through the box
            t = zero if zero < 2.0 else lo - slo * (hi - lo) / (shi - slo)
            c0, c1, c2 = a0 + t * e0, a1 + t * e1, a2 + t * e2
    d, w0, w1, w2, n0, n1, n2 = _closest(SHAPE_BOX, h0, h1, h2, c0, c1, c2)
    if d <= 0.0:  # the segment meets the box
        return 0.0, 0.0, False
    _put_closest(c, w, n, c0, c1, c2, w0, w1, w2, n0, n1, n2)
    return d, t, True


@_kernel
def segment_closest(kind, dim, a, b, c, w, n):
    """Signed distance from the segment a-b to a shape in the shape's frame
    (:func:`shape_closest`'s shapes); c: the segment's closest point, w, n: the shape's
    closest surface point and outward normal there. Returns (distance, t), c = a + t (b − a).

    The signed distance f(t) of the point a + t (b − a) to a convex shape is convex in
    t, its slope f'(t) = n(t)ᵀ(b − a) non-decreasing: the minimum is where the slope
    changes sign, found by regula falsi with the Illinois rule on the bracket [0, 1]
    (superlinear where f is smooth, never leaves the bracket), stopped when t moves
    less than SEGMENT_TOL [m] along the segment; a parallel segment (slope 0 over an
    interval) stops at the first point of that interval reached. A box that the segment
    stays outside of: in closed form (:func:`_segment_box`)."""
    if kind == SHAPE_BOX:
        e0, e1, e2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
        if e0 * e0 + e1 * e1 + e2 * e2 >= 1e-24:
            d, t, found = _segment_box(dim, a, b, c, w, n)
            if found:
                return d, t
    return _segment_iterate(kind, dim, a, b, c, w, n)


@_kernel
def _segment_iterate(kind, dim, a, b, c, w, n):
    """:func:`segment_closest` by its iteration alone (any shape, and a segment of no
    length: the distance of its point)."""
    a0, a1, a2, b0, b1, b2 = a[0], a[1], a[2], b[0], b[1], b[2]
    e0, e1, e2 = b0 - a0, b1 - a1, b2 - a2
    length2 = e0 * e0 + e1 * e1 + e2 * e2
    h0, h1, h2 = dim[0], dim[1], dim[2]
    # on scalars (:func:`_closest`); c, w, n written once, from the last evaluation
    d0, w0, w1, w2, n0, n1, n2 = _closest(kind, h0, h1, h2, a0, a1, a2)
    g0 = n0 * e0 + n1 * e1 + n2 * e2
    if length2 < 1e-24 or g0 >= 0.0:
        _put_closest(c, w, n, a0, a1, a2, w0, w1, w2, n0, n1, n2)
        return d0, 0.0
    d1, w0, w1, w2, n0, n1, n2 = _closest(kind, h0, h1, h2, b0, b1, b2)
    g1 = n0 * e0 + n1 * e1 + n2 * e2
    if g1 <= 0.0:
        _put_closest(c, w, n, b0, b1, b2, w0, w1, w2, n0, n1, n2)
        return d1, 1.0
    lo, hi, glo, ghi = 0.0, 1.0, g0, g1
    tol = SEGMENT_TOL / math.sqrt(length2)
    flat = 1e-14 * math.sqrt(length2)
    side = 0
    t = 0.5
    last = -1.0
    d = d0
    c0, c1, c2 = a0, a1, a2
    for _ in range(SEGMENT_ITERATIONS):
        t = lo - glo * (hi - lo) / (ghi - glo)
        if not (lo < t < hi):
            t = 0.5 * (lo + hi)
        c0, c1, c2 = a0 + t * (b0 - a0), a1 + t * (b1 - a1), a2 + t * (b2 - a2)
        d, w0, w1, w2, n0, n1, n2 = _closest(kind, h0, h1, h2, c0, c1, c2)
        g = n0 * e0 + n1 * e1 + n2 * e2
        if abs(g) <= flat or abs(t - last) <= tol:
            break
        last = t
        if g < 0.0:
            lo, glo = t, g
            if side == -1:
                ghi *= 0.5
            side = -1
        else:
            hi, ghi = t, g
            if side == 1:
                glo *= 0.5
            side = 1
        if hi - lo <= tol:
            break
    _put_closest(c, w, n, c0, c1, c2, w0, w1, w2, n0, n1, n2)
    return d, t


@_inline
def _put_closest(c, w, n, c0, c1, c2, w0, w1, w2, n0, n1, n2):
    """c, w, n (3,) of :func:`segment_closest` from scalars."""
    c[0], c[1], c[2] = c0, c1, c2
    w[0], w[1], w[2] = w0, w1, w2
    n[0], n[1], n[2] = n0, n1, n2


@_inline
def _sphere_sphere(shapes, j, obstacles, o, R, joint, pg, rad, feat, i, x):
    """Pair j's features where its shape is a sphere (centre pg [m] in the world) and its
    obstacle a sphere (a point of radius ``rad``), in the world, without the shape's frame
    (~150 flops less than the general path; the Panda's capsule links, each a cylinder
    and two spheres: 22 of its 33 pairs): d = |pg − o| − r − rad, the normal from the
    obstacle to the link, the witness points along it and the drift −nᵀv_o into feat[i];
    x gets the link's witness. Where the centres meet, the normal is the general path's,
    −R_g e_z (R_g = R_joint Rs)."""
    g0, g1, g2 = pg[0] - obstacles[o, O_POS], pg[1] - obstacles[o, O_POS + 1], pg[2] - obstacles[o, O_POS + 2]
    rho = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
    radius = shapes[j, S_DIM]
    drift = 0.0
    for r in range(3):
        if rho > 1e-12:
            nr = (g0, g1, g2)[r] / rho
        else:
            nr = -(R[joint, r, 0] * shapes[j, S_ROT + 2] + R[joint, r, 1] * shapes[j, S_ROT + 5]
                   + R[joint, r, 2] * shapes[j, S_ROT + 8])
        x[r] = pg[r] - radius * nr
        feat[i, r] = x[r]
        feat[i, 3 + r] = obstacles[o, O_POS + r] + rad * nr
        feat[i, 6 + r] = nr
        drift -= nr * obstacles[o, O_VEL + r]
    feat[i, F_DRIFT] = drift
    return rho - radius - rad


@_kernel
def primitive_features(q, packed, FE, feat, aux, L):
    """Every pair's feature of one tick (one feature per pair): FE[r] = (d, nᵀJ_p,
    nᵀJ_p) (a world obstacle has J_o = 0), feat[r] = (witness on the link, witness on
    the obstacle, n, −nᵀv_o), aux[p, 3] = r (the pair's closest feature), L[L_Q:] = q
    (what :meth:`~vishard7_qp.distances.primitives.PrimitiveSet.jacobian` recomputes a
    Jacobian from); r = header H_ROW0 + j and p = H_PAIR0 + j for the packed pair j (0
    when these are all the tick's pairs). ``packed``: :func:`unpack`'s layout.

    An obstacle is a capsule A-B of a radius (a sphere: A = B); its velocity at the
    witness point is that of the axis point c = A + t (B − A), (1 − t) v_A + t v_B.
    A limb that moves with the robot (O_ATTACH: the joint of the hand's grip) moves with
    q̇ there: the held wrist translates with that joint's origin (the handle; it does
    not turn with it: a human wrist gives), the elbow with it as the arm's geometry
    says, each end by its coupling, v_A = E_A J_o q̇ + v_A (and B alike); the rate row is
    then nᵀ(J_p − ((1 − t) E_A + t E_B) J_o), and v_A, v_B in the drift are the ends'
    motion that the handle does not explain (:func:`.limbs.place_limbs`).

    The broad phase (header gain > 0): a pair whose damper row no q̇ within the speed
    limits can make bind, gain (d − d_s) − |v_o| ≥ the shape's largest speed, and which
    adds nothing to q̇₀ (d ≥ d_max: C_CA = 0), gets its distance, witness points and
    normal but no Jacobian (rows of 0: the damper row 0 ≤ h, h > 0, holds as the true
    one does for every q̇ within the bounds, so the optimum is the same). Against a
    capsule obstacle not held by the robot the test is first made on a lower bound, the
    distance from the capsule's axis to the shape's bounding sphere (S_EXTENT about its
    centre) less both radii: where that already passes, the exact distance is not
    computed and the pair reports the bound (a distance ≥ d_max, smaller than or equal
    to the true one) and the bounding sphere's witnesses."""
    nj = int(packed[0, 0])
    R = np.empty((nj, 3, 3))
    p = np.empty((nj, 3))
    chain_placements(q, packed[1:1 + nj], R, p)
    placed_primitive_features(q, packed, R, p, FE, feat, aux, L, np.empty(primitive_work_size(q.shape[0])))


@_kernel
def primitive_work_size(nv):
    """Floats of work space of :func:`placed_primitive_features` for nv joints (the
    chain's screws for nv + 1 joint rows among them)."""
    return 9 * nv + 30


@_kernel
def placed_primitive_features(q, packed, R, p, FE, feat, aux, L, tmp):
    """:func:`primitive_features` from the chain's placements R, p at q, already
    computed (:func:`chain_placements`; the tick's, with the task Jacobian's, where the
    header's H_TASK_CHAIN says the chains are one). ``tmp``: work space of
    :func:`primitive_work_size` floats (the tick's own: no allocation a tick)."""
    nv = q.shape[0]
    chain, shapes, obstacles = unpack(packed)
    gain, safety, d_max = packed[0, H_GAIN], packed[0, H_SAFETY], packed[0, H_DMAX]
    row0, pair0 = int(packed[0, H_ROW0]), int(packed[0, H_PAIR0])
    jh = tmp[:3 * nv].reshape((3, nv))  # the holding joint origin's Jacobian (once per tick)
    jh_joint = -1
    work = tmp[3 * nv:3 * nv + 24].reshape((8, 3))
    screws = tmp[3 * nv + 24:3 * nv + 24 + 6 * chain.shape[0]].reshape((chain.shape[0], 6))
    placed, turned = 0, False  # the S_PLACE whose pg is in pg; whether g00 .. g22 are its Rg yet
    g00 = g01 = g02 = g10 = g11 = g12 = g20 = g21 = g22 = 0.0  # (scalars: no array for the compiler to alias)
    if shapes.shape[0] > 0:
        joint_screws(chain, R, p, screws)
    c, w, n, x, pg, nn, ea, eb = work[0], work[1], work[2], work[3], work[4], work[5], work[6], work[7]
    for j in range(shapes.shape[0]):
        i = row0 + j
        joint = int(shapes[j, S_JOINT])
        o = int(shapes[j, S_OBST])
        # the shape's world placement pg = p_joint + R_joint ps (and, where the general
        # path needs it, Rg = R_joint Rs): once for the pairs that share it (S_PLACE)
        place = int(shapes[j, S_PLACE])
        if place == 0 or place != placed:
            for r in range(3):
                pg[r] = p[joint, r] + R[joint, r, 0] * shapes[j, S_POS] + R[joint, r, 1] * shapes[j, S_POS + 1] + \
                    R[joint, r, 2] * shapes[j, S_POS + 2]
            placed, turned = place, False
        held = int(obstacles[o, O_ATTACH])
        rad = obstacles[o, O_RADIUS]
        if gain > 0.0 and held == 0:  # the bound first: the axis to the shape's bounding sphere
            e0 = obstacles[o, O_END] - obstacles[o, O_POS]
            e1 = obstacles[o, O_END + 1] - obstacles[o, O_POS + 1]
            e2 = obstacles[o, O_END + 2] - obstacles[o, O_POS + 2]
            length2 = e0 * e0 + e1 * e1 + e2 * e2
            if length2 > 0.0:
                t0 = ((pg[0] - obstacles[o, O_POS]) * e0 + (pg[1] - obstacles[o, O_POS + 1]) * e1
                      + (pg[2] - obstacles[o, O_POS + 2]) * e2) / length2
                t0 = 0.0 if t0 < 0.0 else (1.0 if t0 > 1.0 else t0)
                c[0] = obstacles[o, O_POS] + t0 * e0
                c[1] = obstacles[o, O_POS + 1] + t0 * e1
                c[2] = obstacles[o, O_POS + 2] + t0 * e2
                g0, g1, g2 = pg[0] - c[0], pg[1] - c[1], pg[2] - c[2]
                gap = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
                bound = gap - shapes[j, S_EXTENT] - rad
                if bound >= d_max and gap > 0.0:
                    va = math.sqrt(obstacles[o, O_VEL] ** 2 + obstacles[o, O_VEL + 1] ** 2 + obstacles[o, O_VEL + 2] ** 2)
                    vb = math.sqrt(obstacles[o, O_VEND] ** 2 + obstacles[o, O_VEND + 1] ** 2
                                   + obstacles[o, O_VEND + 2] ** 2)
                    if gain * (bound - safety) - max(va, vb) >= shapes[j, S_SPEED]:
                        drift = 0.0
                        for r in range(3):
                            nr = (g0, g1, g2)[r] / gap
                            feat[i, r] = pg[r] - shapes[j, S_EXTENT] * nr
                            feat[i, 3 + r] = c[r] + rad * nr
                            feat[i, 6 + r] = nr
                            drift -= nr * ((1.0 - t0) * obstacles[o, O_VEL + r] + t0 * obstacles[o, O_VEND + r])
                        feat[i, F_DRIFT] = drift
                        FE[i, 0] = bound
                        FE[i, 1:] = 0.0
                        aux[pair0 + j, 3] = i
                        continue
        kind = int(shapes[j, S_KIND])
        t = 0.0
        if kind == SHAPE_SPHERE and held == 0 and obstacles[o, O_END] == obstacles[o, O_POS] \
                and obstacles[o, O_END + 1] == obstacles[o, O_POS + 1] \
                and obstacles[o, O_END + 2] == obstacles[o, O_POS + 2]:
            d = _sphere_sphere(shapes, j, obstacles, o, R, joint, pg, rad, feat, i, x)
        else:
            if not turned:  # Rg = R_joint Rs, row by row
                g00, g01, g02 = _row_times_packed(R, joint, 0, shapes, j, S_ROT)
                g10, g11, g12 = _row_times_packed(R, joint, 1, shapes, j, S_ROT)
                g20, g21, g22 = _row_times_packed(R, joint, 2, shapes, j, S_ROT)
                turned = place != 0
            # the obstacle's ends in the shape's frame: Rgᵀ (end − pg)
            for e in range(2):
                col = O_POS if e == 0 else O_END
                x0, x1, x2 = obstacles[o, col] - pg[0], obstacles[o, col + 1] - pg[1], obstacles[o, col + 2] - pg[2]
                out = ea if e == 0 else eb
                out[0] = g00 * x0 + g10 * x1 + g20 * x2
                out[1] = g01 * x0 + g11 * x1 + g21 * x2
                out[2] = g02 * x0 + g12 * x1 + g22 * x2
            # segment_closest's cases called here, where they are cheap (~100 ns less a pair
            # than through segment_closest: measured on VISHARD7's boxes): a point obstacle
            # (a sphere), a box the segment stays outside of, then the iteration
            dim = shapes[j, S_DIM:S_DIM + 3]
            e0, e1, e2 = eb[0] - ea[0], eb[1] - ea[1], eb[2] - ea[2]
            if e0 * e0 + e1 * e1 + e2 * e2 < 1e-24:
                d, w0, w1, w2, n0, n1, n2 = _closest(kind, dim[0], dim[1], dim[2], ea[0], ea[1], ea[2])
                _put_closest(c, w, n, ea[0], ea[1], ea[2], w0, w1, w2, n0, n1, n2)
            else:
                found = False
                if kind == SHAPE_BOX:
                    d, t, found = _segment_box(dim, ea, eb, c, w, n)
                if not found:  # (the iteration alone: _segment_box has been tried)
                    d, t = _segment_iterate(kind, dim, ea, eb, c, w, n)
            d -= rad
            # to the world (v_world = Rg v): witness on the link x, normal from the obstacle to the link
            w0, w1, w2, n0, n1, n2 = w[0], w[1], w[2], n[0], n[1], n[2]
            x[0] = pg[0] + g00 * w0 + g01 * w1 + g02 * w2
            x[1] = pg[1] + g10 * w0 + g11 * w1 + g12 * w2
            x[2] = pg[2] + g20 * w0 + g21 * w1 + g22 * w2
            nn[0] = -(g00 * n0 + g01 * n1 + g02 * n2)
            nn[1] = -(g10 * n0 + g11 * n1 + g12 * n2)
            nn[2] = -(g20 * n0 + g21 * n1 + g22 * n2)
            drift = 0.0
            for r in range(3):
                xr, nr = x[r], nn[r]
                axis = (1.0 - t) * obstacles[o, O_POS + r] + t * obstacles[o, O_END + r]
                vr = (1.0 - t) * obstacles[o, O_VEL + r] + t * obstacles[o, O_VEND + r]
                feat[i, r] = xr
                feat[i, 3 + r] = axis + rad * nr
                feat[i, 6 + r] = nr
                drift -= nr * vr
            feat[i, F_DRIFT] = drift
        FE[i, 0] = d
        aux[pair0 + j, 3] = i
        if held == 0 and gain > 0.0 and d >= d_max:
            va = math.sqrt(obstacles[o, O_VEL] ** 2 + obstacles[o, O_VEL + 1] ** 2 + obstacles[o, O_VEL + 2] ** 2)
            vb = math.sqrt(obstacles[o, O_VEND] ** 2 + obstacles[o, O_VEND + 1] ** 2 + obstacles[o, O_VEND + 2] ** 2)
            if gain * (d - safety) - max(va, vb) >= shapes[j, S_SPEED]:
                FE[i, 1:] = 0.0
                continue
        _normal_row(chain, screws, joint, x, feat[i, 6], feat[i, 7], feat[i, 8], FE, i, nv)
        if held > 0:  # the rate row's obstacle part: − nᵀ E J_o, E = (1 − t) E_A + t E_B: (Eᵀ n)ᵀ J_o
            for r in range(3):
                v = 0.0
                for cc in range(3):
                    v += ((1.0 - t) * obstacles[o, O_EA + 3 * cc + r] + t * obstacles[o, O_EB + 3 * cc + r]) * \
                        feat[i, 6 + cc]
                nn[r] = v
            if held != jh_joint:  # the holding joint's origin: the wrist translates with it
                for r in range(3):
                    ea[r] = p[held, r]  # (ea is free now; pg is kept for the next pair on this shape)
                point_jacobian(chain, R, p, held, ea, jh)
                jh_joint = held
            for k in range(nv):
                FE[i, 1 + nv + k] -= nn[0] * jh[0, k] + nn[1] * jh[1, k] + nn[2] * jh[2, k]
    for k in range(nv):
        L[L_Q + k] = q[k]
