"""Kinematic simulation at the control rate (docs/results.md, "The paper's three scenarios").

Each tick: the commanded twist is the reference twist plus a proportional correction
of the pose error, ω = ω_ref + K (pose_ref ⊖ pose); the resolver maps it to q̇; the
posture integrates q ← q + dt q̇. The log keeps one row per tick; the summary has the
keys of docs/summary.md.
"""

from __future__ import annotations

import csv
import functools
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from .config import Config
from .errors import InputError
from .kernels import ACCEPT_TOL
from .resolvers.base import Resolver, StepResult
from .robot import Robot
from .scenarios import Scenario

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

__all__ = ["SimulationResult", "simulate", "library_versions", "off_segment", "DAMPER_TOLERANCE", "SUMMARY_KEYS"]

#: A damped distance more than this below d_s counts as a damper violation [m].
DAMPER_TOLERANCE = 1e-4

#: The summary keys that scripts rely on (docs/summary.md; more follow them: ``fallback_ticks``, ...).
SUMMARY_KEYS = (
    "scenario", "resolver", "solver", "dt", "ticks", "min_distance_machine", "min_distance_human",
    "max_task_residual", "max_position_error", "max_orientation_error", "min_singularity_margin",
    "joint_limit_violations", "damper_violations", "relaxed_ticks", "tick_us_median", "tick_us_p99",
    "max_qdot_change", "config", "versions",
)


def off_segment(achieved: np.ndarray, commanded: np.ndarray) -> float:
    """Distance of ``achieved`` from the segment [0, ``commanded``]: the part of a handle
    velocity that was not asked for (sideways, against the command, or beyond it)."""
    norm = math.sqrt(float(commanded @ commanded))
    if norm < 1e-12:
        return math.sqrt(float(achieved @ achieved))
    along = float(achieved @ commanded) / norm
    perp2 = max(0.0, float(achieved @ achieved) - along * along)
    return math.sqrt(perp2 + (max(0.0, along - norm) + max(0.0, -along)) ** 2)


@functools.cache
def library_versions() -> dict[str, str]:
    """Versions of this package and of the libraries that shape its numbers (looked up
    once per process, on the first summary)."""
    import importlib.metadata as md

    out = {}
    for name in ("vishard7-qp", "pin", "coal", "numpy", "scipy", "qpsolvers", "proxsuite", "osqp", "daqp",
                 "quadprog", "clarabel", "piqp"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            out[name] = "not installed"
    return out


@dataclass
class SimulationResult:
    """The outcome of :func:`simulate`.

    Attributes:
        scenario: Scenario name. resolver: Resolver kind. solver: QP backend or "none".
        dt: Period [s]. pair_names: Distance pairs, in column order of the log.
        joint_names: Joint names, in column order of the log.
        log: Per-tick arrays: ``t`` [s] (T,), ``q`` (T, n), ``qdot`` (T, n), ``twist``
            (T, 6), ``distance`` [m] (T, P), ``c_ca`` (T, P), ``c_sa`` (T,),
            ``residual`` (T,), ``position_error`` [m] (T,), ``orientation_error``
            [rad] (T,), ``singularity_margin`` [rad] (T,), ``sa_term`` / ``ca_term``
            (T, n) (the criteria's contributions to q̇₀), ``damped`` / ``relaxed`` /
            ``fallback`` (T,) booleans, ``tick_us`` [µs] (T,), ``constraint_violation``
            (T,) (QP only, NaN otherwise), ``solve_us`` [µs] (T,) (QP backend time),
            ``uncommanded_linear`` [m/s] / ``uncommanded_angular`` [rad/s] (T,): the
            handle velocity J q̇ off the segment from 0 to the command,
            ``standstill_allowed`` (T,) booleans, ``hard_feasible`` (T,) (1, 0, NaN: not
            tried), ``shoulder`` [m] and ``shoulder_velocity`` [m/s] (T, 2) (VISHARD7: the
            operator's shoulder).
        summary: The summary dict (its keys: docs/summary.md).
    """

    scenario: str
    resolver: str
    solver: str
    dt: float
    pair_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    log: dict[str, np.ndarray]
    summary: dict[str, Any] = field(default_factory=dict)

    def write_summary(self, path: str | Path) -> None:
        """Write ``summary`` as JSON."""
        Path(path).write_text(json.dumps(self.summary, indent=2) + "\n")

    def write_csv(self, path: str | Path) -> None:
        """Write the log, one row per tick (t, q, q̇, distances, weights, residual, ...)."""
        n = len(self.joint_names)
        header = ["t"] + [f"q{i + 1}" for i in range(n)] + [f"qdot{i + 1}" for i in range(n)]
        header += [f"distance_{p}" for p in self.pair_names] + [f"c_ca_{p}" for p in self.pair_names]
        header += ["c_sa", "residual", "position_error", "orientation_error", "singularity_margin",
                   "damped", "relaxed", "fallback", "tick_us"]
        lg = self.log
        cols = [lg["t"][:, None], lg["q"], lg["qdot"], lg["distance"], lg["c_ca"]]
        cols += [lg[k][:, None].astype(float) for k in
                 ("c_sa", "residual", "position_error", "orientation_error", "singularity_margin",
                  "damped", "relaxed", "fallback", "tick_us")]
        table = np.hstack(cols)
        with Path(path).open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(header)
            for row in table:
                writer.writerow([f"{x:.9g}" for x in row])


def _summarize(result: SimulationResult, robot: Robot, config: Config) -> dict[str, Any]:
    safety = config.damper.safety
    lg = result.log
    s: dict[str, Any] = {
        "scenario": result.scenario,
        "resolver": result.resolver,
        "solver": result.solver,
        "dt": result.dt,
        "ticks": int(lg["t"].size),
    }
    for name in ("machine", "human") + tuple(p for p in result.pair_names if p not in ("machine", "human")):
        key = f"min_distance_{name}"
        if name in result.pair_names:
            s[key] = float(lg["distance"][:, result.pair_names.index(name)].min())
        elif name == "human" and any("/" in p for p in result.pair_names):
            # the operator in 3-D: the closest of the device's shapes to any limb
            limbs = [j for j, p in enumerate(result.pair_names) if "/" in p]
            s[key] = float(lg["distance"][:, limbs].min())
        else:
            s[key] = None
    s["max_task_residual"] = float(lg["residual"].max())
    s["max_position_error"] = float(lg["position_error"].max())
    s["max_orientation_error"] = float(lg["orientation_error"].max())
    margin = lg["singularity_margin"]
    s["min_singularity_margin"] = float(np.nanmin(margin)) if np.isfinite(margin).any() else None
    q = lg["q"]
    tol = 1e-9
    outside = (q < robot.q_min - tol) | (q > robot.q_max + tol)
    s["joint_limit_violations"] = int(outside.any(axis=1).sum())
    # how much further outside its range any joint got than it started [rad or m]
    excess = np.maximum(np.maximum(robot.q_min - q, q - robot.q_max), 0.0)
    s["max_limit_overshoot"] = float((excess - excess[0]).max()) if q.shape[0] else 0.0
    below = (lg["distance"] < safety - DAMPER_TOLERANCE).any(axis=1) if lg["distance"].size else np.zeros(0, bool)
    s["damper_violations"] = int(below.sum())
    s["relaxed_ticks"] = int(lg["relaxed"].sum())
    s["tick_us_median"] = float(np.median(lg["tick_us"]))
    s["tick_us_p99"] = float(np.percentile(lg["tick_us"], 99))
    solve = lg["solve_us"][np.isfinite(lg["solve_us"])]
    # the QP solve's own share of a tick (structural solve or backend call); None for gp
    s["solve_us_median"] = float(np.median(solve)) if solve.size else None
    s["fallback_ticks"] = int(lg["fallback"].sum())
    s["damped_ticks"] = int(lg["damped"].sum())
    viol = lg["constraint_violation"]
    # the smallest slack h − G q̇ of any damper row or bound over the run [m/s or rad/s]:
    # ≥ 0 every constraint held (a row at its bound gives 0; −1e-9 is solver tolerance),
    # < 0 one was broken by that much (a fallback or an infeasible start); None for gp
    s["min_constraint_margin"] = -float(np.nanmax(viol)) if np.isfinite(viol).any() else None
    change = np.abs(np.diff(lg["qdot"], axis=0)).max(axis=1) if lg["qdot"].shape[0] > 1 else np.zeros(1)
    s["max_qdot_change"] = float(change.max())
    s["qdot_change_p999"] = float(np.percentile(change, 99.9))
    s["non_finite_ticks"] = int((~np.isfinite(lg["qdot"])).any(axis=1).sum())
    # faithfulness: the handle's motion that was not commanded, where standing still was
    # allowed (docs/formulation.md §6: on those ticks the handle moves less, never elsewhere)
    still = lg["standstill_allowed"]
    s["max_uncommanded_linear"] = float(lg["uncommanded_linear"][still].max()) if still.any() else 0.0
    s["max_uncommanded_angular"] = float(lg["uncommanded_angular"][still].max()) if still.any() else 0.0
    # the same where q̇ = 0 met every level above the hand (docs/formulation.md §6): the
    # rows and bounds, and the per-tick bound |0 − q̇_last| ≤ qp.max_qdot_change (QP only)
    rest = _rest_reachable(lg["qdot"], still, config.qp.max_qdot_change if result.resolver == "qp" else 0.0)
    s["max_uncommanded_linear_rest_reachable"] = float(lg["uncommanded_linear"][rest].max()) if rest.any() else 0.0
    s["max_uncommanded_angular_rest_reachable"] = float(lg["uncommanded_angular"][rest].max()) if rest.any() else 0.0
    inexact = lg["residual"] > ACCEPT_TOL  # the tolerance a solve is accepted within
    s["inexact_ticks"] = int(inexact.sum())
    # inexact although the structural solve found the hard QP feasible (numerics)
    s["inexact_feasible_ticks"] = int((inexact & (lg["hard_feasible"] == 1.0)).sum())
    s["moving_shoulder"] = bool(np.ptp(lg["shoulder"], axis=0).max() > 0.0) if lg["shoulder"].size else False
    joint = getattr(robot, "singularity_joint", None)
    if joint is not None:  # ticks where the wrist passes q_j = 0 or π
        x = lg["q"][:, joint]
        s["singularity_crossings"] = int((np.diff(np.sign(x)) != 0).sum()
                                         + (np.diff(np.sign(x - math.pi)) != 0).sum())
    s["config"] = config.to_dict()
    s["versions"] = library_versions()
    return s


def _rest_reachable(qdot: np.ndarray, still: np.ndarray, max_change: float) -> np.ndarray:
    """Ticks (T,) on which q̇ = 0 met every level above the hand's: ``still`` (every row
    and bound) and, after the first tick, |q̇_last|∞ ≤ ``max_change`` [rad/s] (0: no
    per-tick bound). On them the hand's segment is reachable (s = 0 is on it), so the
    strict order keeps the handle on its command."""
    rest = still.copy()
    if max_change > 0.0 and qdot.shape[0] > 1:
        rest[1:] &= np.abs(qdot[:-1]).max(axis=1) <= max_change * (1.0 + 1e-9)
    return rest


def _new_log(ticks: int, dt: float, n: int, npairs: int) -> dict[str, np.ndarray]:
    """The per-tick arrays of :class:`SimulationResult`'s ``log``, to be filled."""
    return {
        "t": np.arange(ticks) * dt,
        "q": np.empty((ticks, n)), "qdot": np.empty((ticks, n)), "twist": np.empty((ticks, 6)),
        "distance": np.empty((ticks, npairs)), "c_ca": np.empty((ticks, npairs)),
        "c_sa": np.empty(ticks), "residual": np.empty(ticks), "position_error": np.empty(ticks),
        "orientation_error": np.empty(ticks), "singularity_margin": np.full(ticks, np.nan),
        "sa_term": np.empty((ticks, n)), "ca_term": np.empty((ticks, n)),
        "damped": np.zeros(ticks, bool), "relaxed": np.zeros(ticks, bool),
        "fallback": np.zeros(ticks, bool), "tick_us": np.empty(ticks),
        "constraint_violation": np.empty(ticks), "solve_us": np.empty(ticks),
        "uncommanded_linear": np.empty(ticks), "uncommanded_angular": np.empty(ticks),
        "standstill_allowed": np.zeros(ticks, bool), "hard_feasible": np.full(ticks, np.nan),
        "shoulder": np.full((ticks, 2), np.nan), "shoulder_velocity": np.zeros((ticks, 2)),
        "operator": np.full((ticks, 18), np.nan),  # the 3-D operator's keypoints (6 x 3) [m]
    }


def _record(lg: dict[str, np.ndarray], k: int, out: StepResult, handle: np.ndarray, twist: np.ndarray, m: int,
            q: np.ndarray) -> None:
    """Tick k of the log: the step's result, and the handle's velocity J q̇ [m/s, rad/s]
    measured against the segment from 0 to the command (``m``: the task's size)."""
    lg["uncommanded_linear"][k] = off_segment(handle[:3], twist[:3])
    lg["uncommanded_angular"][k] = off_segment(handle[3:], twist[3:]) if m == 6 else 0.0
    lg["standstill_allowed"][k] = out.standstill_allowed
    feasible = out.hard_feasible
    lg["hard_feasible"][k] = np.nan if feasible is None else float(feasible)
    lg["q"][k] = q
    lg["qdot"][k] = out.qdot
    lg["twist"][k] = twist
    lg["distance"][k] = out.distances
    pref = out.preference
    lg["c_ca"][k] = pref.c_ca
    lg["c_sa"][k] = pref.c_sa
    lg["residual"][k] = out.task_residual
    lg["sa_term"][k] = pref.singularity_term
    lg["ca_term"][k] = pref.collision_term
    lg["damped"][k] = out.damped
    lg["relaxed"][k] = out.relaxed
    lg["fallback"][k] = out.fallback
    violation, solve = out.constraint_violation, out.solve_time_s  # None: not applicable (gp)
    lg["constraint_violation"][k] = math.nan if violation is None else violation
    lg["solve_us"][k] = math.nan if solve is None else solve * 1e6


def simulate(robot: Robot, resolver: Resolver, scenario: Scenario, *, config: Config | None = None,
             q0: np.ndarray | None = None, duration: float | None = None) -> SimulationResult:
    """Run ``scenario`` with ``resolver`` in closed loop and return the log and summary.

    Args:
        robot: The robot the resolver was built for.
        resolver: Any resolver (its ``dt`` is the simulation period).
        scenario: The scenario (start posture and reference motion).
        config: Source of ``simulation.pose_gain`` and ``damper.safety`` (the threshold
            of ``damper_violations``); default: the resolver's config, else ``Config()``.
        q0: Start posture; default: ``robot.posture_from_handle`` of the scenario's start.
        duration: Simulated time [s]; default: the scenario's.

    ``damper_violations`` uses the same d_s for every resolver, so the gradient-projection
    schemes (which have no damper) are measured against the same safety distance.
    """
    config = config or getattr(resolver, "config", None) or Config()
    gain = config.simulation.pose_gain
    dt = resolver.dt
    if q0 is None:
        q = robot.posture_from_handle(scenario.start_handle, scenario.start_heading)  # type: ignore[attr-defined]
    else:
        q = np.array(q0, dtype=float)
    duration = scenario.duration if duration is None else duration
    ticks = int(round(duration / dt))
    n, npairs = robot.nv, len(resolver.pairs)

    # A private pinocchio data for the pose feedback, so the resolver's cache is untouched.
    model = robot.model
    data = model.createData()
    fid = robot.frame_id
    pin.framesForwardKinematics(model, data, q)
    p0 = data.oMf[fid].translation.copy()
    r0 = data.oMf[fid].rotation.copy()
    margin_fn = getattr(robot, "singularity_margin", None)

    lg = _new_log(ticks, dt, n, npairs)
    geometry = getattr(robot, "geometry", None)
    shoulder0 = getattr(geometry, "shoulder", None)
    names = getattr(resolver, "obstacle_names", ())
    moving = shoulder0 is not None and scenario.moves_shoulder and "shoulder" in names
    # the operator in 3-D: keypoints for a tracked resolver, the 3-D shoulder for an
    # estimated one, the same shoulder's (x, y) for a planar one
    in_3d = shoulder0 is not None and scenario.operator is not None
    shape = resolver.obstacle_shape("operator") if in_3d and "operator" in names else ()
    tracked = len(shape) == 2  # (k, 3) keypoints; an estimated arm takes the shoulder
    rows = shape[0] if tracked else 0
    hand_z0 = float(p0[2])
    if in_3d and tracked:
        given = scenario.operator_state(0.0, shoulder0, p0, np.zeros(3), hand_z0)[0].shape[0]
        if given < rows:
            raise InputError("operator", f"scenario {scenario.name!r} gives {given} keypoints; the resolver's "
                             f"[operator] model needs {rows} (arms = {rows // 3})")
    twist = np.empty(6)
    # a position task (``resolver.task = "position"``) is given the linear part only: its
    # orientation is free (logged, not commanded)
    m = getattr(resolver, "task_size", 6)
    command = twist[:m]
    resolver.reset()
    clock = time.perf_counter
    for k in range(ticks):
        ref = scenario.reference(k * dt, p0, r0)
        pin.framesForwardKinematics(model, data, q)
        pose = data.oMf[fid]
        e_p = ref.position - pose.translation
        e_r = pin.log3(ref.rotation @ pose.rotation.T)  # world-frame rotation error [rad]
        twist[:3] = ref.linear + gain * e_p
        twist[3:] = ref.angular + gain * e_r
        obstacles = scenario.obstacles(k * dt, shoulder0) if moving else None
        if in_3d:
            points, vels = scenario.operator_state(k * dt, shoulder0, pose.translation, ref.linear, hand_z0)
            lg["operator"][k, :points.size] = points.ravel()
            if tracked:
                obstacles = {"operator": (np.ascontiguousarray(points[:rows]), np.ascontiguousarray(vels[:rows]))}
            elif "shoulder" in names:
                obstacles = {"shoulder": (points[0].copy(), vels[0].copy())}
        t0 = clock()
        out = resolver.step(q, command, obstacles)
        lg["tick_us"][k] = (clock() - t0) * 1e6
        if shoulder0 is not None:
            if obstacles is not None and "shoulder" in obstacles:
                lg["shoulder"][k] = obstacles["shoulder"][0][:2]
                lg["shoulder_velocity"][k] = obstacles["shoulder"][1][:2]
            elif in_3d:
                lg["shoulder"][k] = lg["operator"][k, :2]
            else:
                lg["shoulder"][k] = shoulder0
        _record(lg, k, out, pin.computeFrameJacobian(model, data, q, fid, _LWA) @ out.qdot, twist, m, q)
        lg["position_error"][k] = math.sqrt(float(e_p @ e_p))
        lg["orientation_error"][k] = math.sqrt(float(e_r @ e_r))
        if margin_fn is not None:
            lg["singularity_margin"][k] = margin_fn(q)
        q = q + dt * out.qdot
    result = SimulationResult(
        scenario=scenario.name, resolver=resolver.kind,
        solver=getattr(resolver, "solver_name", "none"), dt=dt,
        pair_names=resolver.pair_names, joint_names=robot.joint_names, log=lg,
    )
    result.summary = _summarize(result, robot, config)
    if getattr(resolver, "config", None) is not None:  # the configuration that made the resolver
        result.summary["config"] = resolver.config.to_dict()
    return result
