"""The moving operator: random runs with the operator's shoulder wandering next to link 4.

    python benchmarks/bench_moving.py --runs 3000 --jobs 2          # ~20 min on 2 cores
    python benchmarks/bench_moving.py --runs 50 --seed 3 --still    # the same starts, shoulder still

Each run (:func:`vishard7_qp.scenarios.random_moving_operator`): link 4 starts within
15 cm of the forearm, the shoulder wanders on a smooth path of up to 0.3 m/s per axis, the
handle is commanded towards the shoulder, the column or out of reach (half with a yaw),
for 4 s at 1 kHz in closed loop (twist = feed-forward + pose gain x error). Measured per
run, independently of the resolver's own numbers:

* the clearance by coal on the URDF's shapes (the forearm capsule at the shoulder's
  position of that tick) on every tick whose model distance is within 8 cm, and every 10th;
* ticks where no q̇ within the joint speed and limit bounds meets every clearance row:
  an LP (scipy's HiGHS) on the tick's own rows, run on every tick whose status says the
  safety level gave way, and on every tick that ends below d_s − 1 mm;
* the per-tick change of q̇ (p99.9 exact, from every change above 0.01 kept per run), the
  handle's motion off its command where standing still met every row (and, apart, where
  it did not: pushed aside as far as the safety level needs; and apart again the ticks
  where standing still met every row but the per-tick bound, above the hand, left no q̇ on
  the command's segment: braking after a push), whether the hard problem
  was feasible and solved exactly, q6 crossings, NaN and exceptions, and the statuses.

Writes ``moving.json.gz`` / ``moving.md`` (``--out``; default ``results/bench/``).
"""

from __future__ import annotations

import argparse
import collections
import gzip
import json
import math
import sys
import tomllib
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

import vishard7_qp as v7  # noqa: E402

#: A run fails the safety figure below d_s minus this [m].
SAFETY_TOLERANCE = 1e-3
#: The per-tick change of q̇ counted exactly [rad/s or m/s] (the p99.9 target; a change
#: at the bound, to rounding, is not over it).
CHANGE_LIMIT = 0.05 * (1.0 + 1e-9)
#: Changes above this are kept per run, so that p99.9 over all ticks is exact.
TAIL = 0.01
#: The largest per-tick change allowed on any tick [rad/s or m/s].
JUMP_LIMIT = 0.5


def no_safe_velocity(problem: Any, rows: int) -> bool:
    """True when no q̇ within the limit bounds (speed limits included, no per-tick bound)
    meets the first ``rows`` (clearance) rows G q̇ ≤ h: the LP finds none."""
    from scipy.optimize import linprog

    G, h = problem.G[:rows], problem.h[:rows]
    active = np.isfinite(h)
    if not active.any():
        return False
    res = linprog(np.zeros(G.shape[1]), A_ub=G[active], b_ub=h[active] + 1e-9,
                  bounds=list(zip(problem.lb, problem.ub)), method="highs")
    return res.status == 2  # infeasible


def run_case(args: tuple[int, int, bool, dict]) -> dict[str, Any]:
    """One random run (seed, index): its figures (see the module's docstring)."""
    import pinocchio as pin

    from vishard7_qp.scenarios import random_moving_operator
    from vishard7_qp.simulation import off_segment
    from vishard7_qp.vishard7.clearance import CoalClearance

    seed, index, still, config_dict = args
    robot = v7.Vishard7()
    rng = np.random.default_rng([seed, index])
    scenario, q = random_moving_operator(rng, index, robot=robot)
    config = v7.Config.from_dict(config_dict)
    safety = config.damper.safety
    row = {"name": scenario.name, "exception": None}
    try:
        resolver = v7.make_resolver(robot, config)
        qp_kind = config.resolver.kind == "qp"
        # the rows the LP reads: the QP's own; for gradient projection a QP built beside it
        rows_of = resolver if qp_kind else v7.make_resolver(robot, config.with_overrides(resolver={"kind": "qp"}))
        checker = CoalClearance(robot)
        model, data, fid = robot.model, robot.model.createData(), robot.frame_id
        pin.framesForwardKinematics(model, data, q)
        p0, r0 = data.oMf[fid].translation.copy(), data.oMf[fid].rotation.copy()
        dt, gain = resolver.dt, config.simulation.pose_gain
        base = robot.geometry.shoulder
        clearance_rows = sum(p.witness_count for p in resolver.pairs)
        ticks = int(round(scenario.duration / dt))
        twist = np.empty(6)
        last = None
        changes = np.zeros(ticks)
        statuses: collections.Counter = collections.Counter()
        min_coal = math.inf
        worst_tick = -1
        unsafe_ticks = infeasible_ticks = gave_way = 0
        pushed = 0.0
        unverified = 0
        off_lin = off_ang = 0.0
        kept_lin = kept_ang = 0.0  # the same where the hand's level kept the segment
        rest_lin = rest_ang = 0.0  # the same where q̇ = 0 met every level above the hand
        box = config.qp.max_qdot_change if qp_kind else 0.0
        braking = 0
        inexact_feasible = 0
        nan = False
        q6 = [q[5]]
        resolver.reset()
        for k in range(ticks):
            t = k * dt
            ref = scenario.reference(t, p0, r0)
            pin.framesForwardKinematics(model, data, q)
            pose = data.oMf[fid]
            twist[:3] = ref.linear + gain * (ref.position - pose.translation)
            twist[3:] = ref.angular + gain * pin.log3(ref.rotation @ pose.rotation.T)
            obstacles = scenario.obstacles(t, base)
            if still:
                obstacles = {"shoulder": (obstacles["shoulder"][0] * 0 + np.array(base) +
                                          np.array(scenario.shoulder_offset), np.zeros(2))}
            out = resolver.step(q, twist, obstacles)
            qd = out.qdot
            if not np.all(np.isfinite(qd)):
                nan = True
                break
            statuses[out.detail.split(" (")[0] if out.detail.startswith("solved") else out.detail] += 1
            # q̇ = 0 within the per-tick bound from the last q̇ (QP): with the rows, every level above the hand
            in_box = last is None or box <= 0.0 or float(np.abs(last).max()) <= box * (1.0 + 1e-9)
            if last is not None:
                changes[k] = float(np.abs(qd - last).max())
            last = qd.copy()
            handle = pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED) @ qd
            if out.standstill_allowed or not qp_kind:  # gradient projection: every tick
                lin, ang = off_segment(handle[:3], twist[:3]), off_segment(handle[3:], twist[3:])
                off_lin, off_ang = max(off_lin, lin), max(off_ang, ang)
                if in_box:
                    rest_lin, rest_ang = max(rest_lin, lin), max(rest_ang, ang)
                if "hand" in out.detail:  # no q̇ on the segment within the per-tick bound
                    braking += 1
                else:
                    kept_lin, kept_ang = max(kept_lin, lin), max(kept_ang, ang)
            else:  # a violated row: the handle pushed aside as far as the safety level needs
                pushed = max(pushed, off_segment(handle[:3], twist[:3]))
            if out.hard_feasible and not out.detail.startswith("solved"):
                inexact_feasible += 1
            level1 = "safety" in out.detail
            q_tick, q = q, q + dt * qd
            q6.append(q[5])
            # the clearance reached after the step, at the shoulder of the next tick
            shoulder = tuple(scenario.obstacles(t + dt, base)["shoulder"][0]) if not still else \
                tuple(obstacles["shoulder"][0])
            near = min(out.distances) < 0.08 or k % 10 == 0
            d = min(checker.distances(q, shoulder)) if near else math.inf
            if d < min_coal:
                min_coal, worst_tick = d, k
            below = d < safety - SAFETY_TOLERANCE
            if level1 or below:
                # the tick's rows with the limit bounds only (no per-tick bound)
                if not qp_kind:
                    rows_of.step(q_tick, twist, obstacles)  # the rows at the tick's state
                none = no_safe_velocity(rows_of._problem(rate_box=False), clearance_rows)
                infeasible_ticks += int(none)
                gave_way += int(level1)
                if below:
                    unsafe_ticks += 1
                    unverified += int(not none)
        q6 = np.array(q6)
        crossings = int(np.sum(np.diff(np.sign(q6)) != 0) + np.sum(np.diff(np.sign(q6 - math.pi)) != 0))
        row.update({
            "min_clearance_coal": min_coal, "worst_tick": worst_tick,
            "ticks_below_safety": unsafe_ticks, "ticks_below_safety_feasible": unverified,
            "ticks_no_safe_velocity": infeasible_ticks, "max_pushed_linear": pushed,
            "ticks_safety_gave_way": gave_way,
            "max_qdot_change": float(changes.max()), "qdot_changes_over_limit": int((changes > CHANGE_LIMIT).sum()),
            "qdot_changes": ticks - 1, "qdot_change_tail": sorted(changes[changes > TAIL].tolist()),
            "max_uncommanded_linear": off_lin, "max_uncommanded_angular": off_ang,
            "max_uncommanded_linear_hand_kept": kept_lin, "max_uncommanded_angular_hand_kept": kept_ang,
            "max_uncommanded_linear_rest_reachable": rest_lin, "max_uncommanded_angular_rest_reachable": rest_ang,
            "standstill_ticks_hand_gave_way": braking,
            "inexact_feasible_ticks": inexact_feasible, "q6_crossings": crossings, "nan": nan,
            "statuses": dict(statuses),
        })
    except Exception as exc:  # counted, never hidden
        row["exception"] = f"{type(exc).__name__}: {exc}"
    return row


def run_basics(rows: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], int, np.ndarray, int,
                                                    collections.Counter, list[dict[str, Any]]]:
    """(runs without exception, their q̇ changes, the kept tail of changes sorted down, the
    rank of p99.9 in it, the statuses' tick counts, the 10 runs of least clearance)."""
    ok = [r for r in rows if r["exception"] is None]
    changes = sum(r["qdot_changes"] for r in ok)
    tail = np.sort(np.concatenate([r["qdot_change_tail"] for r in ok] + [np.zeros(0)]))[::-1]
    above = int(math.floor(0.001 * changes))  # p99.9: the largest change with 0.1 % above it
    statuses: collections.Counter = collections.Counter()
    for r in ok:
        statuses.update(r["statuses"])
    return ok, changes, tail, above, statuses, sorted(ok, key=lambda r: r["min_clearance_coal"])[:10]


def statistics(rows: list[dict[str, Any]], safety: float) -> dict[str, Any]:
    """The figures over all runs."""
    ok, changes, tail, above, statuses, worst = run_basics(rows)
    p999 = float(tail[above]) if tail.size > above else TAIL  # (else at most TAIL)
    return {
        "runs": len(rows), "exceptions": len(rows) - len(ok), "nan_runs": sum(r["nan"] for r in ok),
        "min_clearance_coal": min(r["min_clearance_coal"] for r in ok),
        "runs_below_safety": sum(r["min_clearance_coal"] < safety - SAFETY_TOLERANCE for r in ok),
        "runs_below_safety_where_feasible": sum(r["ticks_below_safety_feasible"] > 0 for r in ok),
        "ticks_no_safe_velocity": sum(r["ticks_no_safe_velocity"] for r in ok),
        "max_pushed_linear": max(r["max_pushed_linear"] for r in ok),
        "ticks_safety_gave_way": sum(r["ticks_safety_gave_way"] for r in ok),
        "max_qdot_change": max(r["max_qdot_change"] for r in ok),
        "runs_with_jump": sum(r["max_qdot_change"] > JUMP_LIMIT for r in ok),
        "p999_qdot_change": p999,
        "p999_qdot_change_is_bound": not tail.size > above,  # then p99.9 <= TAIL, not = TAIL
        "share_changes_over_limit": sum(r["qdot_changes_over_limit"] for r in ok) / max(1, sum(
            r["qdot_changes"] for r in ok)),
        "max_uncommanded_linear": max(r["max_uncommanded_linear"] for r in ok),
        "max_uncommanded_angular": max(r["max_uncommanded_angular"] for r in ok),
        "max_uncommanded_linear_hand_kept": max(r["max_uncommanded_linear_hand_kept"] for r in ok),
        "max_uncommanded_angular_hand_kept": max(r["max_uncommanded_angular_hand_kept"] for r in ok),
        "max_uncommanded_linear_rest_reachable": max(r["max_uncommanded_linear_rest_reachable"] for r in ok),
        "max_uncommanded_angular_rest_reachable": max(r["max_uncommanded_angular_rest_reachable"] for r in ok),
        "standstill_ticks_hand_gave_way": sum(r["standstill_ticks_hand_gave_way"] for r in ok),
        "runs_standstill_hand_gave_way": sum(r["standstill_ticks_hand_gave_way"] > 0 for r in ok),
        "inexact_feasible_ticks": sum(r["inexact_feasible_ticks"] for r in ok),
        "ticks": sum(r["qdot_changes"] + 1 for r in ok),
        "q6_crossings": sum(r["q6_crossings"] for r in ok),
        "statuses": dict(statuses.most_common()),
        "worst_runs": [{k: r[k] for k in ("name", "min_clearance_coal", "worst_tick", "max_qdot_change")}
                       for r in worst],
    }


def markdown(stats: dict[str, Any], args: argparse.Namespace, env: dict[str, Any]) -> str:
    lines = [f"# Moving operator: {stats['runs']} random runs of {args.resolver} (seed {args.seed}"
             f"{', shoulder still' if args.still else ''})", "",
             f"{env['date_utc']}, {env['cpu']}, vishard7-qp {env['packages'].get('vishard7-qp')}", "",
             *([f"Config set over the defaults (`--config`): `{env['config_overrides']}`.", ""]
               if env.get("config_overrides") else []),
             "| figure | value |", "|---|---|"]
    for key, value in stats.items():
        if key in ("statuses", "worst_runs"):
            continue
        lines.append(f"| {key} | {value:.4g} |" if isinstance(value, float) else f"| {key} | {value} |")
    lines += ["", "Statuses (ticks):", "", "| status | ticks |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in stats["statuses"].items()]
    lines += ["", "Worst runs by coal's clearance:", "", "| run | min clearance [m] | tick | max change |",
              "|---|---|---|---|"]
    lines += [f"| {r['name']} | {r['min_clearance_coal']:.4f} | {r['worst_tick']} | {r['max_qdot_change']:.3f} |"
              for r in stats["worst_runs"]]
    return "\n".join(lines) + "\n"


#: What a result file's environment records of how its runs were made; chunks merged must agree on each
RUN_SETTINGS = ("seed", "config_overrides", "resolver", "still", "keypoint_speed")


def merged_runs(files: list[Path], key: str = "name") -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The runs of several result files of one sweep (run by chunks, ``--first``), in run
    order (by the runs' ``key``), and the environment of the first; a run found twice is
    refused (it would count twice), and so are files whose runs were made otherwise
    (:data:`RUN_SETTINGS`: another seed, other config overrides, ...)."""
    rows: list[dict[str, Any]] = []
    env: dict[str, Any] = {}
    for path in files:
        with gzip.open(path, "rt") as f:
            data = json.load(f)
        other = [k for k in RUN_SETTINGS if env and data["environment"].get(k) != env.get(k)]
        if other:
            raise SystemExit(f"--merge: {path.name} was run with another {', '.join(other)} "
                             f"than {files[0].name}")
        env = env or data["environment"]
        rows += data["runs"]
    twice = sorted(str(n) for n, c in collections.Counter(r[key] for r in rows).items() if c > 1)
    if twice:
        raise SystemExit(f"--merge: runs found in more than one file: {', '.join(twice[:5])}")
    return sorted(rows, key=lambda r: r[key]), env


def merge_note(files: list[Path]) -> str:
    """The line a merged result's markdown ends with."""
    return f"\nMerged from {', '.join(p.name for p in files)} (the date is the first file's).\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=3000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--first", type=int, default=0, help="index of the first run")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--still", action="store_true", help="keep the shoulder still (where it starts)")
    parser.add_argument("--config", type=Path, default=None)
    parser.add_argument("--out", type=Path, default=common.RESULTS)
    parser.add_argument("--name", default="moving")
    parser.add_argument("--resolver", default="qp", choices=("qp", "gp", "gp-sa"), help="resolver.kind (default qp)")
    parser.add_argument("--merge", type=Path, nargs="+", default=None, metavar="FILE",
                        help="no runs: the figures over the runs of these .json.gz files (chunks of one sweep, "
                             "each run once) written as --name")
    args = parser.parse_args(argv)
    config = v7.load_config(args.config) if args.config else v7.Config()
    if args.merge:
        rows, env = merged_runs(args.merge)
        for setting in ("seed", "resolver", "still"):  # (the markdown names how the chunks were run)
            setattr(args, setting, env.get(setting, getattr(args, setting)))
        if env.get("config_overrides"):  # the chunks' own config (their d_s for the figures)
            if args.config and tomllib.loads(args.config.read_text()) != env["config_overrides"]:
                raise SystemExit(f"--config: {args.config} is not the config the merged chunks were run with "
                                 f"({env['config_overrides']}); leave it out")
            config = v7.Config.from_dict(env["config_overrides"])
    else:
        settings = config.to_dict()
        settings.setdefault("resolver", {})["kind"] = args.resolver
        jobs = [(args.seed, i, args.still, settings) for i in range(args.first, args.first + args.runs)]
        if args.jobs > 1:
            with ProcessPoolExecutor(args.jobs) as pool:
                rows = list(pool.map(run_case, jobs, chunksize=4))
        else:
            rows = [run_case(j) for j in jobs]
        env = common.environment()
        env.update(seed=args.seed, resolver=args.resolver, still=args.still)
        if args.config:
            env["config_overrides"] = tomllib.loads(args.config.read_text())
    stats = statistics(rows, config.damper.safety)
    args.out.mkdir(parents=True, exist_ok=True)
    # gzipped: every run's tail of changes makes the file large (p99.9 is re-computable from it)
    with gzip.open(args.out / f"{args.name}.json.gz", "wt") as f:
        json.dump({"environment": env, "statistics": stats, "runs": rows}, f, default=float)
    text = markdown(stats, args, env)
    if args.merge:
        text += merge_note(args.merge)
    (args.out / f"{args.name}.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
