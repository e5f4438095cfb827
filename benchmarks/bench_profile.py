"""Where the time of one default tick goes, through ``resolver.step``: VISHARD7 and the Panda.

    python benchmarks/bench_profile.py [--ticks 4000] [--rounds 5] [--out DIR]

On the postures and twists of a closed-loop run (VISHARD7: the paper's three scenarios;
the Panda: ``panda_past_sphere``), each piece of ``step`` is timed alone, in loops of
``--ticks`` calls, ``--rounds`` times (the median of the round medians is reported):

* ``step``: the whole call, as a control loop makes it;
* ``step_into``: the same tick writing q̇ into the caller's array, no ``StepResult``;
* ``step, obstacle moved``: ``step`` with a moving obstacle's state given every tick
  (``obstacles=``: VISHARD7's operator shoulder, the Panda's sphere), as a loop that
  tracks one does;
* ``python in``: ``step`` minus the rest: the thread guard, the calls down to the
  compiled tick, its clock (q and the twist go to it as they are);
* ``compiled tick``: ``kernels.run_tick_strict`` alone as ``step`` calls it (the
  check and copy of q and the twist, the task Jacobian, distances, criteria, the QP),
  on the resolver's own buffers; inside it, timed alone through
  their own calls: ``jacobian`` (``kernels.task_jacobian``) and ``distances``
  (``kernels.pair_features`` for VISHARD7, ``kernels.primitive_features`` for the Panda);
* ``pinocchio jacobian``: ``computeFrameJacobian``, what the tick used before it computed
  the Jacobian itself (for comparison; not on the path);
* ``result``: building the ``StepResult`` from what the compiled tick returns (its copy
  of the record, the info it needs).

Writes ``profile.json`` and ``profile.md`` (default ``results/bench/``).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

import vishard7_qp as v7  # noqa: E402
from vishard7_qp import kernels as K  # noqa: E402

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _states(robot: v7.Robot, config: v7.Config, scenarios: Sequence[v7.scenarios.Scenario],
            pairs=None, q0=None) -> tuple[np.ndarray, np.ndarray]:
    qs, ws = [], []
    for sc in scenarios:
        res = v7.simulate(robot, v7.make_resolver(robot, config, pairs=pairs), sc, config=config, q0=q0)
        qs.append(res.log["q"])
        ws.append(res.log["twist"])
    return np.vstack(qs), np.vstack(ws)


def _loop_us(fn, n: int) -> float:
    """Median over the calls of one loop [µs] (each call timed alone)."""
    clock = time.perf_counter
    t = np.empty(n)
    for i in range(n):
        t0 = clock()
        fn(i)
        t[i] = clock() - t0
    return float(np.median(t) * 1e6)


def profile(robot: v7.Robot, config: v7.Config, qs: np.ndarray, ws: np.ndarray, ticks: int, rounds: int,
            pairs=None, moving: tuple[str, np.ndarray] = ("shoulder", np.array((0.7, 0.0)))) -> dict[str, float]:
    """The pieces' times [µs]; ``moving``: the obstacle the ``step, obstacle moved`` loop
    moves (name, start position [m]: it drifts by 1 µm a tick at 1 mm/s, and is put back
    after the loop)."""
    resolver = v7.make_resolver(robot, config, pairs=pairs)
    n = min(ticks, qs.shape[0])
    idx = np.linspace(0, qs.shape[0] - 1, n).astype(int)
    qs, ws = np.ascontiguousarray(qs[idx]), np.ascontiguousarray(ws[idx][:, :resolver.task_size])
    kin = resolver._kin
    model, data, fid = kin.model, kin.data, kin.frame_id
    fs = resolver._features
    table = resolver._tick_table.table
    jmodel, J6 = resolver._jmodel, np.zeros((6, robot.nv))
    FE, feat, aux, L = fs.FE, fs.feat, fs.aux, fs.link4
    names = ("step", "step_into", "step, obstacle moved", "compiled tick", "jacobian", "distances", "result",
             "pinocchio jacobian")
    rows: dict[str, list[float]] = {k: [] for k in names}

    def step(i):
        resolver.step(qs[i], ws[i])

    qdot = np.empty(robot.nv)
    moved, start = moving
    drift = np.zeros_like(start)
    drift[0] = 1e-6
    states = [(start + k * drift, drift * 1e3) for k in range(n)]

    def step_moved(i):
        resolver.step(qs[i], ws[i], {moved: states[i]})

    def step_into(i):
        resolver.step_into(qs[i], ws[i], qdot)

    def pinocchio_jacobian(i):
        pin.computeFrameJacobian(model, data, qs[i], fid, _LWA)

    def jac(i):
        K.task_jacobian(qs[i], jmodel, J6)

    def tick(i):  # as step calls it: the caller's arrays, which the tick checks and copies in
        K.run_tick_strict(qs[i], ws[i], table, record)

    def distances(i):
        if fs.primitive is None:
            K.pair_features(qs[i], fs.kinds, fs.params, fs.offsets, FE, feat, aux, L)
        else:
            fs.evaluate(qs[i], kin)

    record = resolver._ws[:resolver._record_size].copy()

    def result(i):
        resolver._result(None, 0.0, v7.Status.SOLVED, "solved (nullspace)", 0.0, 0.0, 0.0, 0.0, (), record)

    for _ in range(rounds):
        for name, fn in (("step", step), ("step_into", step_into), ("compiled tick", tick), ("jacobian", jac),
                         ("distances", distances), ("result", result), ("pinocchio jacobian", pinocchio_jacobian),
                         ("step, obstacle moved", step_moved)):
            resolver.reset()
            rows[name].append(_loop_us(fn, n))
        resolver.step(qs[0], ws[0], {moved: (start, np.zeros_like(start))})
    out = {k: float(np.median(v)) for k, v in rows.items()}
    out["python in"] = out["step"] - out["compiled tick"] - out["result"]
    out["ticks"] = n
    return out


def markdown(payload: dict[str, Any]) -> str:
    lines = ["# Where the time of one tick goes", "",
             "`python benchmarks/bench_profile.py`: the default qp tick through `resolver.step`, each piece timed "
             "alone on the postures and twists of a closed-loop run (median of the round medians, µs). "
             "`python in` is `step` minus the compiled tick and the result: the thread guard, the calls "
             "down to the compiled tick and its clock (q and the twist go to it as they are: it checks "
             "and copies them). The Jacobian and the distances are inside the compiled "
             "tick (timed alone through their own calls, each with a call's overhead); pinocchio's "
             "Jacobian, which the tick no longer needs, for comparison.", "",
             "`step, obstacle moved`: `step` with a moving obstacle's state given every tick (VISHARD7: the "
             "operator's shoulder; the Panda: its sphere).", "",
             "| arm | step | step_into | step, obstacle moved | python in | compiled tick | of it: jacobian "
             "| of it: distances | result | pinocchio jacobian |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for arm, r in payload["arms"].items():
        lines.append(f"| {arm} | {r['step']:.2f} | {r['step_into']:.2f} | {r['step, obstacle moved']:.2f} | "
                     f"{r['python in']:.2f} | "
                     f"{r['compiled tick']:.2f} | "
                     f"{r['jacobian']:.2f} | {r['distances']:.2f} | {r['result']:.2f} | "
                     f"{r['pinocchio jacobian']:.2f} |")
    lines += ["", common.environment_markdown(payload["environment"]), ""]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=4000)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--out", default="results/bench")
    args = parser.parse_args(argv)
    config = v7.Config()
    robot = v7.Vishard7()
    arms: dict[str, Any] = {}
    qs, ws = _states(robot, config, v7.scenarios.paper_scenarios())
    arms["VISHARD7"] = profile(robot, config, qs, ws, args.ticks, args.rounds)
    from vishard7_qp.arms import build_arm

    panda_config = v7.load_config(v7.examples_dir() / "panda.toml")
    arm = build_arm(panda_config.robot)
    pq, pw = _states(arm.robot, panda_config, [v7.scenarios.get("panda_past_sphere")], arm.pairs, arm.q0)
    sphere = np.array(panda_config.robot.spheres[0][:3], dtype=float)
    arms[f"Panda ({len(arm.pairs)} pairs)"] = profile(arm.robot, panda_config, pq, pw, args.ticks, args.rounds,
                                                      arm.pairs, ("sphere", sphere))
    payload = {"arms": arms, "environment": common.environment()}
    common.write_outputs(args.out, "profile", payload, markdown(payload))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
