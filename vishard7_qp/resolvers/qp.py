"""The QP resolver: the paper's criteria as a weighted QP solved every tick.

Cost ½ (q̇ − q̇₀)ᵀ W (q̇ − q̇₀) with the same q̇₀ (and C weights) as ``gp``; the handle
twist J q̇ = ω as a hard equality; velocity dampers on every distance pair (and
optionally on the singularity margin of q6); joint position limits over the next tick
and joint speed limits as bounds (SPEC.md section 4).

Degradation, never an exception or a NaN inside the loop:

1. The hard-task QP is solved; its solution is accepted only if it is finite and meets
   the equality, the damper rows and the bounds to ``ACCEPT_TOL``.
2. Otherwise (infeasible, solver failure, inaccurate), the equality is relaxed into a
   cost ½ ρ |J q̇ − ω|² (ρ = ``qp.slack_weight``) and solved again: ``relaxed``.
3. If that fails too, the gradient-projection q̇ clipped to the bounds is returned:
   ``fallback``.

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
from ..proximity import DistancePair, Proximity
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
        self.limits = JointLimits(robot, self.dt)
        self.backend = backend or make_backend(r.solver, config.qp)
        # The relaxed problem has other dimensions: its own backend (own warm start).
        self.relaxed_backend = make_backend(self.backend.name, config.qp)
        self.solver_name = self.backend.name
        self.slack_weight = config.qp.slack_weight
        self.shortcut = config.qp.shortcut
        self.projector = TaskProjector(self.weights, r.damping_threshold, r.damping_max)
        self.last_problem: QPProblem | None = None
        self._P = np.diag(self.weights)
        self._P.flags.writeable = False
        self._eye = np.eye(robot.nv)

    def inequalities(self, q: np.ndarray, proximities: Sequence[Proximity]) -> Constraint:
        """All damper rows for this posture (constant count from tick to tick)."""
        rows = self.damper.rows(proximities, self.robot.nv)
        if self.singularity_damper is None:
            return rows
        extra = self.singularity_damper.rows(q)
        return Constraint(np.vstack((rows.G, extra.G)), np.concatenate((rows.h, extra.h)),
                          rows.names + extra.names)

    def build(self, q: np.ndarray, twist: np.ndarray, jac: np.ndarray, preference: Preference,
              proximities: Sequence[Proximity]) -> QPProblem:
        """The hard-task QP of this tick (inspectable; :meth:`step` calls it)."""
        return build_qp(self.weights, preference.qdot0, jac, twist, self.inequalities(q, proximities),
                        self.limits.bounds(q), self._P)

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

    def _solve(self, q: np.ndarray, twist: np.ndarray, jac: np.ndarray,
               preference: Preference, proximities: tuple[Proximity, ...]) -> StepResult:
        problem = self.build(q, twist, jac, preference, proximities)
        self.last_problem = problem
        if self.shortcut:
            qdot, lam = self.projector(jac, twist, preference.qdot0)
            if lam == 0.0:
                r = problem.residuals(qdot)
                if r.inequality <= 0.0 and r.bounds <= 0.0 and r.equality <= ACCEPT_TOL:
                    return StepResult(qdot, preference, proximities, r.equality, False, 0.0, False, False,
                                      "solved (no active row)", 0.0, max(r.inequality, r.bounds))
                found = self._one_active_row(problem, jac, twist, preference.qdot0, qdot, r)
                if found is not None:
                    qdot, r = found
                    return StepResult(qdot, preference, proximities, r.equality, False, 0.0, False, False,
                                      "solved (one active row)", 0.0, max(r.inequality, r.bounds))
        res = self.backend.solve(problem)
        solve_time = res.solve_time_s
        if res.found:
            r = problem.residuals(res.x)
            if r.ok(ACCEPT_TOL):
                return StepResult(res.x, preference, proximities, r.equality, False, 0.0, False, False,
                                  res.status, solve_time, max(r.inequality, r.bounds))
        first_status = res.status if not res.found else "inaccurate"
        soft = relax(problem, self.slack_weight)
        res = self.relaxed_backend.solve(soft)
        solve_time += res.solve_time_s
        if res.found:
            r = soft.residuals(res.x)
            if r.ok(ACCEPT_TOL):
                return StepResult(res.x, preference, proximities, float(np.abs(jac @ res.x - twist).max()),
                                  relaxed=True, status=f"relaxed ({first_status})", solve_time_s=solve_time,
                                  constraint_violation=max(r.inequality, r.bounds))
        qdot, lam = self.projector(jac, twist, preference.qdot0)
        if not math.isfinite(float(qdot.sum())):
            qdot = np.zeros_like(qdot)
        qdot = np.clip(qdot, problem.lb, problem.ub)
        r = problem.residuals(qdot)
        return StepResult(qdot, preference, proximities, r.equality,
                          damped=lam != 0.0, damping=0.0 if math.isnan(lam) else lam, relaxed=True,
                          fallback=True, status=f"fallback ({first_status}; relaxed: {res.status})",
                          solve_time_s=solve_time, constraint_violation=max(r.inequality, r.bounds))
