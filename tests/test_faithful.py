"""The handle goes where the operator pushes it, and nowhere else: faithful relaxation,
exact when feasible, no seams, moving obstacles, never stuck, one resolver per thread.

The oracles here do not call the resolver's own maths: the handle's velocity is J q̇
from pinocchio, clearances come from coal, feasibility from an LP (SciPy's HiGHS).
"""

from __future__ import annotations

import math
import threading

import numpy as np
import pinocchio as pin
import pytest

import vishard7_qp as v7
from vishard7_qp import kernels as K
from vishard7_qp.vishard7.clearance import CoalClearance

SAFETY = v7.Config().damper.safety
QP = v7.Config().with_overrides(resolver={"kind": "qp"})
#: Largest uncommanded handle speed allowed [m/s], [rad/s] (the issue's bounds).
LIN_TOL, ANG_TOL = 5e-3, 0.02


def handle_twist(robot: v7.Robot, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
    """J q̇ of the handle from pinocchio (base-aligned)."""
    data = robot.model.createData()
    jac = pin.computeFrameJacobian(robot.model, data, q, robot.frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    return jac @ qdot


def off_segment(achieved: np.ndarray, commanded: np.ndarray) -> float:
    """Distance of ``achieved`` from the segment [0, commanded]: the motion that was not
    asked for (sideways, against, or beyond the command)."""
    norm = float(np.linalg.norm(commanded))
    if norm < 1e-12:
        return float(np.linalg.norm(achieved))
    u = commanded / norm
    along = float(achieved @ u)
    perp = float(np.linalg.norm(achieved - along * u))
    return math.hypot(perp, max(0.0, along - norm) + max(0.0, -along))


def uncommanded(robot, q, qdot, twist) -> tuple[float, float]:
    got = handle_twist(robot, q, qdot)
    return off_segment(got[:3], twist[:3]), off_segment(got[3:], twist[3:])


def test_off_segment_oracle():
    c = np.array([1.0, 0.0, 0.0])
    assert off_segment(0.5 * c, c) == 0.0
    assert off_segment(np.array([0.5, 0.3, 0.0]), c) == pytest.approx(0.3)
    assert off_segment(-0.2 * c, c) == pytest.approx(0.2)
    assert off_segment(1.5 * c, c) == pytest.approx(0.5)


def random_ticks(robot, seed: int, draws: int, half_width: float):
    """(q, twist) of ``draws`` random draws that VISHARD7 can reach: the handle in
    x ∈ [0.05, 0.45] m, |y| ≤ ``half_width``, any heading, q6 ∈ [0.12, 3.0] rad; twists
    up to 1.5 m/s (0.3 m/s vertically) and 3 rad/s per axis."""
    rng = np.random.default_rng(seed)
    for _ in range(draws):
        p = rng.uniform((0.05, -half_width), (0.45, half_width))
        try:
            q = robot.posture_from_handle(tuple(p), rng.uniform(-math.pi, math.pi), q6=rng.uniform(0.12, 3.0))
        except v7.InputError:
            continue
        yield q, np.concatenate((rng.uniform(-1.5, 1.5, 3) * [1, 1, 0.2], rng.uniform(-3.0, 3.0, 3)))


# --- faithful relaxation -----------------------------------------------------------

def test_near_pure_rotation_at_the_wrist_margin_does_not_slide_the_handle(robot):
    """q6 held at its 0.1 rad wrist margin, q7 at its -3.1 limit, an almost pure
    rotation commanded: the handle rotates (less) and does not translate."""
    resolver = v7.make_resolver(robot, QP)
    q = robot.posture_from_handle((0.35, 0.05), -0.6, q6=0.1005, q7=-3.099)
    twist = np.array([0.0, 0.0, 0.0, 0.0, 0.68, -2.0])
    worst_lin = worst_ang = 0.0
    inexact = 0
    for _ in range(400):
        out = resolver.step(q, twist)
        lin, ang = uncommanded(robot, q, out.qdot, twist)
        if out.standstill_allowed:
            worst_lin, worst_ang = max(worst_lin, lin), max(worst_ang, ang)
        inexact += out.task_residual > 1e-6
        q = q + 0.001 * out.qdot
    assert inexact > 50  # the task had to give way on many ticks
    assert worst_lin <= LIN_TOL and worst_ang <= ANG_TOL, (worst_lin, worst_ang)


@pytest.mark.parametrize("solver", ["nullspace", "proxsuite", "daqp"])
def test_relaxed_ticks_scale_the_command_on_random_states(robot, solver):
    """Random postures near the column and the arm, random twists up to 1 m/s and
    2 rad/s: wherever standing still is allowed, the handle's linear and angular
    velocity each lie on the segment from 0 to the commanded one — with the default
    structural solve and with general backends, whose failed hard solves and damped
    ticks go to the same scaled task (a slack on the whole twist moved ProxSuite's
    handle up to 0.75 m/s sideways)."""
    rng = np.random.default_rng(5)
    resolver = v7.make_resolver(robot, QP.with_overrides(resolver={"solver": solver}))
    scaled = 0
    for _ in range(400):
        heading = rng.uniform(-math.pi, math.pi)
        p = rng.uniform((0.05, -0.35), (0.45, 0.35))
        try:
            q = robot.posture_from_handle(tuple(p), heading, q6=rng.uniform(0.12, 3.0), q7=rng.uniform(-3.0, 3.0))
        except v7.InputError:
            continue
        twist = np.concatenate((rng.uniform(-1.0, 1.0, 3) * [1, 1, 0.2], rng.uniform(-2.0, 2.0, 3)))
        resolver.reset()
        out = resolver.step(q, twist)
        if not out.standstill_allowed or out.fallback:
            continue
        lin, ang = uncommanded(robot, q, out.qdot, twist)
        assert lin <= 1e-6 and ang <= 1e-6, (out.detail, lin, ang)
        if out.relaxed or out.damped:
            scaled += 1
            s_v, s_w = out.task_scale
            assert 0.0 <= s_v <= 1.0 and 0.0 <= s_w <= 1.0
            got = handle_twist(robot, q, out.qdot)
            np.testing.assert_allclose(got, np.concatenate((s_v * twist[:3], s_w * twist[3:])), atol=1e-6)
    assert scaled > 20


def test_inexact_ticks_have_an_infeasible_hard_problem(robot):
    """A relaxed tick's hard problem (its own rows and bounds, ``last_problem``) is
    infeasible by an LP; so is a damped one unless the numerics forbid the exact task
    (``qp.exact_when_feasible`` false)."""
    from scipy.optimize import linprog

    resolver = v7.make_resolver(robot, QP)
    checked = 0
    for q, twist in random_ticks(robot, 8, 300, 0.3):
        resolver.reset()
        out = resolver.step(q, twist)
        if out.task_residual <= 1e-6:
            continue
        prob = resolver.last_problem
        fin = np.isfinite(prob.h)
        lp = linprog(np.zeros(7), A_ub=prob.G[fin], b_ub=prob.h[fin], A_eq=prob.A, b_eq=prob.b,
                     bounds=list(zip(prob.lb, prob.ub)), method="highs")
        assert lp.status == 2, (out.detail, lp.message)  # 2: infeasible
        checked += 1
    assert checked > 20


# --- no seams ----------------------------------------------------------------------

def test_arm_capsule_ends_are_continuously_differentiable():
    for start in (0.2, 0.05):
        for r in np.linspace(0.0, 0.6, 601):
            a, da, b, db = K.arm_ends(r, start, 0.48)
            assert a <= min(start, r) + 1e-15 and b <= min(0.48, r) + 1e-15 and a <= b
            eps = 1e-7
            a2, _, b2, _ = K.arm_ends(r + eps, start, 0.48)
            assert (a2 - a) / eps == pytest.approx(da, abs=1e-5)
            assert (b2 - b) / eps == pytest.approx(db, abs=1e-5)
        # the derivative has no jump where r crosses the start
        _, below, _, _ = K.arm_ends(start - 1e-9, start, 0.48)
        _, above, _, _ = K.arm_ends(start + 1e-9, start, 0.48)
        assert abs(below - above) < 1e-6


def _rows_at(robot, resolver, q, shoulder):
    resolver.reset()
    resolver.step(q, np.zeros(6), obstacles={"shoulder": (shoulder, (0.0, 0.0))})
    return resolver.last_problem


def test_damper_rows_continuous_where_the_hand_crosses_arm_start(robot):
    """Moving the shoulder through r = arm_start (0.20 m) changes the rows by O(step)."""
    resolver = v7.make_resolver(robot, QP)
    q = robot.posture_from_handle((0.30, 0.0), -1.2)
    hand = robot.closed_form_handle_position(q)[:2]
    e = np.array((1.0, 0.25)) / np.hypot(1.0, 0.25)
    worst = 0.0
    previous = None
    for r in np.linspace(0.17, 0.23, 121):  # steps of 0.5 mm
        prob = _rows_at(robot, resolver, q, tuple(hand + r * e))
        human = [i for i, n in enumerate(prob.names) if n.startswith("damper:human")]
        rows = np.column_stack((prob.G[human], prob.h[human]))
        rows = np.where(np.isfinite(rows), rows, 0.0)
        if previous is not None:
            worst = max(worst, float(np.abs(rows - previous).max()))
        previous = rows
    assert worst < 0.02, worst  # a seam jumped by 0.12-0.17


def test_per_tick_bound_holds_while_the_hand_crosses_arm_start(robot):
    """The handle moves away from a shoulder 0.15 m away, through r = 0.20 m: q̇ changes
    by at most qp.max_qdot_change per tick and the bound is never dropped."""
    resolver = v7.make_resolver(robot, QP)
    q = robot.posture_from_handle((0.30, 0.0), -1.9)
    hand = robot.closed_form_handle_position(q)[:2]
    shoulder = (float(hand[0]) + 0.15, float(hand[1]) + 0.02)
    twist = np.array([-0.1, 0.02, 0.0, 0.0, 0.0, 0.4])
    last = None
    crossed = False
    for _ in range(1000):
        out = resolver.step(q, twist, obstacles={"shoulder": (shoulder, (0.0, 0.0))})
        assert "smoothness" not in out.detail
        if last is not None:
            assert np.abs(out.qdot - last).max() <= v7.Config().qp.max_qdot_change + 1e-9
        last = out.qdot.copy()
        q = q + 0.001 * out.qdot
        r = float(np.hypot(*(robot.closed_form_handle_position(q)[:2] - shoulder)))
        crossed |= r > 0.2
    assert crossed


# --- moving obstacles ----------------------------------------------------------------

def test_obstacles_are_checked_and_kept_per_resolver(robot):
    a, b = v7.make_resolver(robot, QP), v7.make_resolver(robot, QP)
    q = robot.posture_from_handle((0.30, 0.0), -math.pi / 2)
    assert a.obstacle_names == ("shoulder",)
    with pytest.raises(v7.InputError, match="unknown obstacle"):
        a.step(q, np.zeros(6), obstacles={"elbow": ((0.6, 0.0), (0.0, 0.0))})
    with pytest.raises(v7.InputError, match="velocity"):
        a.step(q, np.zeros(6), obstacles={"shoulder": ((0.6, 0.0), (math.nan, 0.0))})
    with pytest.raises(v7.InputError, match="position"):
        a.step(q, np.zeros(6), obstacles={"shoulder": ((0.6, 0.0, 0.0, 1.0), (0.0, 0.0))})
    with pytest.raises(v7.InputError, match="position"):
        a.step(q, np.zeros(6), obstacles={"shoulder": (0.6, 0.0)})
    near = a.step(q, np.zeros(6), obstacles={"shoulder": ((0.52, 0.20, 1.0), (0.0, 0.0, 0.0))})
    again = a.step(q, np.zeros(6))  # kept until another call gives another
    other = b.step(q, np.zeros(6))
    assert near.distances[1] < other.distances[1] - 0.05
    assert again.distances == near.distances
    assert robot.geometry.shoulder == (0.70, 0.00)
    np.testing.assert_allclose(a.obstacles["shoulder"][0], (0.52, 0.20, 1.0))
    # a refused q or twist: the obstacle state given with it is kept all the same
    bad = ((np.full(7, math.nan), np.zeros(6)), (q, np.zeros(5)), (q.tolist()[:6], np.zeros(6)))
    for i, (bad_q, bad_twist) in enumerate(bad):
        shoulder = (0.55 + 0.01 * i, 0.1, 1.0)
        with pytest.raises(v7.InputError):
            a.step(bad_q, bad_twist, obstacles={"shoulder": (shoulder, (0.0, 0.1, 0.0))})
        np.testing.assert_allclose(a.obstacles["shoulder"][0], shoulder)
        np.testing.assert_allclose(a.obstacles["shoulder"][1], (0.0, 0.1, 0.0))


def test_obstacle_velocity_enters_the_damper(robot):
    """The shoulder moving towards the capsule's witness lowers the damper's bound by
    nᵀ dX/dP_op v: compared with a finite difference of coal's distance."""
    resolver = v7.make_resolver(robot, QP)
    coal = CoalClearance(robot)
    q = robot.posture_from_handle((0.30, 0.0), -1.0)
    shoulder, v = np.array((0.66, 0.12)), np.array((-1.0, 1.25))
    still = _rows_at(robot, resolver, q, tuple(shoulder))
    resolver.reset()
    resolver.step(q, np.zeros(6), obstacles={"shoulder": (tuple(shoulder), tuple(v))})
    moving = resolver.last_problem
    rows = [i for i, n in enumerate(still.names) if n.startswith("damper:human") and np.isfinite(still.h[i])]
    closest = rows[int(np.argmin([still.h[i] for i in rows]))]
    eps = 1e-6
    rate = (coal.distances(q, shoulder + eps * v)[1] - coal.distances(q, shoulder - eps * v)[1]) / (2 * eps)
    assert moving.h[closest] - still.h[closest] == pytest.approx(rate, abs=1e-4)
    assert abs(rate) > 0.01


def test_shoulder_stepping_towards_the_device_keeps_the_clearance(robot):
    """The operator steps 10 cm towards link 4 at 0.3 m/s while yawing the handle: coal's
    clearance stays at d_s - 1 mm or more."""
    resolver = v7.make_resolver(robot, QP)
    coal = CoalClearance(robot)
    q = robot.posture_from_handle((0.30, 0.0), -math.pi / 2)
    start, step = np.array((0.70, 0.0)), np.array((-0.08, 0.06))
    speed, duration = 0.3, 0.1 / 0.3
    worst = math.inf
    for k in range(2500):
        t = k * 0.001
        f = min(t / duration, 1.0)
        shoulder = start + f * step
        velocity = (step / 0.1) * speed if t < duration else np.zeros(2)
        twist = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -0.7 if t < 2.0 else 0.0])
        out = resolver.step(q, twist, obstacles={"shoulder": (tuple(shoulder), tuple(velocity))})
        assert not out.fallback
        q = q + 0.001 * out.qdot
        worst = min(worst, coal.distances(q, tuple(shoulder))[1])
    assert worst >= SAFETY - 1e-3, worst


def _clearance_rate(coal, q, qdot, shoulder, velocity, eps=1e-6) -> float:
    """d/dt of coal's forearm clearance when the device moves at ``qdot`` and the shoulder
    at ``velocity`` [m/s] (a central difference)."""
    ahead = coal.distances(q + eps * qdot, tuple(shoulder + eps * velocity))[1]
    behind = coal.distances(q - eps * qdot, tuple(shoulder - eps * velocity))[1]
    return (ahead - behind) / (2 * eps)


def test_arm_approaching_faster_than_the_command_separates_does_not_shrink_the_clearance(robot):
    """Random states with the forearm inside d_s (35-50 mm by coal), the shoulder coming at
    link 4 at 0.3 m/s along coal's gradient, random handle commands (some out of reach of
    the hard problem): wherever the LP finds a q̇ within the speed limits that meets every
    clearance row, coal's clearance does not shrink under the resolver's q̇ and the arm's
    motion together. The same ticks solved blind to the arm's velocity shrink it on some
    states, so a level that ignores an obstacle's velocity fails here."""
    from scipy.optimize import linprog

    coal = CoalClearance(robot)
    rng = np.random.default_rng(5)
    samples = blind_shrinks = relaxed = 0
    while samples < 40:
        try:
            q = robot.posture_from_handle((rng.uniform(0.18, 0.45), rng.uniform(-0.22, 0.22)),
                                          rng.uniform(-math.pi, math.pi))
        except v7.InputError:
            continue
        shoulder = np.array((rng.uniform(0.5, 0.75), rng.uniform(-0.3, 0.3)))
        machine, human = coal.distances(q, tuple(shoulder))
        if not (0.035 <= human <= SAFETY and machine > SAFETY + 0.005):
            continue
        grad = np.array([(coal.distances(q, tuple(shoulder + 1e-6 * e))[1]
                          - coal.distances(q, tuple(shoulder - 1e-6 * e))[1]) / 2e-6 for e in np.eye(2)])
        if np.linalg.norm(grad) < 0.3:  # the arm's motion barely moves the clearance
            continue
        velocity = -0.3 * grad / np.linalg.norm(grad)
        linear = rng.normal(size=2)
        linear *= rng.uniform(0.05, 0.3) / np.linalg.norm(linear)
        twist = np.array([linear[0], linear[1], 0.0, 0.0, 0.0, rng.choice([0.0, rng.uniform(-1.0, 1.0)])])
        samples += 1
        resolver = v7.make_resolver(robot, QP)
        out = resolver.step(q, twist, obstacles={"shoulder": (tuple(shoulder), tuple(velocity))})
        assert not out.fallback and np.all(np.isfinite(out.qdot))
        relaxed += not out.detail.startswith("solved")
        rows = sum(p.witness_count for p in resolver.pairs)
        G, h = resolver.last_problem.G[:rows], resolver.last_problem.h[:rows]
        lp = linprog(np.zeros(7), A_ub=G[np.isfinite(h)], b_ub=h[np.isfinite(h)] + 1e-9,
                     bounds=list(zip(*resolver.limits.bounds(q))), method="highs")
        if lp.status == 0:  # a safe q̇ exists: the clearance must not shrink
            assert _clearance_rate(coal, q, out.qdot, shoulder, velocity) >= -1e-6, out.detail
        blind = v7.make_resolver(robot, QP).step(q, twist, obstacles={"shoulder": (tuple(shoulder), (0.0, 0.0))})
        blind_shrinks += _clearance_rate(coal, q, blind.qdot, shoulder, velocity) < -1e-3
    assert relaxed >= 5  # the relaxation's levels are reached, not only the hard problem
    assert blind_shrinks >= 5  # the states do tell a resolver blind to the arm's motion


def _panda_coal_min(robot, q, sphere_at) -> float:
    model, gm = robot.model, robot.geometry_model
    data, gd = model.createData(), gm.createData()
    pin.updateGeometryPlacements(model, data, gm, gd, q)
    gid = gm.getGeometryId("sphere")
    gd.oMg[gid].translation = np.asarray(sphere_at, dtype=float)
    pin.computeDistances(gm, gd)
    return min(r.min_distance for r in gd.distanceResults)


def test_panda_sphere_moving_towards_the_forearm(robot):
    """A 5 cm sphere moving at 0.2 m/s towards the Panda's forearm (its velocity given
    through ``obstacles``), the hand held still: coal's clearance ≥ d_s − 1 mm."""
    from vishard7_qp.arms.panda import panda_obstacle_demo

    panda, pairs, q0, _ = panda_obstacle_demo(capsules=True)
    resolver = v7.make_resolver(panda, QP, pairs=pairs)
    assert "sphere" in resolver.obstacle_names
    pin.framesForwardKinematics(panda.model, panda.data, q0)
    elbow = panda.data.oMi[panda.model.getJointId("panda_joint4")].translation.copy()
    direction = np.array((0.0, -1.0, 0.0))
    start = elbow - 0.30 * direction  # 30 cm from the elbow, coming at it
    q = q0.copy()
    worst = math.inf
    for k in range(1500):
        centre = start + 0.2 * k * 0.001 * direction
        out = resolver.step(q, np.zeros(6), obstacles={"sphere": (centre, 0.2 * direction)})
        assert not out.fallback
        q = q + 0.001 * out.qdot
        worst = min(worst, _panda_coal_min(panda, q, centre))
    assert worst >= SAFETY - 1e-3, worst


# --- never stuck ---------------------------------------------------------------------

@pytest.mark.parametrize("gap", [0.0, 0.001, 0.010])
def test_handle_at_the_shoulder_follows_a_pull_away(robot, gap):
    """The shoulder at (or 1 mm, 10 mm from) the handle, the operator pulls the handle
    away at 0.1 m/s: it moves away at half that speed or more within 0.2 s, and never
    faster than commanded except where the violated clearance rows (safety, above the
    hand) ask for more separation than the command gives: then the status says the hand
    gave way and every clearance row as built holds (the deviation is what they demand),
    or the LP finds no q̇ within the speed limits that meets them all (the safety level
    gave way too: the overlapping start, shoulder at the handle) within the device's reach
    in one tick about the last q̇ (qp.max_qdot_jump: no tick jumps by more)."""
    resolver = v7.make_resolver(robot, QP)
    reach = resolver.config.qp.max_qdot_jump
    last = None
    q = robot.posture_from_handle((0.30, 0.0), -math.pi / 2)
    hand = robot.closed_form_handle_position(q)[:2]
    away = np.array((-1.0, 0.0))
    shoulder = tuple(hand - gap * away)
    twist = np.array([0.1 * away[0], 0.1 * away[1], 0.0, 0.0, 0.0, 0.0])
    speeds = []
    for _ in range(400):
        out = resolver.step(q, twist, obstacles={"shoulder": (shoulder, (0.0, 0.0))})
        assert not out.fallback, out.detail
        v = handle_twist(robot, q, out.qdot)[:2]
        if "hand" not in out.detail:
            assert float(np.linalg.norm(v)) <= 0.1 + 1e-6
        else:  # pushed aside by the safety level: every clearance row holds, or none can
            problem = resolver.last_problem
            rows = sum(p.witness_count for p in resolver.pairs)
            if "safety" in out.detail:
                from scipy.optimize import linprog

                G, h = problem.G[:rows], problem.h[:rows]
                lb, ub = resolver.limits.bounds(q)
                if last is not None:  # (within one motion: the reach where it overlaps the limits)
                    lo, hi = np.maximum(lb, last - reach), np.minimum(ub, last + reach)
                    lb, ub = np.where(lo <= hi, lo, lb), np.where(lo <= hi, hi, ub)
                lp = linprog(np.zeros(7), A_ub=G[np.isfinite(h)], b_ub=h[np.isfinite(h)],
                             bounds=list(zip(lb, ub)), method="highs")
                assert lp.status == 2, lp.status
            else:
                assert (problem.G[:rows] @ out.qdot - problem.h[:rows]).max() <= 1e-6
        if last is not None:
            assert np.abs(out.qdot - last).max() <= reach * (1.0 + 1e-9)
        speeds.append(float(v @ away))
        last = out.qdot.copy()
        q = q + 0.001 * out.qdot
    assert max(speeds[:200]) >= 0.05
    assert np.mean(speeds[200:]) >= 0.05


# --- one resolver, one thread ------------------------------------------------------------

def test_a_resolver_refuses_a_second_thread(robot):
    resolver = v7.make_resolver(robot, QP)
    q = robot.posture_from_handle((0.30, 0.0), -math.pi / 2)
    inside, release = threading.Event(), threading.Event()
    original = resolver._resolve

    def slow(*args):
        inside.set()
        assert release.wait(10.0)
        return original(*args)

    resolver._resolve = slow  # type: ignore[method-assign]
    errors = []
    worker = threading.Thread(target=lambda: errors.append(resolver.step(q, np.zeros(6))))
    worker.start()
    assert inside.wait(10.0)
    with pytest.raises(v7.ConcurrentUseError):
        resolver.step(q, np.zeros(6))
    release.set()
    worker.join(10.0)
    assert not worker.is_alive() and len(errors) == 1
    resolver._resolve = original  # type: ignore[method-assign]
    assert np.all(np.isfinite(resolver.step(q, np.zeros(6)).qdot))  # usable again


def test_scaled_task_equals_daqp_on_the_whole_problem(robot):
    """The compiled tick's scaled solve (three variables on the task's line) against
    DAQP on the scaled task posed whole in (q̇, s_v, s_w) (``scale_task``). (quadprog
    loses up to 0.05 rad/s on it at ρ = 1e6 (the shortfall weight before 1e4), with a worse
    objective than the compiled solve's; DAQP, Clarabel, PIQP and ProxSuite agree with
    it to 2e-6 or better.)"""
    from vishard7_qp.qp.backends import make_backend
    from vishard7_qp.qp.problem import scale_task

    quadprog = make_backend("daqp", v7.Config().qp)
    resolver = v7.make_resolver(robot, QP)
    compared = worst = 0.0
    for q, twist in random_ticks(robot, 12, 400, 0.35):
        resolver.reset()
        out = resolver.step(q, twist)
        if not (out.relaxed or out.damped) or not out.detail.endswith("(scaled task)") or not out.standstill_allowed:
            continue  # (where standing still breaks a row, safety's handle box joins the rows: level by level below)
        rho = out.task_weight
        ref = quadprog.solve(scale_task(resolver.last_problem, rho))
        assert ref.found, ref.status
        worst = max(worst, float(np.abs(ref.x[:7] - out.qdot).max()))
        np.testing.assert_allclose(ref.x[7:], out.task_scale, atol=1e-8)
        compared += 1
    assert compared > 20
    assert worst <= 1e-8, worst  # the other backends' agreement bound (test_qp.AGREE)


@pytest.mark.parametrize("task", ["pose", "position"])
def test_least_change_scaled_tick_equals_daqp_with_the_term(robot, task):
    """A scaled tick within a motion (the per-tick bound applied) adds ½μ|q̇ − q̇_last|²_W
    (μ = qp.change_weight): the compiled solve against DAQP on the scaled task posed
    whole with that term (``scale_task(..., change_weight, last)``), on random second
    ticks; and the term changes the answer (the same problem without it is farther).
    The pose task's null space has one dimension (the structural tick), the position
    task's four (the reduced tick)."""
    from vishard7_qp.qp.backends import make_backend
    from vishard7_qp.qp.problem import scale_task

    mu = v7.Config().qp.change_weight
    assert mu > 0.0
    daqp = make_backend("daqp", v7.Config().qp)
    resolver = v7.make_resolver(robot, QP.with_overrides(resolver={"task": task}))
    compared, worst, moved = 0, 0.0, 0.0
    for q, twist in random_ticks(robot, 14, 600, 0.35):
        twist = twist if task == "pose" else twist[:3]
        resolver.reset()
        first = resolver.step(q, twist)
        out = resolver.step(q + 0.001 * first.qdot, twist)
        if not out.detail.endswith("(scaled task)") or resolver._info[K.I_RATEBOX] != 1.0:
            continue
        ref = daqp.solve(scale_task(resolver.last_problem, out.task_weight, mu, first.qdot))
        assert ref.found, ref.status
        worst = max(worst, float(np.abs(ref.x[:7] - out.qdot).max()))
        plain = daqp.solve(scale_task(resolver.last_problem, out.task_weight))
        if plain.found:
            moved = max(moved, float(np.abs(plain.x[:7] - out.qdot).max()))
        compared += 1
    assert compared > 20, compared
    assert worst <= 1e-7, worst
    assert moved > 1e-3, moved


def _gave_way(status):
    """The bits of the priority levels a status names (kernels.PRIORITY_ORDER)."""
    named = status.split("gave way: ")[1].rstrip(")").split(", ") if "gave way: " in status else []
    return sum(1 << i for i, (level, _k, _g) in enumerate(K.PRIORITY_ORDER) if level in named)


def test_safety_margin_keeps_a_wide_least_shortfall_from_jumping():
    """Level 1 on a row no q̇ within the bounds meets, whose least shortfall is reached
    (to 1e-3 m/s) on a wide set: the exact witness sits at its far end, 1 rad/s from the
    last q̇ (a jump), but the row is kept within its margin (1 % + 0.1 mm/s), so the
    smoothness level keeps q̇ at the last one without giving way. The margin is not a
    licence to approach: every row the witness meets is kept at its h exactly."""
    from vishard7_qp.kernels import relaxation as R

    nv = 2
    GH = np.array([[1.0, 0.001, -1.0],   # q1 + 0.001 q2 ≤ −1: broken by every q̇ in the box
                   [0.0, 1.0, 0.8]])     # met at q̇ = 0: kept at h
    lb, ub, W = np.full(nv, -0.5), np.full(nv, 0.5), np.ones(nv)
    last = np.array((-0.5, 0.5))
    GK = GH.copy()
    GK[:, nv] = np.inf
    w = np.empty(nv)
    assert R._safety(GH, 2, GK, lb, ub, W, last, w)  # safety gave way
    assert w[1] < -0.49  # the exact least shortfall's witness: the far end of the set
    short = GH[0, :nv] @ w - GH[0, nv]
    assert GK[0, nv] == pytest.approx(GH[0, nv] + short + K.SHORTFALL_REL * short + K.SHORTFALL_ABS, abs=1e-8)
    assert GK[1, nv] == GH[1, nv]
    assert not R._smoothness(GK, lb, ub, last, 0.05, W, w)  # within the margin: no jump
    np.testing.assert_allclose(w, last, atol=1e-9)


def test_safety_stays_within_the_devices_reach_in_one_tick():
    """Level 1 within one motion: the bounds narrowed to |q̇ − last| ≤ qp.max_qdot_jump
    (kernels.relaxation._reach), and the rows then judged at the bounds' point nearest
    q̇ = 0, not at q̇ = 0 (which the reach may exclude). A row no q̇ meets wants q1 at the
    lower speed limit, 3 rad/s from the last q̇ (a jump no drive makes): within the reach
    the witness stops at its edge; a row met at q̇ = 0 but not at that edge gets its least
    shortfall (not a hard row that no q̇ in the reach meets); a row met there stays at its h.
    Where a joint's limit bounds lie wholly outside the reach, they win."""
    from vishard7_qp.kernels import relaxation as R

    nv, reach = 2, 0.5
    GH = np.array([[1.0, 0.0, -3.0],   # q1 ≤ −3: no q̇ within the speed limits meets it
                   [0.0, 1.0, 0.2],    # q2 ≤ 0.2: met at the reach's point nearest 0
                   [1.0, 0.0, 0.2]])   # q1 ≤ 0.2: met at q̇ = 0, not within the reach
    W, last = np.ones(nv), np.array((1.0, 0.4))
    for bounded in (False, True):
        lb, ub = np.full(nv, -2.0), np.full(nv, 2.0)
        if bounded:
            assert R._reach(last, reach, lb, ub, np.zeros(nv))  # q̇ = 0 is beyond the reach
            np.testing.assert_array_equal(lb, last - reach)
            np.testing.assert_array_equal(ub, last + reach)
        GK = GH.copy()
        GK[:, nv] = np.inf
        w = np.empty(nv)
        assert R._safety(GH, 3, GK, lb, ub, W, last, w)  # safety gave way
        assert (lb - 1e-12 <= w).all() and (w <= ub + 1e-12).all()
        if not bounded:  # the speed limits alone: the least shortfall 3 rad/s away
            assert w[0] == pytest.approx(-2.0, abs=1e-6)
            continue
        assert w[0] == pytest.approx(0.5, abs=1e-6)  # the reach's edge
        assert GK[1, nv] == GH[1, nv]
        short = w[0] - 0.2
        assert GK[2, nv] == pytest.approx(0.2 + short + K.SHORTFALL_REL * short + K.SHORTFALL_ABS, abs=1e-8)
        assert w[1] <= GK[1, nv] and w[0] <= GK[2, nv]
    lb, ub = np.array((1.6, -2.0)), np.array((2.0, 2.0))  # joint 1 must speed up beyond the reach
    assert not R._reach(last, reach, lb, ub, np.array((1.8, 0.0)))
    np.testing.assert_array_equal(lb, (1.6, last[1] - reach))
    np.testing.assert_array_equal(ub, (2.0, last[1] + reach))


def test_smoothness_slack_qp_with_one_slack_per_joint_finds_the_two_sided_optimum():
    """Level 2 where the per-tick box cannot meet what level 1 keeps: its slack QP takes one
    slack per joint, |q̇_k − last_k| ≤ c + y_k (at most one side of a joint's box is
    broken, and min y_k² gives y_k = max(0, |q̇_k − last_k| − c)), where it took one per side.
    On random kept sets that push q̇ out of the box, both give the same q̇ and the same
    least excess, and the level widens the box to that q̇ and says it gave way."""
    from vishard7_qp.kernels import relaxation as R

    rng = np.random.default_rng(5)
    nv, c, reached = 7, 0.05, 0
    for trial in range(200):
        lb, ub = -rng.uniform(1.0, 3.0, nv), rng.uniform(1.0, 3.0, nv)
        last = rng.uniform(-0.5, 0.5, nv)
        G = rng.normal(size=(3, nv))
        h = G @ last - rng.uniform(0.2, 1.0, 3)  # broken at last, by more than the box can mend
        GK = np.column_stack((G, h))
        W = rng.uniform(0.5, 2.0, nv)
        SG, sh = np.zeros((2 * nv, nv)), np.empty(2 * nv)
        for k in range(nv):
            SG[2 * k, k], sh[2 * k] = 1.0, last[k] + c
            SG[2 * k + 1, k], sh[2 * k + 1] = -1.0, c - last[k]
        two, one = np.empty(3 * nv), np.empty(2 * nv)
        if not R._level_qp(GK, lb, ub, SG, sh, W, last, R.EPS, K.ACCEPT_TOL, two):
            continue  # (level 1 itself unmet: not this level's case)
        assert R._level_qp(GK, lb, ub, SG, sh, W, last, R.EPS, K.ACCEPT_TOL, one, 2), trial
        np.testing.assert_allclose(one[:nv], two[:nv], atol=1e-7)
        excess = np.maximum(0.0, np.abs(one[:nv] - last) - c)
        np.testing.assert_allclose(one[nv:], excess, atol=1e-7)
        assert np.sum(excess ** 2) == pytest.approx(np.sum(two[nv:] ** 2), rel=1e-6, abs=1e-12)
        blo, bhi, w = lb.copy(), ub.copy(), np.zeros(nv)  # the level itself, from a witness off the box
        assert R._smoothness(GK, blo, bhi, last, c, W, w), trial
        np.testing.assert_allclose(w, one[:nv], atol=1e-12)
        assert np.all(blo <= w) and np.all(w <= bhi)
        reached += 1
    assert reached > 100, reached


def test_smoothness_box_in_closed_form_finds_the_box_qps_optimum():
    """Level 2 where the box's point nearest the last q̇ breaks one kept row: the closed
    form (kernels.relaxation._box_one_row: the W-projection clamp(last − λW⁻¹gᵀ, lo, hi)
    with λ the root of a piecewise-linear function) against the QP it stands before, on
    random boxes and rows: the same q̇ where it is accepted (the row then met, to
    rounding, with λ ≥ 0 and the box kept), and declined where two rows are broken, the
    row cannot be met within the box, or the root breaks another row."""
    from vishard7_qp.kernels import relaxation as R

    rng = np.random.default_rng(23)
    nv = 7
    seen = {"accepted": 0, "two broken": 0, "out of reach": 0, "another broken": 0}
    for trial in range(600):
        last = rng.uniform(-1.0, 1.0, nv)
        c = rng.uniform(0.02, 0.3)
        lo, hi = last - c, last + c
        lo[rng.random(nv) < 0.2] += rng.uniform(0.0, c)  # a limit bound cuts some boxes
        W = rng.uniform(0.5, 2.0, nv)
        nrows = rng.integers(1, 5)
        G = rng.normal(size=(nrows, nv)) * (rng.random((nrows, nv)) < 0.6)  # sparse, as the dampers are
        G[:, 0] += 0.1  # (no empty row)
        p = np.clip(last, lo, hi)
        h = G @ p + rng.uniform(0.01, 0.5, nrows)  # met at the box's point nearest last ...
        h[0] = G[0] @ p - rng.uniform(1e-4, 2.0) * np.abs(G[0]).sum() * c  # ... but the first
        if rng.random() < 0.15:
            h[1 % nrows] = G[1 % nrows] @ p - 0.01  # sometimes a second broken row
        GK = np.column_stack((G, h))
        x, y = np.empty(nv), np.empty(nv)
        closed = R._box_one_row(GK, lo, hi, W, last, x)
        qp = R._level_qp(GK, lo, hi, np.empty((0, nv)), np.empty(0), W, last, 1.0, R.FIX_TOL, y)
        broken = int(np.sum(G @ p - h > 0.0))
        if closed:
            assert broken == 1 and qp, trial  # the QP finds the same point feasible
            np.testing.assert_allclose(x, y, atol=1e-7)
            assert np.all(lo <= x) and np.all(x <= hi)
            assert G[0] @ x - h[0] == pytest.approx(0.0, abs=1e-12)  # the row met, not more
            free = (x > lo + 1e-12) & (x < hi - 1e-12) & (np.abs(G[0]) > 1e-9)
            lam = (last - x)[free] * W[free] / G[0][free]  # one λ ≥ 0 for every joint off its bounds
            assert np.all(lam > 0.0) and (lam.size == 0 or np.ptp(lam) < 1e-9), trial
            seen["accepted"] += 1
        elif broken > 1:
            seen["two broken"] += 1
        elif not qp and np.sum(np.where(G[0] > 0, G[0] * lo, G[0] * hi)) > h[0]:
            seen["out of reach"] += 1  # the row's least value in the box is above h
        else:
            assert np.any(G[1:] @ y - h[1:] > -1e-9) or not qp, trial  # another row binds at the optimum
            seen["another broken"] += 1
    assert min(seen.values()) > 10, seen


def test_wrist_level_in_closed_form_keeps_what_its_slack_qp_keeps():
    """Level 3 where it separates (no kept row involves the wrist's joint): the closed
    form (kernels.relaxation._one_joint) against the slack QP it replaces, on random
    kept sets with the row met, broken a little, or out of reach of the bounds: the same
    kept h for the row (what every level below sees) and a witness whose joint j lies in
    the kept bounds; where a kept row does involve joint j, the slack QP is still used."""
    from vishard7_qp.kernels import relaxation as R

    rng = np.random.default_rng(11)
    nv, j, nrows = 7, 5, 6
    tried = {"met": 0, "broken": 0}
    for trial in range(400):
        G = rng.normal(size=(nrows, nv))
        G[:, j] = 0.0  # the link-4 rows: the wrist comes after link 4
        lb, ub = -rng.uniform(0.1, 3.0, nv), rng.uniform(0.1, 3.0, nv)
        w = rng.uniform(0.5, 1.0) * rng.uniform(lb, ub)  # a witness of the levels above
        h = G @ w + rng.uniform(0.0, 0.2, nrows)  # rows the witness meets
        GH = np.zeros((nrows + 1, nv + 1))
        GH[:nrows, :nv], GH[:nrows, nv] = G, h
        sign = rng.choice((-1.0, 1.0))
        GH[nrows, j] = sign
        GH[nrows, nv] = sign * w[j] - rng.uniform(1e-4, 5.0)  # broken at w: by a little or out of reach
        GK = GH.copy()
        GK[nrows, nv] = np.inf  # the row: not yet kept
        W, ref = rng.uniform(0.5, 2.0, nv), rng.uniform(lb, ub)
        closed, w_closed = GK.copy(), w.copy()
        gave = R._wrist(GH, nrows, closed, lb, ub, W, ref, w_closed)
        x = np.empty(nv + 1)  # the slack QP, as the level was solved before
        assert R._level_qp(GK, lb, ub, GH[nrows:, :nv], GH[nrows:, nv], W, ref, R.EPS, K.ACCEPT_TOL, x)
        qp_kept, w_qp = GK.copy(), x[:nv].copy()
        assert R._keep_rows(GH, np.full(1, nrows), qp_kept, w_qp, 0.0, 0.0) == gave
        # the slack QP's optimum is O(ε) off the exact one (a slack of ~1e-10 where the row
        # can be met, which its kept h then widens by FIX_TOL); the closed form is exact:
        # the row's own h where it can be met, else the bound's value (+ FIX_TOL)
        assert closed[nrows, nv] == pytest.approx(qp_kept[nrows, nv], abs=K.FIX_TOL + 1e-9), trial
        a, row_h = GH[nrows, j], GH[nrows, nv]
        reach = a * (lb[j] if a > 0 else ub[j])  # the least a q̇_j within the bounds
        assert closed[nrows, nv] == (row_h if reach <= row_h else reach + K.FIX_TOL), trial
        np.testing.assert_array_equal(closed[:nrows], GK[:nrows])  # rows above: untouched
        assert lb[j] - 1e-12 <= w_closed[j] <= ub[j] + 1e-12
        np.testing.assert_array_equal(np.delete(w_closed, j), np.delete(w, j))
        tried["broken" if gave else "met"] += 1
    assert min(tried.values()) > 50, tried
    # a kept row on joint j: the level does not separate (the slack QP's witness)
    GH = np.array([[0.0, 1.0, 0.5], [0.0, -1.0, -1.0]])  # q̇2 ≤ 0.5 kept; the row: q̇2 ≥ 1
    GK = GH.copy()
    GK[1, 2] = np.inf
    w = np.zeros(2)
    assert not R._one_joint(GH, 1, GK, np.full(2, -2.0), np.full(2, 2.0), np.zeros(2), w)
    assert R._wrist(GH, 1, GK, np.full(2, -2.0), np.full(2, 2.0), np.ones(2), np.zeros(2), w)
    assert w[1] == pytest.approx(0.5, abs=1e-6)  # the kept row holds: the shortfall is taken


@pytest.mark.parametrize("moving", [False, True])
def test_priority_order_equals_daqp_level_by_level(robot, moving):
    """The compiled priority order (kernels.prioritized) against the same levels posed
    whole and solved one by one by DAQP (tests/lexicographic.py), on random second ticks
    of a motion with the shoulder beside link 4, still or approaching at 0.3 m/s: the same
    levels give way (the status says which), the same kept rows and bounds, the same q̇."""
    from lexicographic import priority_order

    resolver = v7.make_resolver(robot, QP)
    compared = worst = aside_count = worst_aside = 0.0
    gave = set()
    for q, twist in random_ticks(robot, 27, 800, 0.3):
        twist = 0.5 * twist
        hand = robot.closed_form_handle_position(q)[:2]
        shoulder = (float(hand[0]) + 0.2, float(hand[1]) + 0.05)
        velocity = (-0.3, 0.0) if moving else (0.0, 0.0)
        resolver.reset()
        first = resolver.step(q, twist, obstacles={"shoulder": (shoulder, velocity)})
        q2 = q + 0.001 * first.qdot
        out = resolver.step(q2, twist, obstacles={"shoulder": (shoulder, velocity)})
        if not (out.relaxed or out.damped) or out.fallback:
            continue
        last = first.qdot if resolver._info[K.I_MOTION] else None
        G, hk, lb, ub, qdot, bits, aside = priority_order(resolver, q2, last, out.task_weight)
        assert bits == _gave_way(out.detail) & 7, (out.detail, bits)
        gave.add(bits)
        # what the levels above keep holds for the q-dot the tick returns
        finite = np.isfinite(hk)
        assert (G[finite] @ out.qdot - hk[finite]).max() <= 1e-6
        assert (lb - out.qdot).max() <= 1e-6 and (out.qdot - ub).max() <= 1e-6
        if qdot is None:  # the handle pushed aside: level 5 within level 4's least deviation
            assert "hand" in out.detail
            qdot, least, kept = aside
            assert np.abs(kept - least).max() <= K.DEVIATION_TOL * (1.0 + 1e-6)
            worst_aside = max(worst_aside, float(np.abs(qdot - out.qdot).max()))
            aside_count += 1
            continue
        worst = max(worst, float(np.abs(qdot - out.qdot).max()))
        compared += 1
    assert compared > 30, compared
    assert worst <= 1e-6, worst
    assert aside_count > 5 and worst_aside <= 1e-5, (aside_count, worst_aside)
    assert len(gave) > 1, gave  # some ticks where a level above the hand gave way


def _damping(sigmas, twist, rate_lin, rate_ang):
    """kernels.damping on J = [diag(σ), 0] (6 x 7), W = I, every joint free."""
    jac = np.zeros((6, 7))
    jac[:, :6] = np.diag(sigmas)
    lf = np.linalg.cholesky(jac @ jac.T)
    manip = float(np.prod(np.diag(lf)))
    return K.damping(jac, np.asarray(twist, float), np.ones(7), np.ones(7), manip, True, lf, 0.0, 0.05,
                     rate_lin, rate_ang, np.empty(2 * 36 + 7))


def test_scaled_task_weight_of_the_discrete_time_bound_by_hand():
    """ρ of a damped tick (docs/formulation.md §6, item 2), hand-computed: s² =
    1/Σσ⁻², need = rate_lin|v| + rate_ang|w|; ρ = 1/(need − s²) for s² ≥ need/2,
    4s²/need² below, continuous at need/2; +inf (and λ = 0) when s² ≥ need."""
    twist = [0.6, 0.8, 0.0, 0.0, 0.0, 2.0]  # |v| = 1, |w| = 2
    rate_lin, rate_ang = 4e-4, 1e-3  # need = 4e-4 + 2e-3 = 2.4e-3
    need = 2.4e-3
    for s2 in (0.9 * need, 0.6 * need, need / 2, 0.3 * need, 0.01 * need):
        sigma_min = math.sqrt(1.0 / (1.0 / s2 - 5.0))  # five singular values of 1
        lam, rho = _damping([1, 1, 1, 1, 1, sigma_min], twist, rate_lin, rate_ang)
        assert lam == pytest.approx(math.sqrt(need - s2), rel=1e-9)
        expected = 1.0 / (need - s2) if s2 >= need / 2 else 4.0 * s2 / need**2
        assert rho == pytest.approx(max(expected, K.RHO_MIN), rel=1e-9), s2 / need
    lam, rho = _damping([1, 1, 1, 1, 1, 1], twist, rate_lin, rate_ang)
    assert lam == 0.0 and rho == math.inf
    # 1/λ² (what the scaled task used before) lets q̇ overshoot: at s² = need/10 it is 2.8x too large
    lam, rho = _damping([1, 1, 1, 1, 1, math.sqrt(1.0 / (10.0 / need - 5.0))], twist, rate_lin, rate_ang)
    assert 1.0 / lam**2 > 2.5 * rho


def test_joint_outside_its_range_with_the_task_fixing_its_velocity_keeps_the_per_tick_bound(robot):
    """q5 0.043 rad below its limit with q6 = π/2, q7 = 0 (the null space barely moves q5,
    |n5| ~ 1e-5) and the handle held: the return pull and the 'never further out' bound
    left the scaled task one point far from the last q̇ (0.6 rad/s at once, status 'per-tick
    bound dropped'); now it keeps the bound, and the handle stays put."""
    resolver = v7.make_resolver(robot, QP)
    q = np.array([0.0, -0.5214, 2.0067, 2.5721, -1.5433, math.pi / 2, 0.0])
    twist = np.zeros(6)
    last = None
    worst_change = worst_lin = 0.0
    for k in range(300):
        out = resolver.step(q, twist)
        assert "dropped" not in out.detail and not out.fallback, (k, out.detail)
        if last is not None:
            worst_change = max(worst_change, float(np.abs(out.qdot - last).max()))
        lin, _ = uncommanded(robot, q, out.qdot, twist)
        worst_lin = max(worst_lin, lin)
        last = out.qdot.copy()
        q = q + 0.001 * out.qdot
    assert worst_change <= v7.Config().qp.max_qdot_change + 1e-12
    assert worst_lin <= 5e-3
    assert q[4] >= -1.5433 - 1e-9  # never further out
