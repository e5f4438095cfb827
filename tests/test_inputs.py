"""Bad arrays are refused with a message that names the argument."""

from __future__ import annotations

import math

import numpy as np
import pytest

import vishard7_qp as v7
from vishard7_qp import kernels as K


def _read_only(a):
    """A read-only float64 copy of ``a``."""
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


@pytest.fixture(scope="module")
def resolver(robot):
    return v7.make_resolver(robot, kind="gp")


@pytest.fixture(scope="module")
def q0(robot):
    return robot.posture_from_handle((0.3, 0.0), -1.5)


@pytest.mark.parametrize("q, fragment", [
    (np.full(7, np.nan), "non-finite entries at indices [0, 1, 2, 3, 4, 5, 6]"),
    (np.array([0, 0, np.inf, 0, 0, 1.5, 0]), "non-finite entries at indices [2]"),
    (np.zeros(6), "expected shape (7,), got (6,)"),
    (np.zeros((7, 1)), "expected shape (7,), got (7, 1)"),
    ("abc", "cannot be read as a float array"),
])
def test_bad_q(resolver, q, fragment):
    with pytest.raises(v7.InputError) as info:
        resolver.step(q, np.zeros(6))
    assert info.value.name == "q"
    assert fragment in str(info.value)


@pytest.mark.parametrize("twist, fragment", [
    (np.array([0, 0, 0, np.nan, 0, 0]), "non-finite entries at indices [3]"),
    (np.zeros(7), "expected shape (6,), got (7,)"),
    ([1.0, 2.0], "expected shape (6,), got (2,)"),
])
def test_bad_twist(resolver, q0, twist, fragment):
    with pytest.raises(v7.InputError) as info:
        resolver.step(q0, twist)
    assert info.value.name == "twist"
    assert fragment in str(info.value)


@pytest.mark.parametrize("kind", ["gp", "qp"])
@pytest.mark.parametrize("twist", [
    [1e308, 1e308, 0, 0, 0, 0],  # the sum of the entries overflows to inf
    [1e200, 0, 0, 0, 0, 0],
    [0, 0, 0, 0, 0, -2e6],
])
def test_overflowing_twist_is_refused(robot, q0, kind, twist):
    resolver = v7.make_resolver(robot, kind=kind)
    with pytest.raises(v7.InputError, match=r"exceed 1e\+06 in magnitude") as info:
        resolver.step(q0, np.array(twist))
    assert info.value.name == "twist"


@pytest.mark.parametrize("kind", ["gp", "qp"])
def test_overflowing_posture_is_refused(robot, kind):
    resolver = v7.make_resolver(robot, kind=kind)
    with pytest.raises(v7.InputError, match="exceed") as info:
        resolver.step(np.array([0, 1e308, 0, 0, 0, 1.5, 0]), np.zeros(6))
    assert info.value.name == "q"


@pytest.mark.parametrize("kind", ["gp", "qp"])
def test_input_the_compiled_tick_refuses_always_raises(robot, q0, kind, monkeypatch):
    """Where the compiled tick refuses q or twist, the resolver raises even if its own
    Python check were to let them through (two checks apart once let gp return the last
    tick's q̇ with status "ok")."""
    resolver = v7.make_resolver(robot, kind=kind)
    resolver.step(q0, np.zeros(6))
    monkeypatch.setattr(resolver, "_check", lambda q, twist: None)
    with pytest.raises(v7.InputError, match="refused by the compiled tick"):
        resolver.step(q0, np.array([0.0, 0.0, 0.0, 0.0, 0.0, 5e6]))


@pytest.mark.parametrize("kind", ["gp-sa", "gp", "qp"])
@pytest.mark.parametrize("model", ["clearance", "paper"])
def test_handle_on_the_shoulder_gives_finite_velocities(robot, kind, model):
    """The arm's direction is undefined with the hand on the shoulder P_op (0.70, 0)."""
    config = v7.Config().with_overrides(geometry={"model": model})
    resolver = v7.make_resolver(robot, config, kind=kind)
    q = robot.posture_from_handle((0.70, 0.0), 0.3)
    rng = np.random.default_rng(3)
    for twist in [np.zeros(6)] + [0.2 * rng.normal(size=6) for _ in range(5)]:
        out = resolver.step(q, twist)
        assert np.all(np.isfinite(out.qdot)), out.detail
        assert all(np.isfinite(out.distances))


def test_lists_are_accepted(resolver, q0):
    out = resolver.step(q0.tolist(), [0.0] * 6)
    assert np.all(np.isfinite(out.qdot))


def test_unknown_scenario_lists_names():
    with pytest.raises(v7.UnknownNameError, match="unknown scenario 'nope'.*man_machine_yaw"):
        v7.scenarios.get("nope")


def test_unreachable_start_posture(robot):
    with pytest.raises(v7.InputError, match="out of reach"):
        robot.posture_from_handle((2.0, 0.0), 0.0)


def test_errors_share_one_root():
    for cls in (v7.ConfigError, v7.InputError, v7.UnknownNameError, v7.UnknownSolverError, v7.ModelError):
        assert issubclass(cls, v7.Vishard7QPError) and issubclass(cls, ValueError)


def test_bad_parameters_of_helpers_are_library_errors(robot):
    """A profile of no duration, a sphere of no radius: InputError (a Vishard7QPError)
    naming the argument, not a bare ValueError."""
    from vishard7_qp.scenarios import Profile

    with pytest.raises(v7.InputError, match="duration: must be > 0 s"):
        Profile(amount=0.1, duration=0.0)
    from vishard7_qp.arms.panda import load_panda
    from vishard7_qp.distances.coal import add_sphere_obstacle

    panda = load_panda()

    with pytest.raises(v7.InputError, match="radius: must be > 0 m"):
        add_sphere_obstacle(panda, "ball", (0.5, 0.0, 0.4), 0.0)


@pytest.mark.parametrize("kind", ["gp", "qp"])
def test_any_array_the_caller_passes_gives_the_same_tick_and_compiles_nothing(robot, q0, kind):
    """``step`` gives the caller's float64 arrays to the compiled tick as they are; any
    other (a list, read-only, strided, of ints) is checked and copied first: the same q̇
    either way, no version of the tick compiled in the loop, and the caller's arrays
    neither written nor kept."""
    twist = np.array([0.0, 0.05, 0.0, 0.0, 0.0, -0.3])
    expected = v7.make_resolver(robot, kind=kind).step(q0, twist).qdot.copy()

    variants = {"list": lambda a: list(a), "read-only": _read_only, "strided": lambda a: np.repeat(a, 2)[::2],
                "ints": lambda a: np.round(a).astype(int) if a is twist else a}
    for name, make in variants.items():
        resolver = v7.make_resolver(robot, kind=kind)
        compiled = (len(K.run_tick.overloads), len(K.run_tick_strict.overloads))
        out = resolver.step(make(q0), make(twist))
        want = expected if name != "ints" else v7.make_resolver(robot, kind=kind).step(q0, np.zeros(6)).qdot
        assert np.array_equal(out.qdot, want), name
        assert (len(K.run_tick.overloads), len(K.run_tick_strict.overloads)) == compiled, name
    resolver = v7.make_resolver(robot, kind=kind)
    q, tw = q0.copy(), twist.copy()
    out = resolver.step(q, tw)
    assert np.array_equal(q, q0) and np.array_equal(tw, twist)  # not written
    q[:], tw[:] = 0.0, 9.0
    assert np.array_equal(out.qdot, expected)
    if kind == "qp":  # made when read, from the resolver's own copy of the tick's twist
        assert np.array_equal(resolver.last_problem.b, twist)


def test_any_shoulder_state_gives_the_same_tick_and_compiles_nothing(robot, q0):
    """The moving shoulder's hot path (one compiled call checks its shapes and entries
    and writes the pair parameters): float64 vectors of 2 or 3 entries take it; a list, a
    read-only, strided or int array is checked and converted in Python — the same q̇
    either way and no version of the shoulder's kernel compiled in the loop; a wrong
    shape or a non-finite entry is still refused by name and keeps nothing."""
    twist = np.array([0.0, 0.05, 0.0, 0.0, 0.0, -0.3])
    pos, vel = np.array([0.62, 0.05]), np.array([-0.3, 0.1])
    expected = v7.make_resolver(robot).step(q0, twist, {"shoulder": (pos, vel)}).qdot.copy()

    variants = {"float64": lambda a: a.copy(), "3-D": lambda a: np.append(a, 0.4), "list": lambda a: list(a),
                "read-only": _read_only, "strided": lambda a: np.repeat(a, 2)[::2]}
    for name, make in variants.items():
        resolver = v7.make_resolver(robot)
        compiled = (len(K.put_shoulder.overloads), len(K.put_shoulder_strict.overloads))
        out = resolver.step(q0, twist, {"shoulder": (make(pos), make(vel))})
        assert np.array_equal(out.qdot, expected), name  # (z is not used by the planar arm)
        assert (len(K.put_shoulder.overloads), len(K.put_shoulder_strict.overloads)) == compiled, name
    ints = v7.make_resolver(robot).step(q0, twist, {"shoulder": (np.array([1, 0]), np.array([0, 0]))}).qdot
    assert np.array_equal(ints, v7.make_resolver(robot).step(q0, twist, {"shoulder": (np.array([1.0, 0.0]),
                                                                                      np.zeros(2))}).qdot)
    resolver = v7.make_resolver(robot)
    resolver.step(q0, twist, {"shoulder": (pos, vel)})
    kept = resolver._params.copy()
    for bad, match in (((np.zeros(4), np.zeros(4)), "shoulder"), ((pos, np.zeros(3)), "shoulder"),
                       ((np.array([np.nan, 0.0]), vel), "shoulder")):
        with pytest.raises(v7.InputError, match=match):
            resolver.step(q0, twist, {"shoulder": bad})
        assert np.array_equal(resolver._params, kept)  # nothing written


@pytest.mark.parametrize("law", ["palm_to_head", "fixed"])
def test_an_estimated_arm_is_placed_by_the_tick_and_refused_input_places_nothing(robot, q0, law):
    """An estimated arm is placed inside the compiled tick, after it has checked q and
    the twist (``kernels.limbs.place_estimates``): float64 arrays of the right length
    take the hot path; a list, a read-only, strided or int array the checked one — the
    same q̇ and the same limbs either way, no version of the tick compiled in the loop;
    a non-finite or wrong-length q or twist is refused by name with nothing placed."""
    config = v7.Config.from_dict({"operator": {"model": "estimated", "swivel_law": law}})
    twist = np.array([0.0, 0.05, 0.0, 0.0, 0.0, -0.3])
    shoulder = {"shoulder": (np.array([0.68, 0.02, 0.35]), np.array([-0.1, 0.05, 0.0]))}

    def run(q, tw):
        resolver = v7.make_resolver(robot, config)
        resolver.step(q0, twist, shoulder)  # a last q̇: the hand's velocity enters the placement
        return resolver, resolver.step(q, tw, shoulder)

    hot, expected = run(q0, twist)
    assert hot._hot and all(row is not None for _, row in hot._estimated)  # placed by the tick
    limbs = hot._features.primitive.packed.copy()

    variants = {"list": lambda a: list(a), "read-only": _read_only, "strided": lambda a: np.repeat(a, 2)[::2]}
    for name, make in variants.items():
        compiled = len(K.run_tick_strict.overloads), len(K.run_tick.overloads)
        resolver, out = run(make(q0), make(twist))
        assert np.array_equal(out.qdot, expected.qdot), name
        assert np.array_equal(resolver._features.primitive.packed, limbs, equal_nan=True), name  # (NaN: no head)
        assert (len(K.run_tick_strict.overloads), len(K.run_tick.overloads)) == compiled, name
    bad_q, bad_twist = q0.copy(), twist.copy()
    bad_q[2], bad_twist[4] = np.nan, np.inf
    for q, tw, match in ((bad_q, twist, "q"), (q0, bad_twist, "twist"), (q0[:6], twist, "q"), (q0, twist[:5], "twist")):
        resolver = v7.make_resolver(robot, config)
        resolver.step(q0, twist, shoulder)
        kept = resolver._features.primitive.packed.copy()
        with pytest.raises(v7.InputError, match=match):
            resolver.step(q, tw)
        assert np.array_equal(resolver._features.primitive.packed, kept, equal_nan=True)  # nothing placed


@pytest.mark.parametrize("kind", ["gp", "qp"])
def test_a_float64_array_takes_no_python_copy(robot, q0, kind, monkeypatch):
    """The hot path: float64 arrays of the right length reach the compiled tick as they
    are (it checks and copies them itself), without the Python copy into the resolver's
    buffer — made unusable here, so that the copy would raise; a wrong array still gets
    the Python checks."""
    resolver = v7.make_resolver(robot, kind=kind)
    twist = np.array([0.0, 0.05, 0.0, 0.0, 0.0, -0.3])
    expected = v7.make_resolver(robot, kind=kind).step(q0, twist).qdot
    with monkeypatch.context() as m:
        m.setattr(resolver, "_q", np.empty(0))
        assert np.array_equal(resolver.step(q0, twist).qdot, expected)
        with pytest.raises(ValueError):  # (the check that the copy is reached otherwise)
            resolver.step(q0.tolist(), twist)
    with pytest.raises(v7.InputError, match="expected shape"):
        resolver.step(q0[:6], twist)


_OPERATOR_MODELS = {
    "planar": ({}, "shoulder2"),
    "tracked, 1 arm": ({"operator": {"model": "tracked"}}, 3),
    "tracked, 2 arms + torso": ({"operator": {"model": "tracked", "arms": 2}}, 6),
    "estimated": ({"operator": {"model": "estimated"}}, "shoulder3"),
    "estimated, fixed swivel": ({"operator": {"model": "estimated", "swivel_law": "fixed"}}, "shoulder3"),
}


@pytest.mark.parametrize("kind", ["qp", "gp"])
@pytest.mark.parametrize("model", list(_OPERATOR_MODELS))
def test_a_moving_operator_is_the_same_on_the_fast_and_the_checked_path(robot, model, kind):
    """Every operator model, its obstacles moving on every step: float64 arrays (the
    compiled fast paths of the shoulder and the keypoints) and lists (the checked path)
    give the same q̇ and distances on every tick, bit for bit, and both follow the
    motion (a fast path that kept the first state alone would still pass the first tick)."""
    from vishard7_qp.distances.limbs import ArmEstimate

    cfg, what = _OPERATOR_MODELS[model]
    config = v7.Config.from_dict(cfg)
    q0 = robot.posture_from_handle((0.42, 0.05), 0.4)
    est = ArmEstimate()
    hand = robot.closed_form_handle_position(q0)

    def obstacles(k, make):
        shoulder = np.array((0.72 - 0.004 * k, 0.01 * math.sin(0.3 * k), hand[2] + 0.35))
        v = np.array((-4.0, 3.0 * math.cos(0.3 * k), 0.0))
        if isinstance(what, str):
            n = int(what[-1])
            return {"shoulder": (make(shoulder[:n]), make(v[:n]))}
        est.shoulder[:], est.shoulder_velocity[:] = shoulder, v
        points, vels = est.keypoints(hand, np.zeros(3))
        if what == 6:  # the other arm 38 cm beside, the same motion
            points = np.vstack([points, points + (0.0, 0.38, 0.0)])
            vels = np.vstack([vels, vels])
        return {"operator": (make(points), make(vels))}

    logs = []
    for make in (lambda a: np.ascontiguousarray(a, dtype=float), lambda a: np.asarray(a).tolist()):
        resolver = v7.make_resolver(robot, config, kind=kind)
        q, log = q0.copy(), []
        for k in range(30):
            out = resolver.step(q, np.array([0.0, 0.05, 0.0, 0.0, 0.0, -0.3]), obstacles(k, make))
            log.append(np.concatenate([out.qdot, out.distances]))
            q = q + resolver.dt * out.qdot
        logs.append(np.array(log))
    np.testing.assert_array_equal(logs[0], logs[1])
    n = robot.nv
    assert not np.array_equal(logs[0][1, n:], logs[0][-1, n:])  # the distances followed the motion
