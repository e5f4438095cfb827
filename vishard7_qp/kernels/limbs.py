"""Compiled placement of an operator's limbs (capsules) from tracked keypoints, and the
elbow of a human arm estimated from its shoulder and wrist.

Python side: :mod:`vishard7_qp.distances.limbs` (the limbs' spec, the pairs) and
:mod:`vishard7_qp.vishard7.operator` (the VISHARD7 operator's model).
"""

from __future__ import annotations

import math

import numpy as np

from .common import _inline, _kernel, copy_into, strict_twin
from .table import ArrayTable, f64_matrix, f64_vector, i64_vector
from .shapes import H_EST, H_NEST, O_ATTACH, O_EA, O_EB, O_END, O_POS, O_RADIUS, O_VEL, O_VEND, PACK_COLS

#: Keypoints a body may have (two arms: shoulder, elbow, wrist each).
N_KEYPOINTS = 6
# columns of a limb's spec row: radius [m]; end A = Σ_k wA_k P_k + offA, end B alike;
# then A and B moved trimA, trimB [m] inwards along the axis (the part of the hand
# that holds the handle left out); the joint whose link the hand holds (0: the limb
# does not move with the robot); then the body's holding arm, the same in every row:
# the keypoint indices of its shoulder, elbow and wrist (-1: none)
LS_RADIUS, LS_WA, LS_OFFA, LS_WB, LS_OFFB, LS_TRIMA, LS_TRIMB, LS_HELD = 0, 1, 7, 10, 16, 19, 20, 21
LS_SHOULDER, LS_ELBOW, LS_WRIST = 22, 23, 24
LIMB_COLS = 25
#: Below this axis length [m] a trimmed limb collapses to a sphere at its midpoint.
LIMB_MIN = 1e-6
#: Rows of :func:`place_limbs`' work array.
WORK_ROWS = 16
# An estimated arm's block of rows in the packed array (PACK_COLS wide; the header's
# H_EST its first row, H_NEST how many), placed by :func:`place_estimates` in the tick:
# row 0 the estimate (shoulder [m], its velocity [m/s], upper arm, forearm and hand
# lengths [m], swivel [rad], the swivel's reference ``down``, the head's centre
# relative to the shoulder [m] (NaN: none), how many limbs the pairs watch and their
# obstacle rows in the packed array); then those limbs' spec rows; then scratch rows
# (columns 0-2 place_limbs' work); then the keypoints (columns 0-2)
# and their velocities (columns 3-5), three rows
E_SHOULDER, E_VSHOULDER, E_UPPER, E_FORE, E_HAND, E_SWIVEL, E_DOWN, E_HEAD, E_NLIMBS, E_ROWS = \
    0, 3, 6, 7, 8, 9, 10, 13, 16, 17
#: :func:`place_limbs`' ``hand`` where the caller knows no handle: position unknown
#: (NaN: the wrist translates with the handle) and still. Read, never written.
NO_HAND = np.array((np.nan, np.nan, np.nan, 0.0, 0.0, 0.0))
#: The most limbs one estimated arm's block holds.
E_MAX_LIMBS = PACK_COLS - E_ROWS


@_kernel
def estimate_block_rows(n_limbs):
    """Rows of an estimated arm's block whose pairs watch ``n_limbs`` limbs."""
    return 1 + n_limbs + WORK_ROWS + 3


def estimate_block(estimate, spec: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """An estimated arm's block (see E_SHOULDER): from ``estimate`` (an
    :class:`~vishard7_qp.distances.limbs.ArmEstimate`), the watched limbs' ``spec`` rows
    and their obstacle rows ``rows`` in the packed array."""
    n = spec.shape[0]
    if n > E_MAX_LIMBS:
        raise ValueError(f"an estimated arm's pairs watch {n} limbs; at most {E_MAX_LIMBS}")
    block = np.zeros((estimate_block_rows(n), PACK_COLS))
    head = block[0]
    head[E_SHOULDER:E_SHOULDER + 3] = estimate.shoulder
    head[E_VSHOULDER:E_VSHOULDER + 3] = estimate.shoulder_velocity
    head[E_UPPER], head[E_FORE], head[E_HAND] = estimate.upper, estimate.fore, estimate.hand_length
    head[E_SWIVEL] = estimate.swivel
    head[E_DOWN:E_DOWN + 3] = estimate.down
    head[E_HEAD:E_HEAD + 3] = estimate.head_reference
    head[E_NLIMBS] = n
    head[E_ROWS:E_ROWS + n] = rows
    block[1:1 + n, :LIMB_COLS] = spec
    return block


#: The largest rate [m/m] at which the elbow's circle shrinks as the wrist moves away
#: (it grows without bound at full stretch, where the shoulder, not the elbow, gives).
RADIUS_RATE_MAX = 5.0


@_inline
def _end(points, vels, spec, i, w, off, out_p, out_v):
    for r in range(3):
        out_p[r] = spec[i, off + r]
        out_v[r] = 0.0
    for k in range(points.shape[0]):
        c = spec[i, w + k]
        if c != 0.0:
            for r in range(3):
                out_p[r] += c * points[k, r]
                out_v[r] += c * vels[k, r]


@_kernel
def elbow_coupling(shoulder, elbow, wrist, out):
    """out (3, 3): how the elbow moves with the wrist [m/m] when the shoulder stays, the
    upper arm and the forearm keep their lengths (as they are now) and the arm's plane
    turns with the shoulder-wrist axis (the elbow's direction m off the axis carried by
    the axis' least rotation, m' ∝ m − (m·n')n': the swivel held; a hand moved by the
    device moves the arm, not its swivel). With a = wrist − shoulder, d = |a|,
    n = a/d, the elbow at s + α n + ρ m (m ⊥ n): δe = α' n nᵀ δa + (α/d)(I − n nᵀ) δa
    + ρ' m nᵀ δa − (ρ/d) n mᵀ δa, α = (u² − f² + d²)/(2d), α' = ½ − (u² − f²)/(2d²),
    ρ' = −α α'/ρ (bounded by RADIUS_RATE_MAX). Zero where the wrist is at the shoulder."""
    a0, a1, a2 = wrist[0] - shoulder[0], wrist[1] - shoulder[1], wrist[2] - shoulder[2]
    d = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    out[:, :] = 0.0
    if d < 1e-9:
        return
    n = (a0 / d, a1 / d, a2 / d)
    e0, e1, e2 = elbow[0] - shoulder[0], elbow[1] - shoulder[1], elbow[2] - shoulder[2]
    u2 = e0 * e0 + e1 * e1 + e2 * e2
    f0, f1, f2 = wrist[0] - elbow[0], wrist[1] - elbow[1], wrist[2] - elbow[2]
    f2s = f0 * f0 + f1 * f1 + f2 * f2
    along = e0 * n[0] + e1 * n[1] + e2 * n[2]
    m0, m1, m2 = e0 - along * n[0], e1 - along * n[1], e2 - along * n[2]
    rad = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
    da = 0.5 - (u2 - f2s) / (2.0 * d * d)
    if rad > 1e-9:
        m = (m0 / rad, m1 / rad, m2 / rad)
        dr = -along * da / rad
        dr = min(RADIUS_RATE_MAX, max(-RADIUS_RATE_MAX, dr))
    else:
        m = (0.0, 0.0, 0.0)
        dr = 0.0
    k = along / d
    for r in range(3):
        for c in range(3):
            out[r, c] = (da - k) * n[r] * n[c] + dr * m[r] * n[c] - (rad / d) * n[r] * m[c]
        out[r, r] += k


@_kernel
def wrist_coupling(shoulder, wrist, hand, out):
    """out (3, 3): how the holding arm's wrist moves with the handle [m/m] when the
    shoulder stays: the hand, from the grip ``hand`` to ``wrist`` (e = wrist − hand), keeps
    its angle to the line from the grip to the shoulder (u = (shoulder − hand)/r, r its
    length), turning with it by that line's least rotation. δu = −P δh/r (P = I − u uᵀ),
    δw = δh + (u × δu) × e, so out = I − ((uᵀe) P − u eᵀP)/r; for a wrist on the line
    (e = L u, the estimate's own hand: :func:`_arm_points`) I − (L/r) P, the wrist
    moving L/r less than the handle across the line. I where the hand's position is
    unknown (NaN), where the wrist is at the grip, or where the grip is within the hand's
    length of the shoulder (the estimate's wrist is then at the grip)."""
    out[:, :] = 0.0
    for r in range(3):
        out[r, r] = 1.0
    if not math.isfinite(hand[0]):
        return
    s0, s1, s2 = shoulder[0] - hand[0], shoulder[1] - hand[1], shoulder[2] - hand[2]
    e = (wrist[0] - hand[0], wrist[1] - hand[1], wrist[2] - hand[2])
    dist = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
    le = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    if le < 1e-9 or dist <= le:
        return
    u = (s0 / dist, s1 / dist, s2 / dist)
    ue = u[0] * e[0] + u[1] * e[1] + u[2] * e[2]
    ep = (e[0] - ue * u[0], e[1] - ue * u[1], e[2] - ue * u[2])  # Pe (= Pᵀe)
    for r in range(3):
        for c in range(3):
            p = (1.0 if r == c else 0.0) - u[r] * u[c]
            out[r, c] -= (ue * p - u[r] * ep[c]) / dist


@_inline
def _end_coupling(spec, i, w, KW, K, out):
    """out (3, 3): Σ_k w_k K_k over the holding arm's wrist (K = KW, :func:`wrist_coupling`)
    and elbow (K = E KW, ``K``)."""
    out[:, :] = 0.0
    wrist, elbow = int(spec[i, LS_WRIST]), int(spec[i, LS_ELBOW])
    if wrist >= 0:
        c = spec[i, w + wrist]
        if c != 0.0:
            for r in range(3):
                for j in range(3):
                    out[r, j] += c * KW[r, j]
    if elbow >= 0:
        c = spec[i, w + elbow]
        if c != 0.0:
            for r in range(3):
                for j in range(3):
                    out[r, j] += c * K[r, j]


@_inline
def _put_coupling(o, col, base, other, k, u0, u1, u2):
    """o[col:col + 9] (row-major): a trimmed end's coupling to the handle, base + k P
    (other − base), P = I − u uᵀ: end A (base C_A0, other C_B0, k = trimA/|B0 − A0|) or
    end B (base C_B0, other C_A0, k = trimB/|B0 − A0|)."""
    u = (u0, u1, u2)
    for r in range(3):
        for c in range(3):
            pd = 0.0
            if k != 0.0:
                for j in range(3):
                    pj = (1.0 if r == j else 0.0) - u[r] * u[j]
                    pd += pj * (other[j, c] - base[j, c])
            o[col + 3 * r + c] = base[r, c] + k * pd


@_kernel
def place_limbs(points, vels, spec, obstacles, rows, work, hand):
    """Each limb's capsule ends and their velocities from the keypoints ``points`` (k, 3)
    [m] and their velocities ``vels`` (k, 3) [m/s], into ``obstacles[rows[i]]`` (the
    packed obstacle rows of :mod:`.shapes`: A, radius, v_A, B, v_B). A trimmed end moves
    along the axis u = (B0 − A0)/|B0 − A0|: A = A0 + trimA u, v_A = v_A0 + trimA u̇,
    u̇ = (I − u uᵀ)(v_B0 − v_A0)/|B0 − A0|; where trimA + trimB leaves less than
    LIMB_MIN of axis the limb is a sphere at the trimmed axis' middle. ``work``
    (WORK_ROWS, 3).

    A limb that moves with the robot (spec LS_HELD > 0, the joint whose link the hand
    holds): the holding arm's wrist moves with the handle as :func:`wrist_coupling` says
    (KW), its elbow by :func:`elbow_coupling`'s E times that (E KW); each end's coupling
    C (3, 3: its velocity per unit of the handle's) goes into the row (O_EA, O_EB) for
    the tick's rate row (:func:`.shapes.primitive_features`), and its velocity here is
    what the handle does not explain: the measured one less C v_h. ``hand`` (6,): the
    handle's position [m] (NaN: unknown, KW = I) and v_h, its velocity over the last
    tick [m/s] (the layout of the tick's own ``hands``)."""
    a0, b0, va0, vb0 = work[0], work[1], work[2], work[3]
    K, CA, CB, KW = work[4:7], work[7:10], work[10:13], work[13:16]
    K[:, :] = 0.0
    KW[:, :] = 0.0
    for r in range(3):
        KW[r, r] = 1.0  # (without a shoulder the wrist translates with the handle)
    if spec.shape[0] > 0 and spec[0, LS_WRIST] >= 0.0 and spec[0, LS_SHOULDER] >= 0.0:
        shoulder, wrist = points[int(spec[0, LS_SHOULDER])], points[int(spec[0, LS_WRIST])]
        wrist_coupling(shoulder, wrist, hand, KW)
        if spec[0, LS_ELBOW] >= 0.0:
            elbow_coupling(shoulder, points[int(spec[0, LS_ELBOW])], wrist, CA)
            for r in range(3):
                for c in range(3):
                    K[r, c] = CA[r, 0] * KW[0, c] + CA[r, 1] * KW[1, c] + CA[r, 2] * KW[2, c]
    for i in range(spec.shape[0]):
        _end(points, vels, spec, i, LS_WA, LS_OFFA, a0, va0)
        _end(points, vels, spec, i, LS_WB, LS_OFFB, b0, vb0)
        held = spec[i, LS_HELD] > 0.0
        if held:
            _end_coupling(spec, i, LS_WA, KW, K, CA)
            _end_coupling(spec, i, LS_WB, KW, K, CB)
            for r in range(3):
                for c in range(3):
                    va0[r] -= CA[r, c] * hand[3 + c]
                    vb0[r] -= CB[r, c] * hand[3 + c]
        else:
            CA[:, :] = 0.0
            CB[:, :] = 0.0
        e0, e1, e2 = b0[0] - a0[0], b0[1] - a0[1], b0[2] - a0[2]
        length = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        ta, tb = spec[i, LS_TRIMA], spec[i, LS_TRIMB]
        o = obstacles[int(rows[i])]
        o[O_RADIUS] = spec[i, LS_RADIUS]
        o[O_ATTACH] = spec[i, LS_HELD]
        u0, u1, u2 = (e0 / length, e1 / length, e2 / length) if length > 0.0 else (0.0, 0.0, 0.0)
        if ta == 0.0 and tb == 0.0:
            for r in range(3):
                o[O_POS + r], o[O_VEL + r] = a0[r], va0[r]
                o[O_END + r], o[O_VEND + r] = b0[r], vb0[r]
            _put_coupling(o, O_EA, CA, CB, 0.0, u0, u1, u2)
            _put_coupling(o, O_EB, CB, CA, 0.0, u0, u1, u2)
            continue
        if length < LIMB_MIN:
            for r in range(3):
                o[O_POS + r] = o[O_END + r] = 0.5 * (a0[r] + b0[r])
                o[O_VEL + r] = o[O_VEND + r] = 0.5 * (va0[r] + vb0[r])
                for c in range(3):
                    o[O_EA + 3 * r + c] = o[O_EB + 3 * r + c] = 0.5 * (CA[r, c] + CB[r, c])
            continue
        g0, g1, g2 = vb0[0] - va0[0], vb0[1] - va0[1], vb0[2] - va0[2]
        ug = u0 * g0 + u1 * g1 + u2 * g2
        du0, du1, du2 = (g0 - ug * u0) / length, (g1 - ug * u1) / length, (g2 - ug * u2) / length
        keep = length - ta - tb
        if keep < LIMB_MIN:  # trimmed away: a sphere at what is left's middle
            s = ta + 0.5 * keep if keep > 0.0 else length * ta / (ta + tb)
            for r in range(3):
                o[O_POS + r] = o[O_END + r] = a0[r] + s * (u0, u1, u2)[r]
                o[O_VEL + r] = o[O_VEND + r] = va0[r] + s * (du0, du1, du2)[r]
            _put_coupling(o, O_EA, CA, CB, s / length, u0, u1, u2)
            copy_into(o[O_EB:O_EB + 9], o[O_EA:O_EA + 9])
            continue
        for r in range(3):
            u, du = (u0, u1, u2)[r], (du0, du1, du2)[r]
            o[O_POS + r] = a0[r] + ta * u
            o[O_VEL + r] = va0[r] + ta * du
            # B = A0 + (|B0 − A0| − trimB) u: d|B0 − A0|/dt = uᵀ(v_B0 − v_A0)
            o[O_END + r] = a0[r] + (length - tb) * u
            o[O_VEND + r] = va0[r] + (length - tb) * du + ug * u
        _put_coupling(o, O_EA, CA, CB, ta / length, u0, u1, u2)
        _put_coupling(o, O_EB, CB, CA, tb / length, u0, u1, u2)


@_kernel
def limbs_ok(points, vels, limit):
    """True when every keypoint coordinate and velocity is finite and within ±limit."""
    for k in range(points.shape[0]):
        for r in range(3):
            if not (abs(points[k, r]) <= limit and abs(vels[k, r]) <= limit):
                return False
    return True


@_kernel
def elbow_position(shoulder, wrist, upper, fore, swivel, down, out):
    """The elbow of an arm with upper arm ``upper`` and forearm ``fore`` [m] reaching
    from ``shoulder`` to ``wrist`` [m] (3,), at swivel angle ``swivel`` [rad] about the
    shoulder-wrist axis, 0 the lowest point of the elbow's circle (towards ``down``,
    a unit vector, gravity's), positive turning it out by the right hand about the axis
    from the wrist to the shoulder. A wrist beyond reach (or closer than |upper − fore|)
    puts the elbow on the axis, the upper arm's length from the shoulder. Into ``out``
    (3,); returns the circle's radius [m] (0 on the axis)."""
    out[0], out[1], out[2], rad = _elbow(shoulder[0], shoulder[1], shoulder[2], wrist[0], wrist[1], wrist[2], upper,
                                         fore, math.cos(swivel), math.sin(swivel), down[0], down[1], down[2])
    return rad


@_kernel
def _elbow(s0, s1, s2, w0, w1, w2, upper, fore, c, s, down0, down1, down2):
    """:func:`elbow_position` on scalars: the shoulder (s0, s1, s2) and the wrist (w0, w1,
    w2) [m], the swivel's cosine ``c`` and sine ``s``, ``down`` (down0, down1, down2);
    returns the elbow's x, y, z [m] and the circle's radius [m]. (On scalars: the
    estimate places an arm three times a tick, and views of arrays cost more here than
    the arithmetic.)"""
    a0, a1, a2 = w0 - s0, w1 - s1, w2 - s2
    dist = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    if dist < 1e-9:
        return s0 + upper * down0, s1 + upper * down1, s2 + upper * down2, 0.0
    n0, n1, n2 = a0 / dist, a1 / dist, a2 / dist
    along = (upper * upper - fore * fore + dist * dist) / (2.0 * dist)
    rad2 = upper * upper - along * along
    if rad2 <= 0.0:
        along = min(upper, max(-upper, along))
        return s0 + along * n0, s1 + along * n1, s2 + along * n2, 0.0
    rad = math.sqrt(rad2)
    # the circle's lowest direction: down minus its part along the axis
    dn = down0 * n0 + down1 * n1 + down2 * n2
    d0, d1, d2 = down0 - dn * n0, down1 - dn * n1, down2 - dn * n2
    dl = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if dl < 1e-9:  # the arm points along gravity: any horizontal direction; take x
        d0, d1, d2 = 1.0 - n0 * n0, -n0 * n1, -n0 * n2
        dl = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if dl < 1e-9:
            d0, d1, d2, dl = -n1 * n0, 1.0 - n1 * n1, -n1 * n2, math.sqrt((1.0 - n1 * n1))
    d0, d1, d2 = d0 / dl, d1 / dl, d2 / dl
    # side direction: axis (wrist→shoulder, −n) × lowest direction
    x0 = -(n1 * d2 - n2 * d1)
    x1 = -(n2 * d0 - n0 * d2)
    x2 = -(n0 * d1 - n1 * d0)
    return (s0 + along * n0 + rad * (c * d0 + s * x0), s1 + along * n1 + rad * (c * d1 + s * x1),
            s2 + along * n2 + rad * (c * d2 + s * x2), rad)


@_kernel
def palm_to_head(shoulder, wrist, head, out):
    """The swivel reference of the palm-to-head criterion (Kim, Miller, Al-Refai, Brand
    and Rosen, IEEE EMBS 2011: the swivel the arm takes puts the palm towards the head,
    within 5° of recorded reaching): the unit vector from the head's centre
    (``shoulder + head`` [m]) to the shoulder-wrist midpoint into ``out`` (3,). The
    elbow's circle point farthest along it (:func:`elbow_position` at swivel 0) puts
    the arm's plane through the head with the elbow away from it. False (``out``
    untouched) where the head is at that midpoint."""
    ok, out0, out1, out2 = _palm_to_head(shoulder[0], shoulder[1], shoulder[2], wrist[0], wrist[1], wrist[2], head)
    if ok:
        out[0], out[1], out[2] = out0, out1, out2
    return ok


@_kernel
def _palm_to_head(s0, s1, s2, w0, w1, w2, head):
    """:func:`palm_to_head` on scalars: (found, x, y, z)."""
    d0 = 0.5 * (w0 - s0) - head[0]
    d1 = 0.5 * (w1 - s1) - head[1]
    d2 = 0.5 * (w2 - s2) - head[2]
    norm = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if norm < 1e-9:
        return False, 0.0, 0.0, 0.0
    return True, d0 / norm, d1 / norm, d2 / norm


@_kernel
def _arm_points(s0, s1, s2, h0, h1, h2, upper, fore, hand_length, c, s, down, head):
    """The elbow and the wrist (x, y, z each) [m] of the arm whose shoulder is at (s0, s1,
    s2) and hand at (h0, h1, h2) [m]: the wrist ``hand_length`` from the hand towards
    the shoulder; the swivel's cosine ``c`` and sine ``s``; its reference ``down`` or,
    where ``head`` (3,) [m] is finite, the palm-to-head reference (:func:`palm_to_head`;
    the head's centre relative to the shoulder)."""
    e0, e1, e2 = s0 - h0, s1 - h1, s2 - h2
    dist = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    k = hand_length / dist if dist > hand_length else 0.0
    w0, w1, w2 = h0 + k * (s0 - h0), h1 + k * (s1 - h1), h2 + k * (s2 - h2)
    r0, r1, r2 = down[0], down[1], down[2]
    if math.isfinite(head[0]):
        ok, p0, p1, p2 = _palm_to_head(s0, s1, s2, w0, w1, w2, head)
        if ok:
            r0, r1, r2 = p0, p1, p2
    x0, x1, x2, _ = _elbow(s0, s1, s2, w0, w1, w2, upper, fore, c, s, r0, r1, r2)
    return x0, x1, x2, w0, w1, w2


@_kernel
def estimate_arm(shoulder, v_shoulder, hand, v_hand, upper, fore, hand_length, swivel, down, head, points, vels):
    """The keypoints (shoulder, elbow, wrist) of an arm known by its shoulder and its hand
    (the handle) into ``points`` (3, 3) [m], their velocities into ``vels`` (3, 3) [m/s]:
    the derivative of the estimate along (v_shoulder, v_hand), by central differences
    over 1 ms. The swivel's reference: :func:`_arm_points` (``head`` NaN: ``down``)."""
    h = 5e-4
    c, s = math.cos(swivel), math.sin(swivel)
    p = _arm_points(shoulder[0], shoulder[1], shoulder[2], hand[0], hand[1], hand[2], upper, fore, hand_length, c, s,
                    down, head)
    f = _arm_points(shoulder[0] + h * v_shoulder[0], shoulder[1] + h * v_shoulder[1],
                    shoulder[2] + h * v_shoulder[2], hand[0] + h * v_hand[0], hand[1] + h * v_hand[1],
                    hand[2] + h * v_hand[2], upper, fore, hand_length, c, s, down, head)
    b = _arm_points(shoulder[0] - h * v_shoulder[0], shoulder[1] - h * v_shoulder[1],
                    shoulder[2] - h * v_shoulder[2], hand[0] - h * v_hand[0], hand[1] - h * v_hand[1],
                    hand[2] - h * v_hand[2], upper, fore, hand_length, c, s, down, head)
    for r in range(3):
        points[0, r] = shoulder[r]
        vels[0, r] = ((shoulder[r] + h * v_shoulder[r]) - (shoulder[r] - h * v_shoulder[r])) / (2.0 * h)
    points[1, 0], points[1, 1], points[1, 2], points[2, 0], points[2, 1], points[2, 2] = p
    vels[1, 0], vels[1, 1], vels[1, 2] = (f[0] - b[0]) / (2.0 * h), (f[1] - b[1]) / (2.0 * h), (f[2] - b[2]) / (2.0 * h)
    vels[2, 0], vels[2, 1], vels[2, 2] = (f[3] - b[3]) / (2.0 * h), (f[4] - b[4]) / (2.0 * h), (f[5] - b[5]) / (2.0 * h)


@_kernel
def hand_velocity(jac6, last_qdot, has_last, out):
    """out (3,): the handle's velocity over the last tick, J_lin q̇_last [m/s] (0 before one)."""
    for r in range(3):
        v = 0.0
        if has_last != 0.0:
            for k in range(last_qdot.shape[0]):
                v += jac6[r, k] * last_qdot[k]
        out[r] = v


#: The slots of :func:`put_limbs`'s table (:func:`limbs_table`).
(LT_SPEC, LT_OBSTACLES, LT_ROWS, LT_WORK, LT_KEEP_POINTS, LT_KEEP_VELS, LT_JAC, LT_LAST_QDOT, LT_INFO,
 LT_HAND, LT_LAST_HAND) = range(11)


def limbs_table(spec, obstacles, rows, work, keep_points, keep_vels, jac6, last_qdot, info, hand,
                tick_hands) -> ArrayTable:
    """The arrays :func:`put_limbs` reads, as one table (slots ``LT_*``): a body's limb
    specs, the packed obstacle rows and which of them are its limbs (int64), the work
    rows of :func:`place_limbs`, the kept keypoints and velocities (k, 3), the task
    Jacobian (6, nv), the last q̇, the tick's info, the handle's position and velocity
    (6,: :func:`place_limbs`' ``hand``, written here) and ``tick_hands`` (6,: the
    tick's own, :func:`.ticks.tick_hands`; the last tick's handle position [m] read)."""
    return ArrayTable((spec, obstacles, rows, work, keep_points, keep_vels, jac6, last_qdot, info, hand, tick_hands))


@_kernel
def last_hand(jac6, last_qdot, has_last, last, out):
    """out (6,): the handle's position at the last tick [m] (``last[:3]``; NaN before
    one) and its velocity over it (:func:`hand_velocity`) [m/s]: :func:`place_limbs`'
    ``hand`` for keypoints given before this tick's kinematics."""
    for r in range(3):
        out[r] = last[r] if has_last != 0.0 else math.nan
    hand_velocity(jac6, last_qdot, has_last, out[3:])


@_kernel
def put_limbs(points, vels, table, limit, has_last):
    """:func:`place_limbs` after :func:`limbs_ok`, and the keypoints kept: one call per
    tick for ``Resolver.step``'s ``obstacles={"operator": ...}``, on the resolver's
    arrays of ``table`` (:func:`limbs_table`); False (nothing written) unless every entry
    is finite and within ±limit. The handle's last position and velocity
    (:func:`last_hand`, ``info[has_last]`` whether there was a last tick) into ``hand``.
    Nothing is written either when ``points`` or ``vels`` is not of the kept keypoints' shape."""
    spec, obstacles, rows = f64_matrix(table, LT_SPEC), f64_matrix(table, LT_OBSTACLES), i64_vector(table, LT_ROWS)
    work, keep_points = f64_matrix(table, LT_WORK), f64_matrix(table, LT_KEEP_POINTS)
    keep_vels, jac6 = f64_matrix(table, LT_KEEP_VELS), f64_matrix(table, LT_JAC)
    last_qdot, info, hand = f64_vector(table, LT_LAST_QDOT), f64_vector(table, LT_INFO), f64_vector(table, LT_HAND)
    if points.shape != keep_points.shape or vels.shape != keep_points.shape or not limbs_ok(points, vels, limit):
        return False
    last_hand(jac6, last_qdot, info[has_last], f64_vector(table, LT_LAST_HAND), hand)
    place_limbs(points, vels, spec, obstacles, rows, work, hand)
    for i in range(points.shape[0]):
        copy_into(keep_points[i], points[i])
        copy_into(keep_vels[i], vels[i])
    return True


@_kernel
def estimated_arms(packed):
    """How many estimated arms the packed array ``packed`` holds (empty: none)."""
    return int(packed[0, H_NEST]) if packed.shape[0] > 0 else 0


@_kernel
def place_estimates(hands, twist, packed):
    """Each estimated arm of one tick (its block in ``packed``, see E_SHOULDER): the
    keypoints from the shoulder and the handle at ``hands[:3]`` [m] (the task frame's
    origin at the tick's q) moving at the twist's linear part (:func:`estimate_arm`) and
    the limbs placed (:func:`place_limbs`, ``hands`` its ``hand``: the handle's
    position and its velocity over the last tick [m/s], :func:`hand_velocity`) into
    their obstacle rows of ``packed``."""
    r = int(packed[0, H_EST])
    for _ in range(estimated_arms(packed)):
        e = packed[r]
        n = int(e[E_NLIMBS])
        k = r + 1 + n + WORK_ROWS
        work = packed[r + 1 + n:k]  # columns 0-2: place_limbs'
        points, vels = packed[k:k + 3, 0:3], packed[k:k + 3, 3:6]
        estimate_arm(e[E_SHOULDER:E_SHOULDER + 3], e[E_VSHOULDER:E_VSHOULDER + 3], hands[:3], twist[:3], e[E_UPPER],
                     e[E_FORE], e[E_HAND], e[E_SWIVEL], e[E_DOWN:E_DOWN + 3], e[E_HEAD:E_HEAD + 3], points, vels)
        place_limbs(points, vels, packed[r + 1:r + 1 + n], packed, e[E_ROWS:E_ROWS + n], work[:, 0:3], hands)
        r += estimate_block_rows(n)


#: :func:`put_limbs` by a dispatcher that compiles nothing after
#: :func:`~vishard7_qp.kernels.warm_up`: keypoints of another type (a list, read-only,
#: strided, ints) raise TypeError at once, and ``Resolver.step`` checks and copies them.
put_limbs_strict = strict_twin(put_limbs, 2)
