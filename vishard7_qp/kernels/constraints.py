"""The QP's rows and bounds (docs/formulation.md §5): velocity dampers on the features,
the wrist-margin damper, joint-limit bounds, the return pull of a joint outside its
range, and the per-tick rate box.

Python side: :mod:`vishard7_qp.qp.constraints`.
"""

from __future__ import annotations

import math


from .common import _inline, F_DRIFT, V_LASTQD

# --- rows of the QP (docs/formulation.md §5) ------------------------------------------

@_inline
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


@_inline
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


@_inline
def limit_bounds(q, low, high, vmax, gain, lb, ub):
    """lb = max(−v, min(0, −gain (q − low))), ub = min(v, max(0, gain (high − q)))."""
    for k in range(q.shape[0]):
        lb[k] = max(-vmax[k], min(gain * (low[k] - q[k]), 0.0))
        ub[k] = min(vmax[k], max(gain * (high[k] - q[k]), 0.0))


@_inline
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


@_inline
def _rate_box(V, c, lb, ub):
    """The per-tick bound: lb, ub narrowed to within c of the last tick's q̇."""
    for k in range(lb.shape[0]):
        lb[k] = max(lb[k], V[V_LASTQD, k] - c)
        ub[k] = min(ub[k], V[V_LASTQD, k] + c)
