"""The criteria of the preferred velocity q̇₀ (paper eqs. 16-22): C_CA(d), the blend
with C_SA = 1 − max C_CA, and Yoshikawa's manipulability gradient for arms without a
named singular joint.

Python side: :mod:`vishard7_qp.resolvers.criteria`.
"""

from __future__ import annotations

import math

import numpy as np

from .common import (
    _inline,
    P_DMAX,
    P_DMIN,
    P_ESCAPE,
    P_K_CA,
    P_K_SA,
    P_MANIP,
    P_RADIUS,
    P_SING_JOINT,
    V_COLL,
    V_QDOT0,
    V_SING,
    V_WORK,
    _kernel,
)
from .projection import _cholesky, _column_solve

# --- criteria (paper eqs. 16-22) -------------------------------------------------

@_inline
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
        _column_solve(Lw, jac, i, col, y)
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
