"""A fingerprint of the default q̇: to show that a change moves code, not behaviour.

    python benchmarks/probes/qdot_fingerprint.py > before.txt   # on the old commit
    python benchmarks/probes/qdot_fingerprint.py > after.txt    # on the new one
    diff before.txt after.txt                                   # empty: bit-identical

    python benchmarks/probes/qdot_fingerprint.py --save before.npz   # the logs themselves
    python benchmarks/probes/qdot_fingerprint.py --against before.npz
                                          # per run, max |q̇ − q̇_before| [rad/s] and the worst

One line per run: the scenario, the resolver, and the SHA-256 of its q̇ log (every tick,
float64 bytes). The runs: the paper's scenarios with qp, gp and gp-sa at the defaults, and
the first ``--random`` cases of the sweep's stream (``--seed``) with qp, moving shoulders
included, cut to ``--seconds`` each; and ``--moving`` runs of bench_moving's generator
(seed ``--seed``, whole: most of the priority order's hard ticks are in these); and
every operator_* scenario with qp on the 3-D operator models (``[operator] model`` "tracked" and
"estimated", the defaults otherwise); with ``--reduced N``, null spaces of k > 1 dimensions
too: N of those moving runs on VISHARD7's position task and N Panda runs per task (pose,
position) with its sphere driven at the forearm (:func:`_panda_run`; most of their ticks
relaxed).
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import bench_compare as bc  # noqa: E402
import numpy as np  # noqa: E402

import vishard7_qp as v7  # noqa: E402


def _digest(result: v7.SimulationResult) -> str:
    return hashlib.sha256(result.log["qdot"].tobytes()).hexdigest()[:32]


class _Log:
    """The part of a SimulationResult that :func:`main` reads: ``log["qdot"]``."""

    def __init__(self, qdot: np.ndarray) -> None:
        self.log = {"qdot": qdot}


def _panda_run(task: str, rng: np.random.Generator, ticks: int = 2000) -> tuple[_Log, str]:
    """The Panda (33 capsule pairs) with its sphere driven at the forearm: a random
    constant command (0.1-0.3 m/s, and for a pose task up to 0.5 rad/s) and the sphere
    moving at 0.1-0.4 m/s from 8 cm off the forearm's start towards the arm's base.
    Returns the q̇ log and the statuses' counts."""
    from vishard7_qp.arms.panda import panda_obstacle_demo

    robot, pairs, q0, _scenario = panda_obstacle_demo(capsules=True)
    config = v7.Config.from_dict({"resolver": {"kind": "qp", "task": task}})
    resolver = v7.make_resolver(robot, config, pairs=pairs)
    dt = config.simulation.dt
    m = 6 if task == "pose" else 3
    twist = np.zeros(m)
    direction = rng.normal(size=3)
    twist[:3] = rng.uniform(0.1, 0.3) * direction / np.linalg.norm(direction)
    if m == 6:
        twist[3:] = rng.uniform(-0.5, 0.5, 3)
    centre = np.array([0.05, 0.20, 0.80])
    velocity = -centre / np.linalg.norm(centre) * rng.uniform(0.1, 0.4)
    q = q0.copy()
    qdots = np.empty((ticks, q.shape[0]))
    counts: dict[str, int] = {}
    for k in range(ticks):
        out = resolver.step(q, twist, obstacles={"sphere": (centre + k * dt * velocity, velocity)})
        qdots[k] = out.qdot
        counts[str(out.status)] = counts.get(str(out.status), 0) + 1
        q = q + dt * out.qdot
    return _Log(qdots), ", ".join(f"{s} {n}" for s, n in sorted(counts.items()))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--random", type=int, default=40, help="random cases (default 40)")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--seconds", type=float, default=2.0, help="duration of a random case [s]")
    parser.add_argument("--moving", type=int, default=20, help="moving-operator runs (default 20)")
    parser.add_argument("--reduced", type=int, default=0,
                        help="runs with a null space of k > 1 (VISHARD7's position task, the Panda): "
                             "this many moving-operator runs and Panda runs per task (default 0)")
    parser.add_argument("--save", help="also write every run's q̇ log to this .npz")
    parser.add_argument("--against", help="print max |q̇ − q̇ of this .npz| per run instead of the digests")
    args = parser.parse_args()
    logs: dict[str, np.ndarray] = {}
    before = dict(np.load(args.against)) if args.against else None
    worst = 0.0

    def report(key: str, result: v7.SimulationResult) -> None:
        nonlocal worst
        logs[key] = result.log["qdot"]
        if before is None:
            print(key, _digest(result), flush=True)
        else:
            diff = float(np.abs(result.log["qdot"] - before[key]).max())
            worst = max(worst, diff)
            print(key, f"{diff:.3e}", flush=True)

    robot = v7.Vishard7()
    config = v7.Config()
    for name in v7.scenarios.names():
        for kind in ("qp", "gp", "gp-sa"):
            res = v7.simulate(robot, v7.make_resolver(robot, config, kind=kind), v7.scenarios.get(name), config=config)
            report(f"{name} {kind}", res)
        for model in ("tracked", "estimated") if name.startswith("operator_") else ():
            cfg = v7.Config.from_dict({"operator": {"model": model}})
            res = v7.simulate(robot, v7.make_resolver(robot, cfg), v7.scenarios.get(name), config=cfg)
            report(f"{name} qp operator={model}", res)
    for i, (scenario, q0) in enumerate(bc.candidates(args.seed, robot)):
        if i >= args.random:
            break
        res = v7.simulate(robot, v7.make_resolver(robot, config), scenario, config=config, q0=q0,
                          duration=min(args.seconds, scenario.duration))
        report(f"{scenario.name} qp", res)
    for i in range(args.moving):
        scenario, q0 = v7.scenarios.random_moving_operator(np.random.default_rng([args.seed, i]), i, robot=robot)
        res = v7.simulate(robot, v7.make_resolver(robot, config), scenario, config=config, q0=q0)
        report(f"moving_{i:04d} {scenario.name} qp", res)
    if args.reduced:  # null spaces of k > 1: VISHARD7's position task, the Panda
        position = v7.Config.from_dict({"resolver": {"task": "position"}})
        for i in range(args.reduced):
            scenario, q0 = v7.scenarios.random_moving_operator(np.random.default_rng([args.seed, i]), i, robot=robot)
            res = v7.simulate(robot, v7.make_resolver(robot, position), scenario, config=position, q0=q0)
            report(f"moving_{i:04d} {scenario.name} qp task=position", res)
        for task in ("pose", "position"):
            for i in range(args.reduced):
                logs_i, text = _panda_run(task, np.random.default_rng([args.seed, 1000 + i]))
                report(f"panda {task} {i:04d}", logs_i)
                print("   ", text, flush=True)
    if args.save:
        np.savez(args.save, **logs)
    if before is not None:
        print(f"worst {worst:.3e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
