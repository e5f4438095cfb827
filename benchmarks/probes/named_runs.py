"""Replay named runs of a sweep seed under config overrides and compare their smoothness.

    python benchmarks/probes/named_runs.py SEED NAME[,NAME...] [KEY=VALUE[;KEY=VALUE] ...]

Each extra argument is one variant: ``;``-separated dotted config keys, e.g.
``qp.change_weight=0;qp.shortfall_weight=1e6`` (the old defaults) or ``-`` for the
defaults. Per variant: the largest per-tick change of q̇, the ticks changing it by more
than 0.05 rad/s, the runs above 0.5 rad/s, the handle error, the uncommanded speed,
inexact and fallback ticks, the smallest human distance — over the named runs (2
processes). The worst runs of a sweep are the ones with the largest ``max_qdot_change``
in its sweep.json; worst_runs_seed31.txt lists the 32 of the 10,000-run sweep (seed 31) on
e8fe8f8 that jumped by more than 0.3 rad/s or fell back:

    python benchmarks/probes/named_runs.py 31 $(cat benchmarks/probes/worst_runs_seed31.txt) - \
        "qp.change_weight=0;qp.shortfall_weight=1e6"
"""

from __future__ import annotations

import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import bench_compare as bc  # noqa: E402

import vishard7_qp as v7  # noqa: E402


def _overrides(text: str) -> dict:
    out: dict = {}
    if text in ("", "-"):
        return out
    for item in text.split(";"):
        key, value = item.split("=", 1)
        section, name = key.split(".", 1)
        out.setdefault(section, {})[name] = _value(value)
    return out


def _value(text: str):
    if text in ("true", "false"):
        return text == "true"
    try:
        return float(text)
    except ValueError:
        return text


def _one(args):
    scenario, q0, variant = args
    robot = v7.Vishard7()
    config = v7.Config.from_dict(_overrides(variant))
    res = v7.simulate(robot, v7.make_resolver(robot, config, kind="qp"), scenario, config=config, q0=q0)
    s = res.summary
    change = np.abs(np.diff(res.log["qdot"], axis=0)).max(axis=1)
    return (scenario.name, variant, s["max_qdot_change"], int((change > 0.05).sum()), s["max_position_error"],
            s["max_uncommanded_linear"], s["max_uncommanded_angular"], s["inexact_ticks"], s["fallback_ticks"],
            s["min_distance_human"])


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        print(__doc__)
        return 2
    seed, names = int(argv[0]), set(argv[1].split(","))
    variants = argv[2:] or ["-"]
    robot = v7.Vishard7()
    cases, want = [], set(names)
    for scenario, q0 in bc.candidates(seed, robot):
        if scenario.name in want:
            cases.append((scenario, q0))
            want.discard(scenario.name)
            if not want:
                break
    with ProcessPoolExecutor(2) as pool:
        rows = list(pool.map(_one, [(s, q, v) for v in variants for s, q in cases]))
    for v in variants:
        a = np.array([r[2:] for r in rows if r[1] == v], dtype=float)
        print(f"{v}: max dq {a[:, 0].max():.3f}, ticks > 0.05 {int(a[:, 1].sum())}, runs > 0.5 "
              f"{int((a[:, 0] > 0.5).sum())} of {len(a)}, handle error max {a[:, 2].max():.3f} mean {a[:, 2].mean():.4f} m, "
              f"uncommanded {a[:, 3].max():.2e} m/s {a[:, 4].max():.2e} rad/s, inexact {int(a[:, 5].sum())}, "
              f"fallback {int(a[:, 6].sum())}, min d human {a[:, 7].min():.4f}")
        for r in rows:
            if r[1] == v and r[2] > 0.5:
                print(f"    {r[0]}: max dq {r[2]:.3f}, ticks > 0.05 {r[3]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
