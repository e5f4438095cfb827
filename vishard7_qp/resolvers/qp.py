"""The QP resolver: the paper's criteria as a weighted QP solved every tick.

Cost ½ (q̇ − q̇₀)ᵀ W (q̇ − q̇₀) with the same q̇₀ (and C weights) as ``gp``, plus the
pull back into range of a joint outside its limits; the handle twist J q̇ = ω as a hard
equality; velocity dampers on every feature of every distance pair and on the
singularity margin of q6; joint position limits as dampers and speed limits as bounds
(docs/formulation.md §5).

The structural solve (``resolver.solver = "nullspace"``, the default): for a 6-D task
on 7 joints the feasible set of the hard QP is the line q̇ = q̇_gp + t n, with q̇_gp the
task-only optimum (gradient projection with the QP's q̇₀ and W) and n spanning the null
space of J. On it the cost is ½ t² nᵀWn + const (nᵀW(q̇_gp − q̇₀) = 0), so the
optimum is t = clamp(0, t_lo, t_hi), t_lo and t_hi from the damper rows and the bounds:
exact, a few hundred flops (:func:`vishard7_qp.kernels.nullspace_solve`), accepted when
the equality, rows and bounds hold to ``ACCEPT_TOL`` (KKT then holds: the one active
constraint's multiplier has the sign of t). t_lo > t_hi means the hard task is
infeasible. Any other solver name calls that backend on every tick's hard QP.

Degradation, never an exception or a NaN inside the loop (docs/formulation.md §6):

1. Exact first: a tick whose hard QP is feasible is solved exactly, also where the
   damping rule marks it (λ > 0; ``qp.exact_when_feasible``).
2. Otherwise one strict priority order, a lexicographic QP in the compiled tick
   (:func:`vishard7_qp.kernels.prioritized`, :data:`vishard7_qp.kernels.PRIORITY_ORDER`):
   safety (every clearance row, with the obstacle's own velocity, and the joint limits),
   smoothness (the per-tick bound on the change of q̇), the wrist margin, the hand (the
   scaled task J q̇ = (s_v v, s_w w), s ∈ [0, 1]: the handle moves along its command,
   less), the criteria; each level met where it can be, else its least-squares shortfall
   kept for every level below. The status names the levels that gave way.
3. The scaled task's shortfall is weighted by ρ = ``qp.shortfall_weight`` (``relaxed``)
   or the discrete-time bound's weight (≤ 1/λ², ``damped``; ``StepResult.task_weight``).
4. A task without a one-dimensional null space keeps the soft task ½ρ|J q̇ − ω|²
   (``qp.relaxed_solver``: the compiled dual active set, or a backend).
5. If every solve fails, the returned q̇ is the damped gradient-projection q̇ scaled down
   until it meets every damper row and bound that standing still meets (``fallback``):
   it never approaches an obstacle or a limit faster than the dampers allow.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from .. import kernels as K
from ..config import Config
from ..distances.pair import DistancePair
from ..qp.backends import Backend, make_backend
from ..qp.constraints import JointLimits, SingularityDamper, VelocityDamper
from ..qp.problem import QPProblem, bound_row_names, relax
from ..robot import Robot
from .base import Resolver, StepResult
from .criteria import PreferredVelocity
from .gradient_projection import discrete_time_rates, least_squares
from .status import Status, detail, gave_way_text

__all__ = ["QPResolver", "ACCEPT_TOL"]

#: A solution is accepted when equality, damper and bound residuals are within this.
ACCEPT_TOL = K.ACCEPT_TOL

# the hot path's names, bound once
_clock = time.perf_counter
_empty = np.empty
_BAD_INPUT = K.CODE_BAD_INPUT
_SOLVED, _LAM = K.CODE_SOLVED, K.I_LAM


#: The levels of :data:`~vishard7_qp.kernels.PRIORITY_ORDER` that gave way, by
#: info[I_DROPPED]'s bits (bit k: level k + 1).
_GAVE_WAY = tuple(tuple(level for bit, (level, _keeps, _gives) in enumerate(K.PRIORITY_ORDER[:4]) if mask >> bit & 1)
                  for mask in range(16))


def _gave_way_texts(kind: str) -> tuple[str, ...]:
    """The detail of a tick settled by the priority order, by info[I_DROPPED]'s bits."""
    return tuple(detail("scaled", kind=kind, gave=gave_way_text(gave)) for gave in _GAVE_WAY)


#: The one table from a kernel result code settled in the tick to (status, detail texts
#: by I_DROPPED); CODE_SOLVED's texts name the active row (``_solved``).
_SETTLED = {K.CODE_RELAXED: (Status.RELAXED, _gave_way_texts("relaxed")),
            K.CODE_DAMPED_SOFT: (Status.DAMPED, _gave_way_texts("damped")),
            K.CODE_DAMPED: (Status.DAMPED, (detail("damped"),) * 16)}  # (DLS met every row: a general backend's)
_OK = Status.SOLVED


class QPResolver(Resolver):
    """Weighted QP with hard task, velocity dampers and joint limits.

    Args:
        robot: The robot. preferred: The criteria making q̇₀ (as for ``gp``).
        pairs: Distance pairs; each gets a velocity damper.
        config: Damper, QP, W, DLS and ``simulation.dt`` settings; ``resolver.solver``
            names the backend ("nullspace": the structural solve).
        backend: A ready backend for the hard QP instead of the one ``config`` names
            (optional; it is then called on every tick).
    """

    kind = "qp"

    def __init__(self, robot: Robot, preferred: PreferredVelocity, pairs: Sequence[DistancePair] = (),
                 config: Config | None = None, backend: Backend | None = None) -> None:
        config = config or Config()
        r = config.resolver
        d = config.damper
        self.damper = VelocityDamper(d.influence, d.safety, d.xi, d.recovery_speed)
        joint = getattr(robot, "singularity_joint", None)
        self.singularity_damper = (
            SingularityDamper(joint, robot.nv, d.singularity_influence, d.singularity_safety, d.singularity_xi)
            if d.singularity and joint is not None else None
        )
        super().__init__(robot, preferred, pairs, r.joint_weights or None, config.simulation.dt, task=r.task)
        self.config = config
        lim = config.limits
        self.limits = JointLimits(robot, lim.gain, lim.margin, lim.return_rate)
        name = backend.name if backend is not None else r.solver
        #: True when the tick's hard QP is solved by the structural solve in the kernel.
        self.structural = backend is None and name == "nullspace"
        self.backend = backend or make_backend(name, config.qp)
        relaxed = config.qp.relaxed_solver
        #: True when relaxed and damped soft problems are solved inside the compiled tick.
        self.builtin_soft = relaxed == "builtin"
        if relaxed == "builtin":
            relaxed = "daqp"  # the second opinion when the built-in solver fails
        elif relaxed == "same":
            relaxed = "daqp" if name == "nullspace" else name  # the structural solve has no soft form
        # The relaxed problem has other dimensions: its own backend (own warm start).
        self.relaxed_backend = make_backend(relaxed, config.qp)
        #: Solves the hard QP when the structural solve does not apply (no 1-D null space).
        self.general_backend = self.relaxed_backend if self.structural else self.backend
        self.solver_name = self.backend.name
        self._P = np.diag(self.weights)
        self._P.flags.writeable = False
        # the kernel's constants
        prm, V = self._prm, self._V
        prm[K.P_QP] = 1.0  # (the compiled tick's kind: gradient projection's stays 0)
        prm[K.P_THRESH], prm[K.P_LAMMAX] = r.damping_threshold, r.damping_max
        prm[K.P_RATE_LIN], prm[K.P_RATE_ANG] = discrete_time_rates(self.dt, r.damping_length)
        prm[K.P_DGAIN], prm[K.P_DSAFE] = self.damper.gain, self.damper.safety
        sd = self.singularity_damper
        if sd is not None:
            prm[K.P_SDAMP], prm[K.P_SINF], prm[K.P_SSAFE], prm[K.P_SXI] = 1.0, sd.influence, sd.safety, sd.xi
        prm[K.P_LGAIN], prm[K.P_RETURN] = lim.gain, lim.return_rate
        prm[K.P_MAXCHANGE] = config.qp.max_qdot_change
        prm[K.P_MAXJUMP] = config.qp.max_qdot_jump
        prm[K.P_SAME_MOTION] = 2.0 * self.dt * float(np.max(robot.v_max)) + 1e-12
        prm[K.P_NULLSPACE] = 1.0 if self.structural else 0.0
        prm[K.P_SOFT] = 1.0 if self.builtin_soft else 0.0
        # a general backend's tick leaves its damped ticks to Python (CODE_NEED_SOFT), which
        # runs them again with the structural solve and the scaled task (_kernel_relaxation),
        # as the default resolver does — not the DLS q̇ nor a soft problem with a slack on
        # the whole twist
        #: True when the kernel's structural solve and scaled task take over the ticks a
        #: general backend cannot settle (:meth:`_kernel_relaxation`).
        self.kernel_relaxes = self.builtin_soft and not self.structural
        prm[K.P_DEFER] = 1.0 if self.kernel_relaxes else 0.0
        prm[K.P_SHORTFALL] = config.qp.shortfall_weight
        prm[K.P_RECOVER] = d.recovery_speed
        prm[K.P_EXACT] = 1.0 if config.qp.exact_when_feasible else 0.0
        prm[K.P_DT] = self.dt
        prm[K.P_CHANGE] = config.qp.change_weight
        V[K.V_LOW], V[K.V_HIGH] = self.limits.low, self.limits.high
        self._allocate_rows()
        if self._features.primitive is not None:  # closed-form pairs: the Jacobians of those
            # whose damper rows cannot bind, and which C_CA ignores, are skipped (docs/arms.md)
            self._features.primitive.broad_phase(self.damper.gain, self.damper.safety,
                                                 float(preferred.d_max))

    @property
    def slack_weight(self) -> float:
        """ρ of the soft task (``qp.slack_weight``; read from the config, the one source)."""
        return self.config.qp.slack_weight

    def _extra_rows(self) -> int:
        return 0 if self.singularity_damper is None else 1

    def _allocate_rows(self) -> None:
        """The damper rows' labels and status texts for the current pairs."""
        robot, sd = self.robot, self.singularity_damper
        n_rows = self._GH.shape[0]
        self.row_names = self.damper.labels(self.pair_names, [p.witness_count for p in self.pairs]) + (
            ("damper:singularity",) if sd is not None else ())
        m, nv = n_rows, robot.nv
        active = ["none"] + list(self.row_names) + [f"lower bound of {j}" for j in robot.joint_names] + [
            f"upper bound of {j}" for j in robot.joint_names]
        self._solved = tuple(detail("solved") if a == "none" else detail("solved active", row=a)
                             for a in active)
        assert len(self._solved) == m + 2 * nv + 1
        self._problem_cache: QPProblem | None = None
        self._has_problem = False
        self._reduced_arrays: tuple | None = None

    @property
    def last_problem(self) -> QPProblem | None:
        """The hard-task QP of the last tick as arrays any QP solver takes (P = W,
        q = −W q̇₀, A = J, b = ω, G, h with +inf on unused rows, lb, ub with the per-tick
        bound when it applied); None before the first step. Made when read."""
        if not self._has_problem:
            return None
        if self._problem_cache is None:
            self._problem_cache = self._problem(rate_box=True)
        return self._problem_cache

    def _problem(self, rate_box: bool) -> QPProblem:
        """The hard QP from the tick's arrays (copies)."""
        V, nv = self._V, self.robot.nv
        if rate_box or self._info[K.I_RATEBOX] == 0.0:
            lb, ub = V[K.V_LB].copy(), V[K.V_UB].copy()
        else:
            lb, ub = self.limits.bounds(self._q)
        return QPProblem(self._P, -self.weights * V[K.V_QP0], self._jac.copy(), self._twist.copy(),
                         self._GH[:, :nv].copy(), self._GH[:, nv].copy(), lb, ub, self.row_names)

    def _resolve(self, q: np.ndarray, twist: np.ndarray, jac: np.ndarray) -> StepResult:
        self._problem_cache = None
        self._has_problem = True
        t0 = _clock()
        record = _empty(self._record_size) if self._keep_record else self._no_record
        code, eq, violation, active, change = self._tick(q, twist, record)
        if code == _SOLVED:  # the hot path: no array read here
            return self._result(None, eq, _OK, self._solved[int(active) + 1], 0.0, _clock() - t0, violation,
                                change, (), record)
        if code in _SETTLED:  # relaxed or damped in the tick: ``active`` has the gave-way bits
            return self._settled_as(code, int(active), eq, violation, change, _clock() - t0, record)
        if code == _BAD_INPUT:
            self._refuse_input(q, twist)
        return self._resolve_hard_case(int(code), self._q, self._twist, jac, _clock() - t0)  # (the tick's copies)

    def _settled_as(self, code: float, mask: int, eq: float, violation: float, change: float, solve_time: float,
                    record: np.ndarray | None) -> StepResult:
        """The result of a tick the kernel settled with ``code`` (a key of
        :data:`_SETTLED`), ``mask`` the bits of the levels that gave way (``record``: the
        kernel's copy of its workspace)."""
        status, texts = _SETTLED[code]
        damping = self._info.item(_LAM) if status is Status.DAMPED else 0.0
        return self._result(None, eq, status, texts[mask], damping, solve_time, violation, change, _GAVE_WAY[mask],
                            record)

    def _resolve_hard_case(self, code: int, q: np.ndarray, twist: np.ndarray, jac: np.ndarray,
                           solve_time: float) -> StepResult:
        """Every tick the compiled tick does not settle: a general backend's hard solve,
        the damped or relaxed soft problem (a configured relaxed backend, or where the task
        has no null-space structure), the fallback."""
        info = self._info
        lam = float(info[K.I_LAM])
        if code == K.CODE_NEED_SOFT and self.kernel_relaxes:
            # a damped tick whose DLS q̇ breaks a row: the kernel's own path (the exact task
            # where it is feasible, else the priority order)
            settled = self._kernel_relaxation(q, twist, jac, solve_time, "a damped tick's exact task")
            if settled is not None:
                return settled
            code = int(info[K.I_CODE])
        first_status = "infeasible"
        if code == K.CODE_NEED_GENERAL:
            settled, first_status, solve_time = self._general_solve(q, twist, jac, lam, solve_time)
            if settled is not None:
                return settled
            code = int(info[K.I_CODE])
        return self._soft_task(code, twist, jac, lam, first_status, solve_time)

    def _general_solve(self, q: np.ndarray, twist: np.ndarray, jac: np.ndarray, lam: float,
                       solve_time: float) -> tuple[StepResult | None, str, float]:
        """The hard QP by the general backend (reduced to the null space where it has one,
        else whole), then, where it finds no optimum, the tick again in the kernel
        (:meth:`_kernel_relaxation`). Returns (result or None, why not, solve time)."""
        info, V = self._info, self._V
        if lam == 0.0 and info[K.I_MANIP] > 0.0:
            # the hard QP reduced to the null space (k variables, no equality): smaller and
            # better conditioned for every backend (formulation §5.1)
            t0 = _clock()
            reduced, basis, particular = self._reduced(jac)
            res = self.general_backend.solve(reduced)
            if res.found:
                x = particular + basis @ res.x
                eq, ineq, bnd = K.residuals(jac, twist, self._GH, V[K.V_LB], V[K.V_UB], x)
                if eq <= ACCEPT_TOL and ineq <= ACCEPT_TOL and bnd <= ACCEPT_TOL:
                    return self._result(x, eq, _OK, res.status, 0.0, solve_time + _clock() - t0,
                                        max(ineq, bnd)), "", solve_time
            solve_time += _clock() - t0
        problem = self._problem(rate_box=True)
        self._problem_cache = problem
        res = self.general_backend.solve(problem)  # (the whole problem: the reduced one failed)
        solve_time += res.solve_time_s
        if res.found:
            r = problem.residuals(res.x)
            if r.ok(ACCEPT_TOL):
                return self._result(res.x, r.equality, _OK, res.status, 0.0, solve_time,
                                    max(r.inequality, r.bounds)), "", solve_time
        first_status = res.status if not res.found else "inaccurate"
        if self.kernel_relaxes:
            # no hard optimum: the tick again in the kernel, with its structural solve and
            # its priority order, as the default resolver does (a slack on the whole twist
            # moves the handle sideways: docs/results.md, "Why the QP's weights")
            why = detail("after backend", backend=self.backend.name, status=first_status)
            settled = self._kernel_relaxation(q, twist, jac, solve_time, why)
            if settled is not None:
                return settled, first_status, solve_time
        return None, first_status, solve_time

    def _soft_task(self, code: int, twist: np.ndarray, jac: np.ndarray, lam: float, first_status: str,
                   solve_time: float) -> StepResult:
        """The soft problem ½|q̇ − q̇₀|²_W + ½ρ|J q̇ − ω|² (ρ = 1/λ² on a damped tick, else
        ``qp.slack_weight``) with the per-tick bound, then without it; else the fallback."""
        info, V = self._info, self._V
        problem = self._problem(rate_box=True)
        self._problem_cache = problem
        damped = lam != 0.0  # NaN too: even the damped matrix was singular
        lam_out = lam if damped and math.isfinite(lam) else 0.0
        qdot = V[K.V_GP].copy()
        if damped:  # DLS, whose free optimum is gp's q̇ (ρ → ∞ as λ → 0: continuous with the hard task)
            first_status = "damped"
        rho = min(1.0 / (lam * lam), 1e12) if damped and lam > 0.0 else self.config.qp.slack_weight
        soft = relax(problem, rho)
        if code == K.CODE_SINGULAR:
            qdot = least_squares(jac, twist, V[K.V_QP0], V[K.V_WINV])
            r = soft.residuals(qdot)
            if math.isfinite(float(qdot.sum())) and r.inequality <= 0.0 and r.bounds <= 0.0:
                return self._result(qdot, float(np.abs(jac @ qdot - twist).max()), Status.DAMPED,
                                    detail("least squares"), 0.0, solve_time, max(r.inequality, r.bounds))
        attempts = [soft] + ([relax(self._problem(rate_box=False), rho)] if info[K.I_RATEBOX] != 0.0 else [])
        status = Status.DAMPED if damped else Status.RELAXED
        for attempt in attempts:
            gave = ("smoothness",) if attempt is not soft else ()
            tail = gave_way_text(gave)
            if self.builtin_soft and code == K.CODE_NEED_GENERAL:  # not yet tried in the tick
                t0 = _clock()
                x = np.empty(self._nv)
                ok, eq, ineq, bnd = K.soft_solve(jac, twist, V, self._GH, attempt.lb, attempt.ub, rho, x)
                solve_time += _clock() - t0
                if ok:
                    text = (detail("soft damped", solver="active set") if damped
                            else detail("soft relaxed", why=first_status)) + tail
                    return self._result(x, eq, status, text, lam_out, solve_time, max(ineq, bnd), None, gave)
            res = self.relaxed_backend.solve(attempt)
            solve_time += res.solve_time_s
            if res.found:
                r = attempt.residuals(res.x)
                if r.ok(ACCEPT_TOL):
                    text = (detail("soft damped", solver=res.status) if damped
                            else detail("soft relaxed", why=first_status)) + tail
                    return self._result(res.x, float(np.abs(jac @ res.x - twist).max()), status, text, lam_out,
                                        solve_time, max(r.inequality, r.bounds), None, gave)
        full = self._problem(rate_box=False)
        qdot = self.safe_velocity(full, qdot)
        r = full.residuals(qdot)
        return self._result(qdot, r.equality, Status.FALLBACK, detail("fallback", why=first_status, solver=res.status),
                            lam_out, solve_time, max(r.inequality, r.bounds))

    def _kernel_relaxation(self, q: np.ndarray, twist: np.ndarray, jac: np.ndarray, solve_time: float,
                           failed: str) -> StepResult | None:
        """For a general backend whose hard solve failed: the tick run again in the kernel
        with the structural solve (``P_NULLSPACE``), which settles the exact optimum the
        backend missed, or the scaled task where there is none. None when the kernel
        leaves it to Python (``info[I_CODE]`` says how: CODE_NEED_SOFT, NEED_GENERAL, ...)."""
        t0 = _clock()
        prm = self._prm
        prm[K.P_NULLSPACE], prm[K.P_DEFER] = 1.0, 0.0
        try:
            record = _empty(self._record_size) if self._keep_record else self._no_record
            code, eq, violation, active, change = self._tick(q, twist, record)
        finally:
            prm[K.P_NULLSPACE], prm[K.P_DEFER] = 0.0, 1.0
        solve_time += _clock() - t0
        if code == _SOLVED:  # the exact task: a damped tick's, or one the backend missed
            return self._result(None, eq, _OK, detail("solved after", why=failed), 0.0, solve_time, violation,
                                change, (), record)
        return self._settled_as(code, int(active), eq, violation, change, solve_time, record) if code in _SETTLED \
            else None

    def _reduced(self, jac: np.ndarray) -> tuple[QPProblem, np.ndarray, np.ndarray]:
        """The tick's hard QP in t (q̇ = q̇_gp + N t, N W-orthonormal, so P_t = I and
        q_t = 0: :func:`~vishard7_qp.kernels.reduced_rows`), its basis N and q̇_gp, in
        arrays kept from tick to tick (P_t stays the same object: a warm backend keeps
        its factorization)."""
        V, nv = self._V, self._nv
        k = nv - jac.shape[0]
        kept = self._reduced_arrays
        if kept is None or kept[0].shape[0] != k:
            n_rows = self._GH.shape[0] + 2 * nv
            kept = self._reduced_arrays = (np.eye(k), np.zeros(k), np.empty((n_rows, k)), np.empty(n_rows),
                                           np.empty((nv, k)), self.row_names + bound_row_names(nv))
        P, q, Gt, ht, basis, names = kept
        box = K.reduced_problem(jac, V, self._Lf, self._GH, basis, Gt, ht)
        particular = V[K.V_GP].copy()
        lb = np.empty(k)
        lb.fill(-box)
        return QPProblem(P, q, None, None, Gt, ht, lb, -lb, names), basis, particular

    @staticmethod
    def safe_velocity(problem: QPProblem, candidate: np.ndarray) -> np.ndarray:
        """α·candidate with the largest α in [0, 1] that meets every damper row and bound
        which standing still (q̇ = 0) meets; a row that q̇ = 0 breaks (a distance
        already below d_s) is kept from getting worse (G q̇ ≤ 0). The fallback of a tick
        whose solves all failed: it never approaches an obstacle or a limit faster than
        the dampers allow. A non-finite candidate gives q̇ = 0.
        """
        if not math.isfinite(float(candidate.sum())):
            return np.zeros_like(candidate)
        alpha = 1.0
        g = problem.G @ candidate
        limit = np.maximum(problem.h, 0.0)
        over = g > limit  # inactive rows (h = +inf) never are
        if over.any():
            alpha = min(alpha, float(np.min(limit[over] / g[over])))
        with np.errstate(divide="ignore", invalid="ignore"):
            up = np.where(candidate > problem.ub, problem.ub / candidate, 1.0)
            down = np.where(candidate < problem.lb, problem.lb / candidate, 1.0)
        alpha = max(0.0, min(alpha, float(up.min()), float(down.min())))
        return alpha * candidate
