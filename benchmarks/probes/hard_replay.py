"""The compiled cost of the hard ticks alone, each replayed from its saved workspace.

    python benchmarks/probes/hard_replay.py                 # this checkout
    PYTHONPATH=/tmp/old python benchmarks/probes/hard_replay.py --save old.npz   # another
    python benchmarks/probes/hard_replay.py --against old.npz   # both in one table

Runs bench_tick's hard sweep (``--cases`` cases of bench_compare's sweep, seed
``--seed``, the same as ab_tick's) with the default qp resolver. Before every step the
resolver's workspace is copied; for every tick that the priority order settled (relaxed
or damped), the tick is then replayed ``--repeats`` times by the compiled tick alone
(``kernels.run_tick_strict``, as ``step`` calls it, no record), each time from that
copy, and timed as the least of its repeats: the work of the tick without Python around
it and without the machine's interruptions; and the priority order alone
(``kernels.prioritized`` on the tick's own rows, bounds and factors, the last q̇
restored), and the whole ``step`` (the Python around the compiled tick included), each
timed the same way. Each replay's q̇ is checked against the step's (bit for
bit). Printed: the median, p90, p99 and max over the hard ticks, by status and the levels
that gave way, and pinocchio's Jacobian on this machine as a yardstick.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import bench_tick  # noqa: E402
import pinocchio as pin  # noqa: E402

import vishard7_qp as v7  # noqa: E402
from vishard7_qp import kernels as K  # noqa: E402


def _least(repeats: int, restore, call) -> float:
    """The least time [s] of ``call()`` over ``repeats`` runs, each after ``restore()``
    (untimed)."""
    best = np.inf
    for _ in range(repeats):
        restore()
        t0 = time.perf_counter()
        call()
        best = min(best, time.perf_counter() - t0)
    return best


def replay(r: v7.Resolver, step, before: np.ndarray, q, twist, obstacles, out, repeats: int,
           states: list | None) -> tuple[float, float, float]:
    """One hard tick replayed from ``before`` (the workspace before the step that gave
    ``out``; ``step``: the resolver's own step): the least times [µs] of the compiled
    tick, the whole step and the priority order alone (NaN where its q̇ is not the
    step's); the workspace is left as the step left it."""
    ws, params = r._ws, r._params
    after, kept = ws.copy(), params.copy()
    q_in, twist_in = np.array(q, dtype=float), np.array(twist, dtype=float)

    def from_before():
        ws[:] = before
        params[:] = kept

    tick = _least(repeats, from_before, lambda: K.run_tick_strict(
        q_in, twist_in, r._tick_table.table, np.empty(0)))
    if not np.array_equal(r._V[K.V_QDOT], out.qdot):
        raise SystemExit("the replay's q̇ differs from the step's")
    again = []
    whole = _least(repeats, from_before, lambda: again.append(step(q, twist, obstacles)))
    if not np.array_equal(again[-1].qdot, out.qdot):
        raise SystemExit("the replayed step's q̇ differs from the step's")
    # the priority order alone: the tick's arrays as prioritized found them (remember()
    # moved the last q and q̇ on: put them back)
    v, last = K.views(ws, r._lay), K.views(before, r._lay).V
    tick_state = ws.copy()

    def as_found():
        ws[:] = tick_state
        v.V[K.V_LASTQ], v.V[K.V_LASTQD] = last[K.V_LASTQ], last[K.V_LASTQD]

    code = K.CODE_DAMPED_SOFT if out.status is v7.Status.DAMPED else K.CODE_RELAXED
    alone = _least(repeats, as_found, lambda: K.prioritized(
        v.q, v.twist, r._jac6[:twist_in.shape[0]], v.offsets, v.prm, v.V, v.GH, v.info, v.Lf, v.info[K.I_RHO], code))
    same = np.array_equal(v.V[K.V_QDOT], out.qdot)
    if states is not None:
        as_found()
        states.append((r, ws.copy(), code))
    ws[:] = after
    return tick * 1e6, whole * 1e6, alone * 1e6 if same else np.nan


def collect(robot: v7.Vishard7, config: v7.Config, cases: int, seed: int, repeats: int,
            states: list | None = None) -> dict[str, np.ndarray]:
    """Every hard tick of the sweep: its least replay time [µs], the whole step's, the priority order's
    alone (NaN where its q̇ did not come out as the step's), its status and gave-way bits.
    ``states``: where to append each hard tick's (resolver, workspace as prioritized found
    it, code) for a closer look."""
    rows = []
    levels = [level for level, _k, _g in K.PRIORITY_ORDER[:4]]
    for scenario, q0 in bench_tick.hard_sweep(robot, config, cases, seed):
        resolver = v7.make_resolver(robot, config)

        def replaying(q, twist, obstacles=None, _r=resolver, _step=resolver.step):
            before = _r._ws.copy()
            out = _step(q, twist, obstacles)
            if out.status in (v7.Status.RELAXED, v7.Status.DAMPED):
                times = replay(_r, _step, before, q, twist, obstacles, out, repeats, states)
                mask = sum(1 << i for i, level in enumerate(levels) if level in out.gave_way)
                rows.append((*times, out.status.value, mask))
            return out

        resolver.step = replaying
        v7.simulate(robot, resolver, scenario, config=config, q0=q0)
    us, step_us, order_us, status, mask = zip(*rows)
    return {"us": np.array(us), "step_us": np.array(step_us), "order_us": np.array(order_us),
            "status": np.array(status), "mask": np.array(mask, dtype=int)}


def jacobian_us(robot: v7.Vishard7) -> float:
    """pinocchio's frame Jacobian [µs], least of 5 × 5,000 calls: this machine's speed."""
    model, data, q = robot.model, robot.model.createData(), np.zeros(robot.nv)
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(5000):
            pin.computeFrameJacobian(model, data, q, robot.frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        best = min(best, (time.perf_counter() - t0) / 5000)
    return best * 1e6


def rows(label: str, run: dict[str, np.ndarray]) -> list[str]:
    out = []
    levels = [level for level, _k, _g in K.PRIORITY_ORDER[:4]]
    groups = [("all hard ticks", np.ones(run["us"].size, dtype=bool))]
    for status in sorted(set(run["status"].tolist())):
        for mask in sorted(set(run["mask"][run["status"] == status].tolist())):
            names = [levels[i] for i in range(4) if mask >> i & 1] or ["nothing"]
            groups.append((f"{status}, gave way: " + ", ".join(names), (run["status"] == status) & (run["mask"] == mask)))
    for name, sel in groups:
        us, step, order = run["us"][sel], run["step_us"][sel], run["order_us"][sel]
        order = order[np.isfinite(order)]
        cells = " | ".join(f"{np.percentile(step, p):.1f} / {np.percentile(us, p):.1f} / {np.percentile(order, p):.1f}"
                           for p in (50, 90, 99))
        out.append(f"| {label} | {name} | {us.size} | {cells} | {step.max():.1f} / {us.max():.1f} / {order.max():.1f} |")
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=20)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--save", help="write the times to this .npz")
    parser.add_argument("--against", help="a --save of another checkout, printed above this one")
    args = parser.parse_args()
    robot = v7.Vishard7()
    config = v7.Config()
    v7.kernels.warm_up()
    jac = jacobian_us(robot)
    run = collect(robot, config, args.cases, args.seed, args.repeats)
    jac = min(jac, jacobian_us(robot))
    if args.save:
        np.savez(args.save, jacobian_us=jac, **run)
    print(f"pinocchio's Jacobian: {jac:.2f} µs (this run)")
    print("| checkout | ticks | n | median [µs]: step / compiled tick / priority order | p90 | p99 | max |")
    print("|---|---|---|---|---|---|---|")
    if args.against:
        other = dict(np.load(args.against))
        print(f"(--against: its Jacobian {float(other['jacobian_us']):.2f} µs)")
        for line in rows(Path(args.against).stem, other):
            print(line)
    for line in rows("this", run):
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
