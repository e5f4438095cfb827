"""QP backends: any solver of qpsolvers, and a direct warm-started ProxSuite path.

A backend solves a :class:`~vishard7_qp.qp_problem.QPProblem` and never raises: a
failure comes back as ``found=False`` with the solver's status text, so the resolver
can relax or fall back inside the control loop.

Tolerances are tight by default (``qp.eps_abs = 1e-9``) so that the task equality holds
to 1e-6 with every backend; OSQP's own defaults (1e-3) would not.
"""

from __future__ import annotations

import math
import time
import warnings
from abc import ABC, abstractmethod
from typing import Any, NamedTuple

import numpy as np

from .config import QPConfig, available_solvers
from .errors import UnknownSolverError
from .qp_problem import QPProblem

__all__ = ["BackendResult", "Backend", "QpsolversBackend", "ProxsuiteBackend", "make_backend"]

_BIG = 1e20  # what ProxSuite and the others take as infinity


class BackendResult(NamedTuple):
    """Outcome of one solve.

    Attributes:
        x: Solution (n,) or None. found: the solver claims success.
        status: Solver status text. solve_time_s: wall time of the backend call [s].
        iterations: Solver iterations (-1 when not reported).
    """

    x: np.ndarray | None
    found: bool
    status: str
    solve_time_s: float
    iterations: int = -1


class Backend(ABC):
    """Solves QPProblems; subclasses keep whatever state makes the next solve fast."""

    name: str

    @abstractmethod
    def solve(self, problem: QPProblem) -> BackendResult:
        """Solve ``problem``; never raises."""


def _solver_settings(name: str, cfg: QPConfig) -> dict[str, Any]:
    """Per-solver settings that make eps_abs mean the same thing everywhere."""
    eps = cfg.eps_abs
    # Interior-point solvers stop on a duality gap; near a weakly active bound their x is
    # only ~sqrt(gap) accurate (piqp at 1e-9: |x - x*| = 3e-5 on a tick of
    # machine_machine_translation where q3 sits at its limit). A gap 1e-3 x eps_abs gives
    # ~1e-8, at one or two more iterations (benchmarks/bench_tick.py verifies it).
    ipm = eps * 1e-3
    return {
        "osqp": {"eps_abs": eps, "eps_rel": 0.0, "max_iter": max(cfg.max_iter, 20000), "polishing": True,
                 "verbose": False},
        "proxqp": {"eps_abs": eps, "eps_rel": 0.0, "max_iter": max(cfg.max_iter, 1000)},
        "piqp": {"eps_abs": ipm, "eps_rel": 0.0, "max_iter": max(cfg.max_iter, 250)},
        # clarabel's feasibility tolerance at 1e-12 ended in InsufficientProgress where a
        # joint-limit damper bound is weakly active; 0.1 x eps_abs keeps x within 1e-8
        "clarabel": {"tol_gap_abs": ipm, "tol_gap_rel": ipm, "tol_feas": 0.1 * eps,
                     "max_iter": max(cfg.max_iter, 200)},
        "scs": {"eps_abs": eps, "eps_rel": 0.0},
        "highs": {"dual_feasibility_tolerance": eps, "primal_feasibility_tolerance": eps},
    }.get(name, {})


class QpsolversBackend(Backend):
    """A solver reached through ``qpsolvers.solve_problem``. Inactive rows (h = +inf)
    are dropped before the call; sparse solvers get CSC matrices."""

    _SPARSE = frozenset({"osqp", "clarabel", "scs", "highs", "qpalm", "gurobi", "mosek", "piqp_sparse"})

    def __init__(self, name: str, config: QPConfig | None = None) -> None:
        import qpsolvers

        if name not in qpsolvers.available_solvers:
            raise UnknownSolverError(name, available_solvers())
        self.name = name
        self._settings = _solver_settings(name, config or QPConfig())
        self._sparse = name in self._SPARSE
        self._qpsolvers = qpsolvers

    def solve(self, problem: QPProblem) -> BackendResult:
        import scipy.sparse as sp

        t0 = time.perf_counter()
        G, h = problem.active_inequalities()
        # Copies: some solvers write into their inputs (or refuse read-only buffers), and
        # the caller's problem must stay as it was built.
        P = np.array(problem.P)
        A = None if problem.A is None else np.array(problem.A)
        if self._sparse:
            P = sp.csc_matrix(P)
            A = None if A is None else sp.csc_matrix(A)
            G = sp.csc_matrix(G) if G.shape[0] else None
        elif not G.shape[0]:
            G = None
        qp = self._qpsolvers.Problem(P, problem.q.copy(), G, h if G is not None else None, A,
                                     None if problem.b is None else problem.b.copy(),
                                     problem.lb.copy(), problem.ub.copy())
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sol = self._qpsolvers.solve_problem(qp, solver=self.name, **self._settings)
        except Exception as exc:  # solver internals must not leak into the control loop
            return BackendResult(None, False, f"{type(exc).__name__}: {exc}", time.perf_counter() - t0)
        elapsed = time.perf_counter() - t0
        x = sol.x
        found = bool(sol.found) and x is not None and bool(np.all(np.isfinite(x)))
        return BackendResult(x if found else None, found, "solved" if found else "not found", elapsed)


class ProxsuiteBackend(Backend):
    """ProxSuite's dense ProxQP called directly, one solver object per problem shape,
    kept alive across ticks and warm-started from the previous solution.

    The resolver keeps the problem size constant (inactive rows have h = +inf), so after
    the first tick every solve is an ``update`` + ``solve`` on the same factorised object.
    """

    name = "proxsuite"

    def __init__(self, config: QPConfig | None = None) -> None:
        from proxsuite import proxqp

        self._proxqp = proxqp
        self._config = config or QPConfig()
        self._solvers: dict[tuple[int, int, int], Any] = {}
        self._last_p: dict[tuple[int, int, int], np.ndarray] = {}  # H left as is when unchanged

    def _new(self, n: int, n_eq: int, n_in: int) -> Any:
        qp = self._proxqp.dense.QP(n, n_eq, n_in, True)
        s = qp.settings
        s.eps_abs = self._config.eps_abs
        s.eps_rel = 0.0
        s.max_iter = self._config.max_iter
        s.verbose = False
        s.initial_guess = self._proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        return qp

    def solve(self, problem: QPProblem) -> BackendResult:
        """Warm-started solve; a warm start that fails is retried once from cold. A stale
        iterate (e.g. from a relaxed problem hundreds of ticks ago) made ProxSuite report
        MAX_ITER_REACHED, and even PRIMAL_INFEASIBLE, on relaxed problems that a cold
        start solves (random sweep, benchmarks/bench_compare.py); a truly infeasible
        problem pays one extra cold solve."""
        t0 = time.perf_counter()
        key = (problem.q.shape[0], 0 if problem.A is None else problem.A.shape[0], problem.G.shape[0])
        warm = key in self._solvers
        x, status, iters = self._solve(problem, key)
        if x is None and warm:
            x, status, iters = self._solve(problem, key)
            status = f"{status} (after a cold retry)" if x is None else "solved (cold retry)"
        return BackendResult(x, x is not None, status, time.perf_counter() - t0, iters)

    def _solve(self, problem: QPProblem, key: tuple[int, int, int]) -> tuple[np.ndarray | None, str, int]:
        n, n_eq, n_in = key
        u = np.minimum(problem.h, _BIG)
        lower = np.full(n_in, -_BIG)
        try:
            qp = self._solvers.get(key)
            if qp is None:
                qp = self._new(n, n_eq, n_in)
                qp.init(problem.P, problem.q, problem.A, problem.b, problem.G, lower, u,
                        problem.lb, problem.ub)
                self._solvers[key] = qp
                self._last_p[key] = problem.P
            else:
                same_p = problem.P is self._last_p.get(key)
                qp.update(None if same_p else problem.P, problem.q, problem.A, problem.b, problem.G, lower, u,
                          problem.lb, problem.ub, False)
                self._last_p[key] = problem.P
            qp.solve()
        except Exception as exc:  # pragma: no cover - proxsuite rejects malformed input only
            self._solvers.pop(key, None)
            return None, f"{type(exc).__name__}: {exc}", 0
        info = qp.results.info
        x = qp.results.x
        if info.status != self._proxqp.QPSolverOutput.PROXQP_SOLVED or not math.isfinite(float(x.sum())):
            # start the next solve cold: a failed iterate is a poor warm start
            self._solvers.pop(key, None)
            return None, str(info.status).rsplit(".", 1)[-1], int(info.iter)
        return x.copy(), "solved", int(info.iter)


def make_backend(name: str, config: QPConfig | None = None) -> Backend:
    """The backend called ``name``: "proxsuite" or any qpsolvers solver installed here.

    Raises:
        UnknownSolverError: the name is not available; the error lists what is.
    """
    if name == "proxsuite":
        return ProxsuiteBackend(config)
    return QpsolversBackend(name, config)
