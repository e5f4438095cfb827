"""The operator in 3-D: random runs with tracked arms, planar vs 3-D on the paper's
scenarios, and the tick's cost.

    python benchmarks/bench_operator.py runs --runs 2000 --jobs 2     # ~25 min on 2 cores
    python benchmarks/bench_operator.py table                         # planar vs 3-D, ~2 min
    python benchmarks/bench_operator.py cost                          # the tick's cost, ~2 min
    python benchmarks/bench_operator.py elbow --runs 2000             # the estimated elbow, ~1 min

``runs``: each random run starts as the moving-operator benchmark's
(:func:`vishard7_qp.scenarios.random_moving_operator`: link 4 near the operator, the
shoulder wandering, the handle commanded towards the shoulder, the column or out of
reach, half with a yaw; here the shoulder's waves at up to 0.2 m/s per axis), and adds
the operator's arms in 3-D (:class:`vishard7_qp.scenarios.OperatorMotion`): the shoulder
0.25-0.45 m above the handle, the elbow swinging about the shoulder-wrist axis; in
half the runs a lean-in of 3-12 cm towards the device, in half the other hand reaching
over link 4 (to 10-16 cm above where it starts). The start is redrawn until every device shape is ≥ d_s + 5 mm from every
limb. The resolver is the QP with ``[operator] model = "tracked", arms = 2``; it gets
the keypoints and their velocities by finite differences over a tick (as a tracker's).
The command is the reference's twist plus the pose feedback (gain 20/s), the feedback
capped at 0.5 m/s and 2 rad/s (``FEEDBACK_*``). The tracker's keypoints follow the
motion's (:func:`follow`): no faster than 0.3 m/s (``--keypoint-speed``), but the
holding wrist, the hand's length from the handle towards the shoulder, and the holding
elbow, on a rigid arm whose swivel is carried along the shoulder-wrist axis and changes
as the motion's swivel does.
Measured per run, independently of the resolver's numbers:

* the clearance by coal between the URDF's shapes of links 2-4 and the limbs (capsules
  made here from the keypoints, not by the library) on every tick whose model distance is
  within 8 cm, and every 10th;
* on every tick that ends below d_s − 1 mm, whether any q̇ within the speed and limit
  bounds meets every clearance row (an LP, scipy's HiGHS, on the tick's own rows); once
  a stretch below began on such a forced tick, its later ticks whose q̇ meets every
  clearance row count as recovering (the damper's way back), the others as misses;
* the per-tick change of q̇, the handle's motion off its command where standing still
  met every row, NaN, exceptions, statuses, and the fastest keypoint (the held wrist
  apart: it moves with the handle).

``table``: the paper's man-machine scenarios and the three 3-D ones with the planar,
tracked and estimated models, side by side: the model's own distance and coal's 3-D
clearance of the scenario's two arms and torso; where the planar model reports a
collision the 3-D arm does not have, and where it misses one (the posture drawn in
``operator_postures.png``).

``cost``: ``step_into`` over the 3-D scenarios' recorded inputs, per model: median,
p99, p99.9 [µs] over every tick, warmed up, several rounds.

Writes ``operator_<part>.json`` / ``.md`` (``--out``; default ``results/bench/``).
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import gzip
import json
import math
import sys
import time
import tomllib
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402
from bench_moving import merge_note, merged_runs, no_safe_velocity, run_basics  # noqa: E402  (the same LP, figures, merge)

import vishard7_qp as v7  # noqa: E402
from vishard7_qp import scenarios  # noqa: E402

SAFETY_TOLERANCE = 1e-3
CHANGE_LIMIT = 0.05 * (1.0 + 1e-9)
TAIL = 0.01
#: The 3-D operator's model in the runs.
TRACKED = {"operator": {"model": "tracked", "arms": 2}}
MODELS = {"planar": {}, "tracked": TRACKED, "estimated": {"operator": {"model": "estimated"}}}
#: The table's rows: the three models with the QP, and the singularity-only scheme (blind
#: to the operator) whose run shows what the planar model would report on a path that
#: avoidance does not bend: its false alarms.
TABLE_RUNS = {**{m: (c, "qp") for m, c in MODELS.items()}, "planar, blind run (gp-sa)": ({}, "gp-sa")}
#: The pose feedback's part of the command is capped [m/s, rad/s], as a device's
#: controller caps it: a handle held off its reference by the operator's body (the
#: torso in its way) would otherwise wind the command up (7 m/s measured after 2 s).
FEEDBACK_LINEAR, FEEDBACK_ANGULAR = 0.5, 2.0


def _capped(v: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v if n <= limit else v * (limit / n)


#: The fastest a keypoint other than the holding wrist moves [m/s] (``--keypoint-speed``).
KEYPOINT_SPEED = 0.3
#: The holding wrist: it moves with the handle, at whatever speed the handle moves.
HELD_KEYPOINT = 2
#: Any reference direction for :func:`~vishard7_qp.kernels.limbs.elbow_position`: only
#: its circle (centre, radius) is used.
_ANY_DOWN = np.array((0.0, 0.0, -1.0))


def follow(shown: np.ndarray, target: np.ndarray, limit: float, dt: float, turn: float,
           arm: tuple[float, float] = (0.30, 0.27)) -> np.ndarray:
    """The tracked keypoints one tick on, a person's limbs no faster than ``limit``
    [m/s]: each keypoint moves towards the motion's by at most ``limit * dt`` [m], but
    the holding wrist, which is where the handle is, and the holding elbow, which stays
    on its arm (upper arm and forearm ``arm`` [m] long): its direction off the
    shoulder-wrist axis is carried along as the axis turns (the axis' least rotation)
    and turned about it by ``turn`` [rad], the motion's own change of swivel over the
    tick. Without this the motion's elbow, a function of the handle's position, races
    where the device drags the handle near the swivel reference's singular direction
    (18 m/s measured in run 755)."""
    from vishard7_qp.kernels.limbs import elbow_position

    step = target - shown
    length = np.linalg.norm(step, axis=1)
    scale = np.minimum(1.0, limit * dt / np.maximum(length, 1e-300))
    out = shown + step * scale[:, None]
    out[HELD_KEYPOINT] = target[HELD_KEYPOINT]
    s, w = out[0], out[2]
    axis = w - s
    dist = float(np.linalg.norm(axis))
    lowest = np.empty(3)
    rad = elbow_position(s, w, arm[0], arm[1], 0.0, _ANY_DOWN, lowest)
    if rad <= 0.0:  # the arm straight (or folded flat): the elbow on its axis
        out[1] = lowest
        return out
    n = axis / dist
    centre = s + ((lowest - s) @ n) * n  # a point of the circle projected on its axis

    def off_axis(v: np.ndarray, along: np.ndarray) -> np.ndarray | None:
        v = v - (v @ along) * along
        norm = float(np.linalg.norm(v))
        return v / norm if norm > 1e-12 else None

    last_axis = shown[2] - shown[0]
    m = off_axis(shown[1] - shown[0], last_axis / max(float(np.linalg.norm(last_axis)), 1e-12))
    m = None if m is None else off_axis(m, n)
    if m is None:
        out[1] = lowest
        return out
    # positive swivel turns the elbow by the right hand about the axis from the wrist to the shoulder
    m = math.cos(turn) * m + math.sin(turn) * np.cross(-n, m)
    out[1] = centre + rad * m
    return out


# --- an independent 3-D operator (capsules from keypoints) and coal -----------------

class Meter:
    """coal between the URDF's collision shapes on links 2-4 and the operator's capsules,
    made here from the keypoints as docs/operator.md defines them (not by the library)."""

    def __init__(self, robot: v7.Vishard7, config: v7.config.OperatorConfig) -> None:
        import coal
        import pinocchio as pin

        self.coal, self.pin = coal, pin
        self.model = robot.model
        self.data = robot.model.createData()
        self.gm = robot.collision_geometry
        self.gd = self.gm.createData()
        self.shapes = [i for i, g in enumerate(self.gm.geometryObjects) if g.name.split("_")[0] in
                       ("link2", "link3", "link4")]
        #: link 4's vertical cylinder: its axis runs through the handle, not watched against
        #: the holding forearm (docs/operator.md)
        self.around_handle = {i for i in self.shapes if self.gm.geometryObjects[i].name == "link4_1"}
        self.c = config

    LIMBS = ("upper_arm", "forearm", "other_upper_arm", "other_forearm", "torso")

    def limbs(self, p: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, float]]:
        c = self.c
        e_w = p[1] - p[2]
        length = float(np.linalg.norm(e_w))
        fore_end = p[2] + min(c.hold_length, length) * e_w / length
        out = [(p[0], p[1], c.upper_arm_radius), (p[1], fore_end, c.forearm_radius)]
        if p.shape[0] == 6:
            out += [(p[3], p[4], c.upper_arm_radius), (p[4], p[5], c.forearm_radius)]
            mid = 0.5 * (p[0] + p[3])
            top = mid - np.array((0.0, 0.0, c.torso_top))
            out.append((top, top - np.array((0.0, 0.0, c.torso_length)), c.torso_radius))
        return out

    def clearance(self, q: np.ndarray, points: np.ndarray) -> float:
        return self.closest(q, points)[0]

    def closest(self, q: np.ndarray, points: np.ndarray) -> tuple[float, str]:
        """(coal's smallest clearance [m], the limb it is to)."""
        per = self.per_limb(q, points)
        limb = min(per, key=per.get)
        return per[limb], limb

    def per_limb(self, q: np.ndarray, points: np.ndarray) -> dict[str, float]:
        """coal's smallest clearance [m] of links 2-4 to each limb."""
        coal, pin = self.coal, self.pin
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateGeometryPlacements(self.model, self.data, self.gm, self.gd)
        out: dict[str, float] = {}
        for limb, (a, b, r) in zip(self.LIMBS, self.limbs(points)):
            best = math.inf
            axis = b - a
            length = float(np.linalg.norm(axis))
            if length > 1e-9:
                z = axis / length
                helper = np.array((1.0, 0.0, 0.0)) if abs(z[0]) < 0.9 else np.array((0.0, 1.0, 0.0))
                x = np.cross(helper, z)
                x /= np.linalg.norm(x)
                rot = np.column_stack((x, np.cross(z, x), z))
                geom = coal.Capsule(r, length)
            else:
                rot, geom = np.eye(3), coal.Sphere(r)
            tf = coal.Transform3s(rot, 0.5 * (a + b))
            for i in self.shapes:
                if limb == "forearm" and i in self.around_handle:  # the grip's: as docs/operator.md says
                    continue
                m = self.gd.oMg[i]
                req, res = coal.DistanceRequest(), coal.DistanceResult()
                coal.distance(self.gm.geometryObjects[i].geometry, coal.Transform3s(m.rotation, m.translation),
                              geom, tf, req, res)
                best = min(best, res.min_distance)
            out[limb] = best
        return out


# --- random runs --------------------------------------------------------------------

def random_operator(rng: np.random.Generator, robot: v7.Vishard7, q0: np.ndarray,
                    scenario: scenarios.Scenario, meter: Meter) -> scenarios.Scenario:
    """The scenario with random 3-D arms whose start is ≥ d_s + 5 mm from the device."""
    import pinocchio as pin

    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q0)
    hand = data.oMf[robot.frame_id].translation.copy()
    l4 = 0.5 * (data.oMf[robot.model.getFrameId("link4_start")].translation
                + data.oMf[robot.model.getFrameId("link4_end")].translation)
    for _ in range(200):
        amplitude = float(rng.uniform(0.0, 0.8))
        omega = min(2.0 * math.pi, 0.7 / max(amplitude, 1e-3))
        kwargs: dict[str, Any] = {
            "shoulder_height": float(rng.uniform(0.25, 0.45)), "swivel": float(rng.uniform(-0.3, 0.8)),
            "swing_waves": ((amplitude, omega, float(rng.uniform(0, 2 * math.pi))),),
            "other_side": (0.0, float(rng.choice((-1.0, 1.0)))),
        }
        if rng.random() < 0.5:  # lean in towards the device, at most 0.1 m/s... 0.25 m/s
            amount = float(rng.uniform(0.03, 0.12))
            d = np.array((-1.0, float(rng.uniform(-0.5, 0.5)), -float(rng.uniform(0.2, 0.8))))
            kwargs.update(lean_direction=tuple(d / np.linalg.norm(d)),
                          lean=scenarios.Profile(amount, max(7.5 * amount, 0.4), start=float(rng.uniform(0.2, 2.0))))
        if rng.random() < 0.5:  # the other hand reaches over link 4 (10-16 cm above it), at most 0.28 m/s
            target = l4 + np.array((0.0, float(rng.uniform(-0.08, 0.08)), float(rng.uniform(0.10, 0.16))))
            kwargs.update(reach_target=tuple(target), reach=scenarios.Profile(
                float(rng.uniform(0.6, 1.0)), 3.0, start=float(rng.uniform(0.2, 1.0))))
        candidate = dataclasses.replace(scenario, operator=scenarios.OperatorMotion(**kwargs))
        points, _ = candidate.operator_state(0.0, robot.geometry.shoulder, hand, np.zeros(3), float(hand[2]))
        if meter.clearance(q0, points) >= 0.055:
            return candidate
    raise NoClearStart("no start clear of the arms")


class NoClearStart(RuntimeError):
    """The generator found no start clear of the arms (the run is drawn again)."""


#: Draws of a run's set-up before the generator gives up (each from its own stream).
START_DRAWS = 20


def random_run(seed: int, index: int) -> tuple[v7.Vishard7, v7.Config, Meter, scenarios.Scenario, Any, np.ndarray]:
    """One random run's set-up (seed, index): robot, config, meter, scenario, resolver, start q
    (:func:`drawn_run`'s)."""
    return drawn_run(seed, index)[0]


def drawn_run(seed: int, index: int, overrides: dict[str, dict[str, Any]] | None = None,
              ) -> tuple[tuple[v7.Vishard7, v7.Config, Meter, scenarios.Scenario, Any, np.ndarray], int]:
    """(:func:`random_run`'s set-up, how many draws were discarded). Where the first draw
    (stream [seed, index]) has no start clear of the arms, the set-up is drawn again from
    [seed, index, 1], [seed, index, 2], ...: a generator's miss, not the resolver's.
    ``overrides``: config sections' keys set over the tracked model's (``--config``)."""
    from vishard7_qp.scenarios import random_moving_operator

    robot = v7.Vishard7()
    config = v7.Config.from_dict(TRACKED).with_overrides(**(overrides or {}))
    meter = Meter(robot, config.operator)
    for draw in range(START_DRAWS):
        rng = np.random.default_rng([seed, index] if draw == 0 else [seed, index, draw])
        base, q = random_moving_operator(rng, index, robot=robot, max_speed=0.2)
        try:
            scenario = random_operator(rng, robot, q, base, meter)
        except NoClearStart:
            continue
        return (robot, config, meter, scenario, v7.make_resolver(robot, config), q), draw
    raise NoClearStart(f"no start clear of the arms in {START_DRAWS} draws")


def closed_loop(robot: v7.Vishard7, config: v7.Config, scenario: scenarios.Scenario, resolver: Any, q: np.ndarray,
                speed: float = KEYPOINT_SPEED):
    """The runs' closed loop, a tick at a time: yields (k, q, q_next, twist, points, vel,
    out) — the posture the tick was solved at and the next (q + dt q̇), the command, the
    tracked keypoints (no faster than ``speed`` m/s but the held ones, :func:`follow`;
    inf: as the motion makes them) and their velocities by finite difference (zero on
    the first tick), and the step's result. ``twist`` is one array, rewritten each tick."""
    import pinocchio as pin

    model, data, fid = robot.model, robot.model.createData(), robot.frame_id
    pin.framesForwardKinematics(model, data, q)
    p0, r0 = data.oMf[fid].translation.copy(), data.oMf[fid].rotation.copy()
    dt, gain = resolver.dt, config.simulation.pose_gain
    twist = np.empty(6)
    last_pts = None
    for k in range(int(round(scenario.duration / dt))):
        t = k * dt
        ref = scenario.reference(t, p0, r0)
        pin.framesForwardKinematics(model, data, q)
        pose = data.oMf[fid]
        twist[:3] = ref.linear + _capped(gain * (ref.position - pose.translation), FEEDBACK_LINEAR)
        twist[3:] = ref.angular + _capped(gain * pin.log3(ref.rotation @ pose.rotation.T), FEEDBACK_ANGULAR)
        points, _ = scenario.operator_state(t, robot.geometry.shoulder, pose.translation.copy(), ref.linear,
                                            float(p0[2]))
        if last_pts is not None and math.isfinite(speed):
            turn = scenario.operator.swivel_at(t) - scenario.operator.swivel_at(t - dt)
            points = follow(last_pts, points, speed, dt, turn)
        vel = np.zeros((6, 3)) if last_pts is None else (points - last_pts) / dt  # a tracker's
        last_pts = points
        out = resolver.step(q, twist, {"operator": (points, vel)})
        q_next = q + dt * out.qdot
        yield k, q, q_next, twist, points, vel, out
        q = q_next


def run_case(args: tuple[int, int] | tuple[int, int, float]) -> dict[str, Any]:
    """One random run: (seed, index[, keypoint speed limit m/s, default KEYPOINT_SPEED;
    inf: the motion's keypoints as they are])."""
    import pinocchio as pin

    from vishard7_qp.simulation import off_segment

    seed, index = args[0], args[1]
    speed = args[2] if len(args) > 2 else KEYPOINT_SPEED
    overrides = args[3] if len(args) > 3 else None
    row: dict[str, Any] = {"index": index, "exception": None}
    try:
        (robot, config, meter, scenario, resolver, q), row["redraws"] = drawn_run(seed, index, overrides)
        row["name"] = scenario.name
        model, data, fid = robot.model, robot.model.createData(), robot.frame_id
        safety = config.damper.safety
        rows = sum(p.witness_count for p in resolver.pairs)
        ticks = int(round(scenario.duration / resolver.dt))
        changes = np.zeros(ticks)
        statuses: collections.Counter = collections.Counter()
        min_coal, worst_tick = math.inf, -1
        unsafe = infeasible = unverified = recovering = 0
        forced = False  # this stretch below d_s - 1 mm began where no q̇ could keep it
        off_lin = off_ang = fastest = 0.0
        last_qd = None
        nan = False
        for k, q, q_next, twist, points, vel, out in closed_loop(robot, config, scenario, resolver, q, speed):
            if k > 0:
                fastest = max(fastest, float(np.linalg.norm(np.delete(vel, 2, axis=0), axis=1).max()))
            qd = out.qdot
            if not np.all(np.isfinite(qd)):
                nan = True
                break
            statuses[out.detail.split(" (")[0] if out.detail.startswith("solved") else out.detail] += 1
            if last_qd is not None:
                changes[k] = float(np.abs(qd - last_qd).max())
            last_qd = qd.copy()
            if out.standstill_allowed and "hand" not in out.detail:
                handle = pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED) @ qd
                off_lin = max(off_lin, off_segment(handle[:3], twist[:3]))
                off_ang = max(off_ang, off_segment(handle[3:], twist[3:]))
            near = min(out.distances[1:]) < 0.08 or k % 10 == 0
            if near:
                d = meter.clearance(q_next, points)
                if d < min_coal:
                    min_coal, worst_tick = d, k
                if d < safety - SAFETY_TOLERANCE:
                    unsafe += 1
                    none = no_safe_velocity(resolver._problem(rate_box=False), rows)
                    forced = forced or none
                    infeasible += int(none)
                    # after a forced entry, a tick whose q̇ meets every clearance row is
                    # the damper's way back (d grows at gain (d_s - d)), not a miss
                    back = not none and forced and "safety" not in out.gave_way
                    recovering += int(back)
                    unverified += int(not none and not back)
                else:
                    forced = False
        row.update({
            "min_clearance_coal": min_coal, "worst_tick": worst_tick, "ticks_below_safety": unsafe,
            "ticks_below_safety_feasible": unverified, "ticks_no_safe_velocity": infeasible,
            "ticks_recovering": recovering,
            "max_qdot_change": float(changes.max()), "qdot_changes": ticks - 1,
            "qdot_changes_over_limit": int((changes > CHANGE_LIMIT).sum()),
            "qdot_change_tail": sorted(changes[changes > TAIL].tolist()),
            "max_uncommanded_linear": off_lin, "max_uncommanded_angular": off_ang,
            "fastest_keypoint": fastest, "nan": nan, "statuses": dict(statuses),
        })
    except Exception as exc:  # counted, never hidden
        row["exception"] = f"{type(exc).__name__}: {exc}"
    return row


def statistics(rows: list[dict[str, Any]], safety: float) -> dict[str, Any]:
    ok, changes, tail, above, statuses, worst = run_basics(rows)
    return {
        "runs": len(rows), "exceptions": len(rows) - len(ok), "nan_runs": sum(r["nan"] for r in ok),
        "runs_redrawn": sum(r.get("redraws", 0) > 0 for r in ok),
        "min_clearance_coal": min(r["min_clearance_coal"] for r in ok),
        "runs_below_safety": sum(r["min_clearance_coal"] < safety - SAFETY_TOLERANCE for r in ok),
        "runs_below_safety_where_feasible": sum(r["ticks_below_safety_feasible"] > 0 for r in ok),
        "ticks_below_safety": sum(r["ticks_below_safety"] for r in ok),
        "ticks_no_safe_velocity": sum(r["ticks_no_safe_velocity"] for r in ok),
        "ticks_recovering": sum(r.get("ticks_recovering", 0) for r in ok),
        "max_qdot_change": max(r["max_qdot_change"] for r in ok),
        "p999_qdot_change": float(tail[above]) if tail.size > above else TAIL,
        "share_changes_over_limit": sum(r["qdot_changes_over_limit"] for r in ok) / max(1, changes),
        "max_uncommanded_linear": max(r["max_uncommanded_linear"] for r in ok),
        "max_uncommanded_angular": max(r["max_uncommanded_angular"] for r in ok),
        "fastest_keypoint": max(r["fastest_keypoint"] for r in ok),
        "ticks": changes + len(ok),
        "statuses": dict(statuses.most_common()),
        "worst_runs": [{k: r[k] for k in ("index", "name", "min_clearance_coal", "worst_tick", "max_qdot_change")}
                       for r in worst],
        "exception_texts": sorted({r["exception"] for r in rows if r["exception"]})[:5],
        "fastest_keypoint_p50": float(np.median([r["fastest_keypoint"] for r in ok])),
        "runs_keypoints_over_0.3": sum(r["fastest_keypoint"] > 0.3 for r in ok),
    }


def runs_markdown(stats: dict[str, Any], args: argparse.Namespace, env: dict[str, Any]) -> str:
    lines = [f"# Tracked operator in 3-D: {stats['runs']} random runs (seed {args.seed})", "",
             common.environment_markdown(env), "",
             (f"Keypoints move at most {args.keypoint_speed} m/s (`--keypoint-speed`; the tracker's keypoints "
              "follow the motion's at that speed, `follow`), but the holding wrist, the hand's length from the "
              "handle towards the shoulder, and the holding elbow, on a rigid arm whose swivel is carried along "
              "the shoulder-wrist axis."), "",
             *([f"Config set over the tracked model's (`--config`): `{env['config_overrides']}`.", ""]
               if env.get("config_overrides") else []),
             "| figure | value |", "|---|---|"]
    for key, value in stats.items():
        if key in ("statuses", "worst_runs", "exception_texts"):
            continue
        lines.append(f"| {key} | {value:.4g} |" if isinstance(value, float) else f"| {key} | {value} |")
    lines += ["", "Statuses (ticks):", "", "| status | ticks |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in stats["statuses"].items()]
    lines += ["", "Worst runs by coal's clearance:", "", "| run | min clearance [m] | tick | max change |",
              "|---|---|---|---|"]
    lines += [f"| {r['index']} | {r['min_clearance_coal']:.4f} | {r['worst_tick']} | {r['max_qdot_change']:.3f} |"
              for r in stats["worst_runs"]]
    return "\n".join(lines) + "\n"


# --- planar vs 3-D on named scenarios -------------------------------------------------

TABLE_SCENARIOS = ("man_machine_yaw", "man_machine_step", "operator_lean_in", "operator_other_arm_reach",
                   "operator_elbow_swing_yaw")


def _with_arms(name: str) -> scenarios.Scenario:
    """The scenario, with the default 3-D arms where it has none (the paper's)."""
    s = scenarios.get(name)
    return s if s.operator is not None else dataclasses.replace(s, operator=scenarios.OperatorMotion())


def table(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    from vishard7_qp.simulation import simulate

    robot = v7.Vishard7()
    safety = v7.Config().damper.safety
    meter = Meter(robot, v7.Config.from_dict(TRACKED).operator)
    rows, worst_postures = [], {}
    for name in TABLE_SCENARIOS:
        scenario = _with_arms(name)
        for model, (cfg, kind) in TABLE_RUNS.items():
            config = v7.Config.from_dict(cfg)
            result = simulate(robot, v7.make_resolver(robot, config, kind=kind), scenario)
            lg, s = result.log, result.summary
            best, tick, limb, arm = math.inf, -1, "", math.inf
            planar_col = result.pair_names.index("human") if "human" in result.pair_names else None
            alarms = misses = sampled = 0  # ticks: the planar pair below d_s and the 3-D holding arm not, and back
            for k in range(lg["t"].size):
                if k % 5 and k != lg["t"].size - 1:
                    continue
                per = meter.per_limb(lg["q"][k] + result.dt * lg["qdot"][k], lg["operator"][k].reshape(6, 3))
                which = min(per, key=per.get)
                held = min(per["upper_arm"], per["forearm"])
                arm = min(arm, held)
                if planar_col is not None and k + 1 < lg["t"].size:
                    sampled += 1
                    planar_below = lg["distance"][k + 1, planar_col] < safety - SAFETY_TOLERANCE
                    alarms += int(planar_below and held >= safety - SAFETY_TOLERANCE)
                    misses += int(not planar_below and held < safety - SAFETY_TOLERANCE)
                if per[which] < best:
                    best, tick, limb = per[which], k, which
            own = s["min_distance_human"]
            rows.append({"scenario": name, "model": model, "model_distance": own, "clearance_3d": best, "tick": tick,
                         "limb": limb, "holding_arm_3d": arm, "sampled_ticks": sampled,
                         "false_alarm_ticks": alarms, "missed_ticks": misses,
                         "max_position_error": s["max_position_error"], "max_qdot_change": s["max_qdot_change"],
                         "relaxed_ticks": s["relaxed_ticks"], "non_finite_ticks": s["non_finite_ticks"],
                         "false_alarm": own < safety - SAFETY_TOLERANCE and best >= safety - SAFETY_TOLERANCE,
                         "missed": own >= safety - SAFETY_TOLERANCE and best < safety - SAFETY_TOLERANCE})
            if model == "planar":
                worst_postures[name] = (lg["q"][tick], lg["operator"][tick].reshape(6, 3), best, own)
    _draw(robot, worst_postures, args.out / "operator_postures.png")
    lines = ["# Planar vs 3-D operator on the man-machine scenarios", "", common.environment_markdown(
        common.environment()), "",
        "The model's own smallest distance to the operator and coal's 3-D clearance between links 2-4 and the "
        "scenario's two arms and torso (every 5th tick), per operator model, and to the holding arm alone "
        "(upper arm and forearm: what the planar forearm stands for); d_s = 50 mm. *missed*: the model "
        "kept d_s but the 3-D arm came within d_s − 1 mm; *false alarm*: the reverse. Postures of the planar "
        "runs' closest 3-D approach: `operator_postures.png`. The blind run (gp-sa: the singularity criterion "
        "alone) avoids nothing; its row shows what the planar model reports on a path no avoidance bends. "
        "*planar-only / 3-D-only ticks* (every 5th tick, planar rows): ticks where the planar forearm is "
        "within d_s − 1 mm and the 3-D holding arm is not (a collision the planar model invents), and back "
        "(one it misses).", "",
        "| scenario | model | model's distance [mm] | 3-D clearance [mm] | to | at t [s] | holding arm alone [mm] | "
        "planar-only / 3-D-only ticks | max handle error [mm] | max Δq̇ | relaxed ticks | verdict |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        verdict = "missed" if r["missed"] else ("false alarm" if r["false_alarm"] else "")
        ticks = f"{r['false_alarm_ticks']} / {r['missed_ticks']} of {r['sampled_ticks']}" if r["sampled_ticks"] else "–"
        lines.append(f"| {r['scenario']} | {r['model']} | {1e3 * r['model_distance']:.1f} | "
                     f"{1e3 * r['clearance_3d']:.1f} | {r['limb']} | {r['tick'] / 1000:.2f} | "
                     f"{1e3 * r['holding_arm_3d']:.1f} | {ticks} | {1e3 * r['max_position_error']:.1f} | "
                     f"{r['max_qdot_change']:.3f} | {r['relaxed_ticks']} | {verdict} |")
    return {"rows": rows}, "\n".join(lines) + "\n"


def _draw(robot: v7.Vishard7, postures: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pinocchio as pin

    model, data = robot.model, robot.model.createData()
    fig, axes = plt.subplots(2, len(postures), figsize=(3.2 * len(postures), 6.2), squeeze=False)
    chain = ("q2", "q3", "q4", "link4_end", "q5")
    for col, (name, (q, pts, best, own)) in enumerate(postures.items()):
        pin.framesForwardKinematics(model, data, q)
        links = [data.oMi[model.getJointId(n)].translation if model.existJointName(n)
                 else data.oMf[model.getFrameId(n)].translation for n in chain]
        links = np.array(links)
        for row, (i, j, label) in enumerate(((0, 1, "top (x, y)"), (0, 2, "side (x, z)"))):
            ax = axes[row, col]
            ax.plot(links[:, i], links[:, j], "-o", color="tab:orange", lw=3, ms=3, label="device")
            for a, b in ((0, 1), (1, 2), (3, 4), (4, 5)):
                ax.plot(pts[[a, b], i], pts[[a, b], j], "-", color="tab:blue", lw=6, alpha=0.6)
            ax.plot(pts[:, i], pts[:, j], "o", color="tab:blue", ms=3)
            ax.set_aspect("equal")
            ax.set_title(f"{name}\n{label}" if row == 0 else label, fontsize=8)
            ax.tick_params(labelsize=6)
        axes[1, col].set_xlabel(f"planar {1e3 * own:.0f} mm, 3-D {1e3 * best:.0f} mm", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


# --- the estimated elbow ----------------------------------------------------------------

#: The palm-to-head criterion's published error against recorded reaching (Kim, Miller,
#: Al-Refai, Brand and Rosen, IEEE EMBS 2011: "less than 5 deg") [rad].
PUBLISHED_SWIVEL_ERROR = math.radians(5.0)


def _swivel_from(s: np.ndarray, w: np.ndarray, e: np.ndarray, down: np.ndarray) -> tuple[float, float]:
    """(swivel [rad] of elbow e about the s-w axis from the circle's point farthest along
    ``down``, as :func:`~vishard7_qp.kernels.limbs.elbow_position` measures it; the
    circle's radius [m])."""
    n = (w - s) / np.linalg.norm(w - s)
    c = s + np.dot(e - s, n) * n
    d = down - np.dot(down, n) * n
    d /= np.linalg.norm(d)
    v = e - c
    return math.atan2(float(np.dot(v, -np.cross(n, d))), float(np.dot(v, d))), float(np.linalg.norm(v))


def elbow(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    """The estimated model's elbow over the random runs' start postures: the palm-to-head
    law (the default) against the fixed swivel of before (0.35 rad from down-and-out),
    the error the published 5° of the criterion means in elbow position, and how much
    the head's assumed place moves it."""
    import pinocchio as pin

    from vishard7_qp.distances.limbs import ArmEstimate
    from vishard7_qp.scenarios import random_moving_operator

    robot = v7.Vishard7()
    cfg = v7.Config.from_dict({"operator": {"model": "estimated"}}).operator
    data = robot.model.createData()
    head = np.array(cfg.head)
    law = ArmEstimate(cfg.upper_arm_length, cfg.forearm_length, cfg.hand_length, 0.0, head=head)
    fixed = ArmEstimate(cfg.upper_arm_length, cfg.forearm_length, cfg.hand_length, 0.35)
    moved = [ArmEstimate(cfg.upper_arm_length, cfg.forearm_length, cfg.hand_length, 0.0, head=head + d)
             for d in np.vstack([np.eye(3), -np.eye(3)]) * 0.05]
    turn, gap, radius, bound, shift = [], [], [], [], []
    for i in range(args.runs):
        rng = np.random.default_rng([args.seed, i])
        scenario, q0 = random_moving_operator(rng, i, robot=robot)
        pin.framesForwardKinematics(robot.model, data, q0)
        hand = data.oMf[robot.frame_id].translation.copy()
        xy = scenario.obstacles(0.0, robot.geometry.shoulder)["shoulder"][0]
        shoulder = np.array((xy[0], xy[1], hand[2] + rng.uniform(0.25, 0.45)))
        for est in (law, fixed, *moved):
            est.shoulder[:] = shoulder
        (s, e, w), _ = law.keypoints(hand, np.zeros(3))
        if np.linalg.norm(w - s) >= 0.97 * (cfg.upper_arm_length + cfg.forearm_length):
            continue  # (near full stretch the elbow is on the axis whatever the law)
        other = fixed.keypoints(hand, np.zeros(3))[0][1]
        a, r = _swivel_from(s, w, e, fixed.down)
        turn.append(math.degrees(a - 0.35))
        gap.append(float(np.linalg.norm(e - other)))
        radius.append(r)
        bound.append(2.0 * r * math.sin(PUBLISHED_SWIVEL_ERROR / 2.0))
        shift.append(max(abs(math.degrees(_swivel_from(s, w, m.keypoints(hand, np.zeros(3))[0][1], fixed.down)[0] - a))
                         for m in moved))
    stats = {name: {"median": float(np.median(x)), "p5": float(np.percentile(x, 5)),
                    "p95": float(np.percentile(x, 95)), "max": float(np.max(np.abs(x)))}
             for name, x in (("swivel_law_minus_fixed_deg", turn), ("elbow_gap_m", gap), ("circle_radius_m", radius),
                             ("published_error_m", bound), ("head_5cm_swivel_deg", shift))}
    out = {"postures": len(turn), "seed": args.seed, "head": list(cfg.head), "statistics": stats}
    rows = [("the law's swivel minus the fixed 0.35 rad [deg]", "swivel_law_minus_fixed_deg", 1.0, "{:.1f}"),
            ("elbow: the law's against the fixed one's [cm]", "elbow_gap_m", 100.0, "{:.1f}"),
            ("the elbow's circle radius [cm]", "circle_radius_m", 100.0, "{:.1f}"),
            ("the published 5° as elbow position [cm]", "published_error_m", 100.0, "{:.1f}"),
            ("swivel change for the head 5 cm off along any axis [deg]", "head_5cm_swivel_deg", 1.0, "{:.1f}")]
    lines = ["# The estimated elbow", "", common.environment_markdown(common.environment()), "",
             f"`python benchmarks/bench_operator.py elbow --runs {args.runs}`: the start postures of the random "
             f"runs (seed {args.seed}; {len(turn)} within 97 % of the arm's reach), the shoulder 0.25-0.45 m above "
             f"the handle at the run's shoulder. The estimated model's elbow by the palm-to-head law (Kim, Miller, "
             f"Al-Refai, Brand and Rosen, IEEE EMBS 2011; the head's centre at {tuple(cfg.head)} m from the "
             f"shoulder) against the fixed swivel it replaced.", "",
             "| figure | median | p5 | p95 | max abs |", "|---|---|---|---|---|"]
    for label, key, k, f in rows:
        st = stats[key]
        lines.append(f"| {label} | " + " | ".join(f.format(k * st[c]) for c in ("median", "p5", "p95", "max")) + " |")
    return out, "\n".join(lines) + "\n"


# --- the tick's cost -------------------------------------------------------------------

def cost(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    robot = v7.Vishard7()
    out: dict[str, Any] = {}
    inputs: dict[str, list] = {}
    for name in ("operator_lean_in", "operator_other_arm_reach", "operator_elbow_swing_yaw", "man_machine_yaw"):
        scenario = _with_arms(name)
        from vishard7_qp.simulation import simulate

        result = simulate(robot, v7.make_resolver(robot, v7.Config.from_dict(TRACKED)), scenario)
        lg = result.log
        recs = []
        for k in range(lg["t"].size):
            pts = lg["operator"][k].reshape(6, 3)
            recs.append((lg["q"][k].copy(), lg["twist"][k].copy(), np.ascontiguousarray(pts),
                         np.zeros((6, 3)) if k == 0 else (pts - lg["operator"][k - 1].reshape(6, 3)) / result.dt))
        inputs[name] = recs
    variants = {"planar": ({}, None), "tracked, 1 arm": ({"operator": {"model": "tracked"}}, 3),
                "tracked, 2 arms + torso": (TRACKED, 6), "estimated": ({"operator": {"model": "estimated"}}, "shoulder")}
    clock = time.perf_counter_ns
    resolvers = {label: v7.make_resolver(robot, v7.Config.from_dict(cfg)) for label, (cfg, _rows) in variants.items()}
    ticks = sum(len(recs) for recs in inputs.values())
    samples = {label: np.empty((args.rounds, ticks)) for label in variants}
    qd = np.zeros(robot.nv)
    for rnd in range(args.rounds):  # the models alternate round by round: a slow spell of the VM hits them all
        for label, (_cfg, rows) in variants.items():
            resolver, row, i = resolvers[label], samples[label][rnd], 0
            for name, recs in inputs.items():
                resolver.reset()
                for q, tw, pts, vel in recs:
                    if rows is None:
                        obstacles = {"shoulder": (pts[0, :2].copy(), vel[0, :2].copy())}
                    elif rows == "shoulder":
                        obstacles = {"shoulder": (pts[0].copy(), vel[0].copy())}
                    else:
                        obstacles = {"operator": (np.ascontiguousarray(pts[:rows]), np.ascontiguousarray(vel[:rows]))}
                    t0 = clock()
                    resolver.step_into(q, tw, qd, obstacles)
                    row[i] = (clock() - t0) / 1e3
                    i += 1
    for label in variants:
        x = samples[label][1:]  # the first round warms up
        least = x.min(axis=0)  # each tick's least time over the rounds: the runs are deterministic
        out[label] = {"ticks": int(x.size), "median_us": float(np.median(x)), "p99_us": float(np.percentile(x, 99)),
                      "p999_us": float(np.percentile(x, 99.9)), "least_median_us": float(np.median(least)),
                      "least_p99_us": float(np.percentile(least, 99)), "pairs": len(resolvers[label].pairs)}
    base = out["planar"]["least_median_us"]
    lines = ["# The tick's cost with the operator in 3-D", "", common.environment_markdown(common.environment()), "",
             f"`step_into` on the recorded inputs of 4 scenarios (the 3 of the 3-D operator and man_machine_yaw, "
             f"{args.rounds} rounds, the first dropped; the models alternate round by round), obstacles given every "
             f"tick. \"least\": each tick's least time over the rounds (the runs are deterministic: the tick's own "
             f"cost with the machine's interruptions taken out).", "",
             "| model | pairs | ticks | median [µs] | p99 [µs] | p99.9 [µs] | least: median [µs] | least: p99 [µs] "
             "| least median over planar [µs] |", "|---|---|---|---|---|---|---|---|---|"]
    for label, r in out.items():
        lines.append(f"| {label} | {r['pairs']} | {r['ticks']} | {r['median_us']:.2f} | {r['p99_us']:.2f} | "
                     f"{r['p999_us']:.2f} | {r['least_median_us']:.2f} | {r['least_p99_us']:.2f} | "
                     f"{r['least_median_us'] - base:+.2f} |")
    return out, "\n".join(lines) + "\n"


def tracked_runs(args: argparse.Namespace, env: dict[str, Any]) -> list[dict[str, Any]]:
    """The random runs of ``--indices`` or ``--first``/``--runs``, with ``--config``'s keys
    over the tracked model's config (recorded in ``env``)."""
    indices = [int(v) for v in args.indices.read_text().split()] if args.indices else \
        list(range(args.first, args.first + args.runs))
    overrides = None
    if args.config:
        overrides = tomllib.loads(args.config.read_text())
        v7.Config.from_dict(TRACKED).with_overrides(**overrides)  # (refused here, by name, if wrong)
        env["config_overrides"] = overrides
    env.update(seed=args.seed, keypoint_speed=args.keypoint_speed)
    jobs = [(args.seed, i, args.keypoint_speed, overrides) for i in indices]
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            return list(pool.map(run_case, jobs, chunksize=4))
    return [run_case(j) for j in jobs]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("part", choices=("runs", "table", "cost", "elbow"))
    parser.add_argument("--runs", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=30)
    parser.add_argument("--first", type=int, default=0)
    parser.add_argument("--indices", type=Path, default=None,
                        help="runs: a file of run indices (one per line) instead of --first/--runs")
    parser.add_argument("--name", default="operator_runs", help="runs: the results' file name")
    parser.add_argument("--keypoint-speed", type=float, default=KEYPOINT_SPEED,
                        help="runs: the fastest a keypoint but the holding wrist moves [m/s] (inf: unlimited)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--out", type=Path, default=common.RESULTS)
    parser.add_argument("--config", type=Path, default=None,
                        help="runs: a TOML file whose keys are set over the tracked model's config "
                             "(e.g. [qp] shortfall_weight = 1000.0)")
    parser.add_argument("--merge", type=Path, nargs="+", default=None, metavar="FILE",
                        help="runs: no runs, the figures over the runs of these .json.gz files (chunks of one "
                             "seed run with --first, each run once) written as --name")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    env = common.environment()
    if args.part == "runs":
        rows, env = merged_runs(args.merge, key="index") if args.merge else (tracked_runs(args, env), env)
        args.seed = env.get("seed", args.seed)  # (a merge names the seed its files were run with)
        args.keypoint_speed = env.get("keypoint_speed", args.keypoint_speed)
        # the runs' own d_s: the tracked model's config with the overrides they were run with
        safety = v7.Config.from_dict(TRACKED).with_overrides(**env.get("config_overrides", {})).damper.safety
        stats = statistics(rows, safety)
        with gzip.open(args.out / f"{args.name}.json.gz", "wt") as f:
            json.dump({"environment": env, "statistics": stats, "runs": rows}, f, default=float)
        text = runs_markdown(stats, args, env)
        if args.merge:
            text += merge_note(args.merge)
        (args.out / f"{args.name}.md").write_text(text)
        print(text)
        return 0
    else:
        payload, text = {"table": table, "cost": cost, "elbow": elbow}[args.part](args)
        common.write_json(args.out / f"operator_{args.part}.json", {"environment": env, **payload})
    (args.out / f"operator_{args.part}.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
