"""Side-by-side runs of every resolver on scenarios, and their tables and plots.

Used by ``vishard7-qp compare`` and by ``benchmarks/bench_compare.py``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from .. import scenarios as scenario_registry
from ..config import Config
from ..resolvers import make_resolver
from ..robot import Robot
from ..scenarios import Scenario
from ..simulation import SimulationResult, simulate

__all__ = ["TABLE_COLUMNS", "ARM_TABLE_COLUMNS", "COLUMN_LABELS", "variants", "run_all", "arm_rows", "markdown_table",
           "write_outputs"]

#: Columns of the comparison table (summary keys).
TABLE_COLUMNS = (
    "scenario", "resolver", "solver", "min_distance_machine", "min_distance_human", "max_task_residual",
    "max_position_error", "max_orientation_error", "min_singularity_margin", "joint_limit_violations",
    "damper_violations", "relaxed_ticks", "tick_us_median", "tick_us_p99", "solve_us_median",
)


#: Printed headers of the table's columns, with units.
COLUMN_LABELS = {
    "scenario": "scenario", "resolver": "resolver", "solver": "solver",
    "min_distance_machine": "min d machine [m]", "min_distance_human": "min d human [m]",
    "max_task_residual": "max task residual [m/s, rad/s]", "max_position_error": "max position error [m]",
    "max_orientation_error": "max orientation error [rad]", "min_singularity_margin": "min q6 margin [rad]",
    "joint_limit_violations": "joint-limit ticks", "damper_violations": "damper-violation ticks",
    "relaxed_ticks": "relaxed ticks", "tick_us_median": "tick median [µs]", "tick_us_p99": "tick p99 [µs]",
    "solve_us_median": "solve median [µs]", "max_qdot_change": "max Δq̇ per tick [rad/s]",
    "fallback_ticks": "fallback ticks", "damped_ticks": "damped ticks",
    "min_constraint_margin": "min constraint margin [m/s, rad/s]",
    "closest_pair": "closest pair", "min_distance": "its min d [m]",
}


def variants(config: Config) -> list[tuple[str, str | None]]:
    """(kind, solver) pairs to compare: gp-sa, gp, then qp with each configured backend."""
    out: list[tuple[str, str | None]] = [("gp-sa", None), ("gp", None)]
    return out + [("qp", s) for s in config.compare.resolved()]


#: The comparison table's columns for an arm other than VISHARD7: its closest pair
#: instead of VISHARD7's machine and human pairs (see :func:`arm_rows`).
ARM_TABLE_COLUMNS = ("scenario", "resolver", "solver", "closest_pair", "min_distance") + TABLE_COLUMNS[5:]


def run_all(robot: Robot, scenarios: Iterable[Scenario], config: Config,
            kinds: Sequence[tuple[str, str | None]] | None = None,
            progress: Callable[[str], None] | None = None, pairs: Sequence | None = None,
            q0: Any = None) -> list[SimulationResult]:
    """Every scenario with every (kind, solver) variant; one fresh resolver per run.
    ``pairs``, ``q0``: an arm's distance pairs and start posture (:func:`~vishard7_qp.arms.build.build_arm`;
    None: VISHARD7's own pairs and each scenario's start)."""
    kinds = variants(config) if kinds is None else kinds
    results = []
    for scenario in scenarios:
        for kind, solver in kinds:
            if progress:
                progress(f"{scenario.name} / {kind}{' / ' + solver if solver else ''}")
            resolver = make_resolver(robot, config, kind=kind, solver=solver, pairs=pairs)
            results.append(simulate(robot, resolver, scenario, config=config, q0=q0))
    return results


def closest_pair(result: SimulationResult) -> str | None:
    """The pair whose minimum distance in the run was the smallest (None: no pairs)."""
    return min(result.pair_names, key=lambda n: result.summary[f"min_distance_{n}"], default=None)


def arm_rows(results: Sequence[SimulationResult]) -> list[dict[str, Any]]:
    """Summaries with ``closest_pair`` and its ``min_distance`` [m] added (copies), for
    :data:`ARM_TABLE_COLUMNS`."""
    rows = []
    for r in results:
        s = dict(r.summary)
        closest = closest_pair(r)
        s["closest_pair"] = closest
        s["min_distance"] = None if closest is None else s[f"min_distance_{closest}"]
        rows.append(s)
    return rows


def _column_format(values: Sequence[Any]) -> str:
    """One number format for a whole column: fixed with 1 decimal when every value is
    0 or ≥ 1 in magnitude (µs, counts as floats), fixed with 4 decimals when every one
    is 0 or within [0.01, 1000), else scientific with 3 significant digits."""
    nums = [abs(v) for v in values if isinstance(v, float) and math.isfinite(v) and v != 0.0]
    if all(x >= 1.0 for x in nums):
        return ".1f"
    if all(1e-2 <= x < 1e3 for x in nums):
        return ".4f"
    return ".2e"


def _cell(value: Any, fmt: str) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return format(value, fmt) if math.isfinite(value) else str(value)
    return str(value)


def markdown_table(summaries: Sequence[dict[str, Any]], columns: Sequence[str] = TABLE_COLUMNS) -> str:
    """A Markdown table with one row per summary; headers from :data:`COLUMN_LABELS`
    (with units), a column without a label under its summary key; one number format
    per column (:func:`_column_format`)."""
    heads = [COLUMN_LABELS.get(c, c) for c in columns]
    fmts = [_column_format([s.get(c) for s in summaries]) for c in columns]
    lines = ["| " + " | ".join(heads) + " |", "|" + "|".join("---" for _ in columns) + "|"]
    for s in summaries:
        lines.append("| " + " | ".join(_cell(s.get(c), f) for c, f in zip(columns, fmts)) + " |")
    return "\n".join(lines) + "\n"


_GEOMETRY_TEXT = {
    "clearance": "air between the collision shapes",
    "paper": "the paper's point model, column axis and arm point P_h to the link-4 centreline",
}


def write_outputs(results: Sequence[SimulationResult], robot: Robot, config: Config, out: Path) -> None:
    """comparison.json, comparison.md and per-scenario plots under ``out``."""
    from ..vishard7.model import Vishard7
    from . import plots

    out.mkdir(parents=True, exist_ok=True)
    summaries = [r.summary for r in results]
    (out / "comparison.json").write_text(json.dumps(summaries, indent=2) + "\n")
    c = config.criteria
    vishard7 = isinstance(robot, Vishard7)
    if vishard7:
        what = f"Geometry: {config.geometry.model} ({_GEOMETRY_TEXT[config.geometry.model]}). "
    else:
        n_pairs = len(results[0].pair_names) if results else 0
        what = (f"Robot: {config.robot.model} ({robot.nv} joints, task frame {robot.frame_name}), {n_pairs} "
                "distance pairs; `closest pair`: the one that came closest in that run. ")
    header = (
        "# vishard7-qp comparison\n\n" + what +
        f"d_m = {c.dist_min} m, d_M = {c.dist_max} m, k_SA = {c.k_sa}, k_CA = {c.k_ca} 1/s, "
        f"d_s = {config.damper.safety} m, d_inf = {config.damper.influence} m, xi = {config.damper.xi} m/s, "
        f"dt = {config.simulation.dt} s. Distances in m, residuals in m/s or rad/s, angles in rad, "
        "tick times in µs. `solve_us_median`: the QP's share of a tick (for `nullspace` the whole compiled "
        "tick — features, criteria, rows and the structural solve; for the others the backend call, made on "
        "every tick).\n\n"
    )
    table = markdown_table(summaries) if vishard7 else markdown_table(arm_rows(results), ARM_TABLE_COLUMNS)
    (out / "comparison.md").write_text(header + table)
    by_scenario: dict[str, list[SimulationResult]] = {}
    for r in results:
        by_scenario.setdefault(r.scenario, []).append(r)
    for name, group in by_scenario.items():
        if vishard7:
            try:
                pair = scenario_registry.get(name).pair
            except Exception:  # random scenarios are not registered
                pair = group[0].pair_names[0]
        else:  # the pair that came closest in any run
            pair = min((row["min_distance"], row["closest_pair"]) for row in arm_rows(group)
                       if row["closest_pair"] is not None)[1] if group[0].pair_names else None
        if pair is not None:
            plots.plot_distances(group, pair, out / f"{name}_distance.png", c.dist_min, config.damper.safety,
                                 c.dist_max)
        if not vishard7:  # the planar plots (yaw split, top view, criteria) are VISHARD7's
            continue
        # one panel per scheme: the QP backends give the same motion (the table shows it),
        # so the panels show the first backend's run only
        qp_runs = [r for r in group if r.resolver == "qp"]
        panels = [r for r in group if r.resolver != "qp"] + qp_runs[:1]
        plots.plot_yaw_split(panels, out / f"{name}_yaw_split.png")
        plots.plot_top_view(panels, robot, out / f"{name}_top_view.png")
        for r in panels:  # every scheme's criteria, weights and redundant joint velocity
            plots.plot_criteria(r, out / f"{name}_criteria_{r.resolver}.png", c.dist_min, c.dist_max, robot)
