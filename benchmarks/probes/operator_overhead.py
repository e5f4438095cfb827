"""The 3-D operator's overhead at equal QP work: one posture, the operator far (every tick
solved in the null space), step_into with and without obstacles per tick (the shoulder or the keypoints) and the compiled
features alone, per model (medians of 5 x 30,000 calls). python benchmarks/probes/operator_overhead.py"""
import numpy as np, time
import vishard7_qp as v7
from vishard7_qp import kernels as K
robot=v7.Vishard7()
q=robot.posture_from_handle((0.30,0.0),-np.pi/2); tw=np.array([0.02,0,0,0,0,0.1])
far=np.array([[0.9,0,0.8],[0.9,0,0.5],[0.9,0,0.23],[0.9,0.38,0.8],[0.9,0.38,0.5],[0.9,0.38,0.23]])
def tm(f,n=30000):
    for _ in range(2000): f()
    best=[]
    for rep in range(5):
        t=time.perf_counter_ns()
        for i in range(n): f()
        best.append((time.perf_counter_ns()-t)/n/1e3)
    return np.median(best)
qd=np.zeros(7)
out={}
for label,cfg,obs in (("planar",{},{"shoulder":(np.array([0.9,0.0]),np.zeros(2))}),("tracked 1",{"operator":{"model":"tracked"}},{"operator":(far[:3].copy(),np.zeros((3,3)))}),
                      ("tracked 2",{"operator":{"model":"tracked","arms":2}},{"operator":(far.copy(),np.zeros((6,3)))}),
                      ("estimated",{"operator":{"model":"estimated"}},{"shoulder":(np.array([0.9,0,0.8]),np.zeros(3))})):
    r=v7.make_resolver(robot,v7.Config.from_dict(cfg))
    r.step(q,tw,obs)
    fs=r._features
    a=tm(lambda: r.step_into(q,tw,qd,obs)); b=tm(lambda: r.step_into(q,tw,qd))
    c=tm(lambda: K.features(q, fs.kinds, fs.params, fs.offsets, fs.FE, fs.feat, fs.aux, fs.link4))
    print(f"{label:10s} step_into+obstacles {a:.2f} us, without obstacles {b:.2f} us, features alone {c:.2f} us, detail {r.step(q,tw,obs).detail}")
