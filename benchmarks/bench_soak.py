"""Soak: one QP resolver for 10⁶ consecutive ticks of random handle motion, resident
memory sampled, every q̇ checked finite.

    python benchmarks/bench_soak.py                  # 10^6 ticks (~4 min here)
    python benchmarks/bench_soak.py --ticks 200000

The motion chains random scenarios of the sweep's generator (each starts where the last
ended: the handle follows the next motion's reference from the current posture), so the
resolver runs as in a control loop that never stops. Writes ``soak.json`` and
``soak.md`` under ``benchmarks/results/`` (``--out``): ticks, exceptions, non-finite
q̇, relaxed/damped/fallback ticks, the largest per-tick change of q̇ and its p99.9, the
handle position error (all ticks and damped ticks), tick time
percentiles and the resident set size (VmRSS) at every sample.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

import vishard7_qp as v7  # noqa: E402
from vishard7_qp.scenarios import random_scenario  # noqa: E402


def rss_mib() -> float:
    """Resident set size of this process [MiB] (Linux /proc)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return math.nan  # pragma: no cover - not Linux


def soak(ticks: int, seed: int, sample_every: int) -> dict:
    robot = v7.Vishard7()
    config = v7.Config().with_overrides(resolver={"kind": "qp"})
    resolver = v7.make_resolver(robot, config)
    rng = np.random.default_rng(seed)
    model, data, fid = robot.model, robot.model.createData(), robot.frame_id
    gain, dt = config.simulation.pose_gain, resolver.dt
    q = robot.posture_from_handle((0.30, 0.0), -math.pi / 2)
    counts = {"exceptions": 0, "non_finite": 0, "relaxed": 0, "damped": 0, "fallback": 0, "motions": 0}
    tick_us = np.empty(ticks)
    error = np.full(ticks, np.nan)  # handle position error [m]
    damped = np.zeros(ticks, bool)
    change = np.zeros(ticks)
    max_change, last = 0.0, None
    samples = []
    twist = np.empty(6)
    k = 0
    clock = time.perf_counter
    while k < ticks:
        scenario = random_scenario(rng, counts["motions"])
        counts["motions"] += 1
        pin.framesForwardKinematics(model, data, q)
        p0, r0 = data.oMf[fid].translation.copy(), data.oMf[fid].rotation.copy()
        for j in range(int(round(scenario.duration / dt))):
            if k == ticks:
                break
            ref = scenario.reference(j * dt, p0, r0)
            pin.framesForwardKinematics(model, data, q)
            pose = data.oMf[fid]
            e_p = ref.position - pose.translation
            error[k] = float(np.linalg.norm(e_p))
            twist[:3] = ref.linear + gain * e_p
            twist[3:] = ref.angular + gain * pin.log3(ref.rotation @ pose.rotation.T)
            t0 = clock()
            try:
                out = resolver.step(q, twist)
            except Exception:  # counted: the loop must never raise
                counts["exceptions"] += 1
                k += 1
                continue
            tick_us[k] = (clock() - t0) * 1e6
            if not np.all(np.isfinite(out.qdot)):
                counts["non_finite"] += 1
                k += 1
                continue
            counts["relaxed"] += out.relaxed
            counts["damped"] += out.damped
            damped[k] = out.damped and not out.relaxed
            counts["fallback"] += out.fallback
            if last is not None:
                change[k] = float(np.abs(out.qdot - last).max())
                max_change = max(max_change, change[k])
            last = out.qdot
            q = q + dt * out.qdot
            if k % sample_every == 0:
                samples.append((k, rss_mib()))
            k += 1
    samples.append((ticks, rss_mib()))
    def pct(x: np.ndarray) -> dict[str, float]:
        x = x[np.isfinite(x)]
        return {p: float(np.percentile(x, v)) if x.size else math.nan
                for p, v in (("median", 50), ("p99", 99), ("max", 100))}

    return {"ticks": ticks, "seed": seed, **counts, "max_qdot_change": max_change,
            "qdot_change_p999": float(np.percentile(change[1:], 99.9)),
            "position_error_m": pct(error), "position_error_damped_m": pct(error[damped]),
            "tick_us": {p: float(np.percentile(tick_us, v)) for p, v in
                        (("median", 50), ("p99", 99), ("p99.9", 99.9), ("max", 100))},
            "rss_mib": samples}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=1_000_000, help="consecutive qp ticks (default 10^6)")
    parser.add_argument("--seed", type=int, default=11, help="seed of the chained random motions (default 11)")
    parser.add_argument("--sample-every", type=int, default=20_000,
                        help="ticks between two samples of the resident memory (default 20,000)")
    parser.add_argument("--out", default=str(common.RESULTS),
                        help="results folder (default: results/bench/, untracked; the committed ones: "
                             "benchmarks/results)")
    args = parser.parse_args(argv)
    if args.ticks < 1 or args.sample_every < 1:
        parser.error("--ticks and --sample-every must be at least 1")
    result = soak(args.ticks, args.seed, args.sample_every)
    env = common.environment()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    common.write_json(out / "soak.json", {"environment": env, **result})
    rss = [m for _, m in result["rss_mib"]]
    t = result["tick_us"]
    text = (f"# Soak: {result['ticks']} ticks of the QP (defaults), {result['motions']} chained random motions\n\n"
            + common.environment_markdown(env)
            + f"\n| exceptions | non-finite q̇ | relaxed | damped | fallback | max / p99.9 per-tick change of q̇ | "
            "handle error median / p99 / max [m] | on damped ticks [m] | "
            "tick median / p99 / p99.9 / max [µs] | RSS first / last / max [MiB] |\n|---|---|---|---|---|---|---|---|---|---|\n"
            f"| {result['exceptions']} | {result['non_finite']} | {result['relaxed']} | {result['damped']} | "
            f"{result['fallback']} | {result['max_qdot_change']:.3g} / {result['qdot_change_p999']:.3g} | "
            + " / ".join(f"{result['position_error_m'][p]:.2g}" for p in ("median", "p99", "max")) + " | "
            + " / ".join(f"{result['position_error_damped_m'][p]:.2g}" for p in ("median", "p99", "max")) + " | "
            f"{t['median']:.1f} / {t['p99']:.1f} / {t['p99.9']:.1f} / {t['max']:.0f} | "
            f"{rss[0]:.1f} / {rss[-1]:.1f} / {max(rss):.1f} |\n")
    (out / "soak.md").write_text(text)
    print(text)
    return 1 if result["exceptions"] or result["non_finite"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
