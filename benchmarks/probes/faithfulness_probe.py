"""Faithfulness probe: per tick status, the handle motion off the segment [0, command]
(linear [m/s], angular [rad/s]) and, on every 5th damped/relaxed tick, whether its hard
problem was feasible (HiGHS LP). Usage: python benchmarks/probes/faithfulness_probe.py SEED RUNS
(the random cases of bench_compare.candidates; a "*" marks ticks where standing still
breaks a row)."""
import sys, math, time, collections
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import numpy as np, pinocchio as pin
import vishard7_qp as v7
from bench_compare import candidates
from scipy.optimize import linprog

def seg_dist(a, c):
    """distance of achieved a from segment [0, c]"""
    nc = np.linalg.norm(c)
    if nc < 1e-12:
        return np.linalg.norm(a)
    u = c / nc
    beta = a @ u
    perp = np.linalg.norm(a - beta * u)
    return math.hypot(perp, max(0.0, beta - nc) + max(0.0, -beta))

def hard_feasible(p):
    # J x = b, G x <= h (finite), lb <= x <= ub
    fin = np.isfinite(p.h)
    res = linprog(np.zeros(7), A_ub=p.G[fin], b_ub=p.h[fin], A_eq=p.A, b_eq=p.b,
                  bounds=list(zip(p.lb, p.ub)), method="highs")
    return res.status == 0

seed, runs = int(sys.argv[1]), int(sys.argv[2])
robot = v7.Vishard7()
config = v7.Config().with_overrides(resolver={"kind": "qp"})
stats = collections.defaultdict(lambda: [0, 0.0, 0.0, 0, 0])  # count, max_lin, max_ang, n>5mm, feasible
worst = []
model = robot.model; data = model.createData(); fid = robot.frame_id
stream = candidates(seed, robot)
t0 = time.time()
for r in range(runs):
    sc, q0 = next(stream)
    res_ = v7.make_resolver(robot, config)
    q = q0.copy(); gain = config.simulation.pose_gain
    pin.framesForwardKinematics(model, data, q)
    p0 = data.oMf[fid].translation.copy(); r0 = data.oMf[fid].rotation.copy()
    res_.reset()
    for k in range(int(round(sc.duration / 0.001))):
        ref = sc.reference(k * 0.001, p0, r0)
        pin.framesForwardKinematics(model, data, q)
        pose = data.oMf[fid]
        tw = np.empty(6)
        tw[:3] = ref.linear + gain * (ref.position - pose.translation)
        tw[3:] = ref.angular + gain * pin.log3(ref.rotation @ pose.rotation.T)
        out = res_.step(q, tw)
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
        ach = J @ out.qdot
        p = res_.last_problem
        fin = np.isfinite(p.h)
        still = bool(np.all(p.h[fin] >= 0)) and bool(np.all(robot.q_min <= q)) and bool(np.all(q <= robot.q_max))
        ul, ua = seg_dist(ach[:3], tw[:3]), seg_dist(ach[3:], tw[3:])
        st = out.status.split(",")[0].split("(")[0].strip() + ("" if still else "*")
        s = stats[st]
        s[0] += 1; s[1] = max(s[1], ul); s[2] = max(s[2], ua)
        if ul > 5e-3 or ua > 0.02: s[3] += 1
        if st.startswith(("damped", "relaxed")) and k % 5 == 0:
            s[4] += hard_feasible(p)
        if still and ul > 0.1: worst.append((ul, ua, sc.name, k, out.status, tw.round(3).tolist(), ach.round(3).tolist()))
        q = q + 0.001 * out.qdot
print(f"{runs} runs {time.time()-t0:.0f}s")
for k, v in sorted(stats.items()):
    print(f"{k:30s} ticks {v[0]:7d} max_lin {v[1]:.4f} max_ang {v[2]:.4f} unfaithful {v[3]:6d} feasible(1/5) {v[4]}")
worst.sort(reverse=True)
for w in worst[:5]: print(w)
