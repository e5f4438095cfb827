"""The paper's simulations (docs/results.md, "The paper's three scenarios") and random handle motions.

A :class:`Scenario` gives the start posture (handle position P_EE, link-4 heading θ)
and the reference pose of the handle over time: a rotation about a fixed axis through
the handle (VISHARD7's: the vertical, a yaw) and/or a translation along a fixed direction
(planar for VISHARD7, any in 3-D for another robot), each a :class:`Profile` of time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError, UnknownNameError

__all__ = ["Profile", "Scenario", "Reference", "get", "names", "arm_names", "all_scenarios", "paper_scenarios", "random_scenario",
           "random_shoulder_motion", "random_moving_operator", "MOVING_TARGETS"]


@dataclass(frozen=True)
class Profile:
    """A scalar motion starting at 0: quintic rest-to-rest (``"quintic"``) over
    ``duration`` seconds to ``amount``, or constant rate (``"ramp"``) of
    ``amount / duration`` for ``duration`` seconds; held afterwards. ``start`` delays it [s]."""

    amount: float = 0.0
    duration: float = 1.0
    shape: str = "quintic"
    start: float = 0.0

    def __post_init__(self) -> None:
        if self.shape not in ("quintic", "ramp"):
            raise UnknownNameError("profile shape", self.shape, ("quintic", "ramp"))
        if not self.duration > 0.0:
            raise InputError("duration", f"must be > 0 s, got {self.duration!r}")

    def at(self, t: float) -> tuple[float, float]:
        """(value, rate) at time t [s]."""
        tau = (t - self.start) / self.duration
        if tau < 0.0:
            return 0.0, 0.0
        if tau >= 1.0:
            return self.amount, 0.0
        if self.shape == "ramp":
            return self.amount * tau, self.amount / self.duration
        s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)
        ds = 30.0 * tau * tau * (1.0 - tau) ** 2 / self.duration
        return self.amount * s, self.amount * ds


@dataclass(frozen=True, slots=True)
class Reference:
    """Reference handle pose and twist at one instant (base frame).

    Attributes:
        position: [m] (3,). rotation: (3, 3). linear: [m/s] (3,). angular: [rad/s] (3,).
    """

    position: np.ndarray
    rotation: np.ndarray
    linear: np.ndarray
    angular: np.ndarray


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)))


def _rot(axis: tuple[float, float, float], a: float) -> np.ndarray:
    """Rotation by ``a`` [rad] about the unit ``axis`` (Rodrigues)."""
    if axis == (0.0, 0.0, 1.0):
        return _rot_z(a)
    x, y, z = axis
    c, s = math.cos(a), math.sin(a)
    t = 1.0 - c
    return np.array(((c + t * x * x, t * x * y - s * z, t * x * z + s * y),
                     (t * x * y + s * z, c + t * y * y, t * y * z - s * x),
                     (t * x * z - s * y, t * y * z + s * x, c + t * z * z)))


#: The share of an arm's length (upper arm + forearm) a scenario's wrist reaches at most.
REACH_SHARE = 0.9


@dataclass(frozen=True)
class OperatorMotion:
    """The operator's two arms in 3-D over time: the keypoints a tracker would give
    (docs/operator.md), rows shoulder, elbow, wrist of the arm that holds the handle,
    then the other arm's.

    The holding shoulder starts ``shoulder_height`` [m] above the handle at the
    scenario's shoulder (P_op plus ``Scenario.shoulder_offset``, and its motion), and
    leans by ``lean.at(t)[0] * lean_direction`` [m] (x, y, z); the holding wrist is
    ``hand_length`` from the handle towards the shoulder, the elbow on its circle at
    swivel ``swivel + swing.at(t)[0]`` [rad] (0: towards down-and-out, (0, 0, −1) minus
    the other shoulder's side, over √2) plus waves (amplitude [rad], angular
    frequency [rad/s], phase [rad]: amplitude (sin(ω t + φ) − sin φ)). The other shoulder
    is ``shoulder_width`` beside the first along ``other_side`` (x, y), the other hand
    at rest below it (``rest``, relative to its shoulder) and reaching by
    ``reach.at(t)[0]`` (0 to 1) of the way to ``reach_target`` [m] (base frame; its
    elbow at swivel ``other_swivel``). No wrist is farther than REACH_SHARE of the arm's
    length from its shoulder: near full stretch the elbow's circle shrinks and the elbow
    would race (twice the stretch's rate at 97 %); beyond, the holding shoulder steps
    after the handle and the other hand stops short.
    """

    shoulder_height: float = 0.35
    upper: float = 0.30
    fore: float = 0.27
    hand_length: float = 0.08
    swivel: float = 0.35
    swing: Profile = field(default_factory=lambda: Profile(0.0))
    swing_waves: tuple[tuple[float, float, float], ...] = ()
    lean_direction: tuple[float, float, float] = (0.0, 0.0, 0.0)
    lean: Profile = field(default_factory=lambda: Profile(0.0))
    shoulder_width: float = 0.38
    other_side: tuple[float, float] = (0.0, 1.0)
    rest: tuple[float, float, float] = (-0.10, 0.0, -0.52)
    reach_target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    reach: Profile = field(default_factory=lambda: Profile(0.0))
    other_swivel: float = 0.35

    def swivel_at(self, t: float) -> float:
        """The holding elbow's swivel [rad] at time t [s]: ``swivel``, the swing and the
        waves."""
        return self.swivel + self.swing.at(t)[0] + sum(
            a * (math.sin(w * t + ph) - math.sin(ph)) for a, w, ph in self.swing_waves)

    def _points(self, t: float, hand: np.ndarray, shoulder_xy: np.ndarray, hand_z0: float,
                out: np.ndarray) -> None:
        from .kernels.limbs import elbow_position

        lean, _ = self.lean.at(t)
        s = np.array((shoulder_xy[0], shoulder_xy[1], hand_z0 + self.shoulder_height)) + lean * np.array(
            self.lean_direction)
        swivel = self.swivel_at(t)
        to_s = s - hand
        dist = float(np.linalg.norm(to_s))
        wrist = hand + (self.hand_length / dist) * to_s if dist > self.hand_length else hand.copy()
        reach = REACH_SHARE * (self.upper + self.fore)
        to_s = s - wrist
        dist = float(np.linalg.norm(to_s))
        if dist > reach:  # the handle out of the arm's easy reach: the operator steps after it
            s = wrist + (reach / dist) * to_s
        side = np.array((self.other_side[0], self.other_side[1], 0.0))
        side /= max(float(np.linalg.norm(side)), 1e-12)
        # swivel 0: the elbow down and out (away from the other shoulder), a reference no
        # arm that holds a handle in front of the body points along
        down = np.array((0.0, 0.0, -1.0))
        ref = (down - side) / math.sqrt(2.0)
        out[0], out[2] = s, wrist
        elbow_position(s, wrist, self.upper, self.fore, swivel, ref, out[1])
        s2 = s + self.shoulder_width * side
        rest = s2 + np.array(self.rest)
        w2 = rest + self.reach.at(t)[0] * (np.array(self.reach_target) - rest)
        to_w = w2 - s2
        dist = float(np.linalg.norm(to_w))
        if dist > reach:  # a target beyond easy reach: the hand stops short of it
            w2 = s2 + (reach / dist) * to_w
        out[3], out[5] = s2, w2
        # the other arm's swivel turns the other way (its mirror image)
        elbow_position(s2, w2, self.upper, self.fore, -self.other_swivel, (down + side) / math.sqrt(2.0), out[4])

    def keypoints(self, t: float, hand: np.ndarray, hand_velocity: np.ndarray, shoulder_xy: np.ndarray,
                  shoulder_velocity: np.ndarray, hand_z0: float) -> tuple[np.ndarray, np.ndarray]:
        """(points, velocities) (6, 3) [m, m/s] at time t [s], the handle at ``hand`` moving
        at ``hand_velocity``, the scenario's shoulder at ``shoulder_xy`` (x, y) moving at
        ``shoulder_velocity``, the handle's height at t = 0 ``hand_z0``; velocities by
        central differences over 1 ms."""
        points, a, b = np.empty((6, 3)), np.empty((6, 3)), np.empty((6, 3))
        self._points(t, hand, shoulder_xy, hand_z0, points)
        h = 5e-4
        self._points(t + h, hand + h * hand_velocity, shoulder_xy + h * shoulder_velocity, hand_z0, a)
        self._points(t - h, hand - h * hand_velocity, shoulder_xy - h * shoulder_velocity, hand_z0, b)
        return points, (a - b) / (2.0 * h)


#: Keypoint names of an operator track's columns (``<name>_x``, ``_y``, ``_z``), in order.
TRACK_KEYPOINTS = ("shoulder", "elbow", "wrist", "other_shoulder", "other_elbow", "other_wrist")


@dataclass(frozen=True)
class OperatorTrack:
    """Recorded keypoints of the operator (a motion-capture or IMU track), replayed at
    the control rate: positions interpolated linearly between frames, velocities the
    frames' finite differences (constant between two frames), the first frame held
    before it and the last after it (velocity 0).

    Attributes:
        times: (N,) strictly increasing time stamps [s], N >= 2.
        points: (N, k, 3) keypoints [m] in the base frame, k = 3 (the holding arm's
            shoulder, elbow, wrist) or 6 (and the other arm's).
    """

    times: np.ndarray
    points: np.ndarray

    def __post_init__(self) -> None:
        t, p = np.asarray(self.times, dtype=float), np.asarray(self.points, dtype=float)
        if t.ndim != 1 or t.shape[0] < 2 or not np.all(np.isfinite(t)) or not np.all(np.diff(t) > 0.0):
            raise InputError("operator track times", "expected at least 2 finite, strictly increasing stamps [s]")
        if p.shape not in ((t.shape[0], 3, 3), (t.shape[0], 6, 3)) or not np.all(np.isfinite(p)):
            raise InputError("operator track points", f"got shape {p.shape}; allowed: ({t.shape[0]}, 3 or 6, 3), "
                                                      "finite [m]")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "points", p)

    @classmethod
    def from_csv(cls, path: str | Path) -> OperatorTrack:
        """A track from a CSV file: a header ``t`` then ``<keypoint>_x, _y, _z`` for the
        first 3 or all 6 of :data:`TRACK_KEYPOINTS` in that order; one row per frame;
        lines starting with ``#`` are comments."""
        import csv

        try:
            with Path(path).open(newline="") as fh:
                rows = list(csv.reader(line for line in fh if not line.lstrip().startswith("#")))
        except OSError as exc:
            raise InputError(f"operator track {path}", f"cannot be read ({exc.strerror})") from None
        if not rows:
            raise InputError(f"operator track {path}", "is empty")
        header = [h.strip() for h in rows[0]]
        for k in (3, 6):
            want = ["t"] + [f"{n}_{a}" for n in TRACK_KEYPOINTS[:k] for a in "xyz"]
            if header == want:
                break
        else:
            raise InputError(f"operator track {path}", f"header {header!r}; allowed: "
                             f"{['t'] + [f'{n}_{a}' for n in TRACK_KEYPOINTS[:3] for a in 'xyz']} or the same for "
                             "all 6 keypoints")
        try:
            data = np.array([[float(v) for v in r] for r in rows[1:] if r], dtype=float)
        except ValueError as exc:
            raise InputError(f"operator track {path}", f"a value is not a number ({exc})") from None
        if data.ndim != 2 or data.shape[1] != len(header):
            raise InputError(f"operator track {path}", f"every row needs {len(header)} values")
        return cls(data[:, 0], data[:, 1:].reshape(data.shape[0], k, 3))

    def keypoints(self, t: float, *_ignored: object) -> tuple[np.ndarray, np.ndarray]:
        """(points, velocities) (k, 3) at time t [s] (the handle's and shoulder's
        arguments of :meth:`OperatorMotion.keypoints` are not used: the track is what it is)."""
        times = self.times
        if t <= times[0]:
            return self.points[0].copy(), np.zeros_like(self.points[0])
        if t >= times[-1]:
            return self.points[-1].copy(), np.zeros_like(self.points[-1])
        i = int(np.searchsorted(times, t, side="right")) - 1
        span = times[i + 1] - times[i]
        a = (t - times[i]) / span
        return (1.0 - a) * self.points[i] + a * self.points[i + 1], (self.points[i + 1] - self.points[i]) / span


@dataclass(frozen=True)
class Scenario:
    """A start posture and a reference handle motion.

    Attributes:
        name: Identifier used by the CLI.
        description: One line for listings.
        start_handle: Planar handle position P_EE at t = 0 [m].
        start_heading: Heading θ of link 4 at t = 0 [rad].
        duration: Simulated time [s].
        yaw: Rotation of the handle [rad] over time about ``rotation_axis`` through it
            (default the vertical: a yaw).
        translation_direction: The handle moves by ``translation_profile.at(t)[0] *
            translation_direction`` [m]: (x, y) in the horizontal plane, or (x, y, z).
        translation_profile: The translation's profile.
        rotation_axis: Unit axis (x, y, z) of ``yaw`` in the base frame (default (0, 0, 1);
            normalized when made). With a 3-D direction and another axis a scenario is a
            reference pose path in SE(3) for any robot (``simulate(..., q0=...)``).
        pair: The distance pair the scenario is about ("human" or "machine").
        figure: The paper's figures it reproduces.
        shoulder_direction, shoulder_profile: The operator's shoulder moves by
            ``shoulder_profile.at(t)[0] * shoulder_direction`` [m] from where it starts
            (VISHARD7's P_op); :meth:`obstacles` gives its state for ``Resolver.step``.
        shoulder_offset: Where the shoulder starts relative to the robot's P_op [m].
        shoulder_waves: A smooth wandering of the shoulder on top of the above: terms
            (axis 0 = x or 1 = y, amplitude [m], angular frequency [rad/s], phase [rad]),
            each adding amplitude (sin(ω t + φ) − sin φ) to that axis (0 at t = 0).
        operator: The operator's arms in 3-D (:class:`OperatorMotion`, or a recorded
            :class:`OperatorTrack`), for a resolver whose ``[operator]`` model is not
            planar (keypoints, or the 3-D shoulder); a planar resolver gets the same
            shoulder's (x, y). None: the planar operator.
    """

    name: str
    description: str
    start_handle: tuple[float, float]
    start_heading: float
    duration: float
    yaw: Profile = field(default_factory=lambda: Profile(0.0))
    translation_direction: tuple[float, ...] = (0.0, 0.0)
    translation_profile: Profile = field(default_factory=lambda: Profile(0.0))
    pair: str = "machine"
    figure: str = ""
    shoulder_direction: tuple[float, float] = (0.0, 0.0)
    shoulder_profile: Profile = field(default_factory=lambda: Profile(0.0))
    rotation_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    shoulder_offset: tuple[float, float] = (0.0, 0.0)
    shoulder_waves: tuple[tuple[int, float, float, float], ...] = ()
    operator: OperatorMotion | OperatorTrack | None = None

    def __post_init__(self) -> None:
        direction = tuple(float(v) for v in self.translation_direction)
        if len(direction) not in (2, 3) or not all(math.isfinite(v) for v in direction):
            raise InputError("translation_direction", f"got {self.translation_direction!r}; allowed: (x, y) or "
                                                      "(x, y, z), finite [m]")
        axis = tuple(float(v) for v in self.rotation_axis)
        norm = math.sqrt(sum(v * v for v in axis)) if len(axis) == 3 else math.nan
        if not (norm > 0.0 and math.isfinite(norm)):
            raise InputError("rotation_axis", f"got {self.rotation_axis!r}; allowed: a finite non-zero (x, y, z)")
        object.__setattr__(self, "translation_direction", direction)
        object.__setattr__(self, "rotation_axis", axis if norm == 1.0 else tuple(v / norm for v in axis))

    @property
    def moves_shoulder(self) -> bool:
        """True when the operator's shoulder moves in this scenario."""
        if isinstance(self.operator, OperatorTrack):
            return True
        lean = self.operator is not None and self.operator.lean.amount != 0.0 and any(self.operator.lean_direction)
        return lean or bool(self.shoulder_waves) or any(self.shoulder_offset) or (
            self.shoulder_profile.amount != 0.0 and any(self.shoulder_direction))

    def obstacles(self, t: float, shoulder: tuple[float, float]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """{"shoulder": (position [m], velocity [m/s])} at time t [s], the shoulder starting
        at ``shoulder`` (the form ``Resolver.step(obstacles=...)`` takes)."""
        dist, rate = self.shoulder_profile.at(t)
        ux, uy = self.shoulder_direction
        pos = [shoulder[0] + self.shoulder_offset[0] + ux * dist, shoulder[1] + self.shoulder_offset[1] + uy * dist]
        vel = [ux * rate, uy * rate]
        for axis, amplitude, omega, phase in self.shoulder_waves:
            pos[axis] += amplitude * (math.sin(omega * t + phase) - math.sin(phase))
            vel[axis] += amplitude * omega * math.cos(omega * t + phase)
        return {"shoulder": (np.array(pos), np.array(vel))}

    def operator_state(self, t: float, shoulder: tuple[float, float], hand: np.ndarray, hand_velocity: np.ndarray,
                       hand_z0: float) -> tuple[np.ndarray, np.ndarray]:
        """The 3-D operator's keypoints and velocities (6, 3) at time t [s]
        (:class:`OperatorMotion`; its shoulder follows :meth:`obstacles`'s), the handle at
        ``hand`` [m] moving at ``hand_velocity`` [m/s], at height ``hand_z0`` at t = 0."""
        if self.operator is None:
            raise InputError("scenario", f"{self.name!r} has no 3-D operator motion")
        pos, vel = self.obstacles(t, shoulder)["shoulder"]
        return self.operator.keypoints(t, hand, hand_velocity, pos, vel, hand_z0)

    def reference(self, t: float, start_position: np.ndarray, start_rotation: np.ndarray) -> Reference:
        """The reference pose and twist at time t [s] relative to the start pose."""
        psi, dpsi = self.yaw.at(t)
        dist, ddist = self.translation_profile.at(t)
        d = self.translation_direction
        ux, uy, uz = d[0], d[1], (d[2] if len(d) == 3 else 0.0)
        position = start_position + np.array((ux * dist, uy * dist, uz * dist))
        linear = np.array((ux * ddist, uy * ddist, uz * ddist))
        ax, ay, az = self.rotation_axis
        return Reference(position, _rot(self.rotation_axis, psi) @ start_rotation, linear,
                         np.array((ax * dpsi, ay * dpsi, az * dpsi)))


_SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            "man_machine_yaw",
            "yaw of -115 deg near the operator's arm (quintic over 3 s, hold 1 s)",
            (0.30, 0.00), math.radians(-90.0), 4.0,
            yaw=Profile(math.radians(-115.0), 3.0), pair="human", figure="Figs. 12-13",
        ),
        Scenario(
            "machine_machine_yaw",
            "yaw of -90 deg with link 4 sweeping past the column (quintic over 3 s, hold 1 s)",
            (0.20, 0.05), math.radians(60.0), 4.0,
            yaw=Profile(math.radians(-90.0), 3.0), pair="machine", figure="Fig. 14",
        ),
        Scenario(
            "machine_machine_translation",
            "translation at 0.1 m/s along +y past the column for 8 s",
            (0.20, -0.40), math.radians(10.0), 8.0,
            translation_direction=(0.0, 1.0), translation_profile=Profile(0.8, 8.0, "ramp"),
            pair="machine", figure="Figs. 15-19",
        ),
        Scenario(
            "man_machine_step",
            "the operator steps 10 cm towards the device and link 4 at 0.3 m/s (t = 2 s) while yawing -115 deg",
            (0.30, 0.00), math.radians(-90.0), 4.0,
            yaw=Profile(math.radians(-115.0), 3.0), pair="human",
            shoulder_direction=(-0.5, math.sqrt(3.0) / 2.0),
            shoulder_profile=Profile(0.10, 0.10 / 0.3, "ramp", start=2.0),
        ),
        # the operator in 3-D (docs/operator.md): keypoints for a tracked resolver, the
        # 3-D shoulder for an estimated one, its (x, y) for the planar one
        Scenario(
            "operator_lean_in",
            "the operator leans 12 cm in and down towards link 4 at up to 0.23 m/s (t = 1 s) while yawing -60 deg",
            (0.30, 0.00), math.radians(-90.0), 4.0,
            yaw=Profile(math.radians(-60.0), 3.0), pair="human",
            operator=OperatorMotion(lean_direction=(-0.8, 0.0, -0.6), lean=Profile(0.12, 1.0, start=1.0)),
        ),
        Scenario(
            "operator_other_arm_reach",
            "the other hand reaches for link 4's middle at up to 0.29 m/s (t = 0.5 s), then rests on it",
            (0.30, 0.00), math.radians(-90.0), 5.0, pair="human",
            operator=OperatorMotion(reach_target=(0.32, 0.17, 0.62), reach=Profile(1.0, 3.2, start=0.5)),
        ),
        Scenario(
            "operator_elbow_swing_yaw",
            "the elbow swings out 1.2 rad about the shoulder-wrist axis while the handle yaws -115 deg",
            (0.30, 0.00), math.radians(-90.0), 4.0,
            yaw=Profile(math.radians(-115.0), 3.0), pair="human",
            operator=OperatorMotion(swing=Profile(1.2, 3.0)),
        ),
    )
}


#: Scenarios for an arm other than VISHARD7 (``[robot]`` in the config, docs/arms.md): only
#: their motion counts, relative to the start pose of ``robot.q0`` (start_handle and
#: start_heading are VISHARD7's and unused).
_ARM_SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("panda_past_sphere", "the hand translates 0.3 m along +y (quintic over 3 s, hold 1 s)",
                 (0.0, 0.0), 0.0, 4.0, translation_direction=(0.0, 1.0, 0.0),
                 translation_profile=Profile(0.30, 3.0), pair="panda_link5"),
        Scenario("arm_reach_down", "the hand moves 0.2 m down and turns 60 deg about z (quintic over 3 s, "
                 "hold 1 s)", (0.0, 0.0), 0.0, 4.0, translation_direction=(0.0, 0.0, -1.0),
                 translation_profile=Profile(0.20, 3.0), yaw=Profile(math.radians(60.0), 3.0), pair=""),
    )
}


def arm_names() -> tuple[str, ...]:
    """Names of the scenarios for other arms (their motion relative to the start pose)."""
    return tuple(_ARM_SCENARIOS)


def names() -> tuple[str, ...]:
    """Names of the scenarios: the paper's three, then ``man_machine_step`` (a moving
    operator)."""
    return tuple(_SCENARIOS)


def all_scenarios() -> tuple[Scenario, ...]:
    """Every scenario of :func:`names`, in order."""
    return tuple(_SCENARIOS.values())


def paper_scenarios() -> tuple[Scenario, ...]:
    """The paper's three scenarios (section VI): those that reproduce one of its figures."""
    return tuple(s for s in _SCENARIOS.values() if s.figure)


def get(name: str) -> Scenario:
    """The scenario called ``name`` (VISHARD7's or another arm's); UnknownNameError
    lists the names."""
    found = _SCENARIOS.get(name) or _ARM_SCENARIOS.get(name)
    if found is None:
        raise UnknownNameError("scenario", name, {**_SCENARIOS, **_ARM_SCENARIOS})
    return found


def random_scenario(rng: np.random.Generator, index: int = 0) -> Scenario:
    """A random smooth handle motion that brings link 4 near the column or the arm.

    The start is drawn in the region where link 4 can reach the column (|P_EE| < l4h)
    or points towards the operator; the motion combines a quintic yaw of up to
    ±120° and a quintic planar translation of up to 0.25 m, over 2-4 s, then a 0.5 s
    hold. Draws are reproducible for a given generator state.
    """
    kind = rng.choice(("machine", "human"))
    if kind == "machine":
        radius = rng.uniform(0.12, 0.30)
        angle = rng.uniform(-math.pi / 2, math.pi / 2)
        start = (radius * math.cos(angle), radius * math.sin(angle))
        heading = angle + math.pi + rng.uniform(-1.6, 1.6)
    else:
        start = (rng.uniform(0.25, 0.40), rng.uniform(-0.15, 0.15))
        heading = rng.uniform(-2.2, -0.9) if rng.random() < 0.5 else rng.uniform(0.9, 2.2)
    heading = math.atan2(math.sin(heading), math.cos(heading))
    move = float(rng.uniform(2.0, 4.0))
    yaw = float(rng.uniform(-2.1, 2.1))
    step = float(rng.uniform(0.0, 0.25))
    direction = float(rng.uniform(-math.pi, math.pi))
    return Scenario(
        f"random_{index:04d}",
        f"random {kind} motion: yaw {math.degrees(yaw):.0f} deg, translation {step:.2f} m",
        (float(start[0]), float(start[1])), float(heading), move + 0.5,
        yaw=Profile(yaw, move),
        translation_direction=(math.cos(direction), math.sin(direction)),
        translation_profile=Profile(step, move),
        pair=str(kind),
    )


def random_shoulder_motion(rng: np.random.Generator, scenario: Scenario) -> Scenario:
    """``scenario`` with the operator's shoulder moving too: a step of 3-12 cm in a
    random direction with a peak speed of 0.1-0.4 m/s, starting within the first 2 s.

    The step is minimum-jerk (quintic; human reaching, Flash and Hogan 1985): its
    velocity starts and ends at 0. A constant-speed step (``"ramp"``, as in
    ``man_machine_step``) starts and stops its velocity at once, and a damper's term
    for the obstacle's own rate — so q̇ — jumps with it, as it must."""
    import dataclasses

    angle = float(rng.uniform(-math.pi, math.pi))
    amount = float(rng.uniform(0.03, 0.12))
    speed = float(rng.uniform(0.1, 0.4))
    # the quintic's peak rate is 15/8 of its mean
    return dataclasses.replace(scenario, shoulder_direction=(math.cos(angle), math.sin(angle)),
                               shoulder_profile=Profile(amount, 1.875 * amount / speed, "quintic",
                                                        start=float(rng.uniform(0.0, 2.0))))


#: Where :func:`random_moving_operator` sends the handle.
MOVING_TARGETS = ("shoulder", "column", "out_of_reach")


def random_moving_operator(rng: np.random.Generator, index: int = 0, *, max_speed: float = 0.3,
                           robot: object | None = None, start_within: float = 0.15,
                           safety: float = 0.05) -> tuple[Scenario, np.ndarray]:
    """A moving operator next to link 4: (scenario, start posture).

    The shoulder starts within ±5 cm (x) / ±10 cm (y) of P_op and wanders on a smooth
    path, two sinusoids per horizontal axis of 0.3-1.5 Hz whose peak speed is drawn up to
    ``max_speed`` [m/s] per axis; link 4 starts with a clearance to the forearm (coal's,
    on the URDF's shapes) between ``safety`` + 5 mm and ``start_within`` [m], and to the
    column above ``safety``; the handle is commanded, quintic over 1.5-3 s then held for
    the rest of the 4 s, towards the shoulder, the column or out of reach (0.3-0.6 m
    radially outwards), with a yaw of ±0.5-2 rad in half of the cases.

    ``robot``: a :class:`~vishard7_qp.vishard7.model.Vishard7` (made when None); draws are
    reproducible for a given generator state."""
    from .vishard7.clearance import CoalClearance

    if robot is None:
        from .vishard7.model import Vishard7

        robot = Vishard7()
    checker = CoalClearance(robot)
    base = robot.geometry.shoulder  # type: ignore[attr-defined]
    for _ in range(1000):
        offset = (float(rng.uniform(-0.05, 0.05)), float(rng.uniform(-0.10, 0.10)))
        shoulder = (base[0] + offset[0], base[1] + offset[1])
        start = (float(rng.uniform(0.18, 0.45)), float(rng.uniform(-0.22, 0.22)))
        heading = float(rng.uniform(-math.pi, math.pi))
        try:
            q0 = robot.posture_from_handle(start, heading)  # type: ignore[attr-defined]
        except InputError:
            continue
        machine, human = checker.distances(q0, shoulder)
        if safety + 0.005 <= human <= start_within and machine > safety + 0.005:
            break
    else:  # pragma: no cover - the region above always has such postures
        raise InputError("random_moving_operator", "found no start posture near the forearm")
    target = MOVING_TARGETS[int(rng.integers(len(MOVING_TARGETS)))]
    if target == "shoulder":
        direction = np.array(shoulder) - np.array(start)
        amount = float(rng.uniform(0.1, 0.3))
    elif target == "column":
        direction = -np.array(start)
        amount = float(rng.uniform(0.5, 1.0)) * float(np.linalg.norm(start))
    else:
        direction = np.array(start)
        amount = float(rng.uniform(0.3, 0.6))
    direction = direction / float(np.linalg.norm(direction))
    move = float(rng.uniform(1.5, 3.0))
    yaw = float(rng.choice((-1.0, 1.0)) * rng.uniform(0.5, 2.0)) if rng.random() < 0.5 else 0.0
    waves = []
    for axis in (0, 1):
        peak = float(rng.uniform(0.3, 1.0)) * max_speed
        share = float(rng.uniform(0.2, 0.8))
        for part in (share, 1.0 - share):
            omega = 2.0 * math.pi * float(rng.uniform(0.3, 1.5))
            waves.append((axis, part * peak / omega, omega, float(rng.uniform(-math.pi, math.pi))))
    scenario = Scenario(
        f"moving_{index:04d}_{target}",
        f"moving operator (up to {max_speed:g} m/s per axis), handle towards the {target.replace('_', ' ')}"
        f"{f', yaw {math.degrees(yaw):.0f} deg' if yaw else ''}",
        start, heading, 4.0, yaw=Profile(yaw, move), translation_direction=(float(direction[0]), float(direction[1])),
        translation_profile=Profile(amount, move), pair="human", shoulder_offset=offset,
        shoulder_waves=tuple(waves))
    return scenario, q0
