"""The compiled closed form of primitive shapes against spheres (vishard7_qp.distances.primitives),
checked against independent answers: coal's distances and witness points, pinocchio's
Jacobians, and the support function of each shape."""

from __future__ import annotations

import math

import coal
import numpy as np
import pinocchio as pin
import pytest
from conftest import coal_clearance

import vishard7_qp as v7
import vishard7_qp.distances.features as features_module
from vishard7_qp import kernels as K
from vishard7_qp.arms.panda import SPHERE_ON_PATH, panda_obstacle_demo
from vishard7_qp.distances.coal import CoalDistancePair, add_sphere_obstacle
from vishard7_qp.distances.features import FeatureSet
from vishard7_qp.distances.primitives import primitive_set
from vishard7_qp.kernels import shapes as S
from vishard7_qp.robot import Robot

SAFETY = v7.Config().damper.safety
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@pytest.fixture(scope="module")
def panda():
    return panda_obstacle_demo(capsules=True)


def _compare_with_coal(robot, pairs, postures):
    """The compiled features against coal's, pair by pair, where the pair is apart
    (coal's GJK is exact there; inside, its EPA may pick another face)."""
    kin = robot.fork()
    compiled = FeatureSet(pairs, robot.nv, robot=kin)
    generic = FeatureSet(pairs, robot.nv)
    assert compiled.primitive is not None and compiled.compiled and generic.primitive is None
    apart = 0
    for q in postures:
        kin.update(q)
        generic.evaluate(q, kin)
        compiled.evaluate(q, kin)
        ok = generic.FE[:, 0] > 1e-4
        apart += int(ok.sum())
        np.testing.assert_allclose(compiled.FE[ok], generic.FE[ok], atol=1e-9)
        for j in np.flatnonzero(ok):
            got, want = compiled.proximity(j), generic._last[j]
            np.testing.assert_allclose(got.point, want.point, atol=1e-9)
            np.testing.assert_allclose(got.obstacle_point, want.obstacle_point, atol=1e-9)
            np.testing.assert_allclose(got.normal, want.normal, atol=1e-9)
            np.testing.assert_allclose(got.jacobian, want.jacobian, atol=1e-12)
    return apart


def test_panda_capsule_pairs_equal_coal_where_apart(panda):
    robot, pairs, _, _ = panda
    rng = np.random.default_rng(7)
    postures = [rng.uniform(robot.q_min, robot.q_max) for _ in range(150)]
    assert _compare_with_coal(robot, pairs, postures) > 150 * 25


def _support(kind, dim, u):
    """h_K(u) = max over the shape of u·x, for unit directions u (rows)."""
    if kind == S.SHAPE_SPHERE:
        return np.full(len(u), dim[0])
    if kind == S.SHAPE_CAPSULE:
        return dim[0] + dim[1] * np.abs(u[:, 2])
    if kind == S.SHAPE_CYLINDER:
        return dim[0] * np.hypot(u[:, 0], u[:, 1]) + dim[1] * np.abs(u[:, 2])
    return np.abs(u) @ np.asarray(dim)


def _oracle_distance(kind, dim, c, u):
    """max over unit u of (u·c − h_K(u)): the signed distance of c to a convex K, inside
    (−depth) and out. Over the directions u, then refined on a patch around the best."""
    value = u @ c - _support(kind, dim, u)
    top = float(value.max())
    # h has kinks (edges, rims) along which the maximum may be flat: refine around
    # several of the best directions, each on shrinking patches
    a, b = np.meshgrid(np.linspace(-1.0, 1.0, 81), np.linspace(-1.0, 1.0, 81))
    a, b = a.reshape(-1, 1), b.reshape(-1, 1)
    for start in np.argsort(value)[-12:]:
        best = u[start]
        for width in (0.2, 1e-2, 5e-4, 2.5e-5, 1.2e-6):
            e1 = np.cross(best, (1.0, 0.0, 0.0) if abs(best[0]) < 0.9 else (0.0, 1.0, 0.0))
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(best, e1)
            patch = best + width * (a * e1 + b * e2)
            patch /= np.linalg.norm(patch, axis=1, keepdims=True)
            value_p = patch @ c - _support(kind, dim, patch)
            best = patch[int(np.argmax(value_p))]
            top = max(top, float(value_p.max()))
    return top


@pytest.mark.slow
def test_signed_distance_of_each_shape_against_its_support_function():
    """The closed form against an oracle that shares nothing with it: the support
    function of each shape (:func:`_oracle_distance`; its own error is below 1e-6 m at
    these sizes)."""
    rng = np.random.default_rng(11)
    k = 20_000
    i = np.arange(k) + 0.5
    phi = np.arccos(1.0 - 2.0 * i / k)
    theta = math.pi * (1.0 + 5.0 ** 0.5) * i
    u = np.column_stack((np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)))
    shapes = [(S.SHAPE_SPHERE, (0.07, 0.0, 0.0)), (S.SHAPE_CAPSULE, (0.05, 0.12, 0.0)),
              (S.SHAPE_CYLINDER, (0.09, 0.05, 0.0)), (S.SHAPE_CYLINDER, (0.03, 0.2, 0.0)),
              (S.SHAPE_BOX, (0.1, 0.04, 0.07))]
    w, n = np.empty(3), np.empty(3)
    inside = 0
    for kind, dim in shapes:
        for _ in range(40):
            c = rng.uniform(-0.25, 0.25, 3) * rng.choice((0.2, 0.5, 1.0))
            d = S.shape_closest(kind, np.array(dim), c, w, n)
            assert d == pytest.approx(_oracle_distance(kind, dim, c, u), abs=1e-6), (kind, dim, c)
            np.testing.assert_allclose(np.linalg.norm(n), 1.0)
            # the witness lies in the shape (u·w ≤ h(u) for every u), |d| from c, along n
            assert float(np.max(u @ w - _support(kind, dim, u))) <= 1e-12
            assert float(np.linalg.norm(c - w)) == pytest.approx(abs(d), abs=1e-12)
            if d > 1e-6:
                np.testing.assert_allclose(c, w + d * n, atol=1e-12)
            inside += d < 0.0
    assert inside > 20


def _odd_chain_robot():
    """A 4-joint chain with every joint kind the closed form knows (revolute about a
    tilted axis, prismatic along one, RX, PY) carrying a box, a capsule, a cylinder and
    a sphere; a sphere obstacle."""
    model = pin.Model()
    axes = [np.array((0.3, -0.5, 0.8)), np.array((0.6, 0.0, 0.8)), None, None]
    joints = [pin.JointModelRevoluteUnaligned(axes[0] / np.linalg.norm(axes[0])),
              pin.JointModelPrismaticUnaligned(axes[1] / np.linalg.norm(axes[1])), pin.JointModelRX(),
              pin.JointModelPY()]
    parent = 0
    rng = np.random.default_rng(2)
    for i, joint in enumerate(joints):
        rot = pin.rpy.rpyToMatrix(*rng.uniform(-1.0, 1.0, 3))
        placement = pin.SE3(rot, np.array((0.0, 0.05 * i, 0.2)))
        parent = model.addJoint(parent, joint, placement, f"j{i}", np.full(1, 10.0), np.full(1, 2.0),
                                np.full(1, -2.0), np.full(1, 2.0))
        model.appendBodyToJoint(parent, pin.Inertia.FromSphere(1.0, 0.05), pin.SE3.Identity())
        model.addFrame(pin.Frame(f"b{i}", parent, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    gm = pin.GeometryModel()
    bodies = [coal.Box(0.2, 0.08, 0.14), coal.Capsule(0.04, 0.2), coal.Cylinder(0.05, 0.16), coal.Sphere(0.06)]
    for i, shape in enumerate(bodies):
        rot = pin.rpy.rpyToMatrix(*rng.uniform(-1.0, 1.0, 3))
        gm.addGeometryObject(pin.GeometryObject(f"g{i}", i + 1, pin.SE3(rot, rng.uniform(-0.05, 0.05, 3)), shape))
    robot = Robot(model, "b3", geometry_model=gm)
    add_sphere_obstacle(robot, "ball", (0.3, 0.2, 0.5), 0.05)
    pairs = [CoalDistancePair(f"g{i}", robot, f"g{i}", "ball") for i in range(4)]
    return robot, pairs


def test_every_joint_kind_and_shape_equal_coal_and_pinocchio():
    robot, pairs = _odd_chain_robot()
    rng = np.random.default_rng(5)
    postures = [rng.uniform(-2.0, 2.0, robot.nv) for _ in range(200)]
    assert _compare_with_coal(robot, pairs, postures) > 200 * 3
    # the forward kinematics itself against pinocchio's placements
    ps = primitive_set(robot, pairs)
    chain, _, _ = S.unpack(ps.packed)
    R, p = np.zeros((chain.shape[0], 3, 3)), np.zeros((chain.shape[0], 3))
    for q in postures[:20]:
        S.chain_placements(q, chain, R, p)
        pin.forwardKinematics(robot.model, robot.data, q)
        for i in range(1, robot.model.njoints):
            np.testing.assert_allclose(R[i], robot.data.oMi[i].rotation, atol=1e-12)
            np.testing.assert_allclose(p[i], robot.data.oMi[i].translation, atol=1e-12)


def test_other_geometry_keeps_coal_one_pair_at_a_time(panda):
    meshes, mesh_pairs, _, _ = panda_obstacle_demo()  # the Panda's meshes
    assert primitive_set(meshes, mesh_pairs) is None
    assert FeatureSet(mesh_pairs, meshes.nv, robot=meshes).compiled is False
    robot, pairs = _odd_chain_robot()
    gm = robot.geometry_model
    gm.addGeometryObject(pin.GeometryObject("crate", 0, pin.SE3(np.eye(3), np.array((0.0, 0.6, 0.3))),
                                            coal.Box(0.1, 0.1, 0.1)))
    robot.geometry_data = gm.createData()
    boxed = pairs + [CoalDistancePair("g0-crate", robot, "g0", "crate")]
    assert primitive_set(robot, boxed) is None  # an obstacle that is not a sphere


def test_a_moving_sphere_gives_the_same_steps_as_coal(panda, monkeypatch):
    """The same run — the sphere moving towards the forearm through obstacles= — with
    the compiled closed form and with coal pair by pair: the same q̇ on every tick."""
    robot, pairs, q0, _ = panda
    config = v7.Config()
    fast = v7.make_resolver(robot, config, kind="qp", pairs=pairs)
    monkeypatch.setattr(features_module, "primitive_set", lambda robot, pairs, *where: None)
    slow = v7.make_resolver(robot, config, kind="qp", pairs=pairs)
    assert fast._features.primitive is not None and slow._features.primitive is None
    start = np.array(robot.geometry_model.geometryObjects[robot.geometry_model.getGeometryId("sphere")]
                     .placement.translation)
    velocity = np.array((0.0, -0.2, 0.0))
    q, dt = q0.copy(), config.simulation.dt
    twist = np.array((0.0, 0.05, 0.0, 0.0, 0.0, 0.0))
    for k in range(600):
        obstacles = {"sphere": (start + k * dt * velocity, velocity)}
        a, b = fast.step(q, twist, obstacles), slow.step(q, twist, obstacles)
        np.testing.assert_allclose(a.qdot, b.qdot, atol=1e-8)
        assert a.detail == b.detail
        q = q + dt * a.qdot
    assert min(a.distances) < 0.12  # the sphere came close


def test_a_moving_spheres_compiled_fast_path_is_the_checked_path(panda):
    """A sphere moved through obstacles= as float64 arrays takes the compiled fast path
    (kernels.put_point: its obstacle row written once for the 33 pairs), as lists the
    checked one: the same q̇ bit for bit on every tick and the same kept state; a
    non-finite entry on the fast path is refused by name and changes nothing."""
    robot, pairs, q0, _ = panda
    config = v7.Config()
    fast = v7.make_resolver(robot, config, kind="qp", pairs=pairs)
    checked = v7.make_resolver(robot, config, kind="qp", pairs=pairs)
    start = np.array((0.05, 0.20, 0.80))
    velocity = np.array((0.0, -0.3, 0.05))
    q, dt = q0.copy(), config.simulation.dt
    twist = np.array((0.0, 0.05, 0.0, 0.0, 0.0, 0.1))
    for k in range(400):
        centre = start + k * dt * velocity
        a = fast.step(q, twist, {"sphere": (centre, velocity)})
        b = checked.step(q, twist, {"sphere": (centre.tolist(), velocity.tolist())})
        assert np.array_equal(a.qdot, b.qdot) and a.detail == b.detail, k
        q = q + dt * a.qdot
    assert "sphere" in fast._point_fast  # (the fast path was bound and taken)
    for r in (fast, checked):
        np.testing.assert_array_equal(r.obstacles["sphere"][0], centre)
        np.testing.assert_array_equal(r.obstacles["sphere"][1], velocity)
    assert min(a.distances) < 0.12  # the sphere came close
    with pytest.raises(v7.InputError, match="sphere"):
        fast.step(q, twist, {"sphere": (np.array((0.0, np.nan, 0.8)), velocity)})
    np.testing.assert_array_equal(fast.obstacles["sphere"][0], centre)
    again = fast.step(q, twist)
    assert np.array_equal(again.qdot, checked.step(q, twist).qdot)


def test_panda_sphere_on_the_path_keeps_its_clearance_by_coal(panda):
    """The hard task runs into a sphere on the hand's path: the compiled closed form
    keeps d_s, measured by coal on the logged postures."""
    robot, pairs, q0, scenario = panda_obstacle_demo(center=SPHERE_ON_PATH, capsules=True)
    config = v7.Config()
    resolver = v7.make_resolver(robot, config, kind="qp", pairs=pairs)
    assert resolver._features.primitive is not None
    res = v7.simulate(robot, resolver, scenario, config=config, q0=q0)
    assert res.summary["relaxed_ticks"] > 0 and res.summary["fallback_ticks"] == 0
    worst = coal_clearance(robot, pairs, res.log["q"][::5])
    assert worst >= SAFETY - 1e-3, worst


def test_a_sphere_centred_in_a_link_sphere_gets_the_shapes_own_axis_as_its_normal(panda):
    """A sphere against a sphere is computed in the world (no shape frame): where the
    obstacle's centre is the link sphere's, the distance is −(r + r_o) and the normal,
    from the obstacle to the link, −R_g e_z with R_g the shape's placement (pinocchio's
    oMg), as on the general path; the link's witness pg − r n."""
    robot, pairs, q0, _ = panda
    prim = primitive_set(robot, pairs)
    gm = robot.geometry_model
    sphere = gm.getGeometryId("sphere")
    nv, k = robot.nv, len(pairs)
    kin = robot.fork()
    kin.update(q0)
    _, shapes, _ = S.unpack(prim.packed)
    checked = 0
    for j, pr in enumerate(pairs):
        if int(shapes[j, S.S_KIND]) != S.SHAPE_SPHERE:
            continue
        cp = gm.collisionPairs[pr.pair_index]
        link = cp.first if cp.second == pr.obstacle_id else cp.second
        placement = kin.geometry_data.oMg[link]
        prim.move(sphere, placement.translation.copy(), np.zeros(3))
        FE, feat = np.zeros((k, 1 + 2 * nv)), np.zeros((k, K.FEAT_COLS))
        S.primitive_features(q0, prim.packed, FE, feat, np.zeros((k, 4)), np.zeros(K.link_state_size(nv)))
        r, r_o = shapes[j, S.S_DIM], float(gm.geometryObjects[sphere].geometry.radius)
        normal = -placement.rotation[:, 2]
        np.testing.assert_allclose(FE[j, 0], -(r + r_o), atol=1e-12)
        np.testing.assert_allclose(feat[j, 6:9], normal, atol=1e-12)
        np.testing.assert_allclose(feat[j, 0:3], placement.translation - r * normal, atol=1e-12)
        np.testing.assert_allclose(feat[j, 3:6], placement.translation + r_o * normal, atol=1e-12)
        checked += 1
    assert checked >= 10


def test_the_broad_phase_skips_only_pairs_whose_damper_row_cannot_bind(panda):
    """Random postures, sphere positions and sphere velocities: every pair the broad
    phase skips has d ≥ d_max (C_CA = 0) and a true damper row that no q̇ within the
    speed limits makes bind (Σ_k v_max,k |G_k| ≤ h); every pair it keeps has the same
    features as without it; and it skips some."""
    robot, pairs, _, _ = panda
    config = v7.Config()
    resolver = v7.make_resolver(robot, config, kind="qp", pairs=pairs)
    on = resolver._features.primitive
    off = primitive_set(robot, pairs)
    assert on is not None and off is not None and on.packed[0, S.H_GAIN] > 0.0 == off.packed[0, S.H_GAIN]
    gain, safety, d_max = resolver.damper.gain, resolver.damper.safety, 0.15
    nv, k = robot.nv, len(pairs)
    sphere = robot.geometry_model.getGeometryId("sphere")
    rng = np.random.default_rng(3)
    links = [g for g, obj in enumerate(robot.geometry_model.geometryObjects) if obj.parentJoint > 0]
    kin = robot.fork()
    skipped = kept = 0
    for n in range(400):
        q = rng.uniform(robot.q_min, robot.q_max)
        velocity = rng.uniform(-1.0, 1.0, 3) * (0.1 if n % 2 else 1.0)
        if n % 2:  # half of them within d_max of a link (the base's too) and slow
            kin.update(q)
            u = rng.normal(size=3)
            centre = kin.geometry_data.oMg[int(rng.choice(links))].translation + rng.uniform(0.1, 0.25) * u / np.linalg.norm(u)
        else:
            centre = rng.uniform((-0.8, -0.8, 0.0), (0.8, 0.8, 1.2))
        out = []
        for prim in (on, off):
            prim.move(sphere, centre, velocity)
            FE, feat = np.zeros((k, 1 + 2 * nv)), np.zeros((k, K.FEAT_COLS))
            S.primitive_features(q, prim.packed, FE, feat, np.zeros((k, 4)), np.zeros(K.link_state_size(nv)))
            out.append((FE, feat))
        (fe_on, feat_on), (fe_off, feat_off) = out
        np.testing.assert_array_equal(fe_on[:, 0], fe_off[:, 0])  # distances always
        np.testing.assert_array_equal(feat_on, feat_off)
        for j in range(k):
            if np.any(fe_on[j, 1:] != 0.0):
                np.testing.assert_array_equal(fe_on[j], fe_off[j])
                kept += 1
                continue
            skipped += 1
            d, rate = fe_off[j, 0], fe_off[j, 1 + nv:]
            h = gain * (d - safety) + feat_off[j, K.F_DRIFT]  # the row −rate·q̇ ≤ h
            assert d >= d_max and float(np.abs(rate) @ robot.v_max) <= h + 1e-12, (j, d, h)
    assert skipped > 100 and kept > 100, (skipped, kept)


def test_the_broad_phase_leaves_q_dot_as_it_was(panda):
    """panda_obstacle_demo's run with the broad phase on (the default) and off: the same
    q̇ to 1e-9 on every tick."""
    robot, pairs, q0, scenario = panda
    config = v7.Config()
    fast = v7.make_resolver(robot, config, kind="qp", pairs=pairs)
    full = v7.make_resolver(robot, config, kind="qp", pairs=pairs)
    full._features.primitive.broad_phase(0.0, 0.0, 0.0)
    a = v7.simulate(robot, fast, scenario, config=config, q0=q0)
    b = v7.simulate(robot, full, scenario, config=config, q0=q0)
    assert np.abs(a.log["qdot"] - b.log["qdot"]).max() <= 1e-9
    with pytest.raises(v7.InputError, match="broad_phase"):
        full._features.primitive.broad_phase(-1.0, 0.05, 0.15)


def test_the_broad_phase_keeps_every_pair_c_ca_sees(panda):
    """The rule's second half on its own: with every shape's speed bound set to 0 (shapes
    that barely move, as near a base joint's axis) a pair is skipped exactly where
    d ≥ d_max and gain (d − d_s) ≥ |v_o| — never inside d_max, where C_CA > 0 and its
    Jacobian enters q̇₀."""
    robot, pairs, _, _ = panda
    prim = primitive_set(robot, pairs)
    gain, safety, d_max = 5.0, 0.05, 0.15
    prim.broad_phase(gain, safety, d_max)
    first = 1 + int(prim.packed[0, 0])
    prim.packed[first:first + len(pairs), S.S_SPEED] = 0.0
    nv, k = robot.nv, len(pairs)
    sphere = robot.geometry_model.getGeometryId("sphere")
    rng = np.random.default_rng(4)
    inside = 0
    for _ in range(200):
        q = rng.uniform(robot.q_min, robot.q_max)
        velocity = rng.uniform(-0.3, 0.3, 3)
        prim.move(sphere, rng.uniform((-0.6, -0.6, 0.1), (0.6, 0.6, 1.0)), velocity)
        FE = np.zeros((k, 1 + 2 * nv))
        S.primitive_features(q, prim.packed, FE, np.zeros((k, K.FEAT_COLS)), np.zeros((k, 4)), np.zeros(K.link_state_size(nv)))
        d = FE[:, 0]
        skipped = np.all(FE[:, 1:] == 0.0, axis=1)
        expected = (d >= d_max) & (gain * (d - safety) >= np.linalg.norm(velocity))
        np.testing.assert_array_equal(skipped, expected)
        inside += int(((d < d_max) & (gain * (d - safety) >= np.linalg.norm(velocity))).sum())
    assert inside > 20  # pairs the speed rule alone would have skipped


@pytest.mark.parametrize("arm", ["panda", "vishard7 tracked"])
def test_the_tick_places_one_chain_once_for_the_jacobian_and_the_features(panda, robot, arm):
    """Where the primitive pairs' chain is the task Jacobian's (header H_TASK_CHAIN), the
    compiled tick computes their features from the Jacobian's placements: the features
    are bit for bit those of the features kernel alone, the Jacobian pinocchio's, on
    every tick of a moving run."""
    if arm == "panda":
        arm_robot, pairs, q, _ = panda
        resolver = v7.make_resolver(arm_robot, v7.Config(), kind="qp", pairs=pairs)
        twist = np.array((0.0, 0.05, 0.0, 0.0, 0.0, 0.1))
        obstacles = None
    else:
        arm_robot = robot
        resolver = v7.make_resolver(robot, v7.Config.from_dict({"operator": {"model": "tracked"}}))
        q = robot.posture_from_handle((0.45, 0.1), 0.3)
        twist = np.array((0.0, 0.05, 0.0, 0.0, 0.0, 0.2))
        points = np.array([[0.75, 0.05, 1.05], [0.55, 0.25, 0.80], [0.45, 0.1, 0.78]])
        obstacles = {"operator": (points, np.zeros((3, 3)))}
    fs = resolver._features
    assert fs.primitive.packed[0, S.H_TASK_CHAIN] == 1.0
    kin = arm_robot.fork()
    for _ in range(40):
        out = resolver.step(q, twist, obstacles)
        FE, feat = fs.FE.copy(), fs.feat.copy()
        K.features(q, fs.kinds, fs.params, fs.offsets, fs.FE, fs.feat, fs.aux, fs.link4)
        assert np.array_equal(FE, fs.FE) and np.array_equal(feat, fs.feat)
        kin.update(q)
        np.testing.assert_allclose(resolver._jac6, kin.jacobian(), atol=1e-12)
        q = q + 1e-3 * out.qdot
