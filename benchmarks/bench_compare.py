"""Outcome comparison: gradient projection against the QP, on the paper's scenarios,
on a seeded random sweep, and over a grid of collision gains.

    python benchmarks/bench_compare.py                   # everything, defaults below
    python benchmarks/bench_compare.py --runs 50 --jobs 2 --parts sweep
    python benchmarks/bench_compare.py --parts sweep --runs 100000 --dask tcp://scheduler:8786

The sweep and the gain study run on any ``concurrent.futures`` executor: local worker
processes by default (``--jobs``), or a Dask cluster with ``--dask ADDRESS`` (``local``
starts a ``LocalCluster`` of ``--jobs`` processes; needs the ``cluster`` extra,
``pip install ".[cluster]"``). The results depend on the seed only, not on the executor.

Writes under ``benchmarks/results/`` (``--out``):

* ``paper/``, ``clearance/``  the three scenarios x every resolver (gp-sa, gp, qp per
  backend) with the paper's point model and with the true clearances:
  ``comparison.json``, ``comparison.md`` and the plots of ``vishard7-qp compare``.
* ``sweep.json`` / ``sweep.md`` / ``sweep_min_distance.png``  N random smooth motions
  (the same runs for every resolver) that bring link 4 near the column or the arm.
* ``gains.json`` / ``gains.md`` / ``gains.png``  the scenario's minimum distance of gp
  and qp as k_CA varies (the paper's point model).
* ``panda.json`` / ``panda.md``  the Panda of example-robot-data past a sphere (coal
  distances): no avoidance, gp, qp.
* ``moving.json`` / ``moving.md``  the moving operator (``bench_moving.py``'s runs, the
  shoulder wandering at up to 0.3 m/s per axis next to link 4), one row per resolver of
  ``--sweep-resolvers``: clearance, jumps of q̇, the handle off its command, the levels
  of the QP's priority order that gave way.

Every file records package versions, CPU, Python and date. Distances in m.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

import vishard7_qp as v7  # noqa: E402
from vishard7_qp.apps.comparison import markdown_table, run_all, write_outputs  # noqa: E402
from vishard7_qp.errors import InputError  # noqa: E402
from vishard7_qp.scenarios import Scenario, random_scenario, random_shoulder_motion  # noqa: E402
from vishard7_qp.simulation import DAMPER_TOLERANCE  # noqa: E402

#: Resolvers of the sweep: (kind, solver).
SWEEP_VARIANTS: tuple[tuple[str, str | None], ...] = (("gp-sa", None), ("gp", None), ("qp", None))
#: The run that screens a random case: without collision avoidance, does link 4 come
#: within d_inf of the column or the arm? Only such cases enter the sweep.
SCREEN_VARIANT: tuple[str, str | None] = ("gp-sa", None)
#: A run counts as a collision when its minimum distance falls below this [m]. The
#: planar point-segment distances cannot go negative, so "below 0" is read as "link 4
#: reaches the column axis or the arm point P_h" (to within 1 mm).
COLLISION_DISTANCE = 1e-3
#: k_CA grid of the gain study [1/s].
GAINS: tuple[float, ...] = (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 40.0)
#: A random run starts with every clearance at least this [m]: d_s plus 5 mm, so that
#: every resolver starts from a posture that meets its dampers.
START_CLEARANCE = 0.055
#: Kinds of start posture and how often each is drawn: the scenario's own start, one
#: joint near a limit (within 0.05 rad or 0.02 m), one joint outside its range (by up
#: to 0.1 rad or 0.05 m), the wrist near its singularity (q6 within 0.02-0.3 rad of 0
#: or π).
START_KINDS: tuple[tuple[str, float], ...] = (
    ("free", 0.4), ("near_limit", 0.2), ("outside_limit", 0.2), ("near_singularity", 0.2))
#: Share of the random cases in which the operator's shoulder moves too (a step of 3-12 cm
#: at 0.1-0.4 m/s, :func:`~vishard7_qp.scenarios.random_shoulder_motion`).
SHOULDER_SHARE = 0.3


# ---------------------------------------------------------------------------
# The random sweep


def _start_posture(q: np.ndarray, kind: str, rng: np.random.Generator, robot: v7.Vishard7) -> np.ndarray:
    """The scenario's start ``q`` moved to a start of ``kind`` (see START_KINDS)."""
    q = q.copy()
    if kind in ("near_limit", "outside_limit"):
        j = int(rng.integers(robot.nq))
        unit = 0.4 if j == 0 else 1.0  # q1 is prismatic [m]
        upper = bool(rng.random() < 0.5)
        limit = robot.q_max[j] if upper else robot.q_min[j]
        step = rng.uniform(0.0, 0.05) if kind == "near_limit" else rng.uniform(0.005, 0.1)
        inward = -1.0 if upper else 1.0
        q[j] = limit + (inward if kind == "near_limit" else -inward) * step * unit
    elif kind == "near_singularity":
        q[5] = rng.uniform(0.02, 0.3) if rng.random() < 0.5 else math.pi - rng.uniform(0.02, 0.3)
    return q


def candidates(seed: int, robot: v7.Vishard7 | None = None,
               shoulder_share: float = SHOULDER_SHARE) -> Iterator[tuple[Scenario, np.ndarray]]:
    """Random scenarios with start postures, an endless stream reproducible for ``seed``.

    Each draw takes a random motion (:func:`~vishard7_qp.scenarios.random_scenario`)
    and a start of a random kind (:data:`START_KINDS`, named in the scenario's name). A
    draw whose start is out of reach, or closer than ``START_CLEARANCE`` to the column
    or the arm (clearance model), is skipped. In a share ``shoulder_share`` of the cases
    the operator's shoulder moves too (name ending ``_shoulder``).
    """
    robot = robot or v7.Vishard7()
    rng = np.random.default_rng(seed)
    pairs = robot.distance_pairs()
    kinds = [k for k, _ in START_KINDS]
    weights = np.array([w for _, w in START_KINDS])
    index = 0
    while True:
        scenario = random_scenario(rng, index)
        kind = kinds[int(rng.choice(len(kinds), p=weights / weights.sum()))]
        index += 1
        try:
            q0 = robot.posture_from_handle(scenario.start_handle, scenario.start_heading)
        except InputError:
            continue
        q0 = _start_posture(q0, kind, rng, robot)
        robot.update(q0)
        if min(p.compute(robot).distance for p in pairs) < START_CLEARANCE:
            continue
        name = f"{scenario.name}_{kind}"
        # the shoulder's draws come from a generator of their own, so that the cases
        # themselves are those of the same seed without moving shoulders
        own = np.random.default_rng((seed, index))
        if own.random() < shoulder_share:
            scenario = random_shoulder_motion(own, scenario)
            name += "_shoulder"
        yield dataclasses.replace(scenario, name=name), q0


#: Bins of the per-tick change of q̇ [rad/s or m/s] kept per run, so that the sweep's
#: p99.9 over all ticks comes from merged histograms (within one bin, a factor 1.13).
CHANGE_BINS = np.concatenate(([0.0], np.logspace(-9, 2, 201)))
#: The per-tick change of q̇ [rad/s] whose exceedances a sweep counts exactly (the
#: p99.9 target: at most 0.1 % of the ticks above it). A change at the default per-tick
#: bound (0.05) to rounding (0.05 + 1.5e-15) is not above it: with the bound at 0.05 the
#: QP's ticks that brake or speed up at the bound counted as 0.104 % "above" otherwise.
CHANGE_LIMIT = 0.05 * (1.0 + 1e-9)


def _coal_min_clearance(checker: Any, log: dict[str, np.ndarray], influence: float) -> float:
    """Coal's smallest clearance over a run: every tick whose model distance is within
    d_inf + 0.1 m (the point model reads up to ~0.08 m more than the clearance), and every
    10th tick (elsewhere the closed form and coal agree to 1e-6 m)."""
    near = log["distance"].min(axis=1) < influence + 0.1
    near[::10] = True
    shoulders = log["shoulder"]
    return float(min(min(checker.distances(q, tuple(sh))) for q, sh in zip(log["q"][near], shoulders[near])))


def _run_case(args: tuple[Scenario, np.ndarray, Sequence[tuple[str, str | None]], dict]) -> list[dict] | None:
    """Every variant on one case, or None when the case is not relevant: without
    collision avoidance (gp-sa, the screening run) link 4 stays outside d_inf."""
    from vishard7_qp.vishard7.clearance import CoalClearance

    scenario, q0, variants, config_dict = args
    robot = v7.Vishard7()
    config = v7.Config.from_dict(config_dict)
    checker = CoalClearance(robot)  # the bodies' real clearance, whatever the model

    def run(kind: str, solver: str | None) -> dict[str, Any]:
        try:
            resolver = v7.make_resolver(robot, config, kind=kind, solver=solver)
            res = v7.simulate(robot, resolver, scenario, config=config, q0=q0)
        except Exception as exc:  # counted, never hidden: the sweep reports exceptions
            return {"scenario": scenario.name, "resolver": kind, "solver": solver or "none", "pair": scenario.pair,
                    "exception": f"{type(exc).__name__}: {exc}"}
        summary = res.summary
        summary.pop("config", None)  # the sweep records its config once
        summary.pop("versions", None)
        summary["pair"] = scenario.pair
        summary["exception"] = None
        change = np.abs(np.diff(res.log["qdot"], axis=0)).max(axis=1)
        summary["qdot_change_histogram"] = np.histogram(change, CHANGE_BINS)[0].tolist()
        # exact, not binned: the ticks whose q̇ changed by more than CHANGE_LIMIT
        summary["qdot_change_over_limit"] = int((change > CHANGE_LIMIT).sum())
        summary["qdot_changes"] = int(change.size)
        summary["min_clearance_coal"] = _coal_min_clearance(checker, res.log, config.damper.influence)
        return summary

    screen = run(*SCREEN_VARIANT)
    if screen["exception"] is None and _min_distance(screen) >= config.damper.influence:
        return None
    return [screen if (kind, solver) == SCREEN_VARIANT else run(kind, solver) for kind, solver in variants]


def _executor(jobs: int, executor: Executor | None) -> tuple[Executor | None, bool]:
    """The executor to map on and whether this call owns it (then shuts it down)."""
    if executor is not None:
        return executor, False
    return (ProcessPoolExecutor(max_workers=jobs), True) if jobs > 1 else (None, False)


def _mapper(pool: Executor | None, owned: bool) -> Callable:
    if pool is None:
        return map
    if owned:  # our process pool: one case per task (cases differ in cost by 10x)
        return lambda fn, items: pool.map(fn, items, chunksize=1)
    return pool.map


def run_sweep(seed: int, runs: int, config: v7.Config,
              variants: Sequence[tuple[str, str | None]] = SWEEP_VARIANTS, jobs: int = 1,
              progress: bool = True, executor: Executor | None = None) -> list[list[dict[str, Any]]]:
    """Summaries of every variant on ``runs`` relevant random cases: ``[case][variant]``.

    Candidates are drawn from :func:`candidates` in order and screened in batches on
    ``executor`` (any ``concurrent.futures.Executor``, e.g. a Dask client's
    ``get_executor()``; default: ``jobs`` local processes, or this process for 1); the
    first ``runs`` relevant ones by draw order are kept, so the result depends on
    ``seed`` only, not on ``jobs`` or the executor.
    """
    stream = candidates(seed)
    bar = common.Progress(runs, "sweep", progress)
    kept: list[list[dict[str, Any]]] = []
    pool, owned = _executor(jobs, executor)
    map_ = _mapper(pool, owned)
    width = jobs if executor is None else max(jobs, 16)
    try:
        while len(kept) < runs:
            batch = [(s, q0, tuple(variants), config.to_dict())
                     for s, q0 in itertools.islice(stream, max(2 * (runs - len(kept)), width))]
            for r in map_(_run_case, batch):
                if r is not None:
                    kept.append(r)
                    bar.step(r[0]["scenario"])
                    if len(kept) == runs:
                        break
    finally:
        if owned:
            pool.shutdown(cancel_futures=True)
    return kept


def _min_distance(summary: dict[str, Any]) -> float:
    """The run's smallest distance [m]; NaN for a run that raised (no distances)."""
    return min((v for k, v in summary.items() if k.startswith("min_distance_") and v is not None),
               default=math.nan)


def _histogram_percentile(counts: np.ndarray, q: float) -> float:
    """The upper edge of the bin that holds the q-th percentile of the merged counts."""
    cum = np.cumsum(counts)
    if cum[-1] == 0:
        return 0.0
    i = int(np.searchsorted(cum, q / 100.0 * cum[-1]))
    return float(CHANGE_BINS[min(i + 1, len(CHANGE_BINS) - 1)])


def sweep_statistics(runs: list[list[dict[str, Any]]], safety: float) -> list[dict[str, Any]]:
    """Per resolver: runs below d_s and in collision (by the model and by coal), NaN,
    exception and fallback counts, relaxed runs, wrist-singularity passes, joint limits,
    the per-tick change of q̇ and the handle error."""
    stats = []
    for j in range(len(runs[0])):
        every = [case[j] for case in runs]
        column = [s for s in every if s.get("exception") is None]
        dmin = np.array([_min_distance(s) for s in column])
        coal = np.array([s["min_clearance_coal"] for s in column if s.get("min_clearance_coal") is not None])
        hist = np.sum([s["qdot_change_histogram"] for s in column], axis=0)
        first = every[0]
        stats.append({
            "resolver": first["resolver"],
            "solver": first["solver"],
            "runs": len(every),
            "exceptions": len(every) - len(column),
            "runs_below_safety": int((dmin < safety - DAMPER_TOLERANCE).sum()),
            "runs_below_safety_coal": int((coal < safety - 1e-3).sum()) if coal.size else None,
            "runs_in_collision": int((dmin < COLLISION_DISTANCE).sum()),
            "runs_in_collision_coal": int((coal < 0.0).sum()) if coal.size else None,
            "min_clearance_coal": float(coal.min()) if coal.size else None,
            "min_distance_min": float(dmin.min()),
            "min_distance_p5": float(np.percentile(dmin, 5)),
            "min_distance_median": float(np.median(dmin)),
            "max_task_residual": float(max(s["max_task_residual"] for s in column)),
            "max_position_error": float(max(s["max_position_error"] for s in column)),
            "median_max_position_error": float(np.median([s["max_position_error"] for s in column])),
            "min_singularity_margin": float(min(s["min_singularity_margin"] for s in column)),
            # joint 6 passes q6 = 0 or π during the run
            "runs_through_singularity": int(sum(s["singularity_crossings"] > 0 for s in column)),
            "runs_past_joint_limits": int(sum(s["max_limit_overshoot"] > 1e-6 for s in column)),
            "max_limit_overshoot": float(max(s["max_limit_overshoot"] for s in column)),
            "relaxed_ticks": int(sum(s["relaxed_ticks"] for s in column)),
            "runs_relaxed": int(sum(s["relaxed_ticks"] > 0 for s in column)),
            "damped_ticks": int(sum(s["damped_ticks"] for s in column)),
            "fallback_ticks": int(sum(s.get("fallback_ticks", 0) for s in column)),
            "non_finite_ticks": int(sum(s["non_finite_ticks"] for s in column)),
            "max_qdot_change": float(max(s["max_qdot_change"] for s in column)),
            "qdot_change_p999": _histogram_percentile(hist, 99.9),
            # the share [%] of per-tick changes above CHANGE_LIMIT, exact (None for summaries
            # written before it was counted)
            "qdot_change_over_limit_percent": (
                100.0 * sum(s["qdot_change_over_limit"] for s in column) / max(1, sum(s["qdot_changes"] for s in column))
                if all("qdot_change_over_limit" in s for s in column) else None),
            "tick_us_median": float(np.median([s["tick_us_median"] for s in column])),
            "runs_moving_shoulder": int(sum(s.get("moving_shoulder", False) for s in column)),
            # the handle's motion that was not commanded, where standing still was allowed
            "max_uncommanded_linear": float(max(s["max_uncommanded_linear"] for s in column)),
            "max_uncommanded_angular": float(max(s["max_uncommanded_angular"] for s in column)),
            # the same where q̇ = 0 met every level above the hand (the per-tick bound too;
            # None for summaries written before it was counted)
            "max_uncommanded_linear_rest_reachable": _max_of(column, "max_uncommanded_linear_rest_reachable"),
            "max_uncommanded_angular_rest_reachable": _max_of(column, "max_uncommanded_angular_rest_reachable"),
            "ticks": int(sum(s["ticks"] for s in column)),
            "inexact_ticks": int(sum(s["inexact_ticks"] for s in column)),
            "inexact_feasible_ticks": int(sum(s["inexact_feasible_ticks"] for s in column)),
        })
    return stats


def _max_of(column: list[dict[str, Any]], key: str) -> float | None:
    """The largest ``key`` over the runs' summaries (None if one of them lacks it)."""
    return float(max(s[key] for s in column)) if all(key in s for s in column) else None


SWEEP_COLUMNS = (
    "resolver", "solver", "runs", "exceptions", "runs_below_safety", "runs_below_safety_coal", "runs_in_collision_coal",
    "min_clearance_coal", "min_distance_p5", "median_max_position_error", "max_position_error",
    "min_singularity_margin", "runs_through_singularity", "runs_past_joint_limits", "runs_relaxed",
    "fallback_ticks", "non_finite_ticks", "max_qdot_change", "qdot_change_p999", "qdot_change_over_limit_percent",
    "runs_moving_shoulder", "max_uncommanded_linear", "max_uncommanded_angular", "max_uncommanded_linear_rest_reachable",
    "max_uncommanded_angular_rest_reachable", "inexact_ticks", "inexact_feasible_ticks",
)


def plot_sweep(runs: list[list[dict[str, Any]]], safety: float, path: Path) -> None:
    """Empirical distribution of each resolver's per-run minimum distance."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for j in range(len(runs[0])):
        s0 = runs[0][j]
        dmin = np.sort([d for d in (_min_distance(case[j]) for case in runs) if not math.isnan(d)])
        frac = np.arange(1, dmin.size + 1) / dmin.size
        name = s0["resolver"] if s0["solver"] == "none" else f"{s0['resolver']} ({s0['solver']})"
        ax.step(dmin, frac, where="post", label=name)
    ax.axvline(safety, color="r", ls="--", lw=1, label="d_s")
    ax.axvline(0.0, color="k", lw=1)
    ax.set_xlabel("minimum distance of the run [m]")
    ax.set_ylabel("fraction of runs")
    ax.set_title(f"{len(runs)} random motions: minimum distance (CDF)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------
# The gain study


def _map(fn: Callable, items: Sequence, jobs: int, progress: common.Progress,
         executor: Executor | None = None) -> list:
    """``fn`` over ``items`` in order on ``executor`` (default ``jobs`` processes),
    stepping ``progress``."""
    pool, owned = _executor(jobs, executor)
    try:
        out = []
        for r in _mapper(pool, owned)(fn, items):
            out.append(r)
            progress.step()
        return out
    finally:
        if owned:
            pool.shutdown()


def _run_gain(args: tuple[str, str, float, dict]) -> dict[str, Any]:
    name, kind, k_ca, config_dict = args
    robot = v7.Vishard7()
    config = v7.Config.from_dict(config_dict).with_overrides(criteria={"k_ca": k_ca})
    scenario = v7.scenarios.get(name)
    resolver = v7.make_resolver(robot, config, kind=kind)
    s = v7.simulate(robot, resolver, scenario, config=config).summary
    return {"scenario": name, "resolver": kind, "solver": s["solver"], "k_ca": k_ca,
            "min_distance": s[f"min_distance_{scenario.pair}"], "damper_violations": s["damper_violations"],
            "relaxed_ticks": s["relaxed_ticks"], "max_task_residual": s["max_task_residual"],
            "max_position_error": s["max_position_error"]}


def run_gains(config: v7.Config, gains: Sequence[float] = GAINS, jobs: int = 1,
              progress: bool = True, executor: Executor | None = None) -> list[dict[str, Any]]:
    """Minimum distance of gp and qp on each paper scenario for each k_CA (on
    ``executor`` as :func:`run_sweep`)."""
    items = [(name, kind, float(k), config.to_dict())
             for name in [s.name for s in v7.scenarios.paper_scenarios()] for kind in ("gp", "qp") for k in gains]
    return _map(_run_gain, items, jobs, common.Progress(len(items), "gains", progress), executor)


def dask_executor(address: str, jobs: int) -> tuple[Executor, Callable[[], None]]:
    """A Dask cluster as a ``concurrent.futures`` executor, and a function that closes
    it: ``address`` of a running scheduler, or "local" for a ``LocalCluster`` of
    ``jobs`` single-threaded worker processes. This module's functions are sent by
    value, so the workers need the package (``vishard7-qp``) but not ``benchmarks/``."""
    try:
        import cloudpickle
        from distributed import Client, LocalCluster
    except ImportError as exc:  # the optional extra
        raise SystemExit(f"--dask needs dask.distributed: pip install '.[cluster]' ({exc})") from None
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    cloudpickle.register_pickle_by_value(common)
    if address == "local":
        cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)

        def close() -> None:
            client.close()
            cluster.close()
    else:
        client = Client(address)
        close = client.close
    return client.get_executor(), close


def gains_markdown(rows: list[dict[str, Any]]) -> str:
    """One row per scenario and resolver, one column per k_CA: the minimum distance."""
    gains = sorted({r["k_ca"] for r in rows})
    lines = ["| scenario | resolver | " + " | ".join(f"k_CA={g:g}" for g in gains) + " |",
             "|---|---|" + "---|" * len(gains)]
    keys = sorted({(r["scenario"], r["resolver"]) for r in rows}, key=lambda k: (k[0], k[1]))
    for scen, kind in keys:
        by_k = {r["k_ca"]: r for r in rows if r["scenario"] == scen and r["resolver"] == kind}
        cells = []
        for g in gains:
            r = by_k[g]
            mark = f" (relaxed {r['relaxed_ticks']})" if r["relaxed_ticks"] else ""
            cells.append(f"{r['min_distance']:.4f}{mark}")
        lines.append(f"| {scen} | {kind} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_gains(rows: list[dict[str, Any]], safety: float, dist_min: float, path: Path) -> None:
    names = sorted({r["scenario"] for r in rows})
    fig, axes = plt.subplots(1, len(names), figsize=(4.3 * len(names), 3.6), sharey=True, squeeze=False)
    for ax, name in zip(axes[0], names):
        for kind, style in (("gp", "o-"), ("qp", "s-")):
            sel = sorted((r for r in rows if r["scenario"] == name and r["resolver"] == kind),
                         key=lambda r: r["k_ca"])
            ax.semilogx([r["k_ca"] for r in sel], [r["min_distance"] for r in sel], style, label=kind)
        ax.axhline(safety, color="r", ls="--", lw=1, label="d_s")
        if not math.isclose(dist_min, safety):
            ax.axhline(dist_min, color="orange", ls=":", lw=1, label="d_m")
        ax.axhline(0.0, color="k", lw=1)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("k_CA [1/s]")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("minimum distance [m]")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------
# Beyond VISHARD7: the Panda past a sphere


PANDA_COLUMNS = ("variant", "min_distance", "damper_violations", "max_task_residual", "max_position_error",
                 "relaxed_ticks", "tick_us_median", "tick_us_p99")


def run_panda(config: v7.Config) -> list[dict[str, Any]]:
    """The Panda demo (coal distances to a sphere) without avoidance, with gp, with qp."""
    from vishard7_qp.arms.panda import panda_obstacle_demo

    rows = []
    for label, kind, k_ca in (("gp, k_CA = 0 (no avoidance)", "gp", 0.0),
                              (f"gp, k_CA = {config.criteria.k_ca:g}", "gp", config.criteria.k_ca),
                              ("qp (nullspace)", "qp", config.criteria.k_ca)):
        robot, pairs, q0, scenario = panda_obstacle_demo()
        # (VISHARD7's [geometry] does not apply to the Panda: its defaults)
        cfg = config.with_overrides(criteria={"k_ca": k_ca}, geometry=v7.Config().to_dict()["geometry"])
        resolver = v7.make_resolver(robot, cfg, kind=kind, pairs=pairs)
        res = v7.simulate(robot, resolver, scenario, config=cfg, q0=q0)
        s = res.summary
        rows.append({"variant": label, "min_distance": float(res.log["distance"].min()), **{
            k: s[k] for k in PANDA_COLUMNS[2:]}})
    return rows


# ---------------------------------------------------------------------------


#: The moving operator's table: (key of bench_moving's statistics, header).
MOVING_COLUMNS = (
    ("runs", "runs"), ("exceptions", "exceptions"), ("nan_runs", "NaN runs"),
    ("min_clearance_coal", "min clearance by coal [m]"),
    ("runs_below_safety", "runs below d_s - 1 mm"),
    ("runs_below_safety_where_feasible", "of them with a safe q̇ (LP)"),
    ("ticks_no_safe_velocity", "ticks with no safe q̇ (LP)"),
    ("max_qdot_change", "max Δq̇ per tick [rad/s]"), ("runs_with_jump", "runs with Δq̇ > 0.5"),
    ("p999_qdot_change", "Δq̇ p99.9 [rad/s]"),
    ("max_uncommanded_linear_hand_kept", "off command, hand kept [m/s]"),
    ("max_uncommanded_linear", "off command, standing still allowed [m/s]"),
    ("max_uncommanded_linear_rest_reachable", "off command, q̇ = 0 within every level above the hand [m/s]"),
    ("max_pushed_linear", "pushed aside by safety [m/s]"), ("q6_crossings", "q6 crossings"),
)


def _moving_levels(statuses: dict[str, int]) -> dict[str, int]:
    """Ticks on which each level of the priority order gave way, read off the statuses."""
    levels: dict[str, int] = {}
    for text, ticks in statuses.items():
        if "gave way: " in text:
            for level in text.split("gave way: ", 1)[1].rstrip(")").split(", "):
                levels[level] = levels.get(level, 0) + ticks
    return levels


def run_moving(seed: int, runs: int, config: v7.Config, resolvers: Sequence[str], jobs: int = 1,
               progress: bool = True, executor: Executor | None = None) -> list[dict[str, Any]]:
    """bench_moving's figures per resolver on the same ``runs`` moving-operator runs."""
    import bench_moving

    out = []
    for kind in resolvers:
        settings = config.with_overrides(resolver={"kind": kind}).to_dict()
        bar = common.Progress(runs, f"moving {kind}", progress)
        rows = _map(bench_moving.run_case, [(seed, i, False, settings) for i in range(runs)], jobs, bar, executor)
        stats = bench_moving.statistics(rows, config.damper.safety)
        out.append({"resolver": kind, **stats, "levels_gave_way": _moving_levels(stats["statuses"])})
    return out


def moving_markdown(rows: list[dict[str, Any]]) -> str:
    levels = [name for name, _keeps, _gives in v7.kernels.PRIORITY_ORDER[:4]]
    lines = ["| resolver | " + " | ".join(h for _, h in MOVING_COLUMNS) + " |",
             "|---|" + "|".join("---" for _ in MOVING_COLUMNS) + "|"]
    for r in rows:
        cells = [f"{r[k]:.4g}" if isinstance(r[k], float) else str(r[k]) for k, _ in MOVING_COLUMNS]
        if r["p999_qdot_change_is_bound"]:
            cells[[k for k, _ in MOVING_COLUMNS].index("p999_qdot_change")] = f"≤ {r['p999_qdot_change']:g}"
        lines.append(f"| {r['resolver']} | " + " | ".join(cells) + " |")
    lines += ["", "Levels of the priority order that gave way (ticks; the QP only):", "",
              "| resolver | ticks | " + " | ".join(levels) + " |", "|---|---|" + "---|" * len(levels)]
    for r in rows:
        if r["resolver"] == "qp":
            lines.append(f"| qp | {r['ticks']} | " + " | ".join(
                str(r["levels_gave_way"].get(k, 0)) for k in levels) + " |")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--parts", nargs="+", choices=("paper", "sweep", "gains", "panda", "moving"),
                        default=["paper", "sweep", "gains", "panda", "moving"], help="what to run (default: all)")
    parser.add_argument("--runs", type=int, default=200, help="random runs in the sweep (default 200)")
    parser.add_argument("--seed", type=int, default=7, help="seed of the sweep (default 7)")
    parser.add_argument("--moving-runs", type=int, default=100,
                        help="moving-operator runs per resolver (default 100; seed 1 as bench_moving.py)")
    parser.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                        help="worker processes for the sweep and gain study (default: 2)")
    parser.add_argument("--sweep-resolvers", nargs="+", choices=("gp-sa", "gp", "qp"), default=["gp-sa", "gp", "qp"],
                        help="resolvers of the sweep (default: all three; gp-sa screens the cases in any case)")
    parser.add_argument("--config", help="TOML config (default: the library's defaults)")
    parser.add_argument("--out", default=str(common.RESULTS),
                        help="results folder (default: results/bench/, untracked; the committed ones: "
                             "benchmarks/results)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--dask", metavar="ADDRESS",
                        help="run the sweep and the gain study on a Dask cluster: a scheduler's address "
                             "(tcp://host:8786) or 'local' (a LocalCluster of --jobs processes)")
    args = parser.parse_args(argv)
    if args.runs < 1:
        parser.error("--runs must be at least 1")
    if args.moving_runs < 1:
        parser.error("--moving-runs must be at least 1")
    if args.jobs < 1:
        parser.error("--jobs must be at least 1")
    config = v7.load_config(args.config) if args.config else v7.Config()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = common.environment()
    safety = config.damper.safety
    progress = not args.quiet
    executor, close = dask_executor(args.dask, args.jobs) if args.dask else (None, lambda: None)
    try:
        return _run_parts(args, config, out, env, safety, progress, executor)
    finally:
        close()


def _run_parts(args: argparse.Namespace, config: v7.Config, out: Path, env: dict, safety: float, progress: bool,
               executor: Executor | None) -> int:
    if "paper" in args.parts:  # the paper's point model (its figures), then the true clearances
        robot = v7.Vishard7()
        for model, folder in (("paper", "paper"), ("clearance", "clearance")):
            cfg = config.with_overrides(geometry={"model": model})
            bar = common.Progress(len(v7.scenarios.names()) * (2 + len(cfg.compare.resolved())), folder, progress)
            results = run_all(robot, v7.scenarios.all_scenarios(), cfg, progress=lambda note: bar.step(note))
            write_outputs(results, robot, cfg, out / folder)
            common.write_json(out / folder / "environment.json", env)
            print(markdown_table([r.summary for r in results]))

    if "sweep" in args.parts:
        chosen = tuple(v for v in SWEEP_VARIANTS if v[0] in args.sweep_resolvers or v == SCREEN_VARIANT)
        runs = run_sweep(args.seed, args.runs, config, variants=chosen, jobs=args.jobs, progress=progress,
                         executor=executor)
        stats = sweep_statistics(runs, safety)
        common.write_json(out / "sweep.json", {"environment": env, "seed": args.seed, "runs": args.runs,
                                               "safety": safety, "statistics": stats, "summaries": runs})
        table = markdown_table(stats, SWEEP_COLUMNS)
        (out / "sweep.md").write_text(
            f"# Random sweep: {args.runs} runs, seed {args.seed}\n\n" + common.environment_markdown(env)
            + f"\nGeometry: {config.geometry.model}. d_s = {safety} m. runs_below_safety: the run's minimum "
            f"model distance below d_s - {DAMPER_TOLERANCE} m; runs_below_safety_coal: coal's clearance on the "
            "URDF's shapes below d_s - 1e-3 m; runs_in_collision_coal: coal's clearance below 0 (bodies "
            "overlap). Starts: " + ", ".join(f"{k} {w:.0%}" for k, w in START_KINDS) + ". "
            "runs_through_singularity: q6 crosses 0 or pi; runs_past_joint_limits: a joint gets further outside "
            "its range than it started (> 1e-6); max_qdot_change: largest per-tick change of any joint's q-dot "
            "after the first tick [rad/s or m/s], qdot_change_p999 its 99.9th percentile over every tick of "
            f"every run (from merged histograms, within a factor 1.13), qdot_change_over_limit_percent the share "
            f"of those ticks whose change exceeds {CHANGE_LIMIT} (exact). Distances in m.\n\n" + table)
        plot_sweep(runs, safety, out / "sweep_min_distance.png")
        print(table)

    if "gains" in args.parts:  # about the paper's gains: its point model
        rows = run_gains(config.with_overrides(geometry={"model": "paper"}), jobs=args.jobs, progress=progress,
                         executor=executor)
        common.write_json(out / "gains.json", {"environment": env, "rows": rows})
        table = gains_markdown(rows)
        (out / "gains.md").write_text(
            "# Gain study: minimum distance of the scenario's pair [m] as k_CA varies\n\n"
            + common.environment_markdown(env) + f"\nd_s = {safety} m, d_m = {config.criteria.dist_min} m.\n\n"
            + table)
        plot_gains(rows, safety, config.criteria.dist_min, out / "gains.png")
        print(table)

    if "moving" in args.parts:
        rows = run_moving(1, args.moving_runs, config, [k for k in ("qp", "gp", "gp-sa") if k in args.sweep_resolvers],
                          jobs=args.jobs, progress=progress, executor=executor)
        common.write_json(out / "moving.json", {"environment": env, "seed": 1, "rows": rows})
        table = moving_markdown(rows)
        (out / "moving.md").write_text(
            f"# The moving operator: {args.moving_runs} runs, seed 1\n\n" + common.environment_markdown(env)
            + f"\nd_s = {safety} m. The runs of benchmarks/bench_moving.py: link 4 starts within 15 cm of the "
            "forearm, the shoulder wanders at up to 0.3 m/s per axis, the handle is commanded towards the "
            "shoulder, the column or out of reach (half with a yaw), 4 s at 1 kHz in closed loop. Clearance by "
            "coal on the URDF's shapes; 'with a safe q̇': an LP finds a q̇ within the speed limits meeting "
            "every clearance row on a tick that ends below d_s - 1 mm. Off command: the handle's motion off "
            "the segment from 0 to its command, where standing still met every row (gp, gp-sa: every tick); "
            "'hand kept': on those of them where the hand's level did not give way (not braking within the "
            "per-tick bound).\n\n" + table)
        print(table)

    if "panda" in args.parts:
        rows = run_panda(config)
        common.write_json(out / "panda.json", {"environment": env, "rows": rows})
        table = markdown_table(rows, PANDA_COLUMNS)
        (out / "panda.md").write_text(
            "# Panda (example-robot-data) past a sphere: distances from coal [m]\n\n"
            + common.environment_markdown(env) + f"\nd_s = {safety} m; links 3-6 and the hand against a "
            "0.05 m sphere; the hand translates 0.3 m along +y.\n\n" + table)
        print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
