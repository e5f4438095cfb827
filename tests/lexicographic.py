"""A reference for the priority order of the compiled tick (kernels.prioritized): the
same levels, each posed whole in (q̇, slack) and solved by DAQP, so that a test can say
whether the kernel's small QPs solve what they claim to."""

from __future__ import annotations

import numpy as np

from vishard7_qp import kernels as K
from vishard7_qp.config import Config
from vishard7_qp.qp.backends import make_backend
from vishard7_qp.qp.problem import QPProblem, scale_task

_DAQP = make_backend("daqp", Config().qp)
#: The levels' slack QPs (ε spans ten decades: DAQP gives up on some; quadprog, an
#: independent Goldfarb-Idnani code, solves them in the scaled variables)
_LEVELS = make_backend("quadprog", Config().qp)
_FREE = 1e9  # a slack's bound that never binds


def slack_level(G, h, lb, ub, SG, sh, W, ref):
    """min ½|y|² + ½ε|q̇ − ref|²_W s.t. SG q̇ ≤ sh + y, G q̇ ≤ h (finite h), lb ≤ q̇ ≤ ub,
    by DAQP; returns (q̇, y)."""
    nv, ns = lb.size, SG.shape[0]
    P = np.diag(np.concatenate((K.EPS * W, np.ones(ns))))
    q = np.concatenate((-K.EPS * W * ref, np.zeros(ns)))
    Gx = np.vstack((np.hstack((G, np.zeros((G.shape[0], ns)))), np.hstack((SG, -np.eye(ns)))))
    hx = np.concatenate((h, sh))
    keep = np.isfinite(hx)
    d = np.sqrt(np.diag(P))  # in z = d x, where P is the identity (ε spans ten decades)
    lo, hi = np.concatenate((lb, np.full(ns, -_FREE))), np.concatenate((ub, np.full(ns, _FREE)))
    res = _LEVELS.solve(QPProblem(np.eye(nv + ns), q / d, None, None, Gx[keep] / d, hx[keep], lo * d, hi * d, ()))
    assert res.found, res.status
    x = res.x / d
    return x[:nv], x[nv:]


def priority_order(resolver, q, last, rho):
    """The levels for the resolver's last tick (``last``: the previous q̇ of the same
    motion, or None): (the rows G, their kept h, kept lb, kept ub, the final level's q̇ or None where the handle must leave its
    segment, the bits of the levels that gave way)."""
    problem = resolver.last_problem
    nfeat = sum(p.witness_count for p in resolver.pairs)
    G, h = problem.G, problem.h
    W = np.diag(problem.P).copy()
    lb, ub = resolver.limits.bounds(q)
    lb, ub = lb.copy(), ub.copy()
    reach = resolver.config.qp.max_qdot_jump
    if last is not None and reach > 0.0:  # the device's reach in one tick, where it overlaps the limits
        lo, hi = np.maximum(lb, last - reach), np.minimum(ub, last + reach)
        fits = lo <= hi
        lb, ub = np.where(fits, lo, lb), np.where(fits, hi, ub)
    ref = np.zeros(lb.size) if last is None else last
    hk = np.full(h.size, np.inf)  # +inf: a row no level has reached
    hk[:nfeat] = h[:nfeat]
    w = np.clip(np.zeros(lb.size), lb, ub)  # the bounds' point nearest q̇ = 0
    viol = np.flatnonzero(G[:nfeat] @ w > h[:nfeat])
    gave = 0
    if viol.size:
        hk[viol] = np.inf
        w, _ = slack_level(G, hk, lb, ub, G[viol], h[viol], W, ref)
        g = G[viol] @ w
        short = g - h[viol]  # a row that gave way is kept within its margin (formulation §6)
        hk[viol] = np.where(short <= 0.0, h[viol], np.where(
            short <= K.GAVE_TOL, g + K.FIX_TOL, g + K.FIX_TOL + K.SHORTFALL_REL * short + K.SHORTFALL_ABS))
        gave |= K.GAVE_SAFETY if (g - h[viol]).max() > K.GAVE_TOL else 0
    c = resolver.config.qp.max_qdot_change
    if last is not None and c > 0.0:
        nv = lb.size
        SG = np.vstack((np.eye(nv), -np.eye(nv)))
        w, _ = slack_level(G, hk, lb, ub, SG, np.concatenate((last + c, c - last)), W, last)
        lo, hi = last - c, last + c
        gave |= K.GAVE_SMOOTH if ((w < lo - K.GAVE_TOL) | (w > hi + K.GAVE_TOL)).any() else 0
        lb = np.maximum(lb, np.where(w >= lo, lo, w - K.FIX_TOL))
        ub = np.minimum(ub, np.where(w <= hi, hi, w + K.FIX_TOL))
    if resolver.singularity_damper is not None:
        r = nfeat
        if G[r] @ w > h[r]:
            w, _ = slack_level(G, hk, lb, ub, G[r:r + 1], h[r:r + 1], W, ref)
        hk[r] = h[r] if G[r] @ w <= h[r] else G[r] @ w + K.FIX_TOL
        gave |= K.GAVE_WRIST if G[r] @ w - h[r] > K.GAVE_TOL else 0
    mu = resolver.config.qp.change_weight if last is not None else 0.0
    kept = QPProblem(problem.P, problem.q, problem.A, problem.b, G, hk, lb, ub, problem.names)
    scaled = scale_task(kept, rho, mu, last)
    res = _DAQP.solve(scaled)
    qdot = res.x[:lb.size] if res.found else None
    return G, hk, lb, ub, qdot, gave, (None if res.found else deviation_levels(scaled, mu))


def deviation_levels(scaled, mu):
    """Levels 4 and 5 where no q̇ keeps the handle on its segment, on the scaled task
    posed whole (qp.problem.scale_task: x = (q̇, s), A x = δ the deviation): level 4
    min ½|δ|² with the kernel's ε-tail (ε(½|q̇ − q̂|²_W + ½Σ(1 − s)²|ω|²), μ the
    least-change weight that scale_task put in P = (1 + μ)W),
    then level 5, the scaled task's own cost, with each component of δ kept within
    kernels.DEVIATION_TOL of level 4's. Returns (q̇, δ at level 4, δ at level 5)."""
    A, P, q = scaled.A, scaled.P, scaled.q
    n = P.shape[0]
    keep = np.isfinite(scaled.h)
    G, h = scaled.G[keep], scaled.h[keep]
    nv = n - (2 if A.shape[0] == 6 else 1)
    tail = np.diag(P) / (1.0 + mu)
    norms = np.linalg.norm(A[:, nv:], axis=0) ** 2
    tail[nv:] = np.where(norms > 1e-24, norms, 1.0)
    ref = -q / np.diag(P)  # q̂, and 1 for each s
    P4 = A.T @ A + K.EPS_TAIL * np.diag(tail)
    d = np.sqrt(np.diag(P4))  # in z = d x (P4 spans six decades)
    res = _DAQP.solve(QPProblem((P4 / d).T / d, -K.EPS_TAIL * tail * ref / d, None, None, G / d, h,
                                scaled.lb * d, scaled.ub * d, ()))
    assert res.found, res.status
    x4 = res.x / d
    delta = A @ x4
    tol = K.DEVIATION_TOL
    rows = np.vstack((G, A, -A))
    bounds = np.concatenate((h, delta + tol, tol - delta))
    res = _DAQP.solve(QPProblem(P, q, None, None, rows, bounds, scaled.lb, scaled.ub, ()))
    assert res.found, res.status
    return res.x[:nv], delta, A @ res.x
