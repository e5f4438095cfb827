"""The cost of one tick on the Panda, interleaved with mink in one process.

    python benchmarks/bench_panda.py [--seconds 60] [--tasks pose position] [--mink/--no-mink] [--out DIR]

The Panda of example-robot-data with its capsule model (cylinders and spheres; 33
link-part pairs against a 0.05 m sphere near the forearm's path, d_s = 0.05 m), the
hand following a reference pose that translates 0.3 m along +y past the sphere
(quintic over 3 s, 1 s hold), over and over for ``--seconds`` of simulated 1 kHz ticks.
Per tick, one after the other on the same reference:

* vishard7_qp's default QP (the 33 pairs in closed form inside the compiled tick):
  ``step(q, twist)`` with the pose-feedback twist ṗ_ref + 20 (p_ref − p),
  20 log(R_ref Rᵀ) (``resolver.task = "pose"``: the structural solve on a 1-D null
  space), or its linear part alone (``"position"``: the reduced QP on a 4-D one);
* mink 1.3 (if installed: ``pip install mink``) on a MuJoCo model made from the same
  pinocchio model and geometry: a FrameTask on the same reference, ConfigurationLimit,
  VelocityLimit and CollisionAvoidanceLimit over the same 33 pairs (minimum distance
  d_s, detection distance d_inf), ``solve_ik`` with daqp (for the position task the
  FrameTask's orientation cost is 0).

The clock wraps the call only (mink: ``set_target`` + ``solve_ik``; ours: ``step``),
not the twist or the integration. Clearance of both runs measured by coal on every
10th tick (independently of either resolver). Writes ``panda_tick.json`` and
``panda_tick.md`` (default ``results/bench/``; ``--out benchmarks/results`` for the
committed ones).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

import vishard7_qp as v7  # noqa: E402
from vishard7_qp.arms.panda import panda_obstacle_demo  # noqa: E402

_GAIN = 20.0  # pose feedback [1/s]


def _quintic(t: float, duration: float) -> tuple[float, float]:
    """(s, ṡ) of the quintic 0 → 1 over ``duration`` [s], then 1."""
    if t >= duration:
        return 1.0, 0.0
    x = t / duration
    return 10 * x**3 - 15 * x**4 + 6 * x**5, (30 * x**2 - 60 * x**3 + 30 * x**4) / duration


def reference(t: float, p0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The reference position [m] and velocity [m/s] at time t of one 4 s motion."""
    s, ds = _quintic(t % 4.0, 3.0)
    axis = np.array((0.0, 0.30, 0.0))
    return p0 + s * axis, ds * axis


def mujoco_model(robot, obstacle: str = "sphere") -> str:
    """MJCF of the robot's kinematic tree and primitive geometry (cylinders, spheres),
    the obstacle as a world sphere and the task frame as a site named "tcp"."""
    model, gm = robot.model, robot.geometry_model

    def pose(m) -> str:
        q = pin.Quaternion(m.rotation).coeffs()  # x y z w
        t = m.translation
        return f'pos="{t[0]:.9g} {t[1]:.9g} {t[2]:.9g}" quat="{q[3]:.9g} {q[0]:.9g} {q[1]:.9g} {q[2]:.9g}"'

    def geoms(joint: int) -> list[str]:
        out = []
        for g in gm.geometryObjects:
            if g.parentJoint != joint or g.name == obstacle:
                continue
            kind = type(g.geometry).__name__
            if kind == "Cylinder":
                size = f"{g.geometry.radius:.9g} {g.geometry.halfLength:.9g}"
                out.append(f'<geom name="{g.name}" type="cylinder" size="{size}" {pose(g.placement)}/>')
            elif kind == "Sphere":
                out.append(f'<geom name="{g.name}" type="sphere" size="{g.geometry.radius:.9g}" '
                           f'{pose(g.placement)}/>')
        return out

    frame = model.frames[robot.frame_id]

    def body(i: int) -> str:
        inner = [f'<joint name="{model.names[i]}" type="hinge" axis="0 0 1" '
                 f'range="{model.lowerPositionLimit[i - 1]:.9g} {model.upperPositionLimit[i - 1]:.9g}"/>',
                 '<inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>'] + geoms(i)
        if frame.parentJoint == i:
            inner.append(f'<site name="tcp" {pose(frame.placement)}/>')
        inner += [body(c) for c in range(1, model.njoints) if model.parents[c] == i]
        return f'<body name="b{i}" {pose(model.jointPlacements[i])}>' + "".join(inner) + "</body>"

    sphere = gm.geometryObjects[gm.getGeometryId(obstacle)]
    world = geoms(0) + [f'<geom name="{obstacle}" type="sphere" size="{sphere.geometry.radius:.9g}" '
                        f'{pose(sphere.placement)}/>', body(1)]
    return ('<mujoco><compiler angle="radian"/><option timestep="0.001"/>'
            '<default><geom contype="1" conaffinity="1"/></default><worldbody>' + "".join(world) +
            "</worldbody></mujoco>")


def _pose_twist(robot, q, p_ref, v_ref, R_ref) -> np.ndarray:
    robot.update(q)
    p, R = robot.position(), robot.rotation()
    twist = np.empty(6)
    twist[:3] = v_ref + _GAIN * (p_ref - p)
    twist[3:] = _GAIN * pin.log3(R_ref @ R.T)
    return twist


def run(seconds: float, with_mink: bool, task: str = "pose") -> dict:
    robot, pairs, q0, _ = panda_obstacle_demo(capsules=True)
    config = v7.Config.from_dict({"resolver": {"task": task}})
    dt = config.simulation.dt
    resolver = v7.make_resolver(robot, config, kind="qp", pairs=pairs)
    assert resolver._features.primitive is not None
    me = robot.fork()
    me.update(q0)
    p0, R0 = me.position().copy(), me.rotation().copy()
    meter = robot.fork()
    ticks = int(round(seconds / dt))
    ours = np.empty(ticks)
    theirs = np.empty(ticks) if with_mink else None
    clear_ours, clear_mink = math.inf, math.inf
    q = q0.copy()
    statuses: dict[str, int] = {}
    if with_mink:
        import mink
        import mujoco

        mj = mujoco.MjModel.from_xml_string(mujoco_model(robot))
        cfg = mink.Configuration(mj)
        cfg.update(q0.copy())
        frame_task = mink.FrameTask("tcp", "site", position_cost=1.0,
                                    orientation_cost=1.0 if task == "pose" else 0.0, lm_damping=1e-6)
        names = [g.name for g in robot.geometry_model.geometryObjects if g.name != "sphere" and g.parentJoint > 1]
        assert len(names) == len(pairs)
        limits = [mink.ConfigurationLimit(mj), mink.VelocityLimit(mj, {mj.joint(i).name: float(robot.v_max[i])
                                                                        for i in range(mj.njnt)}),
                  mink.CollisionAvoidanceLimit(mj, [(names, ["sphere"])],
                                               minimum_distance_from_collisions=config.damper.safety,
                                               collision_detection_distance=config.damper.influence)]
        import mink.lie

        # the same geometry: MuJoCo's distances at the start against coal's
        md = mujoco.MjData(mj)
        md.qpos[:] = q0
        mujoco.mj_forward(mj, md)
        meter.update(q0)
        sphere_id = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_GEOM, "sphere")
        worst = 0.0
        for pair, name in zip(pairs, names):
            gid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_GEOM, name)
            d_mj = mujoco.mj_geomDistance(mj, md, gid, sphere_id, 10.0, np.zeros(6))
            worst = max(worst, abs(d_mj - pair.compute(meter).distance))
        assert worst < 1e-4, f"the MuJoCo model's geometry differs from coal's by {worst:.3g} m"

    for k in range(ticks):
        t = k * dt
        if k % 4000 == 0:  # a new motion from the start posture
            q = q0.copy()
            resolver.reset()
            if with_mink:
                cfg.update(q0.copy())
        p_ref, v_ref = reference(t, p0)
        twist = _pose_twist(me, q, p_ref, v_ref, R0)
        command = twist if task == "pose" else twist[:3]
        t0 = time.perf_counter()
        out = resolver.step(q, command)
        ours[k] = time.perf_counter() - t0
        statuses[out.detail.split(" (")[0]] = statuses.get(out.detail.split(" (")[0], 0) + 1
        q = q + dt * out.qdot
        if with_mink:
            target = mink.lie.SE3.from_rotation_and_translation(mink.lie.SO3.from_matrix(R0), p_ref)
            t0 = time.perf_counter()
            frame_task.set_target(target)
            vel = mink.solve_ik(cfg, [frame_task], dt, solver="daqp", damping=1e-3, limits=limits)
            theirs[k] = time.perf_counter() - t0
            cfg.integrate_inplace(vel, dt)
        if k % 10 == 0:
            meter.update(q)
            clear_ours = min(clear_ours, min(p.compute(meter).distance for p in pairs))
            if with_mink:
                meter.update(cfg.q.copy())
                clear_mink = min(clear_mink, min(p.compute(meter).distance for p in pairs))

    def stats(x: np.ndarray) -> dict:
        us = x * 1e6
        return {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)),
                "p999_us": float(np.percentile(us, 99.9)), "max_us": float(us.max()),
                "ticks_over_1ms": int((us > 1000.0).sum())}

    result = {"task": task, "ticks": ticks, "pairs": len(pairs), "safety_m": config.damper.safety,
              "ours": {**stats(ours), "min_clearance_coal_m": clear_ours, "statuses": statuses}}
    if with_mink:
        result["mink"] = {**stats(theirs), "min_clearance_coal_m": clear_mink}
        result["speedup_median"] = result["mink"]["median_us"] / result["ours"]["median_us"]
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated seconds of 1 kHz ticks (default 60)")
    parser.add_argument("--tasks", nargs="+", choices=("pose", "position"), default=["pose", "position"],
                        help="which resolver.task to measure (default: both)")
    parser.add_argument("--mink", action=argparse.BooleanOptionalAction, default=True,
                        help="interleave mink (default: when installed)")
    parser.add_argument("--out", type=Path, default=common.RESULTS, help="output folder (default results/bench/)")
    args = parser.parse_args(argv)
    if not args.seconds > 0:
        parser.error("--seconds must be > 0")
    with_mink = args.mink
    if with_mink:
        try:
            import mink  # noqa: F401
        except ImportError:
            print("mink is not installed (pip install mink): measuring vishard7_qp alone", file=sys.stderr)
            with_mink = False
    args.out.mkdir(parents=True, exist_ok=True)
    env = common.environment()
    import importlib.metadata as md

    for name in ("mink", "mujoco"):
        try:
            env["packages"][name] = md.version(name)
        except md.PackageNotFoundError:
            env["packages"][name] = None
    results = [run(args.seconds, with_mink, task) for task in args.tasks]
    common.write_json(args.out / "panda_tick.json", {"environment": env, "runs": results})
    lines = [common.environment_markdown(env), "",
             f"`python benchmarks/bench_panda.py --seconds {args.seconds:g}`: per task {results[0]['ticks']} ticks, "
             f"{results[0]['pairs']} pairs, each tick of both resolvers in one process, one after the other.", "",
             "| task | resolver | median [µs] | p99 [µs] | p99.9 [µs] | max [µs] | ticks > 1 ms | "
             "min clearance by coal [m] |",
             "|---|---|---|---|---|---|---|---|"]
    for result in results:
        rows = [("vishard7_qp qp (closed-form pairs)", result["ours"])]
        if with_mink:
            rows.append(("mink 1.3 (daqp, CollisionAvoidanceLimit)", result["mink"]))
        for name, s in rows:
            lines.append(f"| {result['task']} | {name} | {s['median_us']:.1f} | {s['p99_us']:.1f} | {s['p999_us']:.1f} | "
                         f"{s['max_us']:.0f} | {s['ticks_over_1ms']} | {s['min_clearance_coal_m']:.4f} |")
    lines.append("")
    for result in results:
        if with_mink:
            lines.append(f"- {result['task']}: median speed-up over mink {result['speedup_median']:.1f}x.")
        lines.append(f"- {result['task']}: our statuses " + ", ".join(
            f"{k} {v}" for k, v in sorted(result["ours"]["statuses"].items())) + ".")
    (args.out / "panda_tick.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
