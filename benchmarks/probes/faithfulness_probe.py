"""Faithfulness probe: where does the handle move without being pushed?

    python benchmarks/probes/faithfulness_probe.py [SEED] [RUNS]      # defaults 31, 60

Runs the qp resolver on the first RUNS random cases of ``bench_compare.candidates(SEED)``
in closed loop and groups every tick by its status ("solved", "damped", "relaxed"; a
``*`` marks ticks where standing still breaks a damper or a limit). Per group: the
largest handle velocity off the segment from 0 to the command (J q̇ from pinocchio,
linear [m/s] and angular [rad/s]), the ticks with more than 5 mm/s or 0.02 rad/s of it,
and, on every 5th inexact tick, whether the hard problem (``last_problem``) was feasible
by an LP (SciPy's HiGHS). This measurement found the cause the scaled task cures (see
docs/formulation.md §6); it prints a table and writes nothing.
"""

from __future__ import annotations

import collections
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.optimize import linprog

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench_compare import candidates  # noqa: E402

import vishard7_qp as v7  # noqa: E402
from vishard7_qp.simulation import off_segment  # noqa: E402

LIN_TOL, ANG_TOL = 5e-3, 0.02


def hard_feasible(problem) -> bool:
    """J q̇ = ω, G q̇ ≤ h (active rows), lb ≤ q̇ ≤ ub has a solution (LP)."""
    active = np.isfinite(problem.h)
    lp = linprog(np.zeros(problem.P.shape[0]), A_ub=problem.G[active], b_ub=problem.h[active], A_eq=problem.A,
                 b_eq=problem.b, bounds=list(zip(problem.lb, problem.ub)), method="highs")
    return lp.status == 0


def main(seed: int = 31, runs: int = 60) -> None:
    robot = v7.Vishard7()
    config = v7.Config().with_overrides(resolver={"kind": "qp"})
    model, data, fid = robot.model, robot.model.createData(), robot.frame_id
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    gain, dt = config.simulation.pose_gain, config.simulation.dt
    # group -> [ticks, max linear, max angular, unfaithful ticks, feasible among checked, checked]
    stats: dict[str, list] = collections.defaultdict(lambda: [0, 0.0, 0.0, 0, 0, 0])
    stream = candidates(seed, robot)
    start = time.perf_counter()
    for _ in range(runs):
        scenario, q = next(stream)
        resolver = v7.make_resolver(robot, config)
        pin.framesForwardKinematics(model, data, q)
        p0, r0 = data.oMf[fid].translation.copy(), data.oMf[fid].rotation.copy()
        twist = np.empty(6)
        inexact = 0
        for k in range(int(round(scenario.duration / dt))):
            ref = scenario.reference(k * dt, p0, r0)
            pin.framesForwardKinematics(model, data, q)
            pose = data.oMf[fid]
            twist[:3] = ref.linear + gain * (ref.position - pose.translation)
            twist[3:] = ref.angular + gain * pin.log3(ref.rotation @ pose.rotation.T)
            obstacles = scenario.obstacles(k * dt, robot.geometry.shoulder) if scenario.moves_shoulder else None
            out = resolver.step(q, twist, obstacles)
            handle = pin.computeFrameJacobian(model, data, q, fid, lwa) @ out.qdot
            lin, ang = off_segment(handle[:3], twist[:3]), off_segment(handle[3:], twist[3:])
            group = out.detail.split(" (")[0].split(",")[0] + ("" if out.standstill_allowed else "*")
            s = stats[group]
            s[0] += 1
            s[1], s[2] = max(s[1], lin), max(s[2], ang)
            s[3] += lin > LIN_TOL or ang > ANG_TOL
            if out.task_residual > 1e-6:
                inexact += 1
                if inexact % 5 == 0:
                    s[4] += hard_feasible(resolver.last_problem)
                    s[5] += 1
            q = q + dt * out.qdot
    print(f"{runs} runs of seed {seed} in {time.perf_counter() - start:.0f} s")
    print("| ticks | count | max off-command linear [m/s] | angular [rad/s] | ticks over 5 mm/s or 0.02 rad/s "
          "| hard QP feasible (LP, checked) |")
    print("|---|---|---|---|---|---|")
    for group, (n, lin, ang, bad, feasible, checked) in sorted(stats.items()):
        print(f"| {group} | {n} | {lin:.2e} | {ang:.2e} | {bad} | {feasible} of {checked} |")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
