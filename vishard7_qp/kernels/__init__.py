"""The compiled numerics of one tick (numba, cached on disk, warmed at construction).

This module is the *one* implementation of the per-tick mathematics; the Python
classes (:mod:`~vishard7_qp.vishard7.clearance`, :mod:`~vishard7_qp.resolvers.criteria`,
:mod:`~vishard7_qp.qp.constraints`, the resolvers) call these functions, so what a
test checks through a class is what the control loop runs.

One module per concern, each the one implementation of its maths (the Python side it
serves in brackets):

* :mod:`.common`: the decorator, the index families of the arrays below, shared tolerances.
* :mod:`.pairs`: VISHARD7's link 4 in closed form and the features of its distance pairs
  (paper eqs. 3-8, 17; :mod:`~vishard7_qp.vishard7.clearance`, :mod:`~vishard7_qp.distances.features`).
* :mod:`.shapes`: forward kinematics of a serial chain and the features of primitive
  shapes against spheres, for any arm (:mod:`~vishard7_qp.distances.primitives`).
* :mod:`.criteria`: the preferred velocity q̇₀ (paper eqs. 16-22) and the manipulability
  gradient (:mod:`~vishard7_qp.resolvers.criteria`).
* :mod:`.constraints`: the QP's rows and bounds: velocity dampers, the wrist-margin damper,
  joint-limit bounds (:mod:`~vishard7_qp.qp.constraints`).
* :mod:`.projection`: the task projection q̇ = q̇₀ + W⁻¹Jᵀ(JW⁻¹Jᵀ + λ²I)⁻¹(ω − Jq̇₀) (paper
  eqs. 1, 19), its damping, and the structural solve: for a 6-D task on 7 joints the
  feasible set is the line q̇ = q̇_gp + t·n and the optimum of ½|q̇ − q̇₀|²_W on it is
  q̇_gp + clamp(0, t_lo, t_hi)·n, exactly.
* :mod:`.reduced`: the QP in the task's null space, q̇ = q̇_gp + N t, t ∈ R^k (any k).
* :mod:`.active_set`: the compiled dual active-set solver and the soft-task solve.
* :mod:`.relaxation`: where the hard task is infeasible or damped, one strict priority
  order (:data:`PRIORITY_ORDER`: safety, smoothness, the wrist margin, the hand, the
  criteria), each level a small QP whose optimum binds the levels below; the hand's level
  is the scaled task J q̇ = (s_v v, s_w w), s ∈ [0, 1] (:func:`scaled_task_solve`): the
  handle moves less, never elsewhere (docs/formulation.md §6).
* :mod:`.ticks`: the whole tick and its workspace (:func:`run_tick`, :func:`warm_up`).

This package re-exports their names, so ``kernels.NAME`` works for any of them.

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

from .common import (
    check_cache,
    PP_L2, PP_L3, PP_LENGTH, PP_HALF_WIDTH, PP_DISC, PP_BOX_LO_X, PP_BOX_LO_Y, PP_BOX_HI_X, PP_BOX_HI_Y,
    PP_BOUND, PP_CENTER_X, PP_CENTER_Y, PP_POINT_X, PP_POINT_Y, PP_SHOULDER_X, PP_SHOULDER_Y,
    PP_SHOULDER_VX, PP_SHOULDER_VY, PP_RADIUS, PP_ARM_START, PP_ARM_END, PP_REACH, N_PP,
    FEAT_COLS,
    F_K,
    F_DU,
    F_DRIFT,
    PAIR_COLUMN,
    PAIR_ARM,
    PAIR_POINT,
    PAIR_ARM_POINT,
    PAIR_PRIMITIVE,
    V_W,
    V_WINV,
    V_LOW,
    V_HIGH,
    V_VMAX,
    V_LASTQ,
    V_LASTQD,
    V_QDOT,
    V_QDOT0,
    V_QP0,
    V_SING,
    V_COLL,
    V_LB,
    V_UB,
    V_GP,
    V_N,
    V_WORK,
    V_AVAIL,
    NV_ROWS,
    P_SING_JOINT,
    P_K_SA,
    P_ESCAPE,
    P_RADIUS,
    P_K_CA,
    P_DMIN,
    P_DMAX,
    P_THRESH,
    P_LAMMAX,
    P_DGAIN,
    P_DSAFE,
    P_SDAMP,
    P_SINF,
    P_SSAFE,
    P_SXI,
    P_LGAIN,
    P_RETURN,
    P_MAXCHANGE,
    P_MAXJUMP,
    P_SAME_MOTION,
    P_NULLSPACE,
    P_SOFT,
    P_SHORTFALL,
    P_RATE_LIN,
    P_RATE_ANG,
    P_RECOVER,
    P_EXACT,
    P_DT,
    P_CHANGE,
    P_DEFER,
    P_QP,
    P_MANIP,
    N_PRM,
    I_CSA,
    I_LAM,
    I_MANIP,
    I_CODE,
    I_EQ,
    I_INEQ,
    I_BND,
    I_RATEBOX,
    I_ACTIVE,
    I_HAS_LAST,
    I_CHANGE,
    I_DROPPED,
    I_ALPHA_LIN,
    I_ALPHA_ANG,
    I_STILL,
    I_HARD,
    I_RHO,
    I_MOTION,
    N_INFO,
    CODE_GP,
    CODE_SOLVED,
    CODE_DAMPED,
    CODE_NEED_SOFT,
    CODE_NEED_GENERAL,
    CODE_SINGULAR,
    CODE_RELAXED,
    CODE_DAMPED_SOFT,
    CODE_BAD_INPUT,
    ACCEPT_TOL,
)
from .shapes import L_Q, PACK_COLS, frame_position, segment_closest, unpack, chain_placements, point_jacobian, shape_closest, primitive_features, task_jacobian
from .pairs import (
    ARM_BLEND,
    _ARM_MIN as ARM_MIN_LENGTH,
    _segment_point as segment_point,
    _arm_direction as arm_direction,
    arm_point_motion,
    link4_state,
    _body_row as _body_row,
    smooth_clip,
    arm_ends,
    pair_features,
)
from .criteria import collision_weight, preferred_velocity, manipulability_gradient
from .constraints import damper_rows, singularity_row, limit_bounds, return_velocity
from .projection import (
    LAMBDA_MIN,
    RHO_MIN,
    damping,
    project,
    null_vector,
    task_residual,
    residuals,
    nullspace_solve,
    structural_solve,
    task_point,
)
from .active_set import FEAS_MARGIN, das_work_size, dual_active_set, soft_solve
from .reduced import (
    null_basis,
    reduced_rows,
    reduced_problem,
    reduced_box,
    reduced_solve,
)
from .relaxation import (
    PRIORITY_ORDER,
    GAVE_SAFETY,
    GAVE_SMOOTH,
    GAVE_WRIST,
    GAVE_HAND,
    GAVE_TOL,
    FIX_TOL,
    SHORTFALL_ABS,
    SHORTFALL_REL,
    EPS,
    EPS_TAIL,
    DEVIATION_TOL,
    prioritized,
    scaled_task_solve,
)
from .ticks import (
    MAX_INPUT,
    tick,
    availability,
    remember,
    inputs_ok,
    put_point,
    put_point_strict,
    put_shoulder,
    put_shoulder_strict,
    point_table,
    shoulder_table,
    max_abs_diff,
    L_K,
    L_NPAIRS,
    L_NV,
    L_M,
    L_FE,
    L_FEAT,
    L_AUX,
    L_LINK4,
    L_V,
    L_CCA,
    L_INFO,
    L_GH,
    L_LF,
    L_SCRATCH,
    L_PRM,
    L_Q_IN,
    L_TWIST_IN,
    L_END,
    L_OFFSETS,
    N_SCRATCH,
    link_state_size,
    layout,
    Views,
    views,
    features,
    run_tick,
    run_tick_strict,
    tick_hands,
    tick_table,
    T_JAC,
    T_MODEL,
    T_KINDS,
    T_PARAMS,
    T_WS,
    T_LAY,
    warm_up,
)

__all__ = [
    "L_Q", "PACK_COLS", "frame_position", "segment_closest",
    "PP_L2", "PP_L3", "PP_LENGTH", "PP_HALF_WIDTH", "PP_DISC", "PP_BOX_LO_X", "PP_BOX_LO_Y", "PP_BOX_HI_X",
    "PP_BOX_HI_Y", "PP_BOUND", "PP_CENTER_X", "PP_CENTER_Y", "PP_POINT_X", "PP_POINT_Y", "PP_SHOULDER_X",
    "PP_SHOULDER_Y", "PP_SHOULDER_VX", "PP_SHOULDER_VY", "PP_RADIUS", "PP_ARM_START", "PP_ARM_END", "PP_REACH",
    "N_PP",
    "ARM_MIN_LENGTH", "segment_point", "arm_direction", "arm_point_motion",
   "ACCEPT_TOL", "ARM_BLEND", "CODE_BAD_INPUT", "CODE_DAMPED", "CODE_DAMPED_SOFT", "CODE_GP",
    "CODE_NEED_GENERAL", "CODE_NEED_SOFT", "CODE_RELAXED", "CODE_SINGULAR", "CODE_SOLVED", "DEVIATION_TOL", "EPS", "EPS_TAIL",
    "FEAS_MARGIN", "FEAT_COLS", "FIX_TOL", "GAVE_TOL", "SHORTFALL_ABS", "SHORTFALL_REL", "F_DRIFT", "F_DU", "F_K", "GAVE_HAND", "GAVE_SAFETY", "GAVE_SMOOTH", "GAVE_WRIST", "I_ACTIVE", "I_ALPHA_ANG",
    "I_ALPHA_LIN", "I_BND", "I_CHANGE", "I_CODE", "I_CSA", "I_DROPPED", "I_EQ", "I_HARD", "I_HAS_LAST",
    "I_INEQ", "I_LAM", "I_MANIP", "I_MOTION", "I_RATEBOX", "I_RHO", "I_STILL", "LAMBDA_MIN",
    "L_AUX", "L_CCA", "L_END", "L_FE", "L_FEAT", "L_GH", "L_INFO", "L_K", "L_LF", "L_LINK4", "L_M",
    "L_NPAIRS", "L_NV", "L_OFFSETS", "L_PRM", "L_Q_IN", "L_SCRATCH", "L_TWIST_IN", "L_V", "MAX_INPUT", "NV_ROWS", "N_INFO", "N_PRM",
    "N_SCRATCH", "PAIR_ARM", "PAIR_ARM_POINT", "PAIR_COLUMN", "PAIR_POINT", "PAIR_PRIMITIVE", "P_CHANGE", "P_DEFER", "P_QP",
    "P_DGAIN", "P_DMAX", "P_DMIN", "P_DSAFE", "P_DT", "P_ESCAPE", "P_EXACT", "P_K_CA", "P_K_SA", "P_LAMMAX",
    "P_LGAIN", "P_MANIP", "P_MAXCHANGE", "P_MAXJUMP", "P_NULLSPACE", "P_RADIUS", "P_RATE_ANG", "P_RATE_LIN", "P_RECOVER",
    "P_RETURN", "P_SAME_MOTION", "P_SDAMP", "P_SHORTFALL", "P_SINF", "P_SING_JOINT", "P_SOFT", "P_SSAFE",
    "PRIORITY_ORDER", "P_SXI", "P_THRESH", "RHO_MIN", "V_AVAIL", "V_COLL", "V_GP",
    "V_HIGH", "V_LASTQ", "V_LASTQD", "V_LB", "V_LOW", "V_N", "V_QDOT", "V_QDOT0", "V_QP0", "V_SING", "V_UB",
    "V_VMAX", "V_W", "V_WINV", "V_WORK", "Views", "arm_ends", "availability", "chain_placements", "task_jacobian",
    "collision_weight", "damper_rows", "damping", "das_work_size", "dual_active_set", "features",
    "inputs_ok", "layout", "limit_bounds", "link4_state", "link_state_size", "manipulability_gradient",
    "max_abs_diff", "null_basis", "null_vector", "nullspace_solve", "pair_features", "point_jacobian",
    "preferred_velocity", "primitive_features", "prioritized", "project", "put_shoulder", "reduced_box", "reduced_problem",
    "reduced_rows", "reduced_solve", "remember", "residuals", "return_velocity", "run_tick", "run_tick_strict", "tick_hands", "tick_table", "T_JAC", "T_MODEL", "T_KINDS", "T_PARAMS", "T_WS", "T_LAY", "put_shoulder_strict", "shoulder_table", "put_point", "put_point_strict", "point_table",
    "scaled_task_solve", "shape_closest", "singularity_row", "smooth_clip",
    "check_cache", "soft_solve", "structural_solve", "task_point", "task_residual", "tick", "unpack", "views", "warm_up",
]
