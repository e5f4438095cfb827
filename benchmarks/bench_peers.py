"""vishard7_qp against PlaCo on VISHARD7's own URDF, side by side in one run.

    python benchmarks/bench_peers.py [--rounds 4] [--out DIR] [--placo-venv DIR]

PlaCo (Rhoban's C++ kinematics on pinocchio and coal, a QP inside, Python bindings)
bundles pinocchio 3.8, which cannot share a virtual environment with the project's
pinocchio; so this script makes a virtual environment of its own for it once
(``--placo-venv``, default ``results/bench/placo-venv``, untracked: ``pip install
placo==PLACO_VERSION``) and runs PlaCo in a child process there.

Both run the same closed loop on the paper's three scenarios (and on the Panda past its
sphere, ``examples/panda.toml``, ``--arms``): the same reference (the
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
for name in args["mask"]:
    solver.mask_dof(name)
solver.enable_joint_limits(True)
solver.enable_velocity_limits(True)
solver.dt = float(args["dt"])
joints = args["joints"]
for name, value in zip(joints, ref["q0"]):
    robot.set_joint(name, float(value))
robot.update_kinematics()
frame = args["frame"]
task = solver.add_frame_task(frame, robot.get_T_world_frame(frame))
task.configure(frame, "hard", 1.0, 1.0)
if args["pair"]:
    collide = solver.add_avoid_self_collisions_constraint()
    collide.self_collisions_margin = float(args["margin"])
    collide.self_collisions_trigger = float(args["trigger"])
dt, gain = float(args["dt"]), float(args["gain"])
n = ref["position"].shape[0]
times = np.empty(n)
qs = np.empty((n, len(joints)))
clock = time.perf_counter
target = np.eye(4)
for k in range(n):
    T = robot.get_T_world_frame(frame)
    p, R = T[:3, 3], T[:3, :3]
    v = ref["linear"][k] + gain * (ref["position"][k] - p)
    w = ref["angular"][k] + gain * pin.log3(ref["rotation"][k] @ R.T)
    target[:3, 3] = p + dt * v
    target[:3, :3] = pin.exp3(dt * w) @ R
    task.T_world_frame = target
    qs[k] = [robot.get_joint(name) for name in joints]
    t0 = clock()
    solver.solve(True)
    robot.update_kinematics()
    times[k] = clock() - t0
np.savez(args["output"], times=times, q=qs)
"""


def ensure_placo(venv: Path) -> Path:
    """PlaCo's interpreter, after making its virtual environment when it is missing."""
    python = venv / "bin" / "python"
    if not python.is_file():
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "--quiet", f"placo=={PLACO_VERSION}"], check=True)
    return python


def reference(robot: v7.Robot, scenario: v7.scenarios.Scenario, q0: np.ndarray, dt: float, path: Path) -> None:
    """The scenario's reference from ``q0`` at every tick (what both loops follow), into
    ``path``."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q0)
    p0, r0 = data.oMf[robot.frame_id].translation.copy(), data.oMf[robot.frame_id].rotation.copy()
    n = int(round(scenario.duration / dt))
    refs = [scenario.reference(k * dt, p0, r0) for k in range(n)]
    np.savez(path, q0=q0, position=np.array([r.position for r in refs]),
             rotation=np.array([r.rotation for r in refs]), linear=np.array([r.linear for r in refs]),
             angular=np.array([r.angular for r in refs]))


def run_placo(python: Path, case: dict[str, Any], ref: Path, pair: bool, config: v7.Config,
              out: Path) -> dict[str, np.ndarray]:
    """PlaCo's closed loop on ``case`` (urdf, frame, joints, mask, pairs) in its own venv."""
    args = {**case, "reference": str(ref), "pair": pair, "dt": config.simulation.dt,
            "gain": config.simulation.pose_gain, "margin": config.damper.safety, "trigger": config.damper.influence,
            "output": str(out)}
    proc = subprocess.run([str(python), "-c", PLACO_CHILD, json.dumps(args)], capture_output=True, text=True,
                          timeout=900)
    if proc.returncode != 0:
        raise RuntimeError(f"PlaCo's run failed: {proc.stderr[-2000:]}")
    with np.load(out) as data:
        return {k: data[k].copy() for k in data.files}


def run_ours(arm: dict[str, Any], scenario: v7.scenarios.Scenario, kind: str, config: v7.Config) -> dict[str, Any]:
    robot = arm["robot"]
    resolver = v7.make_resolver(robot, config, kind=kind, pairs=arm["pairs"])
    res = v7.simulate(robot, resolver, scenario, config=config, q0=arm["q0"])
    return {"times": res.log["tick_us"] * 1e-6, "q": res.log["q"]}


def _stats(times_s: np.ndarray) -> dict[str, float]:
    us = np.asarray(times_s) * 1e6
    return {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)), "ticks": int(us.size)}


def _position_error(robot: v7.Robot, qs: np.ndarray, ref_path: Path) -> float:
    with np.load(ref_path) as ref:
        target = ref["position"]
    data = robot.model.createData()
    worst = 0.0
    for q, p in zip(qs, target):
        pin.framesForwardKinematics(robot.model, data, q)
        worst = max(worst, float(np.linalg.norm(data.oMf[robot.frame_id].translation - p)))
    return worst


def _vishard7_clearance(robot: v7.Vishard7) -> Any:
    from vishard7_qp.vishard7.clearance import CoalClearance

    checker = CoalClearance(robot)
    shoulder = tuple(robot.geometry.shoulder)
    return lambda q: checker.distances(q, shoulder)[0]


def _pairs_clearance(robot: v7.Robot, pairs: Sequence[v7.DistancePair]) -> Any:
    def clearance(q: np.ndarray) -> float:
        robot.update(q)
        return min(p.compute(robot).distance for p in pairs)
    return clearance


def vishard7_case(tmp: Path) -> dict[str, Any]:
    robot = v7.Vishard7()
    pairs = tmp / "vishard7_pairs.json"
    pairs.write_text(json.dumps([["base_link", "link4"]]))
    return {"name": "VISHARD7", "robot": robot, "pairs": None, "scenarios": v7.scenarios.paper_scenarios(),
            "q0": None, "clearance": _vishard7_clearance(robot), "clearance_label": "link 4 to the column",
            "placo": {"urdf": str(robot.urdf), "frame": "handle", "joints": list(robot.joint_names), "mask": [],
                      "pairs": str(pairs)}}


def panda_case(tmp: Path) -> dict[str, Any]:
    """The Panda past its sphere (examples/panda.toml: 33 capsule parts against it): for
    PlaCo the sphere becomes a link of the URDF, fixed to the base, and each of the links
    our pairs are on is paired with it (PlaCo pairs links, all their collision shapes)."""
    from vishard7_qp.arms import build_arm
    from vishard7_qp.arms.panda import _robots_dir, panda_urdf

    config = v7.load_config(v7.examples_dir() / "panda.toml")
    arm = build_arm(config.robot)
    (x, y, z, radius), = config.robot.spheres
    text = panda_urdf().with_name("panda_collision.urdf").read_text()
    text = text.replace("package://example-robot-data/robots/", str(_robots_dir()) + "/")
    sphere = (f'<link name="sphere"><collision><origin xyz="{x} {y} {z}"/><geometry><sphere radius="{radius}"/>'
              '</geometry></collision></link><joint name="sphere_joint" type="fixed"><parent link="panda_link0"/>'
              '<child link="sphere"/></joint></robot>')
    urdf = tmp / "panda_sphere.urdf"
    urdf.write_text(text.replace("</robot>", sphere))
    gm = arm.robot.geometry_model
    links = sorted({arm.robot.model.frames[gm.geometryObjects[gm.getGeometryId(p.name)].parentFrame].name
                    for p in arm.pairs})
    pairs = tmp / "panda_pairs.json"
    pairs.write_text(json.dumps([[link, "sphere"] for link in links]))
    return {"name": f"Panda ({len(arm.pairs)} pairs)", "robot": arm.robot, "pairs": arm.pairs,
            "scenarios": (v7.scenarios.get("panda_past_sphere"),), "q0": arm.q0, "config": config,
            "clearance": _pairs_clearance(arm.robot, arm.pairs), "clearance_label": "the arm to the sphere",
            "placo": {"urdf": str(urdf), "frame": arm.robot.frame_name, "joints": list(arm.robot.joint_names),
                      "mask": ["panda_finger_joint1", "panda_finger_joint2"], "pairs": str(pairs)}}


def run(rounds: int, venv: Path, config: v7.Config, arms: Sequence[str]) -> dict[str, Any]:
    python = ensure_placo(venv)
    variants = ("qp", "gp", "placo with pair", "placo without pair")
    rows: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        for make in [{"vishard7": vishard7_case, "panda": panda_case}[a] for a in arms]:
            arm = make(tmp_path)
            robot, arm_config = arm["robot"], arm.get("config", config)
            for scenario in arm["scenarios"]:
                ref = tmp_path / f"{scenario.name}.npz"
                q0 = arm["q0"] if arm["q0"] is not None else robot.posture_from_handle(
                    scenario.start_handle, scenario.start_heading)
                reference(robot, scenario, q0, arm_config.simulation.dt, ref)
                times: dict[str, list[np.ndarray]] = {v: [] for v in variants}
                last: dict[str, np.ndarray] = {}
                for r in range(rounds):
                    for variant in (variants if r % 2 == 0 else variants[::-1]):
                        if variant.startswith("placo"):
                            got = run_placo(python, arm["placo"], ref, variant == "placo with pair", arm_config,
                                            tmp_path / "out.npz")
                        else:
                            got = run_ours(arm, scenario, variant, arm_config)
                        times[variant].append(got["times"])
                        last[variant] = got["q"]
                rows[f"{arm['name']}: {scenario.name}"] = {
                    v: {**_stats(np.concatenate(times[v])), "max_position_error": _position_error(robot, last[v], ref),
                        "min_clearance": float(min(arm["clearance"](q) for q in last[v][::10])),
                        "clearance_of": arm["clearance_label"]} for v in variants}
    return {"scenarios": rows, "rounds": rounds, "placo": PLACO_VERSION}


def markdown(payload: dict[str, Any]) -> str:
    lines = ["# vishard7_qp and PlaCo, side by side", "",
             f"`python benchmarks/bench_peers.py --rounds {payload['rounds']}`: the paper's scenarios, the same "
             "reference and closed loop (twist = feed-forward + pose gain × error, dt = 1 ms), rounds alternating "
             f"ours and PlaCo {payload['placo']} (its own venv). Tick [µs]: ours `resolver.step`, PlaCo "
             "`solve(True)` + `update_kinematics()`. Position error: the task frame against the reference [m]; "
             "clearance [m] (every 10th tick): VISHARD7 link 4 to the column by coal, the Panda its 33 capsule "
             "parts to the sphere.", "",
             "| scenario | variant | median [µs] | p99 [µs] | ticks | max position error [m] | min clearance [m] "
             "| PlaCo with pair / this (median) |",
             "|---|---|---|---|---|---|---|---|"]
    for name, variants in payload["scenarios"].items():
        ref = variants["placo with pair"]["median"]
        for variant, r in variants.items():
            lines.append(f"| {name} | {variant} | {r['median']:.2f} | {r['p99']:.2f} | {r['ticks']} | "
                         f"{r['max_position_error']:.2e} | {r['min_clearance']:.4f} | "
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
    parser.add_argument("--arms", nargs="+", choices=("vishard7", "panda"), default=["vishard7", "panda"])
    args = parser.parse_args(argv)
    payload = run(args.rounds, Path(args.placo_venv), v7.Config(), args.arms)
    payload["environment"] = common.environment()
    common.write_outputs(args.out, "peers", payload, markdown(payload))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
