"""The Panda's features alone (the compiled kernel, 33 pairs) at three postures of its obstacle
demo, and the q̇ of its closed loop (pose and position task) saved for a comparison between two
checkouts. Run one checkout per core at the same time, then swap (a noisy VM drifts between runs):

    taskset -c 0 python benchmarks/probes/panda_features.py old.npz &   # in the other checkout
    taskset -c 1 python benchmarks/probes/panda_features.py new.npz; wait
    python -c "import numpy as np; a, b = np.load('old.npz'), np.load('new.npz'); \\
               print({k: float(abs(a[k] - b[k]).max()) for k in a.files})"
"""
import sys
import time

import numpy as np

import vishard7_qp as v7
from vishard7_qp import kernels as K
from vishard7_qp.arms.panda import panda_obstacle_demo

robot, pairs, q0, scenario = panda_obstacle_demo(capsules=True)
out = {}
for task in ("pose", "position"):
    config = v7.Config.from_dict({"resolver": {"task": task}})
    run = v7.simulate(robot, v7.make_resolver(robot, config, kind="qp", pairs=pairs), scenario, config=config, q0=q0)
    out[task], out[task + "_distance"] = run.log["qdot"], run.log["distance"]
fs = v7.make_resolver(robot, v7.Config(), kind="qp", pairs=pairs)._features


def least(f, n: int = 5000, rounds: int = 10) -> float:
    best = np.inf
    for _ in range(rounds):
        for _ in range(500):
            f()
        t = time.perf_counter_ns()
        for _ in range(n):
            f()
        best = min(best, (time.perf_counter_ns() - t) / n / 1e3)
    return best


times = []
for k in (200, 1000, 2000):
    q = np.ascontiguousarray(run.log["q"][k])
    times.append(least(lambda: K.features(q, fs.kinds, fs.params, fs.offsets, fs.FE, fs.feat, fs.aux, fs.link4)))
if len(sys.argv) > 1:
    np.savez(sys.argv[1], **out)
print(v7.__file__, "features at 3 postures [µs]:", " ".join(f"{t:.2f}" for t in times))
