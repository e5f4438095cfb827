"""QP backends: the structural solve, any solver of qpsolvers, direct ProxSuite and DAQP paths.

A backend solves a :class:`~vishard7_qp.qp.problem.QPProblem` and never raises: a
failure comes back as ``found=False`` with the solver's status text, so the resolver
can relax or fall back inside the control loop.

Tolerances are tight by default (``qp.eps_abs = 1e-9``) so that the task equality holds
to 1e-6 with every backend; OSQP's own defaults (1e-3) would not.
"""

from __future__ import annotations

import contextlib
import math
import sys
import threading
import time
import warnings
from abc import ABC, abstractmethod
from typing import Any, NamedTuple

import numpy as np

from ..config import QPConfig, available_solvers
from ..errors import UnknownSolverError
from .problem import QPProblem

__all__ = ["BackendResult", "Backend", "QpsolversBackend", "ProxsuiteBackend", "DaqpBackend", "NullspaceBackend",
           "make_backend"]

_BIG = 1e20  # what ProxSuite and the others take as infinity

#: Solvers that print although told not to: osqp 1.1 writes "Polishing not needed - no
#: active set detected at optimal point" to Python's ``sys.stdout`` with ``verbose=False``
#: whenever polishing is on (once per tick in a control loop).
_PRINTS_ANYWAY = frozenset({"osqp"})
_QUIET_LOCK = threading.Lock()


class _DropFromThread:
    """``sys.stdout`` for the duration of a solve: what the solving thread writes is
    dropped, what any other thread writes goes where it went before."""

    def __init__(self, target: Any) -> None:
        self._target, self._ident = target, threading.get_ident()

    def write(self, text: str) -> int:
        if threading.get_ident() == self._ident:
            return len(text)
        return self._target.write(text)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._target, name)


@contextlib.contextmanager
def _quiet_stdout():
    """The solving thread's writes to ``sys.stdout`` dropped while the block runs."""
    with _QUIET_LOCK:
        saved = sys.stdout
        sys.stdout = _DropFromThread(saved)
        try:
            yield
        finally:
            sys.stdout = saved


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


def _proxqp_accuracy(eps: float) -> dict[str, Any]:
    """ProxQP settings that make its x as accurate as the active-set solvers'. Its
    stopping test on the residuals alone at eps_abs = 1e-9 left |x − x*| up to 7e-6 on
    near-limit states where the wrist damper is active, and its infeasibility test
    (1e-4) called one of them PRIMAL_INFEASIBLE. Before: the duality gap checked at
    1e-2 eps_abs, which made ~half the ticks of machine_machine_yaw take ~100 iterations
    (~0.5 ms each, p99 1.3 ms over the paper's four scenarios); now: the residuals at
    1e-2 eps_abs and no gap test, which leave |x − x*| ≤ 1.5e-9 (p99 1.4e-11) on those
    ticks' reduced problems at ≤ 19 iterations (mean 23 µs, p99 93 µs; before 4.1e-9 at
    up to 257 iterations) and keep the full problems within the test's 1e-8
    (tests/test_qp.py::test_every_backend_gives_the_structural_solution). The
    infeasibility tolerances at 1e-8."""
    return {"eps_abs": 1e-2 * eps, "check_duality_gap": False, "eps_primal_inf": 1e-8, "eps_dual_inf": 1e-8}


def _proxqp_gap(eps: float) -> dict[str, Any]:
    """The duality-gap stop of qpsolvers' proxqp call (which takes no infeasibility
    tolerances): the gap at 1e-2 eps_abs."""
    return {"check_duality_gap": True, "eps_duality_gap_abs": 1e-2 * eps, "eps_duality_gap_rel": 0.0}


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
        # (qpsolvers' proxqp call takes the duality-gap settings, not the infeasibility ones)
        "proxqp": {"eps_abs": eps, "eps_rel": 0.0, "max_iter": max(cfg.max_iter, 1000),
                   **_proxqp_gap(eps)},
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
        quiet = _quiet_stdout() if self.name in _PRINTS_ANYWAY else contextlib.nullcontext()
        try:
            with warnings.catch_warnings(), quiet:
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
        self._upper: dict[int, np.ndarray] = {}  # the rows' upper side (h, +∞ as _BIG), per row count
        #: A warm-started solve whose duality gap is above this is done again cold
        self._gap_limit = 10.0 * self._config.eps_abs

    def _new(self, n: int, n_eq: int, n_in: int) -> Any:
        qp = self._proxqp.dense.QP(n, n_eq, n_in, True)
        s = qp.settings
        s.eps_abs = self._config.eps_abs
        s.eps_rel = 0.0
        s.max_iter = self._config.max_iter
        s.verbose = False
        s.initial_guess = self._proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        for key, value in _proxqp_accuracy(self._config.eps_abs).items():
            setattr(s, key, value)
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
        if x is not None and warm and abs(self._solvers[key].results.info.duality_gap) > self._gap_limit:
            # the residual test alone can stop a warm start before complementarity is met
            # (a bound 4e-8 short of active, |x − x*| 5e-8): such a solve is done again cold
            self._solvers.pop(key, None)
            x = None
        if x is None and warm:
            x, status, iters = self._solve(problem, key)
            status = f"{status} (after a cold retry)" if x is None else "solved (cold retry)"
        return BackendResult(x, x is not None, status, time.perf_counter() - t0, iters)

    def _solve(self, problem: QPProblem, key: tuple[int, int, int]) -> tuple[np.ndarray | None, str, int]:
        n, n_eq, n_in = key
        u = self._upper.get(n_in)
        if u is None:
            u = self._upper[n_in] = np.empty(n_in)
        np.minimum(problem.h, _BIG, out=u)  # (ProxSuite copies it in)
        try:
            qp = self._solvers.get(key)
            if qp is None:
                qp = self._new(n, n_eq, n_in)
                qp.init(problem.P, problem.q, problem.A, problem.b, problem.G, np.full(n_in, -_BIG), u,
                        problem.lb, problem.ub)
                self._solvers[key] = qp
                self._last_p[key] = problem.P
            else:
                # None: unchanged since the last solve of this shape (P when it is the same
                # object, the rows' lower side −∞ always), which ProxSuite then skips
                same_p = problem.P is self._last_p.get(key)
                qp.update(None if same_p else problem.P, problem.q, problem.A, problem.b, problem.G, None, u,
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


class DaqpBackend(Backend):
    """DAQP (dual active set) called through its own API, not through qpsolvers: ~5 µs
    a call on the relaxed problems of this library. Bounds go in as DAQP's simple
    bounds, the equality (if any) as rows of sense 5, inactive rows (h = +inf) are
    dropped."""

    name = "daqp"

    def __init__(self, config: QPConfig | None = None) -> None:
        import daqp

        self._daqp = daqp
        cfg = config or QPConfig()
        self._settings = {"primal_tol": cfg.eps_abs, "iter_limit": max(cfg.max_iter, 1000)}

    def solve(self, problem: QPProblem) -> BackendResult:
        t0 = time.perf_counter()
        mask = np.isfinite(problem.h)
        G, h = problem.G[mask], problem.h[mask]
        n_in = G.shape[0]
        blocks, upper, lower = [G], [problem.ub, h], [problem.lb, np.full(n_in, -_BIG)]
        n_eq = 0
        if problem.A is not None:
            blocks.insert(0, problem.A)
            n_eq = problem.A.shape[0]
            upper.insert(1, problem.b)
            lower.insert(1, problem.b)
        A = np.ascontiguousarray(np.vstack(blocks)) if len(blocks) > 1 else np.ascontiguousarray(G)
        upper_b = np.ascontiguousarray(np.concatenate(upper))
        lower_b = np.ascontiguousarray(np.concatenate(lower))
        sense = np.zeros(upper_b.shape[0], dtype=np.int32)
        nv = problem.q.shape[0]
        sense[nv:nv + n_eq] = 5
        try:
            # copies: DAQP takes writable buffers, and the caller's problem stays as built
            x, _, flag, info = self._daqp.solve(np.array(problem.P, dtype=float), np.array(problem.q, dtype=float),
                                               A, upper_b, lower_b, sense, **self._settings)
        except Exception as exc:  # solver internals must not leak into the control loop
            return BackendResult(None, False, f"{type(exc).__name__}: {exc}", time.perf_counter() - t0)
        found = flag == 1 and x is not None and math.isfinite(float(np.sum(x)))
        status = "solved" if found else f"exit flag {flag}"
        return BackendResult(np.array(x) if found else None, found, status, time.perf_counter() - t0,
                             int(info.get("iterations", -1)) if isinstance(info, dict) else -1)


class NullspaceBackend(Backend):
    """The QP's exact structural solve (:func:`vishard7_qp.kernels.nullspace_solve`):
    with a diagonal W and a 6-D task on 7 joints the feasible set is the line
    x = x_task + t n, n spanning the null space of A, and the optimum is
    x_task + clamp(0, t_lo, t_hi) n. The solution is accepted only if it meets the
    equality, the rows and the bounds to 1e-6 (then KKT holds: the only active
    constraint's multiplier has the sign of t). A problem without that structure
    (relaxed, a larger null space, a non-diagonal P) or one it finds infeasible goes
    to ``general`` (default: :class:`DaqpBackend`)."""

    name = "nullspace"

    def __init__(self, config: QPConfig | None = None, general: Backend | None = None) -> None:
        self.general = general or DaqpBackend(config)
        self._factor = np.zeros((6, 6))

    def structured(self, problem: QPProblem) -> bool:
        """True when ``problem`` has the one-dimensional structure."""
        P = problem.P
        return (problem.A is not None and problem.A.shape[0] + 1 == problem.q.shape[0] == 7
                and bool(np.all(P == np.diag(np.diagonal(P)))) and bool(np.all(np.diagonal(P) > 0.0)))

    def solve(self, problem: QPProblem) -> BackendResult:
        from .. import kernels

        t0 = time.perf_counter()
        if not self.structured(problem):
            res = self.general.solve(problem)
            return res._replace(status=f"{res.status} ({self.general.name}: no 1-D structure)")
        n = problem.q.shape[0]
        w = np.ascontiguousarray(np.diagonal(problem.P), dtype=float)
        w_inv = 1.0 / w
        jac = np.ascontiguousarray(problem.A, dtype=float)
        b = np.ascontiguousarray(problem.b, dtype=float)
        x_task, null, x = np.empty(n), np.empty(n), np.empty(n)
        scratch = np.empty(kernels.N_SCRATCH)
        # the given QP as it stands: no damping (threshold, λ_max, discrete-time bound 0)
        lam, _, _ = kernels.project(jac, b, -problem.q * w_inv, w_inv, np.ones(n), 0.0, 0.0, 0.0, 0.0,
                                 x_task, self._factor, scratch)
        GH = np.ascontiguousarray(np.column_stack((problem.G, problem.h)), dtype=float)
        lb = np.ascontiguousarray(problem.lb, dtype=float)
        ub = np.ascontiguousarray(problem.ub, dtype=float)
        if not math.isnan(lam):
            kernels.null_vector(jac, w_inv, self._factor, null, scratch)
            accepted, feasible, *_ = kernels.structural_solve(jac, b, x_task, null, GH, lb, ub, x)
            if feasible and accepted:
                return BackendResult(x, True, "solved (nullspace)", time.perf_counter() - t0)
        res = self.general.solve(problem)
        return res._replace(status=f"{res.status} ({self.general.name}: nullspace found none)",
                            solve_time_s=time.perf_counter() - t0)


def make_backend(name: str, config: QPConfig | None = None) -> Backend:
    """The backend called ``name``: "nullspace" (the structural solve), "proxsuite"
    (warm-started ProxSuite dense), "daqp" (DAQP's own API) or any other qpsolvers
    solver installed here.

    Raises:
        UnknownSolverError: the name is not available; the error lists what is.
    """
    if name == "nullspace":
        return NullspaceBackend(config)
    if name == "proxsuite":
        return ProxsuiteBackend(config)
    if name == "daqp":
        return DaqpBackend(config)
    return QpsolversBackend(name, config)
