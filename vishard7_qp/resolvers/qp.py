"""The QP resolver: the paper's criteria as a weighted QP solved every tick.

Cost ½ (q̇ − q̇₀)ᵀ W (q̇ − q̇₀) with the same q̇₀ (and C weights) as ``gp``, plus the
pull back into range of a joint outside its limits; the handle twist J q̇ = ω as a hard
equality; velocity dampers on every feature of every distance pair and on the
singularity margin of q6; joint position limits as dampers and speed limits as bounds
(SPEC.md section 4).

Degradation, never an exception or a NaN inside the loop:

1. Away from rank loss (manipulability above ``resolver.damping_threshold``) the
   hard-task QP is solved; its solution is accepted only if it is finite and meets the
   equality, the damper rows and the bounds to ``ACCEPT_TOL``.
2. Near a rank loss the task is damped instead, exactly as gradient projection damps
   its pseudoinverse: the soft-task problem with ρ = 1/λ², whose optimum without
   active rows *is* the DLS solution (``damped``). A hard task there asks for joint
   speeds of 1/σ_min: bounded by the speed limits they flipped sign tick after tick.
3. A hard task that is infeasible (or a backend failure) is relaxed: its equality
   becomes the cost ½ ρ |J q̇ − ω|² (ρ = ``qp.slack_weight``), solved by
   ``qp.relaxed_solver`` (``relaxed``).
4. If that fails too, the returned q̇ is the damped gradient-projection q̇ scaled down
   until it meets every damper row and bound that standing still meets (``fallback``):
   it never approaches an obstacle or a limit faster than the dampers allow.

Shortcut (``qp.shortcut``, on by default): the equality-constrained optimum is the
gradient-projection q̇ with the same W and q̇₀ (one 6 x 6 Cholesky solve). When it
already meets every damper row and bound, it *is* the QP's solution (KKT holds with
zero inequality multipliers), and the backend is not called; status
"solved (no active row)". When it breaks one to three rows (dampers, joints' bounds),
each is tried as the only active one: the equality-constrained optimum with the row
added (one 7 x 7 Cholesky solve) is the QP's solution if it meets every other row, the
row's multiplier being ≥ 0 (KKT again; status "solved (one active row)"). For a 7-DOF
arm under a 6-D task this settles every feasible tick with at most three broken rows.
Otherwise the backend solves it. Turn the shortcut off to time or compare the backends
themselves.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.linalg.lapack import dposv as _dposv

from ..backends import Backend, make_backend
from ..config import Config
from ..constraints import Constraint, JointLimits, SingularityDamper, VelocityDamper
from ..criteria import Preference, PreferredVelocity
from ..proximity import DistancePair, Proximity, Witnesses
from ..qp_problem import QPProblem, Residuals, build_qp, relax
from ..robot import Robot
from .base import Resolver, StepResult
from .gradient_projection import TaskProjector

__all__ = ["QPResolver", "ACCEPT_TOL"]

#: A solution is accepted when equality, damper and bound residuals are within this.
ACCEPT_TOL = 1e-6


class QPResolver(Resolver):
    """Weighted QP with hard task, velocity dampers and joint limits.

    Args:
        robot: The robot. preferred: The criteria making q̇₀ (as for ``gp``).
        pairs: Distance pairs; each gets a velocity damper.
        config: Damper, QP, W, DLS and ``simulation.dt`` settings; ``resolver.solver``
            names the backend.
        backend: A ready backend instead of the one ``config`` names (optional).
    """

    kind = "qp"

    def __init__(self, robot: Robot, preferred: PreferredVelocity, pairs: Sequence[DistancePair] = (),
                 config: Config | None = None, backend: Backend | None = None) -> None:
        config = config or Config()
        r = config.resolver
        super().__init__(robot, preferred, pairs, r.joint_weights or None, config.simulation.dt)
        self.config = config
        d = config.damper
        self.damper = VelocityDamper(d.influence, d.safety, d.xi)
        joint = getattr(robot, "singularity_joint", None)
        self.singularity_damper = (
            SingularityDamper(joint, robot.nv, d.singularity_influence, d.singularity_safety, d.singularity_xi)
            if d.singularity and joint is not None else None
        )
        lim = config.limits
        self.limits = JointLimits(robot, lim.gain, lim.margin, lim.return_rate)
        self.backend = backend or make_backend(r.solver, config.qp)
        # The relaxed problem has other dimensions: its own backend (own warm start).
        relaxed = config.qp.relaxed_solver
        self.relaxed_backend = make_backend(self.backend.name if relaxed == "same" else relaxed, config.qp)
        self.solver_name = self.backend.name
        self.slack_weight = config.qp.slack_weight
        self.max_change = config.qp.max_qdot_change or None
        self._last_q: np.ndarray | None = None
        self._tick_reach = 2.0 * self.dt * robot.v_max + 1e-12
        self.shortcut = config.qp.shortcut
        self.projector = TaskProjector(self.weights, r.damping_threshold, r.damping_max)
        self.last_problem: QPProblem | None = None
        self._P = np.diag(self.weights)
        self._P.flags.writeable = False
        self._eye = np.eye(robot.nv)

    def inequalities(self, q: np.ndarray, witnesses: Sequence[Witnesses | Proximity]) -> Constraint:
        """All damper rows for this posture (constant count from tick to tick)."""
        rows = self.damper.rows(witnesses, self.robot.nv, self.pair_names)
        if self.singularity_damper is None:
            return rows
        extra = self.singularity_damper.rows(q)
        return Constraint(np.vstack((rows.G, extra.G)), np.concatenate((rows.h, extra.h)),
                          rows.names + extra.names)

    def preferred_velocity(self, q: np.ndarray, preference: Preference) -> np.ndarray:
        """The QP's q̇₀: the criteria's, plus the pull back into range of a joint outside
        its limits (:meth:`JointLimits.return_velocity`), without the singularity term
        while the wrist is past 0 or π (where it would pull it through)."""
        qdot0 = preference.qdot0
        damper = self.singularity_damper
        if damper is not None and not 0.0 <= float(q[damper.joint]) <= math.pi:
            # past a singular value H_SA's pull towards π/2 leads through it: the damper
            # keeps the wrist on its side instead
            qdot0 = qdot0 - preference.singularity_term
        pull = self.limits.return_velocity(q)
        return qdot0 if pull is None else qdot0 + pull

    def build(self, q: np.ndarray, twist: np.ndarray, jac: np.ndarray, preference: Preference,
              witnesses: Sequence[Witnesses | Proximity]) -> QPProblem:
        """The hard-task QP of this tick (inspectable; :meth:`step` calls it)."""
        return build_qp(self.weights, self.preferred_velocity(q, preference), jac, twist,
                        self.inequalities(q, witnesses), self.limits.bounds(q), self._P)

    def _one_active_row(self, problem: QPProblem, jac: np.ndarray, twist: np.ndarray,
                        qdot0: np.ndarray, unconstrained: np.ndarray,
                        residuals: Residuals) -> tuple[np.ndarray, Residuals] | None:
        """The optimum if one of the rows that ``unconstrained`` (the task-only optimum)
        breaks is the only active row, with its residuals; else None. ``residuals``
        are those of ``unconstrained``.

        With a row g q̇ ≤ h as an equality beside J q̇ = ω: q̇ = q̇₀ + W⁻¹Aᵀy with
        (A W⁻¹ Aᵀ) y = b − A q̇₀, A = [J; g], b = [ω; h]. Stationarity holds by
        construction and the row's multiplier μ = −y_g is > 0 for a broken row; the
        candidate is the optimum iff it meets every other row and bound (KKT). With a
        one-dimensional null space (a 7-DOF arm, 6-D task) this settles every feasible
        tick with at most three broken rows: the feasible set is a segment of the task's
        line and the optimum its end nearest the task-only optimum. Each broken row is tried in turn (the caller
        checks feasibility; several broken rows are rare). A row (nearly) in the row
        space of J is skipped: its 7 x 7 system is ill-conditioned.
        """
        candidates = []
        if residuals.inequality > 0.0:
            over = problem.G @ unconstrained - problem.h  # −inf on inactive rows
            candidates += [(problem.G[i], problem.h[i]) for i in np.flatnonzero(over > 0.0)]
        if residuals.bounds > 0.0:
            for j in np.flatnonzero(unconstrained < problem.lb):  # −q̇_j ≤ −lb_j
                candidates.append((-self._eye[j], -problem.lb[j]))
            for j in np.flatnonzero(unconstrained > problem.ub):  # q̇_j ≤ ub_j
                candidates.append((self._eye[j], problem.ub[j]))
        if not candidates or len(candidates) > 3:
            return None
        m = jac.shape[0]
        a = np.empty((m + 1, jac.shape[1]))
        a[:m] = jac
        b = np.empty(m + 1)
        b[:m] = twist
        w_inv = self.projector.w_inv[:, None]
        for g, h in candidates:
            a[m] = g
            b[m] = h
            wat = w_inv * a.T
            gram = a @ wat
            factor, y, info = _dposv(gram, b - a @ qdot0)
            # L_77² = W⁻¹-norm² of g's part outside the row space of J
            if info != 0 or factor[m, m] ** 2 <= 1e-10 * gram[m, m] or y[m] > 0.0:
                continue
            qdot = qdot0 + wat @ y
            r = problem.residuals(qdot)
            if r.ok(ACCEPT_TOL):
                return qdot, r
        return None

    def reset(self) -> None:
        super().reset()
        self._last_q = None

    def rate_bounds(self, problem: QPProblem, last: np.ndarray | None) -> QPProblem:
        """``problem`` with q̇ kept within ``qp.max_qdot_change`` of the last step's q̇
        (a bounded change per tick), or ``problem`` itself without a last step or when
        the box would leave no q̇ within the bounds."""
        if last is None or self.max_change is None:
            return problem
        lb = np.maximum(problem.lb, last - self.max_change)
        ub = np.minimum(problem.ub, last + self.max_change)
        return problem._replace(lb=lb, ub=ub) if np.all(lb <= ub) else problem

    def _solve(self, q: np.ndarray, twist: np.ndarray, jac: np.ndarray, preference: Preference,
               proximities: tuple[Proximity, ...], witnesses: tuple[Witnesses, ...]) -> StepResult:
        # The per-tick bound is about one motion: only when q moved at most two ticks'
        # worth of speed limit since the last step (else: unrelated postures, no bound).
        prev, self._last_q = self._last_q, q.copy()
        last = self._last_qdot
        if prev is None or not np.all(np.abs(q - prev) <= self._tick_reach):
            last = None
        qdot0 = self.preferred_velocity(q, preference)
        full = build_qp(self.weights, qdot0, jac, twist, self.inequalities(q, witnesses), self.limits.bounds(q),
                        self._P)  # = self.build(...), q̇₀ kept
        problem = self.rate_bounds(full, last)
        self.last_problem = problem
        qdot, lam = self.projector(jac, twist, qdot0)  # gp's q̇: the task-only optimum
        damped = lam != 0.0
        solve_time = 0.0
        if not damped:
            if self.shortcut:
                r = problem.residuals(qdot)
                if r.inequality <= 0.0 and r.bounds <= 0.0 and r.equality <= ACCEPT_TOL:
                    return StepResult(qdot, preference, proximities, r.equality, False, 0.0, False, False,
                                      "solved (no active row)", 0.0, max(r.inequality, r.bounds))
                found = self._one_active_row(problem, jac, twist, qdot0, qdot, r)
                if found is not None:
                    x, r = found
                    return StepResult(x, preference, proximities, r.equality, False, 0.0, False, False,
                                      "solved (one active row)", 0.0, max(r.inequality, r.bounds))
            res = self.backend.solve(problem)
            solve_time = res.solve_time_s
            if res.found:
                r = problem.residuals(res.x)
                if r.ok(ACCEPT_TOL):
                    return StepResult(res.x, preference, proximities, r.equality, False, 0.0, False, False,
                                      res.status, solve_time, max(r.inequality, r.bounds))
            first_status = res.status if not res.found else "inaccurate"
            rho = self.slack_weight
        else:
            # DLS: ½|q̇ − q̇₀|²_W + ½ (1/λ²)|J q̇ − ω|², whose free optimum is gp's q̇
            # (ρ → ∞ as λ → 0 at the threshold: continuous with the hard task)
            first_status = "damped"
            rho = min(1.0 / (lam * lam), 1e12) if lam > 0.0 else self.slack_weight
        soft = relax(problem, rho)
        if damped and math.isfinite(float(qdot.sum())):
            r = soft.residuals(qdot)
            if r.inequality <= 0.0 and r.bounds <= 0.0:  # no active row: the DLS q̇ itself
                return StepResult(qdot, preference, proximities, float(np.abs(jac @ qdot - twist).max()),
                                  True, lam, False, False, "damped", 0.0, max(r.inequality, r.bounds))
        # with the per-tick bound, then without it: dampers and limits come first
        for attempt in (soft, relax(full, rho)) if problem is not full else (soft,):
            res = self.relaxed_backend.solve(attempt)
            solve_time += res.solve_time_s
            if res.found:
                r = attempt.residuals(res.x)
                if r.ok(ACCEPT_TOL):
                    status = f"damped ({res.status})" if damped else f"relaxed ({first_status})"
                    if attempt is not soft:
                        status += ", per-tick bound dropped"
                    return StepResult(res.x, preference, proximities, float(np.abs(jac @ res.x - twist).max()),
                                      damped, lam if damped else 0.0, not damped, False, status, solve_time,
                                      max(r.inequality, r.bounds))
        qdot = self.safe_velocity(full, qdot)
        r = full.residuals(qdot)
        return StepResult(qdot, preference, proximities, r.equality,
                          damped=damped, damping=lam if damped and math.isfinite(lam) else 0.0, relaxed=True,
                          fallback=True, status=f"fallback ({first_status}; relaxed: {res.status})",
                          solve_time_s=solve_time, constraint_violation=max(r.inequality, r.bounds))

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
