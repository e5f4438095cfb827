"""A/B of the tick's cost between two checkouts, in alternating fresh processes.

    git worktree add /tmp/old <commit>
    python benchmarks/probes/ab_tick.py /tmp/old . --rounds 4

Each round runs one process per checkout, in turn (A, B, A, B, ...), so a slow spell of
the machine lands on both. A process imports the package of its checkout (PYTHONPATH),
with that checkout's defaults (``v7.Config()``; ``--box`` sets qp.max_qdot_change for
both), and times ``resolver.step`` through
``simulate`` of the default qp on the paper's scenarios (man_machine_step included) and
on bench_tick's hard sweep (20 cases of bench_compare's sweep, seed 7: the same cases in
both, from the gp-sa screen). Printed: per checkout the median and p99 over every round's
ticks, and on the hard sweep apart the relaxed and damped ticks ("hard motions").

The runs are deterministic (the same q̇, the same ticks in every round), so each tick is
also timed as the least of its rounds ("min over rounds"): the tick's own cost with the
machine's interruptions taken out. Its p99 is the tail of the work, the pooled p99 the
tail a loop on this machine sees; a quiet machine lies between them.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

CHILD = r"""
import json, sys
import numpy as np
sys.path.insert(0, sys.argv[1] + "/benchmarks")
import vishard7_qp as v7
import bench_tick
robot = v7.Vishard7()
box = json.loads(sys.argv[2])
config = v7.Config().with_overrides(resolver={"kind": "qp"}, **({"qp": {"max_qdot_change": box}} if box else {}))
out = {"box": config.qp.max_qdot_change}
paper = []
for name in ("man_machine_yaw", "machine_machine_yaw", "machine_machine_translation", "man_machine_step"):
    scenario = v7.scenarios.get(name)
    v7.simulate(robot, v7.make_resolver(robot, config), scenario, config=config)  # warm
    paper.append(v7.simulate(robot, v7.make_resolver(robot, config), scenario, config=config).log["tick_us"])
out["paper"] = np.concatenate(paper).tolist()
cases = bench_tick.hard_sweep(robot, config, 20, 7)
ticks, hard = [], []
for scenario, q0 in cases:
    res = v7.simulate(robot, v7.make_resolver(robot, config), scenario, config=config, q0=q0)
    us = res.log["tick_us"]
    ticks.append(us)
    hard.append(us[res.log["relaxed"] | res.log["damped"]])
out["sweep"] = np.concatenate(ticks).tolist()
out["hard"] = np.concatenate(hard).tolist()
json.dump(out, sys.stdout)
"""


def one(checkout: Path, box: float | None) -> dict:
    env = dict(os.environ, PYTHONPATH=str(checkout))
    proc = subprocess.run([sys.executable, "-c", CHILD, str(checkout), json.dumps(box)], env=env, capture_output=True, text=True,
                          check=True, cwd=checkout)
    return json.loads(proc.stdout)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("a", type=Path)
    parser.add_argument("b", type=Path)
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--box", type=float, default=None,
                        help="qp.max_qdot_change for both (default: each checkout's own default)")
    args = parser.parse_args()
    runs: dict[str, list[dict]] = {"A": [], "B": []}
    for _ in range(args.rounds):
        for key, checkout in (("A", args.a), ("B", args.b)):
            runs[key].append(one(checkout.resolve(), args.box))
    print("| checkout | ticks | box | paper median | paper p99 | sweep median | sweep p99 | hard ticks | hard median | hard p99 |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for key, checkout in (("A", args.a), ("B", args.b)):
        for label, pool in (("pooled", np.concatenate), ("min over rounds", _least)):
            cat = {part: pool([np.asarray(r[part]) for r in runs[key]]) for part in ("paper", "sweep", "hard")}
            cells = [f"{np.median(cat[p]):.1f} | {np.percentile(cat[p], 99):.1f}" for p in ("paper", "sweep")]
            hard = cat["hard"]
            print(f"| {checkout} | {label} | {runs[key][0]['box']} | {cells[0]} | {cells[1]} | {hard.size} | "
                  f"{np.median(hard):.1f} | {np.percentile(hard, 99):.1f} |")
    return 0


def _least(rounds: list[np.ndarray]) -> np.ndarray:
    """Each tick's least time over the rounds (the runs are deterministic: tick i is the
    same tick in every round)."""
    if len({r.size for r in rounds}) != 1:
        raise SystemExit("the rounds ran different numbers of ticks: the runs are not deterministic")
    return np.min(np.stack(rounds), axis=0)


if __name__ == "__main__":
    raise SystemExit(main())
