"""The cost of one tick: every resolver and QP backend, on the paper's scenarios and on
a hard random sweep, against pink, with a 60 s real-time check and the start-up cost.

    python benchmarks/bench_tick.py                       # defaults below
    python benchmarks/bench_tick.py --scenario man_machine_yaw --realtime 10 --sweep-runs 5

Writes ``benchmarks/results/tick.json`` and ``tick.md`` (``--out``). Times in µs,
measured with ``time.perf_counter`` around one ``resolver.step`` (kinematics, distances,
criteria, resolution) inside the closed-loop simulation, after a warm-up run of the same
scenario. Garbage collection stays on, as in a real loop.

* ``gp-sa``, ``gp``; ``qp (nullspace)``, the library's default (the structural solve
  on every tick it settles; relaxed ticks go to DAQP); and ``qp`` with every general
  backend called on every tick's QP, so its own cost is visible (``backend``).
* The hard sweep: the first ``--sweep-runs`` cases of ``bench_compare.py``'s random
  sweep (starts near limits, outside a limit, near the wrist singularity, motions into
  the obstacles), median, p99, p99.9 and max over all ticks, and over relaxed ticks
  alone.
* The floor: pinocchio's kinematics alone (``robot.jacobian_at`` on the same postures,
  the one pinocchio call of a compiled tick).
* pink (``pip install ".[bench]"``): ``solve_ik`` with the handle frame task as an
  equality constraint plus ``ConfigurationLimit`` and ``VelocityLimit``, on the
  postures and twists of our qp runs (scenario and sweep), each backend pink can use;
  and our ``qp`` on the same reduced problem (no criteria, no dampers).
* Start-up: import, resolver construction (numba's compiled kernels loaded from their
  cache, or compiled when the cache is empty) and the first tick, in a fresh process.
* Every timed q̇ is checked against an independent solve: gradient projection against
  ``numpy.linalg.pinv``; each QP variant is replayed on the same states by a fresh
  resolver of the same kind (same q̇: deterministic) whose ``last_problem`` is solved
  by quadprog (daqp for quadprog itself), every 10th tick.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

import vishard7_qp as v7  # noqa: E402
from vishard7_qp import kernels as K  # noqa: E402
from vishard7_qp.config import available_solvers  # noqa: E402
from vishard7_qp.simulation import SimulationResult  # noqa: E402

#: Largest accepted |q̇ − q̇_ref|∞ between a timed tick and its reference [rad/s, m/s].
VERIFY_TOL = 1e-5
#: The real-time budget of one tick at 1 kHz [µs].
BUDGET_US = 1000.0


def percentiles(us: np.ndarray) -> dict[str, float]:
    """median, p90, p99 and max of tick times [µs]."""
    return {"median": float(np.median(us)), "p90": float(np.percentile(us, 90)),
            "p99": float(np.percentile(us, 99)), "max": float(us.max()), "ticks": int(us.size)}


def make(robot: v7.Vishard7, config: v7.Config, kind: str, solver: str | None) -> v7.Resolver:
    return v7.make_resolver(robot, config, kind=kind, solver=solver)


def timed_runs(robot: v7.Vishard7, config: v7.Config, scenario,
               variants: Sequence[tuple[str, str | None, str]],
               repeats: int) -> list[tuple[SimulationResult, np.ndarray]]:
    """Per variant: its last closed-loop run of ``scenario`` and the tick times [µs] of
    all ``repeats`` runs. A warm-up run of each variant comes first; then the variants
    run in turn, ``repeats`` rounds (fresh resolver each run), so a slow spell of the
    machine spreads over all variants instead of landing on one."""
    for kind, solver, _ in variants:
        v7.simulate(robot, make(robot, config, kind, solver), scenario, config=config)
    last: list[SimulationResult | None] = [None] * len(variants)
    ticks: list[list[np.ndarray]] = [[] for _ in variants]
    for _ in range(repeats):
        for i, (kind, solver, _label) in enumerate(variants):
            last[i] = v7.simulate(robot, make(robot, config, kind, solver), scenario, config=config)
            ticks[i].append(last[i].log["tick_us"])
    return [(r, np.concatenate(t)) for r, t in zip(last, ticks)]


def reference_gp(robot: v7.Vishard7, result: SimulationResult, ticks: Sequence[int]) -> float:
    """Largest |q̇ − q̇_ref|∞ with q̇_ref = J⁺ω + (I − J⁺J) q̇₀ from numpy's pinv (W = I)
    and an independent pinocchio Jacobian; damped (DLS) ticks are skipped."""
    model, data = robot.model, robot.model.createData()
    lg = result.log
    worst = 0.0
    for k in ticks:
        if lg["damped"][k]:
            continue
        q = lg["q"][k]
        jac = pin.computeFrameJacobian(model, data, q, robot.frame_id, pin.LOCAL_WORLD_ALIGNED)
        pinv = np.linalg.pinv(jac)
        qdot0 = lg["sa_term"][k] + lg["ca_term"][k]
        ref = pinv @ lg["twist"][k] + (np.eye(robot.nv) - pinv @ jac) @ qdot0
        worst = max(worst, float(np.abs(ref - lg["qdot"][k]).max()))
    return worst


def reference_qp(robot: v7.Vishard7, config: v7.Config, results: Sequence[SimulationResult], solver: str,
                 every: int = 10, q0s: Sequence[np.ndarray | None] | None = None) -> float:
    """Largest |q̇ − q̇_ref|∞ of the logged q̇ of ``results`` (runs of a qp resolver with
    ``solver``): each run is replayed in order by a fresh resolver of the same kind, and
    on every ``every``-th tick the problem it solved is solved by an independent exact
    backend (DAQP, quadprog where DAQP gives up; the other way round for DAQP): ``last_problem`` on a hard tick, its
    scaled form (:func:`~vishard7_qp.qp.problem.scale_task`) or soft form
    (:func:`~vishard7_qp.qp.problem.relax`), ρ = 1/λ² on a damped tick,
    ``qp.slack_weight`` on a relaxed one. Skipped: ticks where a level of the priority
    order above the hand gave way (their problem is ``last_problem`` with the rows or
    bounds that level kept) and fallbacks. The replay must give
    the logged q̇ (the resolver is deterministic) and the reference the same."""
    from vishard7_qp.qp.backends import make_backend
    from vishard7_qp.qp.problem import relax, scale_task

    names = available_solvers()
    # DAQP first: quadprog loses up to 0.05 rad/s on the scaled task at its weight 1e6
    # and gives up on the soft problems of damped ticks near λ = 1e-4 (condition number
    # ~1e8); quadprog, the other exact active-set solver, checks what DAQP cannot
    ref_name = "daqp" if solver != "daqp" or "quadprog" not in names else "quadprog"
    reference = make_backend(ref_name, config.qp)
    second = make_backend("quadprog" if ref_name == "daqp" else "daqp", config.qp)
    worst = 0.0
    for result in results:
        resolver = make(robot, config, "qp", solver)
        lg = result.log
        moving = bool(np.isfinite(lg["shoulder"]).all() and np.ptp(lg["shoulder"], axis=0).max() > 0.0)
        previous = None
        for k in range(lg["t"].size):
            obstacles = {"shoulder": (lg["shoulder"][k], lg["shoulder_velocity"][k])} if moving else None
            out = resolver.step(lg["q"][k], lg["twist"][k], obstacles)
            last, previous = previous, out.qdot
            # within one motion a scaled tick adds the least-change term ½μ|q̇ − q̇_last|²_W
            motion = last is not None and resolver._info[K.I_MOTION] != 0.0
            mu = config.qp.change_weight if motion else 0.0
            # skipped: ticks where a level above the hand gave way or the per-tick bound did
            # not fit the limits (their problem is last_problem with other rows or bounds:
            # tests/test_faithful.py checks them level by level) and fallbacks
            if k % every or out.fallback or "gave way" in out.detail or (
                    motion and resolver._info[K.I_RATEBOX] == 0.0 and "scaled task" in out.detail):
                continue
            problem = resolver.last_problem
            scaled = (out.relaxed or out.damped) and "scaled task" in out.detail
            # the scaled task's weight of the tick; the soft task's 1/λ² or slack weight
            rho = out.task_weight if scaled else (1.0 / out.damping**2 if out.damped else config.qp.slack_weight)
            if scaled:  # the scaled task, posed whole in (q̇, s)
                problem = scale_task(problem, rho, mu, last)
            elif out.relaxed or out.damped:  # the soft task
                problem = relax(problem, rho)
            ref = reference.solve(problem)
            if not ref.found:
                ref = second.solve(problem)
            if not ref.found:
                return math.inf
            x = ref.x[:robot.nv]
            worst = max(worst, float(np.abs(x - lg["qdot"][k]).max()),
                        float(np.abs(out.qdot - lg["qdot"][k]).max()))
    return worst


def kinematics_floor(robot: v7.Vishard7, qs: np.ndarray) -> np.ndarray:
    """Time of ``robot.jacobian_at(q)`` per posture [µs]: the pinocchio call of the
    compiled tick (``pinocchio.computeFrameJacobian``)."""
    clock = time.perf_counter
    out = np.empty(len(qs))
    for k, q in enumerate(qs):
        t0 = clock()
        robot.jacobian_at(q)
        out[k] = (clock() - t0) * 1e6
    return out


def pink_solvers() -> list[str]:
    import qpsolvers

    return [s for s in ("daqp", "quadprog", "proxqp", "piqp", "osqp", "clarabel") if s in qpsolvers.available_solvers]


def time_pink(robot: v7.Vishard7, qs: np.ndarray, twists: np.ndarray, dt: float, solver: str) -> dict[str, Any]:
    """pink's solve_ik on each (q, twist): the handle frame task as an equality
    constraint towards pose ⊕ twist·dt, with ConfigurationLimit and VelocityLimit.

    The time covers ``configuration.update(q)`` (pink's kinematics), ``set_target`` and
    ``solve_ik``. Returns the percentiles and the worst |J q̇ − ω|∞ (first-order check).
    """
    import pink
    from pink.exceptions import NoSolutionFound
    from pink.limits import ConfigurationLimit, VelocityLimit
    from pink.tasks import FrameTask

    model = robot.model
    frame = model.frames[robot.frame_id].name
    configuration = pink.Configuration(model, model.createData(), qs[0])
    task = FrameTask(frame, position_cost=1.0, orientation_cost=1.0)
    limits = [ConfigurationLimit(model), VelocityLimit(model, robot.v_max)]
    import logging

    clock = time.perf_counter
    out = np.empty(len(qs))
    worst = 0.0
    failed = 0
    # pink logs a warning on every tick whose posture is outside a limit (sweep starts):
    # silenced, so that neither the log nor pink's times are about logging
    logging.disable(logging.WARNING)
    for k in range(-50, len(qs)):  # 50 warm-up ticks
        q, w = qs[max(k, 0)], twists[max(k, 0)]
        t0 = clock()
        configuration.update(q)
        pose = configuration.get_transform_frame_to_world(frame)
        # the twist is world-aligned at the frame origin: a left translation and rotation
        target = pin.SE3(pin.exp3(w[3:] * dt) @ pose.rotation, pose.translation + w[:3] * dt)
        task.set_target(target)
        try:
            qdot = pink.solve_ik(configuration, [], dt, solver=solver, constraints=[task], limits=limits,
                                 safety_break=False)
        except NoSolutionFound:  # the hard task and the limits conflict (sweep states): pink gives up
            qdot = None
        elapsed = (clock() - t0) * 1e6
        if k >= 0 and qdot is None:
            failed += 1
        if k >= 0:
            out[k] = elapsed
        if qdot is None:
            continue
            jac = configuration.get_frame_jacobian(frame)  # LOCAL
            rot = pose.rotation
            v = jac @ qdot
            world = np.concatenate((rot @ v[:3], rot @ v[3:]))
            worst = max(worst, float(np.abs(world - w).max()))
    logging.disable(logging.NOTSET)
    stats = percentiles(out)
    stats["first_order_task_residual"] = worst
    stats["no_solution"] = failed
    return stats


def realtime_check(robot: v7.Vishard7, config: v7.Config, kind: str, solver: str | None,
                   seconds: float) -> dict[str, Any]:
    """Ticks over ``seconds`` of simulated time (the paper's scenarios in turn, one
    resolver per scenario run): fraction above the 1 ms budget, worst tick."""
    need = int(round(seconds / config.simulation.dt))
    chunks = []
    while sum(c.size for c in chunks) < need:
        for scenario in v7.scenarios.all_scenarios():
            r = v7.make_resolver(robot, config, kind=kind, solver=solver)
            chunks.append(v7.simulate(robot, r, scenario, config=config).log["tick_us"])
    us = np.concatenate(chunks)[:need]
    return {"resolver": kind, "solver": solver or "none", "seconds": seconds, "ticks": int(us.size),
            "over_budget": int((us > BUDGET_US).sum()), "fraction_over_budget": float((us > BUDGET_US).mean()),
            "worst_us": float(us.max()), "p999_us": float(np.percentile(us, 99.9)),
            "median_us": float(np.median(us))}


def hard_sweep(robot: v7.Vishard7, config: v7.Config, runs: int, seed: int) -> list[tuple[Any, np.ndarray]]:
    """The first ``runs`` relevant cases of bench_compare's random sweep (gp-sa comes
    within d_inf there): (scenario, start posture) each."""
    import bench_compare

    cases = []
    screen = config.damper.influence
    for scenario, q0 in bench_compare.candidates(seed, robot, shoulder_share=0.0):  # the cases of earlier figures
        res = v7.simulate(robot, make(robot, config, "gp-sa", None), scenario, config=config, q0=q0)
        if res.log["distance"].min() < screen:
            cases.append((scenario, q0))
        if len(cases) == runs:
            return cases
    raise AssertionError("unreachable")  # pragma: no cover - candidates() is endless


def time_sweep(robot: v7.Vishard7, config: v7.Config, cases: Sequence[tuple[Any, np.ndarray]],
               variants: Sequence[tuple[str, str | None, str]]) -> list[dict[str, Any]]:
    """Every variant on every case (variants in turn per case): tick percentiles over all
    ticks and over relaxed ticks alone, with the runs kept for verification."""
    out = []
    times: list[list[np.ndarray]] = [[] for _ in variants]
    relaxed: list[list[np.ndarray]] = [[] for _ in variants]
    results: list[list[SimulationResult]] = [[] for _ in variants]
    for scenario, q0 in cases:
        for i, (kind, solver, _) in enumerate(variants):
            res = v7.simulate(robot, make(robot, config, kind, solver), scenario, config=config, q0=q0)
            times[i].append(res.log["tick_us"])
            relaxed[i].append(res.log["relaxed"])
            results[i].append(res)
    for i, (kind, solver, label) in enumerate(variants):
        us = np.concatenate(times[i])
        rel = np.concatenate(relaxed[i])
        row = {"variant": label, "resolver": kind, "solver": solver or "none", **percentiles(us),
               "p999": float(np.percentile(us, 99.9)), "over_budget": int((us > BUDGET_US).sum()),
               "relaxed_ticks": int(rel.sum()),
               "relaxed": {**percentiles(us[rel]), "p999": float(np.percentile(us[rel], 99.9))} if rel.any() else None}
        out.append((row, results[i]))
    return out


def startup(cold: bool) -> dict[str, float]:
    """Import, resolver construction and first tick in a fresh process [s]; ``cold``:
    numba's cache in an empty folder (the kernels are compiled)."""
    import json
    import os
    import subprocess
    import tempfile

    code = (
        "import time, json\n"
        "t0 = time.perf_counter()\n"
        "import numpy as np, vishard7_qp as v7\n"
        "t1 = time.perf_counter()\n"
        "robot = v7.Vishard7()\n"
        "r = v7.make_resolver(robot, kind='qp')\n"
        "t2 = time.perf_counter()\n"
        "q, w = robot.posture_from_handle((0.3, 0.1), -1.2), np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.1])\n"
        "t3 = time.perf_counter()\n"
        "r.step(q, w)\n"
        "t4 = time.perf_counter()\n"
        "r.step(q, w)\n"
        "t5 = time.perf_counter()\n"
        "print(json.dumps({'import_s': t1 - t0, 'construct_s': t2 - t1, 'first_tick_s': t4 - t3, "
        "'second_tick_s': t5 - t4, 'warm_up_s': r.warm_up_s}))\n")
    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as tmp:
        if cold:
            env["NUMBA_CACHE_DIR"] = tmp
        done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def bare_qp_times(robot: v7.Vishard7, config: v7.Config, qs: np.ndarray, twists: np.ndarray,
                  solver: str) -> dict[str, Any]:
    """Our qp on pink's problem (handle task, joint limits; no criteria, no dampers)."""
    bare = config.with_overrides(criteria={"k_sa": 0.0, "k_ca": 0.0}, damper={"singularity": False})
    resolver = v7.make_resolver(robot, bare, kind="qp", solver=solver, pairs=())
    us = np.empty(len(qs))
    for k in range(-50, len(qs)):
        t0 = time.perf_counter()
        resolver.step(qs[max(k, 0)], twists[max(k, 0)])
        if k >= 0:
            us[k] = (time.perf_counter() - t0) * 1e6
    return percentiles(us)


def run(scenario_name: str, solvers: Sequence[str], realtime: float, with_pink: bool,
        config: v7.Config | None = None, verify_every: int = 10, repeats: int = 3,
        sweep_runs: int = 20, sweep_seed: int = 7, cold_startup: bool = True) -> dict[str, Any]:
    """Every measurement; returns the JSON payload (``cold_startup``: also time a fresh
    process with an empty numba cache, ~1 min)."""
    config = config or v7.Config()
    robot = v7.Vishard7()
    scenario = v7.scenarios.get(scenario_name)
    rows = []
    variants: list[tuple[str, str | None, str]] = [("gp-sa", None, "gp-sa"), ("gp", None, "gp"),
                                                   ("qp", "nullspace", "qp (nullspace, default)")]
    variants += [("qp", s, f"qp ({s}, every tick)") for s in solvers if s != "nullspace"]
    qp_states = floor_qs = None
    for (kind, solver, label), (result, tick_us) in zip(
            variants, timed_runs(robot, config, scenario, variants, repeats)):
        lg = result.log
        if kind == "qp":
            error = reference_qp(robot, config, [result], solver, verify_every)
            if qp_states is None:
                qp_states = (lg["q"].copy(), lg["twist"].copy())
        else:
            error = reference_gp(robot, result, range(0, lg["t"].size, verify_every))
            floor_qs = lg["q"]
        solve = lg["solve_us"][lg["solve_us"] > 0] if kind == "qp" else np.zeros(0)
        row = {"variant": label, "resolver": kind, "solver": solver or "none",
               **percentiles(tick_us), "verified_max_error": error, "verified": error <= VERIFY_TOL,
               "relaxed_ticks": int(lg["relaxed"].sum()),
               "solve_us_median": float(np.median(solve)) if solve.size else None}
        rows.append(row)
        print(f"  {label:40s} median {row['median']:7.1f} p99 {row['p99']:7.1f} µs  verified {error:.1e}",
              file=sys.stderr)

    kin = percentiles(kinematics_floor(robot, floor_qs))
    payload: dict[str, Any] = {"environment": common.environment(), "scenario": scenario_name,
                               "ticks": int(len(floor_qs)), "repeats": repeats, "rows": rows,
                               "kinematics_floor": kin}

    # the hard sweep: gp and the default qp (relaxed ticks separately)
    sweep_rows = []
    sweep_states = None
    if sweep_runs > 0:
        cases = hard_sweep(robot, config, sweep_runs, sweep_seed)
        sweep_variants = [("gp", None, "gp"), ("qp", "nullspace", "qp (nullspace, default)")]
        for row, results in time_sweep(robot, config, cases, sweep_variants):
            if row["resolver"] == "qp":
                row["verified_max_error"] = reference_qp(robot, config, results, row["solver"], verify_every)
                sweep_states = (np.concatenate([r.log["q"] for r in results]),
                                np.concatenate([r.log["twist"] for r in results]))
            else:
                row["verified_max_error"] = max(reference_gp(robot, r, range(0, r.log["t"].size, verify_every))
                                                for r in results)
            row["verified"] = row["verified_max_error"] <= VERIFY_TOL
            sweep_rows.append(row)
            print(f"  sweep {row['variant']:34s} median {row['median']:7.1f} p99 {row['p99']:7.1f} "
                  f"p99.9 {row['p999']:7.1f} µs", file=sys.stderr)
        payload["sweep"] = {"runs": sweep_runs, "seed": sweep_seed,
                            "ticks": int(sweep_rows[0]["ticks"]), "rows": sweep_rows}

    # like for like: pink's problem, ours and pink's, on the scenario's and the sweep's states
    states = {"scenario": qp_states}
    if sweep_states is not None:
        states["sweep"] = sweep_states
    same = []
    for where, (qs, ws) in states.items():
        same.append({"variant": "qp (nullspace) on pink's problem", "states": where,
                     **bare_qp_times(robot, config, qs, ws, "nullspace")})
    payload["same_problem_ours"] = same
    if with_pink:
        try:
            import pink  # noqa: F401
        except ImportError:
            payload["pink"] = None
            print("  pink is not installed (pip install '.[bench]'): skipped", file=sys.stderr)
        else:
            pink_rows = []
            for where, (qs, ws) in states.items():
                for solver in pink_solvers():
                    stats = time_pink(robot, qs, ws, config.simulation.dt, solver)
                    pink_rows.append({"variant": f"pink ({solver})", "solver": solver, "states": where, **stats})
                    print(f"  pink ({solver}) on {where}: median {stats['median']:.1f} µs", file=sys.stderr)
            payload["pink"] = pink_rows
            ratios = {}
            for where in states:
                fastest = min((r for r in pink_rows if r["states"] == where), key=lambda r: r["median"])
                ours_full = ({r["variant"]: r for r in rows}["qp (nullspace, default)"] if where == "scenario"
                             else {r["variant"]: r for r in sweep_rows}["qp (nullspace, default)"])
                ours_bare = next(r for r in same if r["states"] == where)
                ratios[where] = {"pink_fastest": fastest["variant"], "pink_fastest_median_us": fastest["median"],
                                 "over_our_qp": fastest["median"] / ours_full["median"],
                                 "over_our_qp_on_pinks_problem": fastest["median"] / ours_bare["median"]}
            payload["ratios"] = ratios
    if realtime > 0:
        payload["realtime"] = [realtime_check(robot, config, "qp", "nullspace", realtime),
                               realtime_check(robot, config, "gp", None, realtime)]
    payload["startup"] = {"cached": startup(cold=False), "cold": startup(cold=True) if cold_startup else None}
    return payload


def _f(x: Any) -> str:
    if x is None:
        return "–"
    if isinstance(x, bool):
        return "yes" if x else "NO"
    if isinstance(x, float):
        return f"{x:.1f}" if abs(x) >= 0.1 or x == 0 else f"{x:.1e}"
    return str(x)


def markdown(payload: dict[str, Any]) -> str:
    """The report: tick tables (scenario, sweep), floor, pink, ratios, real-time check,
    start-up."""
    lines = [f"# Cost of one tick ({payload['scenario']}, {payload['ticks']} ticks x {payload['repeats']} runs)\n",
             common.environment_markdown(payload["environment"]),
             "Times in µs per tick (one `resolver.step`: kinematics, distances, criteria, resolution), after a "
             "warm-up run; the variants' runs are taken in turn. `solve` is the median wall time of the QP "
             "solve on the ticks of the variant (the structural solve inside the compiled tick for "
             "`nullspace`; the backend call for the others, which are called on every tick). `verified`: the "
             "largest |Δq̇|∞ against an independent solve (every 10th tick).\n",
             "| variant | median | p90 | p99 | max | solve | verified (max error) | relaxed ticks |",
             "|---|---|---|---|---|---|---|---|"]
    for r in payload["rows"]:
        lines.append(f"| {r['variant']} | {_f(r['median'])} | {_f(r['p90'])} | {_f(r['p99'])} | {_f(r['max'])} | "
                     f"{_f(r['solve_us_median'])} | {_f(r['verified'])} ({r['verified_max_error']:.1e}) | "
                     f"{r['relaxed_ticks']} |")
    k = payload["kinematics_floor"]
    lines += ["", f"Floor: pinocchio's kinematics alone (`robot.jacobian_at`, the Jacobian the compiled tick takes): median {_f(k['median'])} "
              f"µs, p99 {_f(k['p99'])} µs.", ""]
    sweep = payload.get("sweep")
    if sweep:
        lines += [f"## Hard random sweep ({sweep['runs']} runs of bench_compare's sweep, seed {sweep['seed']}, "
                  f"{sweep['ticks']} ticks)", "",
                  "| variant | median | p99 | p99.9 | max | ticks > 1 ms | relaxed ticks | relaxed: median | "
                  "relaxed: p99 | relaxed: max | verified (max error) |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in sweep["rows"]:
            rel = r["relaxed"] or {}
            lines.append(f"| {r['variant']} | {_f(r['median'])} | {_f(r['p99'])} | {_f(r['p999'])} | "
                         f"{_f(r['max'])} | {r['over_budget']} | {r['relaxed_ticks']} | {_f(rel.get('median'))} | "
                         f"{_f(rel.get('p99'))} | {_f(rel.get('max'))} | {_f(r['verified'])} "
                         f"({r['verified_max_error']:.1e}) |")
        lines += [""]
    rows = list(payload.get("same_problem_ours") or []) + list(payload.get("pink") or [])
    if rows:
        lines += ["## Pink's problem", "", "Handle task as equality, configuration and velocity limits, no "
                  "criteria, no dampers, on the postures and twists of our qp runs:", "",
                  "| variant | states | median | p90 | p99 | max | no solution |", "|---|---|---|---|---|---|---|"]
        for r in rows:
            lines.append(f"| {r['variant']} | {r['states']} | {_f(r['median'])} | {_f(r['p90'])} | {_f(r['p99'])} | "
                         f"{_f(r['max'])} | {r.get('no_solution', '–')} |")
    for where, ratio in (payload.get("ratios") or {}).items():
        lines += ["", f"On the {where} states, fastest pink: {ratio['pink_fastest']} "
                  f"({_f(ratio['pink_fastest_median_us'])} µs); pink median / ours: our full qp "
                  f"{ratio['over_our_qp']:.1f}x, our qp on pink's problem {ratio['over_our_qp_on_pinks_problem']:.1f}x."]
    for rt in payload.get("realtime") or []:
        lines += ["", f"Real-time check, {rt['resolver']} ({rt['solver']}): {rt['ticks']} ticks ({rt['seconds']:g} s "
                  f"simulated); {rt['over_budget']} over 1 ms ({100 * rt['fraction_over_budget']:.3f} %), worst "
                  f"{_f(rt['worst_us'])} µs, p99.9 {_f(rt['p999_us'])} µs, median {_f(rt['median_us'])} µs."]
    st = payload.get("startup")
    if st:
        lines += ["", "Start-up in a fresh process [s] (import `vishard7_qp`; `Vishard7()` + `make_resolver(kind='qp')`, "
                  "which loads or compiles the kernels; the first `step`):", "",
                  "| numba cache | import | construction | of which kernels | first tick | second tick |",
                  "|---|---|---|---|---|---|"]
        for name, t in (("filled", st["cached"]), ("empty (compiles)", st["cold"])):
            if t is None:
                continue
            lines.append(f"| {name} | {t['import_s']:.2f} | {t['construct_s']:.2f} | {t['warm_up_s']:.2f} | "
                         f"{t['first_tick_s'] * 1e6:.0f} µs | {t['second_tick_s'] * 1e6:.0f} µs |")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="machine_machine_translation", choices=v7.scenarios.names())
    parser.add_argument("--solvers", nargs="+", default=None,
                        help=f"QP backends (default: all available: {', '.join(available_solvers())})")
    parser.add_argument("--realtime", type=float, default=60.0,
                        help="seconds of simulated ticks for the real-time check (0: skip; default 60)")
    parser.add_argument("--repeats", type=int, default=3,
                        help="timed runs per variant, taken in turn with the others (default 3)")
    parser.add_argument("--no-pink", action="store_true", help="skip pink")
    parser.add_argument("--sweep-runs", type=int, default=20,
                        help="cases of the hard random sweep (0: skip; default 20)")
    parser.add_argument("--sweep-seed", type=int, default=7, help="seed of the hard sweep (default 7)")
    parser.add_argument("--quick", action="store_true",
                        help="a first look in under a minute: the default qp, gp and gp-sa only, one repeat, "
                             "3 sweep cases, no pink, no real-time check, no empty-cache start-up")
    parser.add_argument("--out", default=str(common.RESULTS),
                        help="results folder (default: results/bench/, untracked; the committed ones: "
                             "benchmarks/results)")
    args = parser.parse_args(argv)
    if args.quick:
        args.solvers = args.solvers or ["nullspace"]
        args.repeats, args.realtime, args.no_pink = 1, 0.0, True
        args.sweep_runs = min(args.sweep_runs, 3)
    solvers = args.solvers or list(available_solvers())
    unknown = sorted(set(solvers) - set(available_solvers()))
    if unknown:
        parser.error(f"unknown or unavailable solvers {unknown}; available: {', '.join(available_solvers())}")
    if args.realtime < 0 or math.isnan(args.realtime):
        parser.error("--realtime must be >= 0 seconds")
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    if args.sweep_runs < 0:
        parser.error("--sweep-runs must be >= 0")
    payload = run(args.scenario, solvers, args.realtime, not args.no_pink, repeats=args.repeats,
                  sweep_runs=args.sweep_runs, sweep_seed=args.sweep_seed, cold_startup=not args.quick)
    out = Path(args.out)
    common.write_json(out / "tick.json", payload)
    report = markdown(payload)
    (out / "tick.md").write_text(report)
    print(report)
    bad = [r["variant"] for r in payload["rows"] + (payload.get("sweep") or {}).get("rows", []) if not r["verified"]]
    if bad:
        print(f"q̇ not verified for {bad}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
