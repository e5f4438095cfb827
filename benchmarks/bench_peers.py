"""vishard7_qp against PlaCo on VISHARD7's own URDF, side by side in one run.

    python benchmarks/bench_peers.py [--rounds 4] [--out DIR] [--placo-venv DIR]

PlaCo (Rhoban's C++ kinematics on pinocchio and coal, a QP inside, Python bindings)
bundles pinocchio 3.8, which cannot share a virtual environment with the project's
pinocchio; so this script makes a virtual environment of its own for it once
(``--placo-venv``, default ``results/bench/placo-venv``, untracked: ``pip install
placo==PLACO_VERSION``) and runs PlaCo in a child process there.

Both run the same closed loop on the paper's three scenarios: the same reference (the
parent computes it and hands it over), the twist = feed-forward + pose gain × error,
dt = 1 ms, from the same start posture. PlaCo: a hard frame task on ``handle`` whose
target is the pose the twist reaches in one tick, joint and velocity limits, and (the
"with pair" variant) the column–link 4 pair as an avoid-self-collisions constraint
(margin d_s, trigger d_inf); timed: ``solve(True)`` and ``update_kinematics()``, what a
tick of it costs. Ours: ``resolver.step`` (``tick_us`` of :func:`vishard7_qp.simulate`:
the Jacobian, distances, criteria, the QP, the result), default qp and gp.

Rounds alternate ours and PlaCo's (A, B, A, B, ...), so that a slow spell of the machine
lands on both; each reported median and p99 is over all rounds' ticks. Writes
``peers.json`` and ``peers.md`` (default ``results/bench/``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

import vishard7_qp as v7  # noqa: E402

#: The PlaCo release measured (its wheel bundles pinocchio 3.8 and coal).
PLACO_VERSION = "0.10.2"

#: The child: PlaCo's closed loop on one scenario's reference, in PlaCo's own venv.
PLACO_CHILD = r"""
import json, sys, time
import numpy as np
import pinocchio as pin
import placo

args = json.loads(sys.argv[1])
ref = np.load(args["reference"])
robot = placo.RobotWrapper(args["urdf"], 0 if args["pair"] else int(placo.Flags.ignore_collisions))
if args["pair"]:
    robot.load_collision_pairs(args["pairs"])
solver = placo.KinematicsSolver(robot)
solver.mask_fbase(True)
solver.enable_joint_limits(True)
solver.enable_velocity_limits(True)
solver.dt = float(args["dt"])
robot.state.q[7:] = ref["q0"]
robot.update_kinematics()
task = solver.add_frame_task("handle", robot.get_T_world_frame("handle"))
task.configure("handle", "hard", 1.0, 1.0)
if args["pair"]:
    collide = solver.add_avoid_self_collisions_constraint()
    collide.self_collisions_margin = float(args["margin"])
    collide.self_collisions_trigger = float(args["trigger"])
dt, gain = float(args["dt"]), float(args["gain"])
n = ref["position"].shape[0]
times = np.empty(n)
qs = np.empty((n, 7))
qdots = np.empty((n, 7))
clock = time.perf_counter
target = np.eye(4)
for k in range(n):
    T = robot.get_T_world_frame("handle")
    p, R = T[:3, 3], T[:3, :3]
    v = ref["linear"][k] + gain * (ref["position"][k] - p)
    w = ref["angular"][k] + gain * pin.log3(ref["rotation"][k] @ R.T)
    target[:3, 3] = p + dt * v
    target[:3, :3] = pin.exp3(dt * w) @ R
    task.T_world_frame = target
    qs[k] = robot.state.q[7:]
    t0 = clock()
    dq = solver.solve(True)
    robot.update_kinematics()
    times[k] = clock() - t0
    qdots[k] = dq[6:] / dt
np.savez(args["output"], times=times, q=qs, qdot=qdots)
"""


def ensure_placo(venv: Path) -> Path:
    """PlaCo's interpreter, after making its virtual environment when it is missing."""
    python = venv / "bin" / "python"
    if not python.is_file():
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "--quiet", f"placo=={PLACO_VERSION}"], check=True)
    return python


def reference(robot: v7.Vishard7, scenario: v7.scenarios.Scenario, dt: float, path: Path) -> np.ndarray:
    """The scenario's reference at every tick (what both loops follow), into ``path``;
    returns the start posture."""
    q0 = robot.posture_from_handle(scenario.start_handle, scenario.start_heading)
    robot.update(q0)
    p0, r0 = robot.position().copy(), robot.rotation().copy()
    n = int(round(scenario.duration / dt))
    refs = [scenario.reference(k * dt, p0, r0) for k in range(n)]
    np.savez(path, q0=q0, position=np.array([r.position for r in refs]),
             rotation=np.array([r.rotation for r in refs]), linear=np.array([r.linear for r in refs]),
             angular=np.array([r.angular for r in refs]))
    return q0


def run_placo(python: Path, urdf: Path, ref: Path, pairs: Path, pair: bool, config: v7.Config,
              out: Path) -> dict[str, np.ndarray]:
    args = {"urdf": str(urdf), "reference": str(ref), "pairs": str(pairs), "pair": pair,
            "dt": config.simulation.dt, "gain": config.simulation.pose_gain, "margin": config.damper.safety,
            "trigger": config.damper.influence, "output": str(out)}
    subprocess.run([str(python), "-c", PLACO_CHILD, json.dumps(args)], check=True, capture_output=True, text=True,
                   timeout=600)
    with np.load(out) as data:
        return {k: data[k].copy() for k in data.files}


def run_ours(robot: v7.Vishard7, scenario: v7.scenarios.Scenario, kind: str, config: v7.Config) -> dict[str, Any]:
    resolver = v7.make_resolver(robot, config, kind=kind)
    res = v7.simulate(robot, resolver, scenario, config=config)
    return {"times": res.log["tick_us"] * 1e-6, "q": res.log["q"], "distance": res.log["distance"],
            "position_error": res.log["position_error"]}


def _stats(times_s: np.ndarray) -> dict[str, float]:
    us = np.asarray(times_s) * 1e6
    return {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)), "ticks": int(us.size)}


def _position_error(robot: v7.Vishard7, qs: np.ndarray, ref_path: Path) -> float:
    with np.load(ref_path) as ref:
        target = ref["position"]
    data = robot.model.createData()
    worst = 0.0
    for q, p in zip(qs, target):
        pin.framesForwardKinematics(robot.model, data, q)
        worst = max(worst, float(np.linalg.norm(data.oMf[robot.frame_id].translation - p)))
    return worst


def _clearance(robot: v7.Vishard7, qs: np.ndarray) -> float:
    from vishard7_qp.vishard7.clearance import CoalClearance

    checker = CoalClearance(robot)
    shoulder = tuple(robot.geometry.shoulder)
    return float(min(checker.distances(q, shoulder)[0] for q in qs[::10]))


def run(rounds: int, venv: Path, config: v7.Config) -> dict[str, Any]:
    python = ensure_placo(venv)
    robot = v7.Vishard7()
    variants = ("qp", "gp", "placo with pair", "placo without pair")
    rows: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        pairs = tmp_path / "pairs.json"
        pairs.write_text(json.dumps([["base_link", "link4"]]))
        for scenario in v7.scenarios.paper_scenarios():
            ref = tmp_path / f"{scenario.name}.npz"
            reference(robot, scenario, config.simulation.dt, ref)
            times: dict[str, list[np.ndarray]] = {v: [] for v in variants}
            last: dict[str, np.ndarray] = {}
            for r in range(rounds):
                order = variants if r % 2 == 0 else variants[::-1]
                for variant in order:
                    if variant.startswith("placo"):
                        got = run_placo(python, robot.urdf, ref, pairs, variant == "placo with pair", config,
                                        tmp_path / "out.npz")
                    else:
                        got = run_ours(robot, scenario, variant, config)
                    times[variant].append(got["times"])
                    last[variant] = got["q"]
            rows[scenario.name] = {
                v: {**_stats(np.concatenate(times[v])), "max_position_error": _position_error(robot, last[v], ref),
                    "min_clearance_machine": _clearance(robot, last[v])} for v in variants}
    return {"scenarios": rows, "rounds": rounds, "placo": PLACO_VERSION}


def markdown(payload: dict[str, Any]) -> str:
    lines = ["# vishard7_qp and PlaCo, side by side", "",
             f"`python benchmarks/bench_peers.py --rounds {payload['rounds']}`: the paper's scenarios, the same "
             "reference and closed loop (twist = feed-forward + pose gain × error, dt = 1 ms), rounds alternating "
             f"ours and PlaCo {payload['placo']} (its own venv). Tick [µs]: ours `resolver.step`, PlaCo "
             "`solve(True)` + `update_kinematics()`. Position error: the handle against the reference [m]; "
             "clearance: link 4 to the column by coal [m] (every 10th tick).", "",
             "| scenario | variant | median [µs] | p99 [µs] | ticks | max position error [m] | min clearance machine [m] "
             "| PlaCo with pair / this (median) |",
             "|---|---|---|---|---|---|---|---|"]
    for name, variants in payload["scenarios"].items():
        ref = variants["placo with pair"]["median"]
        for variant, r in variants.items():
            lines.append(f"| {name} | {variant} | {r['median']:.2f} | {r['p99']:.2f} | {r['ticks']} | "
                         f"{r['max_position_error']:.2e} | {r['min_clearance_machine']:.4f} | "
                         f"{ref / r['median']:.2f} |")
    lines += ["", "What PlaCo does not do that the qp resolver does: the paper's criteria (the singularity "
              "and escape-velocity terms with their C weights), the operator's arm as a moving obstacle "
              "(its velocity in the damper rows), the priority order when a tick cannot be solved as posed "
              "(the handle along its command, less, never elsewhere), the bounded change of q̇ per tick.", "",
              common.environment_markdown(payload["environment"]), ""]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--out", default="results/bench")
    parser.add_argument("--placo-venv", default="results/bench/placo-venv")
    args = parser.parse_args(argv)
    payload = run(args.rounds, Path(args.placo_venv), v7.Config())
    payload["environment"] = common.environment()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    common.write_json(out / "peers.json", payload)
    (out / "peers.md").write_text(markdown(payload))
    print(markdown(payload))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
