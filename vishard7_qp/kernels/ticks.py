"""The whole tick: the dispatch between gradient projection, the structural solve, the
reduced QP and the scaled task; the resolver's workspace layout; input checks; the one
compiled call per tick (:func:`run_tick`) and :func:`warm_up`.

Python side: :mod:`vishard7_qp.resolvers`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import config

from .common import (
    _inline,
    strict_twin,
    ACCEPT_TOL,
    N_PP,
    PP_SHOULDER_VX,
    PP_SHOULDER_VY,
    PP_SHOULDER_X,
    PP_SHOULDER_Y,
    check_cache,
    copy_into,
    inputs_ok,
    CODE_BAD_INPUT,
    CODE_DAMPED,
    CODE_DAMPED_SOFT,
    CODE_GP,
    CODE_NEED_GENERAL,
    CODE_NEED_SOFT,
    CODE_RELAXED,
    CODE_SINGULAR,
    CODE_SOLVED,
    FEAT_COLS,
    I_ACTIVE,
    I_ALPHA_ANG,
    I_ALPHA_LIN,
    I_BND,
    I_CHANGE,
    I_CODE,
    I_CSA,
    I_DROPPED,
    I_EQ,
    I_HARD,
    I_HAS_LAST,
    I_INEQ,
    I_LAM,
    I_MANIP,
    I_RATEBOX,
    I_RHO,
    I_MOTION,
    I_STILL,
    NV_ROWS,
    N_INFO,
    N_PRM,
    PAIR_ARM,
    PAIR_ARM_POINT,
    PAIR_COLUMN,
    PAIR_POINT,
    PAIR_PRIMITIVE,
    P_DEFER,
    P_DGAIN,
    P_DMAX,
    P_DMIN,
    P_DSAFE,
    P_DT,
    P_ESCAPE,
    P_EXACT,
    P_K_CA,
    P_K_SA,
    P_LAMMAX,
    P_LGAIN,
    P_MAXCHANGE,
    P_NULLSPACE,
    P_QP,
    P_RADIUS,
    P_RATE_ANG,
    P_RATE_LIN,
    P_RECOVER,
    P_RETURN,
    P_SAME_MOTION,
    P_SDAMP,
    P_SHORTFALL,
    P_SINF,
    P_SING_JOINT,
    P_SOFT,
    P_SSAFE,
    P_SXI,
    P_THRESH,
    V_AVAIL,
    V_GP,
    V_HIGH,
    V_LASTQ,
    V_LASTQD,
    V_LB,
    V_LOW,
    V_N,
    V_QDOT,
    V_QDOT0,
    V_QP0,
    V_SING,
    V_UB,
    V_VMAX,
    V_W,
    V_WINV,
    V_WORK,
    _kernel,
)
from .shapes import (H_TASK_CHAIN, L_Q, O_END, O_POS, O_VEL, O_VEND, PACK_COLS, chain_placements,
                     placed_frame_jacobian, placed_primitive_features, primitive_work_size)
from .limbs import E_SHOULDER, E_VSHOULDER, estimated_arms, hand_velocity, place_estimates
from .pairs import pair_features
from .criteria import preferred_velocity
from .constraints import _rate_box, damper_rows, limit_bounds, return_velocity, singularity_row
from .projection import null_vector, project, scratch_size, residuals, structural_solve, task_point, task_residual
from .reduced import reduced_problem, reduced_solve
from .relaxation import _soft, prioritized
from .table import ArrayTable, f64_matrix, f64_vector, i64_vector

#: Largest |entry| of q or of a twist (as :data:`vishard7_qp.robot.MAX_INPUT`).
MAX_INPUT = 1e6


@_kernel
def tick(qp, q, twist, jac, FE, feat, offsets, prm, V, GH, c_ca, info, Lf, scratch):
    """One tick after the kinematics and the features: q̇₀, the task projection and,
    for the QP (``qp`` True), its rows, bounds and the structural solve.

    Writes V (rows V_QDOT0 .. V_N), GH, c_ca, Lf and info; info[I_CODE] says what is
    left to the caller: CODE_GP (gradient projection done), CODE_SOLVED (the QP's
    optimum in V[V_QDOT]), CODE_RELAXED and CODE_DAMPED_SOFT (the scaled or soft task
    solved in the tick, q̇ in V[V_QDOT]; info[I_DROPPED] the bits of the priority
    levels that gave way),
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
    copy_into(qp0, V[V_QDOT0])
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
    copy_into(V[V_QDOT], V[V_GP])
    if not qp:
        info[I_CODE] = CODE_SINGULAR if math.isnan(lam) else CODE_GP
        info[I_EQ] = task_residual(jac, twist, V[V_QDOT])
        return
    _qp_tick(q, twist, jac, FE, feat, offsets, prm, V, GH, info, Lf, lam, scratch)


@_inline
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


@_inline
def remember(q, V, info):
    """The step's q and q̇ kept for the next (the per-tick bound, the change of q̇):
    info[I_CHANGE] = max |q̇ − previous q̇| (NaN after a reset)."""
    info[I_CHANGE] = max_abs_diff(V[V_QDOT], V[V_LASTQD]) if info[I_HAS_LAST] != 0.0 else math.nan
    copy_into(V[V_LASTQ], q)
    copy_into(V[V_LASTQD], V[V_QDOT])
    info[I_HAS_LAST] = 1.0


@_kernel
def _qp_tick(q, twist, jac, FE, feat, offsets, prm, V, GH, info, Lf, lam, scratch):
    """The QP part of :func:`tick`: damper rows, per-tick bound, structural solve (the
    limit bounds and the wrist margin's row are already in V and GH)."""
    nv = V.shape[1]
    damper_rows(FE, feat, prm[P_DGAIN], prm[P_DSAFE], prm[P_RECOVER], GH, 0)
    lb, ub = V[V_LB], V[V_UB]
    # the per-tick bound: only within one motion (q moved at most two ticks of speed limit)
    info[I_RATEBOX] = info[I_MOTION] = 0.0
    c = prm[P_MAXCHANGE]
    if info[I_HAS_LAST] != 0.0:
        same = True
        for k in range(nv):
            if abs(q[k] - V[V_LASTQ, k]) > prm[P_SAME_MOTION]:
                same = False
        info[I_MOTION] = 1.0 if same else 0.0
        if same and c > 0.0:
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
            _reduced_tick(q, twist, jac, offsets, prm, V, GH, info, Lf, lam)
            return
        if lam != 0.0:  # DLS: the soft problem with ρ = 1/λ², whose free optimum is V_GP
            eq, ineq, bnd = residuals(jac, twist, GH, lb, ub, V[V_QDOT])
            info[I_EQ], info[I_INEQ], info[I_BND] = eq, ineq, bnd
            if prm[P_DEFER] != 0.0:  # nothing settled (nor remembered): the caller runs it again
                info[I_CODE] = CODE_NEED_SOFT
            elif ineq <= 0.0 and bnd <= 0.0:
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
    prioritized(q, twist, jac, offsets, prm, V, GH, info, Lf, rho,
                CODE_DAMPED_SOFT if lam != 0.0 else CODE_RELAXED)


@_kernel
def _reduced_tick(q, twist, jac, offsets, prm, V, GH, info, Lf, lam):
    """The QP part of a tick whose null space has k > 1 dimensions (a position task, an
    arm of more joints): the hard QP reduced to t ∈ R^k (:func:`reduced_solve`) unless
    damped; else the priority order with the scaled task in reduced form
    (:func:`.relaxation.prioritized`)."""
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
    prioritized(q, twist, jac, offsets, prm, V, GH, info, Lf, rho,
                CODE_DAMPED_SOFT if lam != 0.0 else CODE_RELAXED)


#: The slots of :func:`put_shoulder`'s table (:func:`shoulder_table`).
ST_PARAMS, ST_ROWS, ST_EST_ROWS, ST_KEEP_POS, ST_KEEP_VEL = range(5)


def shoulder_table(params, rows, est_rows, keep_pos, keep_vel) -> ArrayTable:
    """The arrays :func:`put_shoulder` writes, as one table (slots ``ST_*``): the pair
    parameters, the planar arm pairs' rows of them and each estimated arm's first row
    (int64 each), and the kept shoulder state (position, velocity: 2 or 3 entries)."""
    return ArrayTable((params, rows, est_rows, keep_pos, keep_vel))


@_kernel
def put_shoulder(pos, vel, table, limit):
    """The operator's shoulder (position [m], velocity [m/s], 2 or 3 entries) into the
    arrays of ``table`` (:func:`shoulder_table`): the planar pairs' parameters (columns
    PP_SHOULDER_X/Y and PP_SHOULDER_VX/VY of ``params[rows[i]]``, z unused), each
    estimated arm's block (its first row ``params[est_rows[i]]``, columns
    :data:`.limbs.E_SHOULDER` and E_VSHOULDER: 3 entries) and the kept state; False
    (nothing written) unless pos and vel have one length, 2 or 3 (3 where an arm is
    estimated), that of the kept state, and every entry is finite and within ±limit."""
    params, rows, est_rows = f64_matrix(table, ST_PARAMS), i64_vector(table, ST_ROWS), i64_vector(table, ST_EST_ROWS)
    keep_pos, keep_vel = f64_vector(table, ST_KEEP_POS), f64_vector(table, ST_KEEP_VEL)
    n = pos.shape[0]
    if vel.shape[0] != n or keep_pos.shape[0] != n or keep_vel.shape[0] != n or n < 2 or n > 3 \
            or (est_rows.shape[0] > 0 and n != 3) or not inputs_ok(pos, vel, limit):
        return False
    for i in range(rows.shape[0]):
        params[rows[i], PP_SHOULDER_X] = pos[0]
        params[rows[i], PP_SHOULDER_Y] = pos[1]
        params[rows[i], PP_SHOULDER_VX] = vel[0]
        params[rows[i], PP_SHOULDER_VY] = vel[1]
    for i in range(est_rows.shape[0]):
        for k in range(3):
            params[est_rows[i], E_SHOULDER + k] = pos[k]
            params[est_rows[i], E_VSHOULDER + k] = vel[k]
    copy_into(keep_pos, pos)
    copy_into(keep_vel, vel)
    return True


#: :func:`put_shoulder` by a dispatcher that compiles nothing after :func:`warm_up`: a
#: shoulder of another type (a list, read-only, strided, ints, 2-D) raises TypeError at
#: once, and ``Resolver.step`` checks and converts it in Python.
put_shoulder_strict = strict_twin(put_shoulder, 1)


#: The slots of :func:`put_point`'s table (:func:`point_table`).
PT_PACKED, PT_ROWS, PT_KEEP_POS, PT_KEEP_VEL = range(4)


def point_table(packed, rows, keep_pos, keep_vel) -> ArrayTable:
    """The arrays :func:`put_point` writes, as one table (slots ``PT_*``): the primitive
    pairs' packed block, the rows of it that hold the obstacle (int64) and its kept state
    (position, velocity: 3 entries each)."""
    return ArrayTable((packed, rows, keep_pos, keep_vel))


@_kernel
def put_point(pos, vel, table, limit):
    """A world sphere's centre [m] and velocity [m/s] (3 entries each) into the arrays of
    ``table`` (:func:`point_table`): both ends of its obstacle rows (a point: O_POS = O_END,
    O_VEL = O_VEND) and the kept state, once however many pairs watch it; False (nothing
    written) unless both have 3 entries, every one finite and within ±limit."""
    packed, rows = f64_matrix(table, PT_PACKED), i64_vector(table, PT_ROWS)
    keep_pos, keep_vel = f64_vector(table, PT_KEEP_POS), f64_vector(table, PT_KEEP_VEL)
    if pos.shape[0] != 3 or vel.shape[0] != 3 or not inputs_ok(pos, vel, limit):
        return False
    for i in range(rows.shape[0]):
        for k in range(3):
            packed[rows[i], O_POS + k] = packed[rows[i], O_END + k] = pos[k]
            packed[rows[i], O_VEL + k] = packed[rows[i], O_VEND + k] = vel[k]
    copy_into(keep_pos, pos)
    copy_into(keep_vel, vel)
    return True


#: :func:`put_point` by a dispatcher that compiles nothing after :func:`warm_up` (as
#: :data:`put_shoulder_strict`).
put_point_strict = strict_twin(put_point, 1)


@_inline
def max_abs_diff(a, b):
    """max |a − b| (the per-tick change of q̇)."""
    m = 0.0
    for k in range(a.shape[0]):
        m = max(m, abs(a[k] - b[k]))
    return m


# layout of a resolver's workspace (``lay``, int64)
(L_K, L_NPAIRS, L_NV, L_M, L_FE, L_FEAT, L_AUX, L_LINK4, L_V, L_CCA, L_INFO, L_GH, L_LF, L_SCRATCH, L_PRM,
 L_Q_IN, L_TWIST_IN, L_END, L_OFFSETS) = range(19)
#: Floats of work space of :func:`project` and :func:`null_vector` (6-D task, ≤ 9 joints;
#: :func:`.projection.scratch_size` for nv joints).
N_SCRATCH = scratch_size(9)


def link_state_size(nv: int) -> int:
    """Floats of the record's link state: VISHARD7's link 4 (10), then the posture q of
    the primitive pairs (:mod:`~vishard7_qp.distances.primitives`, at ``shapes.L_Q``)."""
    return L_Q + nv


def layout(counts: list[int], nv: int, m: int, task: int = 6) -> np.ndarray:
    """The workspace layout for pairs of ``counts`` features, ``nv`` joints, ``m``
    damper rows and a ``task``-row twist: offsets of each array in one float64 buffer;
    the record a step result copies is ``ws[:lay[L_GH]]`` (features, V, C_CA, info).
    The tick's q and twist are the last two arrays (:func:`run_tick` copies the
    caller's there)."""
    k, npairs = sum(counts), len(counts)
    sizes = [k * (1 + 2 * nv), FEAT_COLS * k, 4 * npairs, link_state_size(nv), NV_ROWS * nv, npairs, N_INFO, m * (nv + 1), 36,
             max(N_SCRATCH, scratch_size(nv)), N_PRM, nv, task]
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
    q: np.ndarray  #: (nv,): the tick's posture [rad or m]
    twist: np.ndarray  #: (task,): the tick's commanded twist [m/s, rad/s]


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
    prm = ws[lay[L_PRM]:lay[L_Q_IN]]
    offsets = lay[L_OFFSETS:L_OFFSETS + npairs + 1]
    return Views(FE, feat, aux, L, V, c_ca, info, GH, Lf, scratch, prm, offsets, ws[lay[L_Q_IN]:lay[L_TWIST_IN]],
                 ws[lay[L_TWIST_IN]:lay[L_END]])


@_kernel
def _packed_block(kinds, params):
    """The primitive pairs' packed block of ``params`` (:func:`features`); empty: none."""
    if kinds.shape[0] == 0:
        return params[:0]
    if kinds[0] == PAIR_PRIMITIVE:
        return params
    return params[kinds.shape[0]:]


@_kernel
def features(q, kinds, params, offsets, FE, feat, aux, L):
    """The compiled pairs' features: VISHARD7's (:func:`pair_features`), or the
    primitive shapes of any serial arm (kinds all PAIR_PRIMITIVE, params packed by
    :class:`~vishard7_qp.distances.primitives.PrimitiveSet`: :func:`.shapes.primitive_features`),
    or both: VISHARD7's pairs first, then primitive ones (kind PAIR_PRIMITIVE, skipped by
    :func:`pair_features`), params their rows (PACK_COLS wide) and then the packed block."""
    packed = _packed_block(kinds, params)
    nj = int(packed[0, 0]) if packed.shape[0] > 0 else 0
    R, p = np.empty((nj, 3, 3)), np.empty((nj, 3))
    if nj > 0:
        chain_placements(q, packed[1:1 + nj], R, p)
    placed_features(q, kinds, params, offsets, FE, feat, aux, L, R, p, np.empty(primitive_work_size(q.shape[0])))


@_kernel
def placed_features(q, kinds, params, offsets, FE, feat, aux, L, R, p, tmp):
    """:func:`features` with the primitive pairs' chain placements at q given in R
    (nj, 3, 3) and p (nj, 3) (:func:`.shapes.chain_placements`; not read where there
    are no primitive pairs); ``tmp``: their work space
    (:func:`.shapes.primitive_work_size` floats)."""
    if kinds[0] != PAIR_PRIMITIVE:
        pair_features(q, kinds, params[:kinds.shape[0]], offsets, FE, feat, aux, L)
    packed = _packed_block(kinds, params)
    if packed.shape[0] > 0:
        placed_primitive_features(q, packed, R, p, FE, feat, aux, L, tmp)


#: The slots of :func:`run_tick`'s table (:func:`tick_table`).
T_JAC, T_MODEL, T_KINDS, T_PARAMS, T_WS, T_LAY, T_PLACE = range(7)


def place_size(nj: int, nv: int) -> int:
    """Floats of :func:`run_tick`'s own work space for a chain of nj joint rows and nv
    velocities: the placements R (nj, 3, 3) and p (nj, 3), the handle's position and
    velocity (6), the primitive pairs' work (:func:`.shapes.primitive_work_size`)."""
    return 12 * nj + 6 + primitive_work_size(nv)


@_kernel
def _place_views(place, nj, nv):
    """R (nj, 3, 3), p (nj, 3), hands (6,), tmp: views of ``place`` (:func:`place_size`)."""
    a, b = 9 * nj, 12 * nj
    return (place[:a].reshape((nj, 3, 3)), place[a:b].reshape((nj, 3)), place[b:b + 6],
            place[b + 6:b + 6 + primitive_work_size(nv)])


def tick_table(jac6, model, kinds, params, ws, lay) -> ArrayTable:
    """The table of a resolver's arrays that :func:`run_tick` reads (slots ``T_*``):
    the Jacobian (6, nv), the chain ``model`` (rows, PACK_COLS; empty: the Jacobian is
    given), the pair kinds (int64), the pair parameters, the workspace and its layout
    (int64), and the tick's own work space (made here, :func:`place_size`: so that a
    tick allocates nothing for the chain's placements)."""
    nj = max(model.shape[0] - 1, 0)
    place = np.zeros(place_size(nj, jac6.shape[1]))
    _place_views(place, nj, jac6.shape[1])[2][:3] = np.nan  # the handle's position: none placed yet
    return ArrayTable((jac6, model, kinds, params, ws, lay, place))


def tick_hands(table: ArrayTable) -> np.ndarray:
    """The view (6,) of :func:`tick_table`'s work space where each tick puts the handle's
    position at its q [m] (NaN until a tick with a chain model places it) and, with
    estimated arms, its velocity over the last tick [m/s]."""
    jac6, model, place = table.arrays[T_JAC], table.arrays[T_MODEL], table.arrays[T_PLACE]
    return _place_views(place, max(model.shape[0] - 1, 0), jac6.shape[1])[2]


@_kernel
def run_tick(q_given, twist_given, table, record):
    """One whole tick in one call, on the resolver's arrays listed in ``table``
    (:func:`tick_table`: one argument where nine cost ~1 µs to pass): ``jac6``,
    ``model``, ``kinds``, ``params``, the workspace ``ws``, its layout ``lay`` and the
    tick's own work space (the chain's placements: nothing is allocated on a tick the
    hard problem settles); the QP's tick or gradient projection's, as the workspace's
    ``prm[P_QP]`` says.
    ``q_given`` and ``twist_given`` checked (their lengths
    the layout's, every entry finite and within ±MAX_INPUT) and copied into the
    workspace's q and twist (the caller's arrays are not kept nor written; they may be
    those very arrays), the task Jacobian (into ``jac6`` (6, nv), from ``model``,
    :func:`.shapes.task_jacobian`; an empty ``model``: the caller's, already in
    ``jac6``; with ``model``, every estimated arm of the packed block placed first,
    :func:`.limbs.place_estimates`), the compiled pairs' features (when ``kinds`` is not empty; else FE was
    filled by the caller; the primitive pairs from the Jacobian's chain placements where
    the packed block's header has H_TASK_CHAIN), :func:`tick` on the twist's rows of the Jacobian, and the q and
    q̇ kept for the next tick when it is settled here.

    ``record``: where to copy the workspace's record (``ws[:lay[L_GH]]``, what a step
    result keeps), or an empty array for none. Returns (code, equality residual, largest
    row or bound violation, active row, change of q̇): what a settled tick's result needs,
    so that the caller reads no array on the hot path; for a tick settled relaxed or
    damped (CODE_RELAXED, CODE_DAMPED_SOFT, CODE_DAMPED) the active row's place holds the
    bits of the priority order's levels that gave way (info[I_DROPPED]) instead. A refused q or twist returns
    CODE_BAD_INPUT and writes nothing but info[I_CODE]."""
    jac6, model, kinds = f64_matrix(table, T_JAC), f64_matrix(table, T_MODEL), i64_vector(table, T_KINDS)
    params, ws, lay = f64_matrix(table, T_PARAMS), f64_vector(table, T_WS), i64_vector(table, T_LAY)
    FE, feat, aux, L, V, c_ca, info, GH, Lf, scratch, prm, offsets, q, twist = views(ws, lay)
    qp = prm[P_QP] != 0.0  # the QP's tick, or gradient projection's
    if q_given.shape[0] != q.shape[0] or twist_given.shape[0] != twist.shape[0] \
            or not inputs_ok(q_given, twist_given, MAX_INPUT):
        info[I_CODE] = CODE_BAD_INPUT  # the caller raises, naming the entries
        return float(CODE_BAD_INPUT), 0.0, 0.0, 0.0, 0.0
    copy_into(q, q_given)
    copy_into(twist, twist_given)
    packed = _packed_block(kinds, params)
    nj = max(model.shape[0] - 1, 0)
    # the chain's placements (for the features too), the handle's position [m] and its
    # velocity over the last tick [m/s], the primitive pairs' work: the table's own space
    R, p, hands, tmp = _place_views(f64_vector(table, T_PLACE), nj, q.shape[0])
    if model.shape[0] > 0:
        estimated = estimated_arms(packed) > 0
        if estimated:  # (from the last tick's Jacobian, before it is overwritten)
            hand_velocity(jac6, V[V_LASTQD], info[I_HAS_LAST], hands[3:])
        placed_frame_jacobian(q, model, R, p, jac6, hands[:3])
        if estimated:  # placed from the handle at q and its last velocity
            place_estimates(hands, twist, packed)
    if kinds.shape[0] > 0:
        if packed.shape[0] == 0 or (model.shape[0] > 0 and packed[0, H_TASK_CHAIN] != 0.0):
            placed_features(q, kinds, params, offsets, FE, feat, aux, L, R, p, tmp)  # (the Jacobian's placements)
        else:  # the primitive pairs' chain is not the Jacobian's (or there is no Jacobian model)
            features(q, kinds, params, offsets, FE, feat, aux, L)
    tick(qp, q, twist, jac6[:twist.shape[0]], FE, feat, offsets, prm, V, GH, c_ca, info, Lf, scratch)
    code = info[I_CODE]
    if code == CODE_GP or code == CODE_SOLVED or code == CODE_DAMPED or code == CODE_RELAXED \
            or code == CODE_DAMPED_SOFT:
        remember(q, V, info)
    for k in range(record.shape[0]):
        record[k] = ws[k]
    settled = code == CODE_RELAXED or code == CODE_DAMPED_SOFT or code == CODE_DAMPED
    return code, info[I_EQ], max(info[I_INEQ], info[I_BND]), info[I_DROPPED] if settled else info[I_ACTIVE], \
        info[I_CHANGE]


#: :func:`run_tick` by a dispatcher that compiles nothing after :func:`warm_up`: a call
#: whose arrays are not of the types it was compiled for (read-only, strided, another
#: dtype, a list) raises TypeError at once instead of compiling a version of the tick in
#: the middle of a control loop; the resolvers then check and copy them
#: (:meth:`~vishard7_qp.resolvers.base.Resolver.step`).
run_tick_strict = strict_twin(run_tick, 1)


def warm_up() -> float:
    """Compile (or load from numba's cache) every kernel once; returns the time [s]."""
    import time

    t0 = time.perf_counter()
    if config.DISABLE_JIT:  # (NUMBA_DISABLE_JIT=1: pure Python, nothing to compile)
        return 0.0
    check_cache()
    nv = 7
    kinds = np.array([PAIR_COLUMN, PAIR_ARM, PAIR_POINT, PAIR_ARM_POINT], dtype=np.int64)
    offsets = np.array([0, 10, 18, 19, 20], dtype=np.int64)
    params = np.zeros((4, N_PP))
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
    table = shoulder_table(params, one, one[:0], np.zeros(2), np.zeros(2)).table
    put_shoulder(np.zeros(2), np.zeros(2), table, 1e6)
    put_shoulder_strict(np.zeros(2), np.zeros(2), table, 1e6)
    put_shoulder_strict.disable_compile()
    table = point_table(np.zeros((2, PACK_COLS)), one, np.zeros(3), np.zeros(3)).table
    put_point(np.zeros(3), np.zeros(3), table, 1e6)
    put_point_strict(np.zeros(3), np.zeros(3), table, 1e6)
    put_point_strict.disable_compile()
    remember(q, V, info)
    for qp in (1.0, 0.0):
        lay = layout([10, 8], nv, 19)
        ws = np.zeros(int(lay[L_END]))
        ws[lay[L_V] + V_W * nv:lay[L_V] + (V_WINV + 1) * nv] = 1.0
        ws[lay[L_PRM] + P_QP] = qp
        none = np.zeros((0, PACK_COLS))
        for fn in (run_tick, run_tick_strict):
            for table, record in ((tick_table(jac, none, kinds[:2], params[:2], ws, lay), np.empty(int(lay[L_GH]))),
                                  (tick_table(jac, none, kinds[:0], params[:0], ws, lay), np.empty(0))):
                fn(q, np.zeros(6), table.table, record)
    run_tick_strict.disable_compile()
    # what the Python side calls directly: features (FeatureSet.evaluate), the reduced
    # problem for the general backends, a primitive pair's Jacobian (its proximity)
    features(q, kinds, params, offsets, FE, feat, aux, L)
    N = np.zeros((nv, 1))
    Lf[:6, :6] = np.eye(6)
    Gt = np.zeros((GH.shape[0] + 2 * nv, 1))
    ht = np.zeros(GH.shape[0] + 2 * nv)
    reduced_problem(jac, V, Lf, GH, N, Gt, ht)
    from .shapes import point_jacobian

    chain = np.zeros((2, PACK_COLS))
    R, p = np.zeros((2, 3, 3)), np.zeros((2, 3))
    chain_placements(q, chain, R, p)
    point_jacobian(chain, R, p, 1, np.zeros(3), np.zeros((3, nv)))
    # the operator's limbs (kernels.limbs) and the task frame's position
    from .limbs import LIMB_COLS, WORK_ROWS, elbow_coupling, estimate_arm, limbs_ok, place_limbs, put_limbs
    from .shapes import frame_position

    pts, vels = np.zeros((3, 3)), np.zeros((3, 3))
    pts[0, 2] = 1.0
    spec = np.zeros((1, LIMB_COLS))
    spec[0, 0], spec[0, 1], spec[0, 11] = 0.05, 1.0, 1.0
    obstacles = np.zeros((1, PACK_COLS))
    rows = np.zeros(1, dtype=np.int64)
    work, hand, hand6 = np.zeros((WORK_ROWS, 3)), np.zeros(3), np.zeros(6)
    elbow_coupling(pts[0], pts[1], pts[2], np.zeros((3, 3)))
    limbs_ok(pts, vels, 1e6)
    place_limbs(pts, vels, spec, obstacles, rows, work, hand6)
    from .limbs import last_hand, limbs_table, put_limbs_strict

    table = limbs_table(spec, obstacles, rows, work, np.zeros((3, 3)), np.zeros((3, 3)), jac, V[V_LASTQD], info, hand6,
                        np.zeros(6))
    for fn in (put_limbs, put_limbs_strict):
        fn(pts, vels, table.table, 1e6, 0)
    put_limbs_strict.disable_compile()
    hand_velocity(jac, q, 0.0, hand)
    last_hand(jac, q, 0.0, hand6, np.zeros(6))
    estimate_arm(pts[0], hand, np.zeros(3), hand, 0.3, 0.27, 0.08, 0.0, np.array((0.0, 0.0, -1.0)), np.full(3, np.nan), pts,
                 vels)
    frame_position(q, np.zeros((3, PACK_COLS)), hand)
    return time.perf_counter() - t0
