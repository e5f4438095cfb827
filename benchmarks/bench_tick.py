"""The cost of one tick: every resolver and QP backend, the floor under them, pink
on the same robot, and a 60 s real-time check.

    python benchmarks/bench_tick.py                       # defaults below
    python benchmarks/bench_tick.py --scenario man_machine_yaw --realtime 10

Writes ``benchmarks/results/tick.json`` and ``tick.md`` (``--out``). Times in µs,
measured with ``time.perf_counter`` around one ``resolver.step`` (kinematics, distances,
criteria, resolution) inside the closed-loop simulation, after a warm-up run of the same
scenario. Garbage collection stays on, as in a real loop.

* ``gp-sa``, ``gp``; ``qp`` with every backend with the shortcut off (so the backend is
  called every tick and its cost is visible), and ``qp (production)`` — ProxSuite with
  the shortcut on, the library's default.
* The floor: pinocchio's kinematics alone (``robot.update`` + ``robot.jacobian`` on the
  same postures), and the wall time of the QP backend call, so the cost of our Python
  around them is visible as a ratio.
* pink (``pip install ".[bench]"``): ``solve_ik`` with the handle frame task as an
  equality constraint plus ``ConfigurationLimit`` and ``VelocityLimit``, on the
  postures and twists of our qp run, each backend pink can use; and our ``qp`` on the
  same reduced problem (no criteria, no dampers) for a like-for-like ratio.
* Every timed q̇ is checked against a reference: gradient projection against an
  independent ``numpy.linalg.pinv`` solution, each QP backend against a fresh
  resolver with another exact backend (quadprog, or daqp for quadprog itself).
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


def make(robot: v7.Vishard7, config: v7.Config, kind: str, solver: str | None, shortcut: bool) -> v7.Resolver:
    cfg = config.with_overrides(qp={"shortcut": shortcut}) if kind == "qp" else config
    return v7.make_resolver(robot, cfg, kind=kind, solver=solver)


def timed_runs(robot: v7.Vishard7, config: v7.Config, scenario,
               variants: Sequence[tuple[str, str | None, bool, str]],
               repeats: int) -> list[tuple[SimulationResult, np.ndarray]]:
    """Per variant: its last closed-loop run of ``scenario`` and the tick times [µs] of
    all ``repeats`` runs. A warm-up run of each variant comes first; then the variants
    run in turn, ``repeats`` rounds (fresh resolver each run), so a slow spell of the
    machine spreads over all variants instead of landing on one."""
    for kind, solver, shortcut, _ in variants:
        v7.simulate(robot, make(robot, config, kind, solver, shortcut), scenario, config=config)
    last: list[SimulationResult | None] = [None] * len(variants)
    ticks: list[list[np.ndarray]] = [[] for _ in variants]
    for _ in range(repeats):
        for i, (kind, solver, shortcut, _label) in enumerate(variants):
            last[i] = v7.simulate(robot, make(robot, config, kind, solver, shortcut), scenario, config=config)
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


def reference_qp(robot: v7.Vishard7, config: v7.Config, result: SimulationResult, solver: str,
                 ticks: Sequence[int]) -> float:
    """Largest |q̇ − q̇_ref|∞ against a fresh QP resolver with another exact backend,
    on the same postures and twists (ticks relaxed in either are skipped)."""
    names = available_solvers()
    ref_solver = "quadprog" if solver != "quadprog" and "quadprog" in names else "daqp"
    reference = make(robot, config, "qp", ref_solver, shortcut=False)
    lg = result.log
    worst = 0.0
    for k in ticks:
        if lg["relaxed"][k]:
            continue
        out = reference.step(lg["q"][k], lg["twist"][k])
        if not out.relaxed:
            worst = max(worst, float(np.abs(out.qdot - lg["qdot"][k]).max()))
    return worst


def kinematics_floor(robot: v7.Vishard7, qs: np.ndarray) -> np.ndarray:
    """Time of ``robot.update(q)`` + ``robot.jacobian()`` per posture [µs]."""
    clock = time.perf_counter
    out = np.empty(len(qs))
    for k, q in enumerate(qs):
        t0 = clock()
        robot.update(q)
        robot.jacobian()
        out[k] = (clock() - t0) * 1e6
    return out


def proxsuite_own_times(robot: v7.Vishard7, config: v7.Config, qs: np.ndarray,
                        twists: np.ndarray) -> dict[str, Any]:
    """ProxSuite's own reported ``run_time`` (setup + solve, its C++ timers) [µs] for the
    QP of each (q, twist), shortcut off, warm-started as in the resolver."""
    resolver = make(robot, config, "qp", "proxsuite", shortcut=False)
    backend = resolver.backend
    out = []
    for q, w in zip(qs, twists):
        for qp in backend._solvers.values():  # objects made by the backend: turn its timers on
            qp.settings.compute_timings = True
        resolver.step(q, w)
        qp = backend._solvers.get((robot.nv, 6, resolver.last_problem.G.shape[0]))
        if qp is not None and qp.settings.compute_timings:
            out.append(qp.results.info.run_time)
    return percentiles(np.asarray(out))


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
    from pink.limits import ConfigurationLimit, VelocityLimit
    from pink.tasks import FrameTask

    model = robot.model
    frame = model.frames[robot.frame_id].name
    configuration = pink.Configuration(model, model.createData(), qs[0])
    task = FrameTask(frame, position_cost=1.0, orientation_cost=1.0)
    limits = [ConfigurationLimit(model), VelocityLimit(model, robot.v_max)]
    clock = time.perf_counter
    out = np.empty(len(qs))
    worst = 0.0
    for k in range(-50, len(qs)):  # 50 warm-up ticks
        q, w = qs[max(k, 0)], twists[max(k, 0)]
        t0 = clock()
        configuration.update(q)
        pose = configuration.get_transform_frame_to_world(frame)
        # the twist is world-aligned at the frame origin: a left translation and rotation
        target = pin.SE3(pin.exp3(w[3:] * dt) @ pose.rotation, pose.translation + w[:3] * dt)
        task.set_target(target)
        qdot = pink.solve_ik(configuration, [], dt, solver=solver, constraints=[task], limits=limits,
                             safety_break=False)
        elapsed = (clock() - t0) * 1e6
        if k >= 0:
            out[k] = elapsed
            jac = configuration.get_frame_jacobian(frame)  # LOCAL
            rot = pose.rotation
            v = jac @ qdot
            world = np.concatenate((rot @ v[:3], rot @ v[3:]))
            worst = max(worst, float(np.abs(world - w).max()))
    stats = percentiles(out)
    stats["first_order_task_residual"] = worst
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


def run(scenario_name: str, solvers: Sequence[str], realtime: float, with_pink: bool,
        config: v7.Config | None = None, verify_every: int = 10, repeats: int = 3) -> dict[str, Any]:
    """Every measurement; returns the JSON payload."""
    config = config or v7.Config()
    robot = v7.Vishard7()
    scenario = v7.scenarios.get(scenario_name)
    rows = []
    variants: list[tuple[str, str | None, bool, str]] = [("gp-sa", None, False, "gp-sa"), ("gp", None, False, "gp")]
    variants += [("qp", s, False, f"qp ({s}, every tick)") for s in solvers]
    variants.append(("qp", "proxsuite", True, "qp (production: proxsuite + shortcut)"))
    qp_states = floor_qs = None
    for (kind, solver, shortcut, label), (result, tick_us) in zip(
            variants, timed_runs(robot, config, scenario, variants, repeats)):
        lg = result.log
        ticks = range(0, lg["t"].size, verify_every)
        if kind == "qp":
            error = reference_qp(robot, config, result, solver or "proxsuite", ticks)
            if qp_states is None:
                qp_states = (lg["q"].copy(), lg["twist"].copy())
        else:
            error = reference_gp(robot, result, ticks)
            floor_qs = lg["q"]
        row = {"variant": label, "resolver": kind, "solver": solver or "none", "shortcut": shortcut,
               **percentiles(tick_us), "verified_max_error": error, "verified": error <= VERIFY_TOL,
               "relaxed_ticks": int(lg["relaxed"].sum()),
               "backend_calls": int(np.sum(lg["solve_us"] > 0)) if kind == "qp" else 0}
        solve = lg["solve_us"][lg["solve_us"] > 0] if kind == "qp" else np.zeros(0)
        row["backend_us_median"] = float(np.median(solve)) if solve.size else None
        rows.append(row)
        print(f"  {label:45s} median {row['median']:7.1f} p99 {row['p99']:7.1f} µs  "
              f"verified {error:.1e}", file=sys.stderr)

    kin = percentiles(kinematics_floor(robot, floor_qs))
    own = proxsuite_own_times(robot, config, *qp_states) if "proxsuite" in solvers else None
    payload: dict[str, Any] = {"environment": common.environment(), "scenario": scenario_name,
                               "ticks": int(len(floor_qs)), "repeats": repeats, "rows": rows,
                               "kinematics_floor": kin, "proxsuite_own_run_time": own}

    # the like-for-like problem of pink: handle task + joint limits, no criteria, no dampers
    bare = config.with_overrides(criteria={"k_sa": 0.0, "k_ca": 0.0})
    states_q, states_w = qp_states
    bare_rows = []
    for solver, shortcut in (("proxsuite", False), ("daqp", False), ("proxsuite", True)):
        if solver not in available_solvers():
            continue
        resolver = v7.make_resolver(robot, bare.with_overrides(qp={"shortcut": shortcut}), kind="qp",
                                    solver=solver, pairs=())
        us = np.empty(len(states_q))
        for k in range(-50, len(states_q)):
            t0 = time.perf_counter()
            resolver.step(states_q[max(k, 0)], states_w[max(k, 0)])
            if k >= 0:
                us[k] = (time.perf_counter() - t0) * 1e6
        label = "qp (production: proxsuite + shortcut)" if shortcut else f"qp ({solver}, every tick)"
        bare_rows.append({"variant": f"{label} on pink's problem", "solver": solver, "shortcut": shortcut,
                          **percentiles(us)})
    payload["same_problem_ours"] = bare_rows
    if with_pink:
        try:
            import pink  # noqa: F401
        except ImportError:
            payload["pink"] = None
            print("  pink is not installed (pip install '.[bench]'): skipped", file=sys.stderr)
        else:
            pink_rows = []
            for solver in pink_solvers():
                stats = time_pink(robot, states_q, states_w, config.simulation.dt, solver)
                pink_rows.append({"variant": f"pink ({solver})", "solver": solver, **stats})
                print(f"  pink ({solver}): median {stats['median']:.1f} µs", file=sys.stderr)
            payload["pink"] = pink_rows
            fastest = min(pink_rows, key=lambda r: r["median"])
            ours = {r["variant"]: r for r in rows}["qp (production: proxsuite + shortcut)"]
            payload["ratios"] = {
                "pink_fastest": fastest["variant"],
                "pink_fastest_median_us": fastest["median"],
                "pink_over_our_qp_production": fastest["median"] / ours["median"],
                "pink_over_our_qp_same_problem": fastest["median"] / min(
                    r["median"] for r in bare_rows if not r["shortcut"]),
                "pink_over_our_qp_same_problem_production": fastest["median"] / min(
                    r["median"] for r in bare_rows if r["shortcut"]),
            }
    if realtime > 0:
        payload["realtime"] = [realtime_check(robot, config, "qp", "proxsuite", realtime),
                               realtime_check(robot, config, "gp", None, realtime)]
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
    """The report: tick table, floor, pink, ratios, real-time check."""
    lines = [f"# Cost of one tick ({payload['scenario']}, {payload['ticks']} ticks x {payload['repeats']} runs)\n",
             common.environment_markdown(payload["environment"]),
             "Times in µs per tick (one `resolver.step`: kinematics, distances, criteria, resolution), after a "
             "warm-up run; the variants' runs are taken in turn. `backend` is the median wall time of the QP backend call on ticks that call it. "
             "`verified` compares every 10th q̇ with a reference solution (max |Δq̇|∞).\n",
             "| variant | median | p90 | p99 | max | backend | verified (max error) | relaxed ticks |",
             "|---|---|---|---|---|---|---|---|"]
    for r in payload["rows"]:
        lines.append(f"| {r['variant']} | {_f(r['median'])} | {_f(r['p90'])} | {_f(r['p99'])} | {_f(r['max'])} | "
                     f"{_f(r['backend_us_median'])} | {_f(r['verified'])} ({r['verified_max_error']:.1e}) | "
                     f"{r['relaxed_ticks']} |")
    k = payload["kinematics_floor"]
    lines += ["", f"Floor: pinocchio kinematics alone (`robot.update` + `robot.jacobian`): median {_f(k['median'])} "
              f"µs, p99 {_f(k['p99'])} µs."]
    own = payload.get("proxsuite_own_run_time")
    if own:
        lines += [f"ProxSuite's own reported run time (setup + solve, its C++ timers, solver every tick): median "
                  f"{_f(own['median'])} µs, p99 {_f(own['p99'])} µs; the rest of its `backend` wall time is the "
                  "Python/pybind11 call."]
    lines += [""]
    rows = list(payload.get("same_problem_ours") or []) + list(payload.get("pink") or [])
    if rows:
        lines += ["Pink's problem (handle task as equality, configuration and velocity limits, no criteria, no "
                  "dampers), on the postures and twists of our qp run:", "",
                  "| variant | median | p90 | p99 | max |", "|---|---|---|---|---|"]
        for r in rows:
            lines.append(f"| {r['variant']} | {_f(r['median'])} | {_f(r['p90'])} | {_f(r['p99'])} | {_f(r['max'])} |")
    ratios = payload.get("ratios")
    if ratios:
        lines += ["", f"Fastest pink: {ratios['pink_fastest']} ({_f(ratios['pink_fastest_median_us'])} µs). "
                  f"Speed-up of ours over it (pink median / ours): production qp (full problem) "
                  f"{ratios['pink_over_our_qp_production']:.2f}x; on pink's problem, solver every tick "
                  f"{ratios['pink_over_our_qp_same_problem']:.2f}x, production "
                  f"{ratios['pink_over_our_qp_same_problem_production']:.2f}x."]
    for rt in payload.get("realtime") or []:
        lines += ["", f"Real-time check, {rt['resolver']} ({rt['solver']}): {rt['ticks']} ticks ({rt['seconds']:g} s "
                  f"simulated); {rt['over_budget']} over 1 ms ({100 * rt['fraction_over_budget']:.3f} %), worst "
                  f"{_f(rt['worst_us'])} µs, p99.9 {_f(rt['p999_us'])} µs, median {_f(rt['median_us'])} µs."]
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
    parser.add_argument("--out", default=str(common.RESULTS), help="results folder")
    args = parser.parse_args(argv)
    solvers = args.solvers or list(available_solvers())
    unknown = sorted(set(solvers) - set(available_solvers()))
    if unknown:
        parser.error(f"unknown or unavailable solvers {unknown}; available: {', '.join(available_solvers())}")
    if args.realtime < 0 or math.isnan(args.realtime):
        parser.error("--realtime must be >= 0 seconds")
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    payload = run(args.scenario, solvers, args.realtime, not args.no_pink, repeats=args.repeats)
    out = Path(args.out)
    common.write_json(out / "tick.json", payload)
    report = markdown(payload)
    (out / "tick.md").write_text(report)
    print(report)
    bad = [r["variant"] for r in payload["rows"] if not r["verified"]]
    if bad:
        print(f"q̇ not verified for {bad}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
