"""The operator's limbs in 3-D (vishard7_qp.distances.limbs, vishard7_qp.vishard7.operator):
the compiled segment-to-shape distance against coal, the damper rows against finite
differences, the limbs' placement and the estimated elbow against their definitions,
and the resolver's input checks and clearance with a tracked arm moving at 0.3 m/s."""

from __future__ import annotations

import math

import coal
import numpy as np
import pytest

import vishard7_qp as v7
from vishard7_qp import kernels as K
from vishard7_qp.config import OperatorConfig
from vishard7_qp.distances.features import FeatureSet
from vishard7_qp.distances.limbs import ArmEstimate, Body, Limb, limb_pairs
from vishard7_qp.errors import ConfigError, InputError
from vishard7_qp.kernels import limbs as KL
from vishard7_qp.kernels import shapes as S
from vishard7_qp.vishard7.operator import operator_body, operator_pairs

SAFETY = v7.Config().damper.safety


@pytest.fixture(scope="module")
def robot():
    return v7.Vishard7()


def _arm_body() -> Body:
    return Body(("shoulder", "elbow", "wrist"),
                [Limb("upper_arm", 0.05, ((0, 1.0),), ((1, 1.0),)),
                 Limb("forearm", 0.04, ((1, 1.0),), ((2, 1.0),), trim_b=0.05)])


def _random_arm(rng):
    return np.array([[0.7, 0.0, 0.9], [0.5, 0.2, 0.7], [0.45, 0.05, 0.6]]) + rng.uniform(-0.3, 0.3, (3, 3))


def _coal_segment(kind, dim, a, b):
    """coal's distance from the segment a-b (a capsule of radius 0) to the shape."""
    geom = {S.SHAPE_BOX: lambda: coal.Box(*(2.0 * dim)), S.SHAPE_CYLINDER: lambda: coal.Cylinder(dim[0], 2 * dim[1]),
            S.SHAPE_SPHERE: lambda: coal.Sphere(dim[0]), S.SHAPE_CAPSULE: lambda: coal.Capsule(dim[0], 2 * dim[1])}[kind]()
    axis = b - a
    length = float(np.linalg.norm(axis))
    z = axis / length
    helper = np.array((1.0, 0.0, 0.0)) if abs(z[0]) < 0.9 else np.array((0.0, 1.0, 0.0))
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    rot = np.column_stack((x, np.cross(z, x), z))
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    coal.distance(geom, coal.Transform3s(np.eye(3), np.zeros(3)), coal.Capsule(1e-9, length),
                  coal.Transform3s(rot, 0.5 * (a + b)), req, res)
    return res.min_distance


@pytest.mark.parametrize("kind, dim", [(S.SHAPE_BOX, (0.165, 0.02, 0.015)), (S.SHAPE_CYLINDER, (0.015, 0.075, 0.0)),
                                       (S.SHAPE_SPHERE, (0.05, 0.0, 0.0)), (S.SHAPE_CAPSULE, (0.03, 0.1, 0.0))])
def test_segment_distance_equals_coal_outside(kind, dim):
    rng = np.random.default_rng(kind + 11)
    dim = np.array(dim, dtype=float)
    c, w, n = np.empty(3), np.empty(3), np.empty(3)
    checked = 0
    for _ in range(400):
        a, b = rng.uniform(-0.3, 0.3, 3), rng.uniform(-0.3, 0.3, 3)
        d, t = S.segment_closest(kind, dim, a, b, c, w, n)
        if d < 1e-3:
            continue
        checked += 1
        # coal's GJK on cylinders stops at ~1e-6; boxes and spheres agree to rounding
        assert d == pytest.approx(_coal_segment(kind, dim, a, b), abs=2e-6)
        # the witnesses: c on the segment at t, w on the surface, n from w to c, |c − w| = d
        np.testing.assert_allclose(c, a + t * (b - a), atol=1e-12)
        np.testing.assert_allclose(c - w, d * n, atol=1e-9)
        # no point of the segment is nearer (dense samples; the distance is convex in t)
        ts = np.linspace(0.0, 1.0, 2001)
        scratch_w, scratch_n = np.empty(3), np.empty(3)
        dense = min(S.shape_closest(kind, dim, a + s * (b - a), scratch_w, scratch_n) for s in ts)
        assert d <= dense + 1e-9
    assert checked > 250


def test_the_box_closed_form_finds_the_least_distance_on_parallel_and_grazing_segments():
    """_segment_box (segment_closest's closed form for a box it stays outside of): the
    least distance over the segment, to rounding, where the iteration's stopping rule
    bites hardest: segments parallel to a face (a flat stretch of minima), nearly
    parallel, short, and passing close by an edge; it gives the case back (False) where
    the segment meets the box, and segment_closest then reports the depth."""
    rng = np.random.default_rng(29)
    c, w, n = np.empty(3), np.empty(3), np.empty(3)
    ts = np.linspace(0.0, 1.0, 4001)
    sw, sn = np.empty(3), np.empty(3)
    found = met = 0
    for i in range(600):
        dim = rng.uniform(0.01, 0.2, 3)
        a, b = rng.uniform(-0.35, 0.35, 3), rng.uniform(-0.35, 0.35, 3)
        if i % 3 == 0:
            b[i % 2] = a[i % 2]  # parallel to two faces
        elif i % 3 == 1:
            b[2] = a[2] + 1e-7 * (b[2] - a[2])  # nearly parallel
        d, t, ok = S._segment_box(dim, a, b, c, w, n)
        dense = min(S.shape_closest(S.SHAPE_BOX, dim, a + s * (b - a), sw, sn) for s in ts)
        if not ok:
            met += 1
            assert dense <= 1e-3 * np.linalg.norm(b - a) or np.all(np.abs(a) <= dim) or np.all(np.abs(b) <= dim)
            assert S.segment_closest(S.SHAPE_BOX, dim, a, b, c, w, n)[0] <= 1e-12
            continue
        found += 1
        assert d <= dense + 1e-12  # no sample nearer
        assert d >= dense - 0.5 * np.linalg.norm(b - a) / 4000 - 1e-12  # and the samples bracket it
        np.testing.assert_allclose(c, a + t * (b - a), atol=1e-12)
        np.testing.assert_allclose(c - w, d * n, atol=1e-12)
        assert d == pytest.approx(_coal_segment(S.SHAPE_BOX, dim, a, b), abs=2e-6)
    assert found > 300 and met > 20


def test_the_box_closed_form_takes_a_flat_stretchs_least_point_every_time():
    """A segment parallel to two of a box's faces (a vertical torso beside a yawing link)
    is at its least distance over a whole stretch of t: _segment_box reports the
    stretch's first point, every time (the witness must not flicker between the
    stretch's ends from one tick to the next on rounding alone: it did on 4 % of such
    pairs when the slope was evaluated at a point recomputed from t)."""
    rng = np.random.default_rng(41)
    c, w, n = np.empty(3), np.empty(3), np.empty(3)
    checked = 0
    for _ in range(400):
        dim = rng.uniform(0.01, 0.2, 3)
        k = int(rng.integers(3))  # the axis the segment runs along
        a = rng.uniform(-0.35, 0.35, 3)
        others = [i for i in range(3) if i != k]
        if np.all(np.abs(a[others]) <= dim[others]):
            continue  # (it would run through the box)
        a[k] = rng.uniform(dim[k], 0.5) * rng.choice((-1.0, 1.0))
        b = a.copy()
        b[k] = -a[k] * rng.uniform(0.5, 2.0)  # across the box's slab along k, parallel to the other two
        lo, hi = sorted(((dim[k] - a[k]) / (b[k] - a[k]), (-dim[k] - a[k]) / (b[k] - a[k])))
        if not (1e-6 < lo < hi < 1.0 - 1e-6):
            continue
        d, t, ok = S._segment_box(dim, a, b, c, w, n)
        assert ok
        # the least distance is the other axes' alone, over all of [lo, hi]
        outside = np.maximum(np.abs(a[others]) - dim[others], 0.0)
        assert d == pytest.approx(np.hypot(*outside), abs=1e-12)
        assert t == pytest.approx(lo, abs=1e-12)  # the stretch's first point, not another of it
        checked += 1
    assert checked > 150


def test_segment_inside_a_box_reports_its_depth():
    dim = np.array((0.1, 0.05, 0.02))
    c, w, n = np.empty(3), np.empty(3), np.empty(3)
    d, _ = S.segment_closest(S.SHAPE_BOX, dim, np.array((-0.3, 0.0, 0.0)), np.array((0.3, 0.0, 0.0)), c, w, n)
    assert d == pytest.approx(-0.02)  # through the box's middle: the thinnest way out, its half height
    np.testing.assert_allclose(np.abs(n), (0.0, 0.0, 1.0))


def test_limb_pairs_equal_coal_on_vishard7(robot):
    body = _arm_body()
    shapes = [g for g in robot.collision_geometry.geometryObjects if g.parentJoint > 0]
    pairs = limb_pairs(shapes, body)
    fs = FeatureSet(pairs, robot.nv, robot=robot)
    assert fs.compiled and fs.primitive is not None
    kin = robot.fork()
    rng = np.random.default_rng(3)
    apart = 0
    for _ in range(150):
        q = robot.neutral() + rng.uniform(-1.0, 1.0, 7) * np.array([0.1, 1, 1, 1, 1, 1, 1])
        pts, vel = _random_arm(rng), rng.normal(size=(3, 3)) * 0.1
        assert fs.primitive.place(body, pts, vel)
        body.place(pts, vel)
        fs.evaluate(q, kin)
        kin.update(q)
        for j, pair in enumerate(pairs):
            want = pair.compute(kin)
            if want.distance > 1e-3:
                apart += 1
                assert fs.FE[j, 0] == pytest.approx(want.distance, abs=3e-6)
    assert apart > 500


def test_holding_arm_pairs_equal_coal_on_vishard7(robot):
    """The holding arm's limbs (held by the hand's joint: their rate rows take the
    holding joint's Jacobian) against links 2-4, two limbs a link shape: each pair's
    distance is coal's (the pairs of one shape share its world placement in the kernel;
    the holding joint's origin must not take its place)."""
    body, fs = _holding_arm_pairs(robot, 0.1)
    places = fs.primitive.packed[1 + int(fs.primitive.packed[0, 0]):, S.S_PLACE][:len(fs.pairs)]
    assert len(set(places)) < len(fs.pairs)  # (pairs share a shape's placement)
    kin = robot.fork()
    rng = np.random.default_rng(13)
    apart = 0
    for _ in range(80):
        q = _random_handle_posture(robot, rng)
        kin.update(q)
        wrist = kin.position() + (0.06, 0.0, 0.02)
        pts = np.array([[0.75, 0.05, 0.75], [0.6, 0.2, 0.55], wrist]) + rng.uniform(-0.1, 0.1, (3, 3))
        vel = rng.normal(size=(3, 3)) * 0.1
        assert fs.primitive.place(body, pts, vel)
        body.place(pts, vel)
        fs.evaluate(q, kin)
        for j, pair in enumerate(fs.pairs):
            want = pair.compute(kin)
            if want.distance > 1e-3:
                apart += 1
                assert fs.FE[j, 0] == pytest.approx(want.distance, abs=3e-6), pair.name
    assert apart > 200


def test_limb_rows_match_finite_differences(robot):
    """ḋ = nᵀ J_p q̇ + drift: the link row against d(q + ε q̇), the drift against the limb's
    keypoints moved ε v (the velocity at the witness point of the limb's axis)."""
    body = _arm_body()
    pairs = limb_pairs([g for g in robot.collision_geometry.geometryObjects if g.name in ("link4_0", "link4_1")], body)
    fs = FeatureSet(pairs, robot.nv, robot=robot)
    rng = np.random.default_rng(5)
    eps = 1e-6
    checked = 0
    for _ in range(60):
        q = robot.neutral() + rng.uniform(-1.0, 1.0, 7) * np.array([0.1, 1, 1, 1, 1, 1, 1])
        pts, vel = _random_arm(rng), rng.normal(size=(3, 3)) * 0.3
        qd = rng.normal(size=7)
        fs.primitive.place(body, pts, vel)
        fs.evaluate(q, None)
        d0, rows, drift = fs.FE[:, 0].copy(), fs.FE[:, 1:8].copy(), fs.feat[:, K.F_DRIFT].copy()
        fs.evaluate(q + eps * qd, None)
        d_q = fs.FE[:, 0].copy()
        fs.primitive.place(body, pts + eps * vel, vel)
        fs.evaluate(q, None)
        d_o = fs.FE[:, 0].copy()
        ok = d0 > 1e-3
        checked += int(ok.sum())
        np.testing.assert_allclose(((d_q - d0) / eps)[ok], (rows @ qd)[ok], atol=2e-4)
        np.testing.assert_allclose(((d_o - d0) / eps)[ok], drift[ok], atol=2e-4)
    assert checked > 60


def _random_handle_posture(robot, rng):
    """A posture with the handle somewhere in front of link 4's reach, any heading."""
    while True:
        try:
            return robot.posture_from_handle((float(rng.uniform(0.25, 0.45)), float(rng.uniform(-0.1, 0.2))),
                                             float(rng.uniform(-3.0, 3.0)))
        except InputError:
            continue


def test_held_forearm_rows_match_finite_differences(robot):
    """The forearm's end held by the hand (held_by = the handle's joint): the wrist
    translates with the handle, the trimmed end turns with the elbow; the rate row and
    the drift against d after q moves ε q̇ (the wrist with the handle) and the elbow ε v."""
    hand_joint = robot.model.frames[robot.frame_id].parentJoint
    body = Body(("shoulder", "elbow", "wrist"), [Limb("forearm", 0.04, ((1, 1.0),), ((2, 1.0),), trim_b=0.1,
                                                      held_by=hand_joint)])
    shapes = [g for g in robot.collision_geometry.geometryObjects if g.name in ("link3_0", "link4_0", "link4_1")]
    fs = FeatureSet(limb_pairs(shapes, body), robot.nv, robot=robot)
    kin = robot.fork()
    rng = np.random.default_rng(8)
    eps, checked = 1e-6, 0
    for _ in range(60):
        q = _random_handle_posture(robot, rng)
        qd = rng.normal(size=7)
        kin.update(q)
        hand = kin.position().copy()
        pts = np.array([[0.7, 0.0, 0.8], [0.55, 0.15, 0.55], hand + (0.06, 0.0, 0.02)]) + rng.uniform(-0.05, 0.05, (3, 3))
        vel = np.zeros((3, 3))
        vel[1] = rng.normal(size=3) * 0.2
        fs.primitive.place(body, pts, vel)
        fs.evaluate(q, None)
        d0, rate, drift = fs.FE[:, 0].copy(), fs.FE[:, 8:].copy(), fs.feat[:, K.F_DRIFT].copy()
        kin.update(q + eps * qd)
        moved = pts + eps * vel
        moved[2] += kin.position() - hand  # the wrist translates with the handle
        fs.primitive.place(body, moved, vel)
        fs.evaluate(q + eps * qd, None)
        ok = d0 > 1e-3
        checked += int(ok.sum())
        np.testing.assert_allclose(((fs.FE[:, 0] - d0) / eps)[ok], (rate @ qd + drift)[ok], atol=5e-4)
    assert checked > 60


def _central_jacobian(fn, x, h=1e-6):
    """(3, 3): ∂fn/∂x at x (3,) by central differences of step h."""
    out = np.empty((3, 3))
    for c in range(3):
        dx = np.zeros(3)
        dx[c] = h
        out[:, c] = (fn(x + dx) - fn(x - dx)) / (2 * h)
    return out


def _swivel_held_elbow(s, e, w, w_new):
    """The elbow after the wrist moves to w_new, the shoulder s still: both lengths kept,
    its direction off the axis carried by the axis' least rotation (the definition)."""
    u, f = np.linalg.norm(e - s), np.linalg.norm(w - e)
    n = (w - s) / np.linalg.norm(w - s)
    m = (e - s) - ((e - s) @ n) * n
    m /= np.linalg.norm(m)
    d = np.linalg.norm(w_new - s)
    n2 = (w_new - s) / d
    along = (u * u - f * f + d * d) / (2 * d)
    m2 = m - (m @ n2) * n2
    return s + along * n2 + math.sqrt(u * u - along * along) * m2 / np.linalg.norm(m2)


def test_elbow_coupling_is_the_swivel_held_elbow_derivative():
    rng = np.random.default_rng(11)
    out = np.empty((3, 3))
    checked = 0
    for _ in range(200):
        s, e, w = _random_arm(rng)
        if not 0.05 < np.linalg.norm(w - s) < 0.95 * (np.linalg.norm(e - s) + np.linalg.norm(w - e)):
            continue
        KL.elbow_coupling(s, e, w, out)
        fd = _central_jacobian(lambda x: _swivel_held_elbow(s, e, w, x), w)
        if np.abs(fd).max() < KL.RADIUS_RATE_MAX:  # (the bound is the coupling's, not the definition's)
            np.testing.assert_allclose(out, fd, atol=1e-6)
            checked += 1
    assert checked > 100


def _holding_arm_pairs(robot, trim_b):
    """The holding arm (both limbs held by the hand's joint, the forearm trimmed by
    ``trim_b`` [m] at the wrist) against links 2-4: (body, its FeatureSet)."""
    hand_joint = robot.model.frames[robot.frame_id].parentJoint
    body = Body(("shoulder", "elbow", "wrist"),
                [Limb("upper_arm", 0.05, ((0, 1.0),), ((1, 1.0),), held_by=hand_joint),
                 Limb("forearm", 0.04, ((1, 1.0),), ((2, 1.0),), trim_b=trim_b, held_by=hand_joint)],
                holding=(0, 1, 2))
    shapes = [g for g in robot.collision_geometry.geometryObjects if g.name in ("link2_0", "link3_0", "link4_0")]
    return body, FeatureSet(limb_pairs(shapes, body), robot.nv, robot=robot)


def _rotated_hand(s, h, w, h_new):
    """The wrist after the grip moves from h to h_new, the shoulder s still: the hand
    (h to w) turned by the least rotation that carries the grip-to-shoulder direction
    along (the definition of :func:`~vishard7_qp.kernels.limbs.wrist_coupling`)."""
    u, u2 = (s - h) / np.linalg.norm(s - h), (s - h_new) / np.linalg.norm(s - h_new)
    axis = np.cross(u, u2)
    sin, cos = np.linalg.norm(axis), float(u @ u2)
    e = w - h
    if sin < 1e-15:
        return h_new + e
    k = axis / sin
    return h_new + e * cos + np.cross(k, e) * sin + k * (k @ e) * (1.0 - cos)


def test_wrist_coupling_is_the_grip_angle_held_wrist_derivative():
    """The holding wrist's coupling to the handle against the derivative of its
    definition (the hand keeps its angle to the grip-shoulder line), for wrists on that
    line (the estimate's own hand: then I − (L/r)(I − u uᵀ)) and off it; I where the
    handle is unknown, the wrist at the grip or the grip within the hand's length of the
    shoulder."""
    rng = np.random.default_rng(12)
    out = np.empty((3, 3))
    for trial in range(200):
        s, h = np.array((0.7, 0.0, 0.9)) + rng.uniform(-0.2, 0.2, 3), np.array((0.35, 0.05, 0.5)) + rng.uniform(
            -0.1, 0.1, 3)
        r = np.linalg.norm(s - h)
        u = (s - h) / r
        length = float(rng.uniform(0.02, 0.1))
        w = h + length * u if trial % 2 else h + rng.uniform(-0.08, 0.08, 3)
        KL.wrist_coupling(s, w, h, out)
        fd = _central_jacobian(lambda x: _rotated_hand(s, h, w, x), h)
        np.testing.assert_allclose(out, fd, atol=1e-7)
        if trial % 2:
            np.testing.assert_allclose(out, np.eye(3) - length / r * (np.eye(3) - np.outer(u, u)), atol=1e-12)
    s, h = np.array((0.7, 0.0, 0.9)), np.array((0.35, 0.05, 0.5))
    for w, hand in ((h + 0.05, np.full(3, np.nan)), (h.copy(), h), (s + (s - h), h)):
        KL.wrist_coupling(s, w, hand, out)
        np.testing.assert_array_equal(out, np.eye(3))


def test_device_moved_holding_wrist_leaves_no_drift(robot):
    """A holding arm whose wrist and elbow move only because the device moves the handle
    (the wrist keeping its angle to the grip-shoulder line, the elbow its swivel, the
    shoulder still): with the handle's position and velocity known, the held limbs'
    drift (the motion the handle does not explain) is 0, and their rate rows match d
    after q moves ε q̇ the same way. (A coupling of I, the wrist translating with the
    handle, leaves (L/r)(I − u uᵀ) v_h of it.)"""
    body, fs = _holding_arm_pairs(robot, 0.05)
    kin = robot.fork()
    rng = np.random.default_rng(13)
    eps, checked, drift_seen = 1e-6, 0, 0.0
    for _ in range(60):
        q = _random_handle_posture(robot, rng)
        qd = rng.normal(size=7)
        kin.update(q)
        hand, jac = kin.position().copy(), kin.jacobian()[:3].copy()
        shoulder = np.array([0.75, 0.05, 0.75]) + rng.uniform(-0.03, 0.03, 3)
        wrist = hand + 0.08 * (shoulder - hand) / np.linalg.norm(shoulder - hand)
        elbow = np.array([0.6, 0.2, 0.55]) + rng.uniform(-0.03, 0.03, 3)
        pts = np.array([shoulder, elbow, wrist])
        v_hand = jac @ qd
        vel = np.zeros((3, 3))
        vel[2] = (_rotated_hand(shoulder, hand, wrist, hand + eps * v_hand)
                  - _rotated_hand(shoulder, hand, wrist, hand - eps * v_hand)) / (2 * eps)
        vel[1] = (_swivel_held_elbow(shoulder, elbow, wrist, wrist + eps * vel[2])
                  - _swivel_held_elbow(shoulder, elbow, wrist, wrist - eps * vel[2])) / (2 * eps)
        fs.primitive.place(body, pts, vel, np.concatenate((hand, v_hand)))
        fs.evaluate(q, None)
        d0, rate, drift = fs.FE[:, 0].copy(), fs.FE[:, 8:].copy(), fs.feat[:, K.F_DRIFT].copy()
        ok = d0 > 1e-3
        np.testing.assert_allclose(drift[ok], 0.0, atol=1e-6)
        fs.primitive.place(body, pts, vel)  # the handle unknown: the wrist taken to translate with it
        fs.evaluate(q, None)
        drift_seen = max(drift_seen, float(np.abs(fs.feat[ok, K.F_DRIFT]).max(initial=0.0)))
        kin.update(q + eps * qd)
        moved = pts.copy()
        moved[2] = _rotated_hand(shoulder, hand, wrist, kin.position())
        moved[1] = _swivel_held_elbow(shoulder, elbow, wrist, moved[2])
        fs.primitive.place(body, moved, np.zeros((3, 3)), np.concatenate((kin.position(), np.zeros(3))))
        fs.evaluate(q + eps * qd, None)
        checked += int(ok.sum())
        np.testing.assert_allclose(((fs.FE[:, 0] - d0) / eps)[ok], (rate @ qd)[ok], atol=5e-4)
    assert checked > 60 and drift_seen > 1e-3


def test_holding_arm_rows_match_finite_differences(robot):
    """The holding arm with ``holding``: the wrist translates with the handle, the elbow
    with it at the same swivel (both limbs held by the hand's joint), plus a tracked
    motion of its own; the rate rows and the drift against d after q moves ε q̇."""
    body, fs = _holding_arm_pairs(robot, 0.1)
    assert body.grips(1) and not body.grips(0)
    kin = robot.fork()
    rng = np.random.default_rng(9)
    eps, checked, coupled = 1e-6, 0, 0
    for _ in range(60):
        q = _random_handle_posture(robot, rng)
        qd = rng.normal(size=7)
        kin.update(q)
        hand = kin.position().copy()
        wrist = hand + (0.06, 0.0, 0.02)
        pts = np.array([[0.75, 0.05, 0.75], [0.6, 0.2, 0.55], wrist]) + rng.uniform(-0.03, 0.03, (3, 3))
        vel = np.zeros((3, 3))
        vel[0] = rng.normal(size=3) * 0.2  # the shoulder's own motion
        fs.primitive.place(body, pts, vel)
        fs.evaluate(q, None)
        d0, rate, drift = fs.FE[:, 0].copy(), fs.FE[:, 8:].copy(), fs.feat[:, K.F_DRIFT].copy()
        link_part = fs.FE[:, 1:8].copy()
        kin.update(q + eps * qd)
        moved = pts.copy()  # the shoulder still: its own motion is the drift's, checked below
        moved[2] = pts[2] + kin.position() - hand  # the wrist translates with the handle
        moved[1] = _swivel_held_elbow(pts[0], pts[1], pts[2], moved[2])
        fs.primitive.place(body, moved, np.zeros((3, 3)))
        fs.evaluate(q + eps * qd, None)
        ok = d0 > 1e-3
        checked += int(ok.sum())
        np.testing.assert_allclose(((fs.FE[:, 0] - d0) / eps)[ok], (rate @ qd)[ok], atol=5e-4)
        coupled += int(sum(ok[i] and "upper_arm" in p.name and np.abs(rate[i] - link_part[i]).max() > 1e-3
                           for i, p in enumerate(fs.pairs)))  # the upper arm moves with the handle too
        # the shoulder's own velocity is in the drift, not taken off as the handle's
        moved = pts.copy()
        moved[0] += eps * vel[0]
        fs.primitive.place(body, moved, np.zeros((3, 3)))
        fs.evaluate(q, None)
        np.testing.assert_allclose(((fs.FE[:, 0] - d0) / eps)[ok], drift[ok], atol=5e-4)
    assert checked > 60 and coupled > 10


def test_holding_is_checked():
    limbs = [Limb("l", 0.03, ((0, 1.0),), ((1, 1.0),))]
    for bad in ((0, 1), (0, 0, 1), (0, 1, 5), "abc"):
        with pytest.raises(InputError, match="holding"):
            Body(("a", "b", "c"), limbs, holding=bad)


def test_place_limbs_trims_and_differentiates():
    body = Body(("a", "b"), [Limb("l", 0.03, ((0, 1.0),), ((1, 1.0),), trim_a=0.02, trim_b=0.05)])
    rng = np.random.default_rng(2)
    for _ in range(20):
        pts, vel = rng.uniform(-1, 1, (2, 3)), rng.normal(size=(2, 3))
        a, b, r = (body.place(pts, vel), body.segment(0))[1]
        u = (pts[1] - pts[0]) / np.linalg.norm(pts[1] - pts[0])
        np.testing.assert_allclose(a, pts[0] + 0.02 * u, atol=1e-12)
        np.testing.assert_allclose(b, pts[1] - 0.05 * u, atol=1e-12)
        assert r == 0.03
        row = body.capsules[0].copy()
        eps = 1e-7
        a2, b2, _ = (body.place(pts + eps * vel, vel), body.segment(0))[1]
        np.testing.assert_allclose((a2 - a) / eps, row[S.O_VEL:S.O_VEL + 3], atol=1e-5)
        np.testing.assert_allclose((b2 - b) / eps, row[S.O_VEND:S.O_VEND + 3], atol=1e-5)


def test_trimmed_away_limb_is_a_sphere():
    body = Body(("a", "b"), [Limb("l", 0.03, ((0, 1.0),), ((1, 1.0),), trim_b=0.5)])
    body.place(np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]), np.zeros((2, 3)))
    a, b, _ = body.segment(0)
    np.testing.assert_allclose(a, b)


def test_estimated_elbow_keeps_the_arm_lengths_and_swivels_out():
    est = ArmEstimate(upper=0.30, fore=0.27, hand_length=0.08, swivel=0.0)
    rng = np.random.default_rng(4)
    for _ in range(50):
        est.shoulder[:] = (0.7, 0.0, 0.85) + rng.uniform(-0.05, 0.05, 3)
        hand = np.array((0.35, 0.0, 0.45)) + rng.uniform(-0.1, 0.1, 3)
        pts, _ = est.keypoints(hand, np.zeros(3))
        s, e, w = pts
        assert np.linalg.norm(e - s) == pytest.approx(0.30)
        assert np.linalg.norm(w - hand) == pytest.approx(0.08)
        if np.linalg.norm(w - s) > 0.57:  # beyond reach: the elbow on the axis, the forearm stretched
            np.testing.assert_allclose(np.cross(e - s, w - s), 0.0, atol=1e-12)
            continue
        assert np.linalg.norm(w - e) == pytest.approx(0.27)
        # swivel 0: the elbow farthest along the reference (down and out); any other
        # swivel turns it away from there
        for swivel in (-0.5, 0.5, 2.0):
            est.swivel = swivel
            other, _ = est.keypoints(hand, np.zeros(3))
            assert other[1] @ est.down < e @ est.down
        est.swivel = 0.0
    # the velocities: the estimate's derivative along the shoulder's and the hand's motion
    _assert_estimate_velocities(est, np.array((0.35, 0.05, 0.45)), np.array((0.1, -0.2, 0.0)))


def _assert_estimate_velocities(est, hand, v_hand):
    """The estimate's keypoint velocities are its derivative along the shoulder's (set
    here) and the hand's motion (forward differences; ``est.shoulder`` is moved)."""
    est.shoulder_velocity[:] = (-0.1, 0.05, 0.02)
    pts, vels = est.keypoints(hand, v_hand)
    eps = 1e-6
    est.shoulder += eps * est.shoulder_velocity
    moved, _ = est.keypoints(hand + eps * v_hand, v_hand)
    np.testing.assert_allclose((moved - pts) / eps, vels, atol=1e-4)


def test_palm_to_head_elbow_puts_the_arm_plane_through_the_head():
    """The palm-to-head law (Kim et al. 2011): at swivel 0 the elbow is on its circle
    where shoulder, elbow, wrist and the head's centre are in one plane, the elbow on the
    far side of the shoulder-wrist axis from the head; the arm's lengths kept, and the
    velocities the estimate's derivative."""
    head = np.array((0.0, 0.19, 0.25))
    est = ArmEstimate(upper=0.30, fore=0.27, hand_length=0.08, swivel=0.0, head=head)
    fixed = ArmEstimate(upper=0.30, fore=0.27, hand_length=0.08, swivel=0.35)
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(60):
        shoulder = np.array((0.7, 0.0, 0.85)) + rng.uniform(-0.05, 0.05, 3)
        est.shoulder[:] = fixed.shoulder[:] = shoulder
        hand = shoulder + (-rng.uniform(0.25, 0.45), rng.uniform(-0.2, 0.2), -rng.uniform(0.25, 0.4))
        (s, e, w), _ = est.keypoints(hand, np.zeros(3))
        if np.linalg.norm(w - s) > 0.55:
            continue
        checked += 1
        assert np.linalg.norm(e - s) == pytest.approx(0.30) and np.linalg.norm(w - e) == pytest.approx(0.27)
        n = (w - s) / np.linalg.norm(w - s)
        h = s + head
        assert abs(np.dot(np.cross(w - s, e - s), h - s)) / (np.linalg.norm(np.cross(w - s, e - s))
                                                             * np.linalg.norm(h - s)) < 1e-9  # one plane
        c = s + np.dot(e - s, n) * n
        assert np.dot(e - c, h - (s + np.dot(h - s, n) * n)) < 0.0  # away from the head
        other, _ = fixed.keypoints(hand, np.zeros(3))
        assert np.linalg.norm(other[1] - e) > 1e-3  # the fixed law is another elbow
    assert checked > 30
    _assert_estimate_velocities(est, est.shoulder + (-0.35, 0.05, -0.35), np.array((0.1, -0.2, 0.05)))


def test_operator_config_is_checked():
    with pytest.raises(ConfigError, match="operator.model"):
        OperatorConfig(model="kinect")
    with pytest.raises(ConfigError, match="operator.swivel_law"):
        OperatorConfig(model="estimated", swivel_law="natural")
    with pytest.raises(ConfigError, match="operator.head"):
        OperatorConfig(model="estimated", head=(0.0, float("nan"), 0.25))
    with pytest.raises(ConfigError, match="operator.head"):
        OperatorConfig(model="estimated", head=(0.0, 0.19))
    with pytest.raises(ConfigError, match="operator.arms"):
        OperatorConfig(model="estimated", arms=2)
    with pytest.raises(ConfigError, match="operator.forearm_radius"):
        OperatorConfig(forearm_radius=-0.01)
    with pytest.raises(ConfigError, match="operator"):
        v7.Config.from_dict({"operator": {"modle": "tracked"}})


def test_tracked_resolver_refuses_bad_keypoints_by_name(robot):
    config = v7.Config.from_dict({"operator": {"model": "tracked", "arms": 2}})
    resolver = v7.make_resolver(robot, config)
    assert "operator" in resolver.obstacle_names
    q, twist = robot.posture_from_handle((0.45, 0.1), 0.3), np.zeros(6)
    with pytest.raises(InputError, match=r"shape \(3, 3\).*\(6, 3\)"):
        resolver.step(q, twist, {"operator": (np.zeros((3, 3)), np.zeros((3, 3)))})
    bad = np.tile((0.8, 0.3, 0.9), (6, 1))
    bad[4, 2] = np.nan
    with pytest.raises(InputError, match=r"points\[4, 2\] \(other_elbow\)"):
        resolver.step(q, twist, {"operator": (bad, np.zeros((6, 3)))})
    with pytest.raises(InputError, match="unknown obstacle"):
        resolver.step(q, twist, {"forearm": (np.zeros(3), np.zeros(3))})
    out = resolver.step(q, twist, {"operator": (np.tile((0.9, 0.4, 1.0), (6, 1)), np.zeros((6, 3)))})
    assert np.all(np.isfinite(out.qdot))


def test_tracked_keypoints_of_any_type_give_the_same_tick_and_compile_nothing(robot, monkeypatch):
    """Float64 keypoints go to the compiled placement as they are (no Python check); a
    list, read-only or strided arrays are checked and copied first: the same q̇, no new
    version of the placement compiled."""
    from vishard7_qp.kernels import limbs as KL
    from vishard7_qp.resolvers import base

    config = v7.Config.from_dict({"operator": {"model": "tracked"}})
    q, twist = robot.posture_from_handle((0.45, 0.1), 0.3), np.array([0.0, 0.05, 0.0, 0.0, 0.0, 0.2])
    points = np.array([[0.75, 0.05, 1.05], [0.55, 0.25, 0.80], [0.45, 0.1, 0.78]])
    vels = np.array([[-0.1, 0.0, 0.0], [0.0, -0.2, 0.0], [0.0, 0.0, 0.0]])
    expected = v7.make_resolver(robot, config).step(q, twist, {"operator": (points, vels)}).qdot

    def read_only(a):
        a = a.copy()
        a.flags.writeable = False
        return a

    compiled = (len(KL.put_limbs.overloads), len(KL.put_limbs_strict.overloads))
    for make in (lambda a: a.tolist(), read_only, lambda a: np.repeat(a, 2, axis=1)[:, ::2]):
        out = v7.make_resolver(robot, config).step(q, twist, {"operator": (make(points), make(vels))})
        assert np.array_equal(out.qdot, expected)
    assert (len(KL.put_limbs.overloads), len(KL.put_limbs_strict.overloads)) == compiled
    resolver = v7.make_resolver(robot, config)
    monkeypatch.setattr(base, "_plain_arrays", None)  # the Python check: not reached by float64 arrays
    out = resolver.step(q, twist, {"operator": (points, vels)})
    assert np.array_equal(out.qdot, expected)


def test_estimated_resolver_takes_the_shoulder_in_3d(robot):
    config = v7.Config.from_dict({"operator": {"model": "estimated"}})
    resolver = v7.make_resolver(robot, config)
    q, twist = robot.posture_from_handle((0.45, 0.1), 0.3), np.zeros(6)
    with pytest.raises(InputError, match=r"position: has 2 entries; allowed: 3"):
        resolver.step(q, twist, {"shoulder": ((0.7, 0.0), (0.0, 0.0))})
    with pytest.raises(InputError, match="estimated from the shoulder"):
        resolver.step(q, twist, {"operator": (np.zeros((3, 3)), np.zeros((3, 3)))})
    out = resolver.step(q, twist, {"shoulder": ((0.7, 0.0, 0.8), (0.0, 0.0, 0.0))})
    assert np.all(np.isfinite(out.qdot))
    # the arm hangs from that shoulder to the handle: the forearm is the nearest limb
    names = [p.name for p in out.proximities]
    assert any(n.endswith("/forearm") for n in names)


@pytest.mark.parametrize("kind", ["float64", "list"])
def test_estimated_arm_follows_a_moving_shoulder(robot, kind):
    """Every step's shoulder places the estimated arm, not the first one's alone: after
    shoulders s1, s2, s3 the limbs (their distances) are where a fresh resolver given s3
    alone puts them, and they moved between the steps (float64 arrays take the compiled
    fast path of the shoulder; lists the checked one)."""
    config = v7.Config.from_dict({"operator": {"model": "estimated"}})
    q, twist = robot.posture_from_handle((0.45, 0.1), 0.3), np.zeros(6)
    make = (lambda a: np.array(a, dtype=float)) if kind == "float64" else list
    resolver = v7.make_resolver(robot, config)
    seen = []
    for x in (0.80, 0.74, 0.68):
        shoulder = (make((x, 0.05, 0.75)), make((-0.2, 0.0, 0.0)))
        seen.append(np.array(resolver.step(q, twist, {"shoulder": shoulder}).distances))
        fresh = np.array(v7.make_resolver(robot, config).step(q, twist, {"shoulder": shoulder}).distances)
        np.testing.assert_array_equal(seen[-1], fresh)
    assert not np.array_equal(seen[0], seen[-1])
    # once a shoulder is kept, a planar (2-entry) one is still refused, nothing written
    kept = resolver._params.copy()
    with pytest.raises(InputError, match="2 entries"):
        resolver.step(q, twist, {"shoulder": (make((0.7, 0.0)), make((0.0, 0.0)))})
    np.testing.assert_array_equal(resolver._params, kept)


def test_planar_stays_the_default(robot):
    resolver = v7.make_resolver(robot)
    assert resolver.pair_names == ("machine", "human")
    assert "operator" not in resolver.obstacle_names


def _coal_clearance(robot, q, body):
    """Independent: coal between the URDF's shapes on links 2-4 and the limbs."""
    kin = robot.fork()
    kin.update(q)
    return min(p.compute(kin).distance for p in operator_pairs(robot, OperatorConfig(model="tracked"), body))


#: How far the elbow swings about the shoulder-wrist axis [rad] in the swing test.
SWING = -2.0


def _swing(robot, config, body, q, est):
    """The elbow swung 2 rad about the shoulder-wrist axis over 2.5 s, then held, the
    handle still: the smallest coal clearance over the run (every 10th tick and every
    tick within 7 cm)."""
    resolver = v7.make_resolver(robot, config)
    dt, worst, prev, own_prev = resolver.dt, math.inf, None, None
    hand0 = robot.closed_form_handle_position(q)
    for k in range(3000):
        est.swivel = SWING * math.sin(min(1.0, k * dt / 2.5) * math.pi / 2)
        pts, _ = est.keypoints(robot.closed_form_handle_position(q), np.zeros(3))
        vel = np.zeros((3, 3)) if prev is None else (pts - prev) / dt
        prev = pts.copy()
        own, _ = est.keypoints(hand0, np.zeros(3))  # the swing itself, the handle where it started
        if own_prev is not None:
            assert np.abs(own - own_prev).max() / dt < 0.3 + 1e-9
        own_prev = own.copy()
        tracked = "operator" in resolver.obstacle_names
        out = resolver.step(q, np.zeros(6), {"operator": (pts, vel)} if tracked else None)
        assert np.all(np.isfinite(out.qdot))
        q = q + dt * out.qdot
        body.place(pts, vel)
        if k % 10 == 0 or (tracked and min(out.distances[1:]) < 0.07) or not tracked:
            worst = min(worst, _coal_clearance(robot, q, body))
    return worst


def test_tracked_arm_swinging_into_link4_is_held_off(robot):
    """The elbow swings at up to 0.3 m/s into link 4 while the handle is held still:
    the tracked model moves link 4 away, every tick at least d_s − 1 mm from every limb
    (coal); the planar model, blind to the elbow, lets it in."""
    body = operator_body(OperatorConfig(model="tracked"))
    for heading in np.linspace(1.5, 3.5, 41):  # link 4 starts 5.5-10 cm from the hanging arm
        q = robot.posture_from_handle((0.40, 0.05), float(heading))
        hand = robot.closed_form_handle_position(q)
        shoulder = np.array((0.72, 0.0, hand[2] + 0.35))
        body.place(*ArmEstimate(0.30, 0.27, 0.08, 0.0, shoulder.copy()).keypoints(hand, np.zeros(3)))
        if 0.055 <= _coal_clearance(robot, q, body) <= 0.10:
            break
    else:
        pytest.fail("no start posture near the arm")
    tracked = _swing(robot, v7.Config.from_dict({"operator": {"model": "tracked"}}), body, q.copy(),
                     ArmEstimate(0.30, 0.27, 0.08, 0.0, shoulder.copy()))
    planar = _swing(robot, v7.Config(), body, q.copy(), ArmEstimate(0.30, 0.27, 0.08, 0.0, shoulder.copy()))
    assert tracked >= SAFETY - 1e-3
    assert planar < SAFETY - 1e-3


def test_the_broad_phase_bound_leaves_qdot_as_it_was(robot):
    """Far limbs skipped on a lower bound (the axis to the shape's bounding sphere): the
    same q̇ as with every pair computed exactly, the bound ≥ d_max and ≤ the true distance."""
    config = v7.Config.from_dict({"operator": {"model": "tracked", "arms": 2}})
    fast, exact = v7.make_resolver(robot, config), v7.make_resolver(robot, config)
    exact._features.primitive.broad_phase(0.0, 0.0, 0.0)  # off: every pair exact
    s = v7.scenarios.get("operator_other_arm_reach")
    run = v7.simulate(robot, v7.make_resolver(robot, config), s, duration=2.0)
    lg, skipped = run.log, 0
    d_max = v7.Config().criteria.dist_max
    for k in range(0, lg["t"].size, 4):
        pts = lg["operator"][k].reshape(6, 3)
        vel = np.full((6, 3), 0.02)
        a = fast.step(lg["q"][k], lg["twist"][k], {"operator": (pts.copy(), vel.copy())})
        b = exact.step(lg["q"][k], lg["twist"][k], {"operator": (pts.copy(), vel.copy())})
        np.testing.assert_allclose(a.qdot, b.qdot, atol=1e-12)
        da, db = np.array(a.distances), np.array(b.distances)
        bound = da < db - 1e-12
        skipped += int(bound.sum())
        assert np.all(da[bound] >= d_max)
        np.testing.assert_allclose(da[~bound], db[~bound], atol=1e-12)
    assert skipped > 100
