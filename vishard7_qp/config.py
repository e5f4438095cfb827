"""Configuration: every tunable value, its default, its unit and its validation.

A :class:`Config` is built from defaults (``Config()``), from a mapping
(:meth:`Config.from_dict`) or from a TOML file (:func:`load_config`). Every value is
checked when the object is made: an unknown key, a wrong type or an impossible value
raises :class:`~vishard7_qp.errors.ConfigError` naming the key and what is allowed.

Every key's default, unit and meaning is declared once, with its field
(:func:`setting`); :func:`reference_toml` writes them out as the annotated TOML of
docs/configuration.md (``python -c "from vishard7_qp.config import write_reference; write_reference('docs/configuration.md')"``
regenerates it; a test checks it is current).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from .errors import ConfigError, ConfigFileError, UnknownSolverError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = [
    "RESOLVER_KINDS",
    "examples_dir",
    "Config",
    "ResolverConfig",
    "CriteriaConfig",
    "DamperConfig",
    "QPConfig",
    "LimitsConfig",
    "GeometryConfig",
    "SimulationConfig",
    "CompareConfig",
    "available_solvers",
    "load_config",
]

#: What ``criteria.singularity`` may name.
SINGULARITY_CRITERIA = ("auto", "wrist", "manipulability", "none")

#: What ``resolver.task`` may name: the rows of the task frame's twist that are commanded.
TASKS = {"pose": 6, "position": 3}

#: Resolver kinds that :func:`vishard7_qp.make_resolver` knows.
RESOLVER_KINDS: tuple[str, ...] = ("gp-sa", "gp", "qp")


#: Keys that existed once, with what replaced them.
_REMOVED = {
    ("qp", "shortcut"): 'removed in 0.2: resolver.solver = "nullspace" (the default) is the exact structural '
                        'solve that replaced the shortcut; another solver name calls that backend every tick',
}


def available_solvers() -> tuple[str, ...]:
    """QP backends usable here: ``"nullspace"`` (the structural solve), ``"proxsuite"``
    (direct warm-started path) and every solver that qpsolvers reports as installed
    (``"daqp"`` is called through its own API)."""
    names = ["nullspace"]
    try:
        import proxsuite  # noqa: F401

        names.append("proxsuite")
    except ImportError:  # pragma: no cover - proxsuite is a dependency
        pass
    import qpsolvers

    names.extend(sorted(qpsolvers.available_solvers))
    return tuple(names)


def setting(default: Any, doc: str) -> Any:
    """A config field: its default and its meaning, with the unit in brackets (the one
    place both are written; :func:`reference_toml` reads them)."""
    return field(default=default, metadata={"doc": doc})


def _positive(key: str, value: float, unit: str = "") -> None:
    if not value > 0.0:
        raise ConfigError(key, f"must be > 0, got {value!r}", f"a positive number{unit}")


@dataclass(frozen=True)
class ResolverConfig:
    """[resolver]: which scheme, which QP backend, the metric W and the DLS damping."""

    kind: str = setting("qp", "\"gp-sa\" | \"gp\" | \"qp\"")
    #: "nullspace": the QP's exact structural solve (a 6-D task on 7 joints leaves a
    #: one-dimensional null space; other shapes go to qp.relaxed_solver). Any other
    #: name calls that backend on every tick's QP.
    solver: str = setting("nullspace", "QP backend (\"nullspace\" = exact structural solve)")
    joint_weights: tuple[float, ...] = setting((), "diagonal of W, one positive value per joint")
    damping_threshold: float = setting(5e-3, "manipulability sqrt(det JW⁻¹Jᵀ) below which DLS damps")
    damping_max: float = setting(0.05, "largest damping factor lambda")
    #: ℓ [m]: how fast a singular value of J may change per radian of joint motion
    #: (translation; rotation uses 1). Near a singularity the projection's q̇ is damped
    #: so that σ² + λ² ≥ dt (ℓ |v| + |ω|): one control period then cannot step over the
    #: singular posture and q̇ cannot reverse tick after tick. VISHARD7: l2 = l3 = 0.35 m
    #: (the stretched arm's singular value changes by l2 l3/(l2 + l3) = 0.175 m/rad);
    #: for another arm, its longest link. 0 disables it.
    damping_length: float = setting(0.35, "[m] discrete-time damping: sigma² + lambda² >= dt (l |v| + |w|)")
    #: What the twist commands: "pose", the task frame's linear and angular velocity
    #: (6 values), or "position", its linear velocity only (3 values; the orientation is
    #: left free, and the null space grows by three dimensions).
    task: str = setting("pose", "\"pose\" (twist of 6: linear, angular) | \"position\" (twist of 3)")

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ConfigError("resolver.task", f"unknown task {self.task!r}", ", ".join(repr(t) for t in TASKS))
        if self.kind not in RESOLVER_KINDS:
            raise ConfigError("resolver.kind", f"unknown resolver kind {self.kind!r}",
                              ", ".join(repr(k) for k in RESOLVER_KINDS))
        solvers = available_solvers()
        if self.solver not in solvers:
            raise UnknownSolverError(self.solver, solvers)
        for i, w in enumerate(self.joint_weights):
            if not (math.isfinite(w) and w > 0.0):
                raise ConfigError(f"resolver.joint_weights[{i}]", f"must be > 0, got {w!r}",
                                  "finite positive weights, one per joint")
        if self.damping_threshold < 0.0:
            raise ConfigError("resolver.damping_threshold", f"got {self.damping_threshold!r}",
                              "a number >= 0 (0 disables damping)")
        if self.damping_max < 0.0:
            raise ConfigError("resolver.damping_max", f"got {self.damping_max!r}", "a number >= 0")
        if not (self.damping_length >= 0.0 and math.isfinite(self.damping_length)):
            raise ConfigError("resolver.damping_length", f"got {self.damping_length!r}",
                              "a finite length >= 0 [m] (0 disables the discrete-time damping)")


@dataclass(frozen=True)
class CriteriaConfig:
    """[criteria]: gains and weight bounds of the paper's side criteria (eqs. 16-22)."""

    k_sa: float = setting(-2.0, "singularity gain (descent: <= 0)")
    k_ca: float = setting(20.0, "escape-velocity gain [1/s] (>= 0)")
    dist_min: float = setting(0.05, "d_m [m]")
    dist_max: float = setting(0.15, "d_M [m]")
    escape_radius: float = setting(0.15, "d_f [m]")
    #: Which H_SA: "auto" — the robot's wrist term (eq. 20) where it names a singular
    #: joint (VISHARD7's q6), else none; "wrist" — that term, refused on a robot that
    #: names none; "manipulability" — H_SA = −w, Yoshikawa's manipulability of the task
    #: Jacobian (any serial arm of revolute joints, pose task); "none".
    singularity: str = setting("auto", "\"auto\" (the robot's wrist term, if it names one) | \"wrist\" | \"manipulability\" | \"none\"")

    def __post_init__(self) -> None:
        if self.singularity not in SINGULARITY_CRITERIA:
            raise ConfigError("criteria.singularity", f"unknown criterion {self.singularity!r}",
                              ", ".join(repr(c) for c in SINGULARITY_CRITERIA))
        if self.k_sa > 0.0:
            raise ConfigError("criteria.k_sa", f"must be <= 0 (H_SA is descended), got {self.k_sa!r}",
                              "a number <= 0")
        if self.k_ca < 0.0:
            raise ConfigError("criteria.k_ca", f"must be >= 0, got {self.k_ca!r}", "a number >= 0 [1/s]")
        if self.dist_min < 0.0:
            raise ConfigError("criteria.dist_min", f"must be >= 0, got {self.dist_min!r}", "0 <= d_m < d_M [m]")
        if self.dist_min >= self.dist_max:
            raise ConfigError("criteria.dist_min",
                              f"d_m = {self.dist_min!r} must be below dist_max d_M = {self.dist_max!r}",
                              "0 <= d_m < d_M [m]")
        _positive("criteria.escape_radius", self.escape_radius, " [m]")


@dataclass(frozen=True)
class DamperConfig:
    """[damper]: velocity dampers of the QP (Faverjon & Tournassoud)."""

    influence: float = setting(0.15, "d_inf [m]")
    safety: float = setting(0.05, "d_s [m]")
    xi: float = setting(0.5, "convergence speed [m/s]")
    singularity: bool = setting(True, "also damp min(q6, pi - q6)")
    singularity_influence: float = setting(0.6, "[rad]")
    singularity_safety: float = setting(0.1, "[rad]")
    singularity_xi: float = setting(2.0, "[rad/s]")
    #: Inside d_s a damper asks for separation at ξ (d_s − d)/(d_inf − d_s), never
    #: faster than this [m/s]: the speed at which a clearance recovers.
    recovery_speed: float = setting(0.1, "largest separation speed asked for inside d_s [m/s]")

    def __post_init__(self) -> None:
        if self.safety < 0.0:
            raise ConfigError("damper.safety", f"must be >= 0, got {self.safety!r}", "0 <= d_s < d_inf [m]")
        if self.safety >= self.influence:
            raise ConfigError("damper.safety",
                              f"d_s = {self.safety!r} must be below influence d_inf = {self.influence!r}",
                              "0 <= d_s < d_inf [m]")
        _positive("damper.xi", self.xi, " [m/s]")
        if self.singularity_safety < 0.0 or self.singularity_safety >= self.singularity_influence:
            raise ConfigError("damper.singularity_safety",
                              f"{self.singularity_safety!r} with singularity_influence "
                              f"{self.singularity_influence!r}",
                              "0 <= singularity_safety < singularity_influence <= pi/2 [rad]")
        if self.singularity_influence > math.pi / 2:
            raise ConfigError("damper.singularity_influence", f"got {self.singularity_influence!r}",
                              "a margin <= pi/2 [rad]")
        _positive("damper.singularity_xi", self.singularity_xi, " [rad/s]")
        _positive("damper.recovery_speed", self.recovery_speed, " [m/s]")


@dataclass(frozen=True)
class QPConfig:
    """[qp]: relaxation weight and solver settings of the QP resolver."""

    #: ρ of the relaxed task, ½ ρ |J q̇ − ω|² against ½ |q̇ − q̇₀|²_W (W of geometric mean 1):
    #: 1/λ² with λ = 0.05, the DLS damping at its strongest; larger, the relaxed optimum
    #: swings between speed limits where the free joints are nearly singular
    #: (docs/results.md, "Why the QP's weights").
    slack_weight: float = setting(400.0, "weight ρ of the soft task's slack (tasks without a 1-D null space; 1/0.05²)")
    #: ρ of the scaled task (docs/formulation.md §6), ½ρ((1 − s_v)²|v|² + (1 − s_w)²|w|²)
    #: against ½|q̇ − q̇₀|²_W: 1/√ρ ≈ 3 cm/s of handle speed is worth 1 rad/s of joint speed, so
    #: that the command is shortened about as far as the rows and bounds demand and the
    #: scaled q̇ stays near the exact one where the hard task stops being feasible; much
    #: smaller weights jump there, and at 1e4 the null space rode the per-tick bound to buy a
    #: little more s (docs/results.md, "Why the QP's weights").
    #: On a damped tick the discrete-time bound may ask for less (``task_weight``).
    shortfall_weight: float = setting(1e3, "weight ρ of the scaled task's shortfall (about 3 cm/s of handle speed for 1 rad/s)")
    #: μ of the least-change term ½μ|q̇ − q̇_last|²_W that a scaled tick adds within one
    #: motion (docs/formulation.md §6): where the task cannot be met, the shortfall's
    #: optimum may sit at one vertex of the rows and bounds one tick and a far one the
    #: next; the term makes the nearer one win. 0: off.
    change_weight: float = setting(3.0, "weight μ of ½μ|q̇ − q̇_last|²_W on scaled ticks within a motion (least change)")
    eps_abs: float = setting(1e-9, "absolute solver tolerance")
    max_iter: int = setting(200, "iteration cap of iterative backends")
    #: Solver of the relaxed (soft-task) problem, whose cost has the condition number of
    #: ρ: "builtin" is the compiled dual active-set method (Goldfarb-Idnani) inside the
    #: tick (~2 µs; an active-set solver ends in a finite number of steps where
    #: ProxSuite's iterations stalled, PROXQP_MAX_ITER_REACHED on thousands of Panda
    #: ticks); DAQP takes over when it fails. Any backend name solves it from Python;
    #: "same": the hard problem's backend.
    #: (The per-tick reversals once blamed on "builtin" were the formulation's: DAQP
    #: gives the same q̇ on those runs; see resolver.damping_length.)
    relaxed_solver: str = setting("builtin", "solver of the relaxed (soft-task) problem (\"builtin\": compiled dual active set)")
    #: Largest change of any joint's q̇ from one tick to the next within one motion
    #: [rad/s or m/s per tick] (50 rad/s² at 1 kHz): the smoothness level of the priority
    #: order, given way to only where the safety level needs more (then by the least
    #: excess); 0 turns it off.
    max_qdot_change: float = setting(0.05, "bound on the per-tick change of q̇ [rad/s per tick]")
    #: The device's reach in one tick [rad/s or m/s per tick] (500 rad/s² at 1 kHz, beyond
    #: what a haptic device's drives follow): within one motion no level of the priority
    #: order, safety included, moves q̇ further from the last tick's; where a joint's limit
    #: bounds lie wholly outside it, they win. Where the person outruns the device, safety
    #: minimizes its shortfall within this reach rather than by a jump the drives could not
    #: make (measured: 4.1 rad/s in one tick for 6 mm/s less shortfall). 0 turns it off.
    max_qdot_jump: float = setting(0.5, "the device's reach in one tick: largest per-tick change of q̇ "
                                        "any priority level may take [rad/s per tick]")
    #: On a tick that the damping rule marks (λ > 0), solve the exact task first and keep
    #: it when the hard QP is feasible; false: damp every such tick (the scaled task).
    exact_when_feasible: bool = setting(True, "damped ticks: the exact task first when the hard QP is feasible")

    def __post_init__(self) -> None:
        _positive("qp.slack_weight", self.slack_weight)
        _positive("qp.shortfall_weight", self.shortfall_weight)
        if not (self.change_weight >= 0.0 and math.isfinite(self.change_weight)):
            raise ConfigError("qp.change_weight", f"got {self.change_weight!r}", "a finite weight >= 0")
        _positive("qp.eps_abs", self.eps_abs)
        if self.max_iter < 1:
            raise ConfigError("qp.max_iter", f"got {self.max_iter!r}", "an integer >= 1")
        if not self.max_qdot_change >= 0.0:
            raise ConfigError("qp.max_qdot_change", f"got {self.max_qdot_change!r}",
                              "a change >= 0 [rad/s or m/s per tick] (0: no bound)")
        if not (self.max_qdot_jump >= 0.0 and math.isfinite(self.max_qdot_jump)):
            raise ConfigError("qp.max_qdot_jump", f"got {self.max_qdot_jump!r}",
                              "a finite change >= 0 [rad/s or m/s per tick] (0: no bound)")
        if 0.0 < self.max_qdot_jump < self.max_qdot_change:
            raise ConfigError("qp.max_qdot_jump", f"got {self.max_qdot_jump!r}, below qp.max_qdot_change "
                              f"{self.max_qdot_change!r}", "0 (no bound) or a change >= qp.max_qdot_change")
        solvers = available_solvers()
        if self.relaxed_solver not in ("same", "builtin") and self.relaxed_solver not in solvers:
            raise UnknownSolverError(self.relaxed_solver, ("builtin", "same") + solvers, key="qp.relaxed_solver")


@dataclass(frozen=True)
class LimitsConfig:
    """[limits]: joint position limits as dampers of the QP (docs/formulation.md §5).

    Within its range a joint may approach a limit no faster than ``gain`` times its
    distance to it (less ``margin``), q̇ ≥ −gain (q − q_min − margin), and never faster
    than its speed limit: a bound continuous in q, so q̇ never flips between full
    speed and zero. A joint outside its range is never driven further out; the QP's
    cost pulls it back at min(return_rate, gain x excess), as far as the handle task
    leaves room in the null space.
    """

    gain: float = setting(10.0, "joint-limit damper: q̇ ≥ −gain (q − q_min − margin) [1/s]")
    margin: float = setting(0.0, "distance kept from each limit [rad or m]")
    return_rate: float = setting(0.5, "speed back into range of a joint outside it [rad/s or m/s]")

    def __post_init__(self) -> None:
        _positive("limits.gain", self.gain, " [1/s]")
        if not self.margin >= 0.0:
            raise ConfigError("limits.margin", f"got {self.margin!r}", "a distance >= 0 [rad or m]")
        _positive("limits.return_rate", self.return_rate, " [rad/s or m/s]")


#: Geometry models of the VISHARD7 distance pairs.
GEOMETRY_MODELS: tuple[str, ...] = ("clearance", "paper")


@dataclass(frozen=True)
class GeometryConfig:
    """[geometry]: how the distances d are measured (docs/formulation.md §2).

    ``model = "clearance"`` (default): air between the collision shapes — link 4's box
    and cylinder against the column's box and against the operator's forearm, a
    capsule of ``arm_radius`` from ``arm_start`` to ``arm_end`` metres from the hand
    along the line to the shoulder. ``model = "paper"``: the paper's point model,
    column axis and arm point P_h to link 4's centreline (reproduces its figures).
    """

    model: str = setting("clearance", "\"clearance\": air between bodies; \"paper\": axis/centreline")
    arm_radius: float = setting(0.04, "operator's forearm capsule radius [m]")
    arm_start: float = setting(0.20, "capsule start, from the hand along the arm [m]")
    arm_end: float = setting(0.48, "capsule end, from the hand (clipped at the shoulder) [m]")

    def __post_init__(self) -> None:
        if self.model not in GEOMETRY_MODELS:
            raise ConfigError("geometry.model", f"unknown geometry model {self.model!r}",
                              ", ".join(repr(m) for m in GEOMETRY_MODELS))
        if not self.arm_radius >= 0.0:
            raise ConfigError("geometry.arm_radius", f"got {self.arm_radius!r}", "a radius >= 0 [m]")
        if not 0.0 <= self.arm_start < self.arm_end:
            raise ConfigError("geometry.arm_start",
                              f"arm_start = {self.arm_start!r} must be below arm_end = {self.arm_end!r}",
                              "0 <= arm_start < arm_end [m]")


#: Models of the operator (docs/operator.md).
OPERATOR_MODELS: tuple[str, ...] = ("planar", "tracked", "estimated")
#: How the estimated model sets the elbow's swivel (docs/operator.md).
SWIVEL_LAWS: tuple[str, ...] = ("palm_to_head", "fixed")


@dataclass(frozen=True)
class OperatorConfig:
    """[operator]: the person who holds the handle (docs/operator.md).

    ``model = "planar"`` (default): the paper's planar forearm of ``[geometry]``.
    ``"tracked"``: the arms in 3-D, capsules between tracked keypoints (shoulder, elbow,
    wrist of the holding arm; with ``arms = 2`` the other arm's after them and a torso
    below the shoulders) that ``step(q, twist, obstacles={"operator": (points,
    velocities)})`` gives. ``"estimated"``: the holding arm alone, its elbow estimated
    from the shoulder (``obstacles={"shoulder": ((x, y, z), (vx, vy, vz))}``) and the
    handle. The device's shapes watched: links 2 and 3, link 4's box and cylinder; the
    handle's grip is held, and the forearm's last ``hold_length`` before the wrist is
    left out.
    """

    model: str = setting("planar", "\"planar\" (paper) | \"tracked\" (3-D keypoints) | \"estimated\" (3-D, shoulder only)")
    arms: int = setting(1, "tracked arms: 1 (the holding arm) | 2 (both, and the torso)")
    upper_arm_radius: float = setting(0.05, "upper-arm capsule radius [m]")
    forearm_radius: float = setting(0.04, "forearm capsule radius [m]")
    hold_length: float = setting(0.10, "holding forearm left out before the wrist (the hand's grip) [m]")
    torso_radius: float = setting(0.15, "torso capsule radius, arms = 2 (0: no torso) [m]")
    torso_top: float = setting(0.15, "torso axis top, below the shoulders' midpoint [m]")
    torso_length: float = setting(0.45, "torso axis length, downwards [m]")
    upper_arm_length: float = setting(0.30, "estimated: shoulder to elbow [m]")
    forearm_length: float = setting(0.27, "estimated: elbow to wrist [m]")
    hand_length: float = setting(0.08, "estimated: handle to wrist, towards the shoulder [m]")
    swivel_law: str = setting("palm_to_head", "estimated: \"palm_to_head\" (the arm's plane through the head, "
                              "Kim et al. 2011) | \"fixed\" (from down-and-out)")
    swivel: float = setting(0.0, "estimated: elbow's swivel from the law's posture (docs/operator.md) [rad]")
    head: tuple[float, ...] = setting((0.0, 0.19, 0.25), "estimated, palm_to_head: the head's centre from the "
                                      "holding shoulder [m]")
    shoulder: tuple[float, ...] = setting((0.70, 0.0, 0.80), "estimated: shoulder until step gives one [m]")

    def __post_init__(self) -> None:
        if self.model not in OPERATOR_MODELS:
            raise ConfigError("operator.model", f"unknown operator model {self.model!r}",
                              ", ".join(repr(m) for m in OPERATOR_MODELS))
        if self.arms not in (1, 2):
            raise ConfigError("operator.arms", f"got {self.arms!r}", "1 or 2")
        if self.model == "estimated" and self.arms != 1:
            raise ConfigError("operator.arms", "the estimated model has the holding arm alone", "1")
        for key in ("upper_arm_radius", "forearm_radius", "hold_length", "torso_radius", "torso_top", "hand_length"):
            if not getattr(self, key) >= 0.0:
                raise ConfigError(f"operator.{key}", f"got {getattr(self, key)!r}", "a length >= 0 [m]")
        for key in ("torso_length", "upper_arm_length", "forearm_length"):
            _positive(f"operator.{key}", getattr(self, key), " [m]")
        if not abs(self.swivel) <= math.pi:
            raise ConfigError("operator.swivel", f"got {self.swivel!r}", "an angle in [-pi, pi] [rad]")
        if self.swivel_law not in SWIVEL_LAWS:
            raise ConfigError("operator.swivel_law", f"unknown swivel law {self.swivel_law!r}",
                              ", ".join(repr(m) for m in SWIVEL_LAWS))
        if len(self.head) != 3 or not all(math.isfinite(v) for v in self.head) or not math.hypot(*self.head) > 0.0:
            raise ConfigError("operator.head", f"got {self.head!r}", "[x, y, z]: 3 finite numbers, not all 0 [m]")
        if len(self.shoulder) != 3 or not all(math.isfinite(v) for v in self.shoulder):
            raise ConfigError("operator.shoulder", f"got {self.shoulder!r}", "[x, y, z]: 3 finite numbers [m]")


@dataclass(frozen=True)
class SimulationConfig:
    """[simulation]: control period and pose feedback of the kinematic simulation."""

    dt: float = setting(0.001, "control period [s]")
    pose_gain: float = setting(20.0, "pose-error feedback [1/s]")

    def __post_init__(self) -> None:
        _positive("simulation.dt", self.dt, " [s]")
        if self.pose_gain < 0.0:
            raise ConfigError("simulation.pose_gain", f"got {self.pose_gain!r}", "a number >= 0 [1/s]")


@dataclass(frozen=True)
class CompareConfig:
    """[compare]: which QP backends ``vishard7-qp compare`` runs (empty: all available)."""

    solvers: tuple[str, ...] = setting((), "QP backends that ``compare`` runs")

    def __post_init__(self) -> None:
        solvers = available_solvers()
        for name in self.solvers:
            if name not in solvers:
                raise UnknownSolverError(name, solvers, key="compare.solvers")

    def resolved(self) -> tuple[str, ...]:
        """The backends to run: the configured ones, or every available one."""
        return self.solvers or available_solvers()


#: robot.model values other than a path to a URDF file.
ROBOT_MODELS = ("vishard7", "panda")
ROBOT_COLLISIONS = ("capsules", "meshes")


@dataclass(frozen=True)
class RobotConfig:
    """[robot]: which arm the command line runs (in code, any :class:`~vishard7_qp.robot.Robot`
    is built directly; docs/arms.md).

    ``model = "vishard7"`` (default): VISHARD7 with its column and the operator's arm;
    ``"panda"``: example-robot-data's Panda (fingers locked); a path ending in ``.urdf``:
    that robot, its collision elements as the geometry. For an arm other than VISHARD7
    the distance pairs are every collision geometry on a moving link against every
    sphere of ``spheres``, and a scenario is its motion relative to the start pose of
    ``q0``.
    """

    model: str = setting("vishard7", "the CLI's arm: \"vishard7\" | \"panda\" (example-robot-data) | a URDF file")
    frame: str = setting("", "task frame (\"\": VISHARD7's handle, the Panda's panda_hand_tcp)")
    collision: str = setting("capsules", "the Panda's collision model: \"capsules\" | \"meshes\"")
    q0: tuple[float, ...] = setting((), "start posture [rad or m] (\"\": the Panda's ready posture; a URDF: required)")
    spheres: tuple[tuple[float, ...], ...] = setting((), "obstacles fixed in the world, [x, y, z, radius] [m] each (not VISHARD7)")

    def __post_init__(self) -> None:
        if self.model not in ROBOT_MODELS and not self.model.endswith(".urdf"):
            raise ConfigError("robot.model", f"unknown robot {self.model!r}",
                              ", ".join(repr(m) for m in ROBOT_MODELS) + " or a path to a .urdf file")
        if self.collision not in ROBOT_COLLISIONS:
            raise ConfigError("robot.collision", f"unknown collision model {self.collision!r}",
                              ", ".join(repr(m) for m in ROBOT_COLLISIONS))
        if self.model == "vishard7":
            for key in ("frame", "q0", "spheres"):
                if getattr(self, key):
                    raise ConfigError(f"robot.{key}", "does not apply to VISHARD7 (its task frame is the handle, "
                                      "its start posture the scenario's, its obstacles the column and the operator)",
                                      "leave it out, or set robot.model to 'panda' or a URDF")
        if self.model.endswith(".urdf") and (not self.frame or not self.q0):
            raise ConfigError("robot.frame" if not self.frame else "robot.q0",
                              f"a URDF robot ({self.model}) needs its task frame and start posture",
                              "robot.frame = a frame of the URDF, robot.q0 = one value per joint")
        for i, sphere in enumerate(self.spheres):
            ok = isinstance(sphere, (list, tuple)) and len(sphere) == 4 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in sphere)
            if not ok or not sphere[3] > 0.0:
                raise ConfigError(f"robot.spheres[{i}]", f"got {sphere!r}",
                                  "[x, y, z, radius]: 4 finite numbers [m], radius > 0")


_SECTIONS: dict[str, type] = {
    "resolver": ResolverConfig,
    "criteria": CriteriaConfig,
    "damper": DamperConfig,
    "qp": QPConfig,
    "limits": LimitsConfig,
    "geometry": GeometryConfig,
    "operator": OperatorConfig,
    "simulation": SimulationConfig,
    "compare": CompareConfig,
    "robot": RobotConfig,
}


@dataclass(frozen=True)
class Config:
    """The whole configuration; see the module docstring for keys and defaults."""

    resolver: ResolverConfig = field(default_factory=ResolverConfig)
    criteria: CriteriaConfig = field(default_factory=CriteriaConfig)
    damper: DamperConfig = field(default_factory=DamperConfig)
    qp: QPConfig = field(default_factory=QPConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    operator: OperatorConfig = field(default_factory=OperatorConfig)
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    compare: CompareConfig = field(default_factory=CompareConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)

    def __post_init__(self) -> None:
        # One tick of the discrete damper must not jump over d_s: xi dt < d_inf - d_s.
        if self.limits.gain * self.simulation.dt >= 1.0:
            raise ConfigError("limits.gain", f"gain * dt = {self.limits.gain * self.simulation.dt!r} is not below 1",
                              "gain < 1 / simulation.dt (else one tick can step over a limit)")
        step = self.damper.xi * self.simulation.dt
        if step >= self.damper.influence - self.damper.safety:
            raise ConfigError("damper.xi",
                              f"xi * dt = {step!r} m is not below influence - safety = "
                              f"{self.damper.influence - self.damper.safety!r} m",
                              "xi < (influence - safety) / simulation.dt")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Config:
        """Build a config from a nested mapping such as a parsed TOML file."""
        if not isinstance(data, Mapping):
            raise ConfigError("<root>", f"expected a table, got {type(data).__name__}")
        sections = {}
        for name, value in data.items():
            if name not in _SECTIONS:
                raise ConfigError(str(name), "unknown section", ", ".join(_SECTIONS))
            if not isinstance(value, Mapping):
                raise ConfigError(name, f"expected a table, got {type(value).__name__}")
            sections[name] = _section_from_mapping(name, _SECTIONS[name], value)
        return cls(**sections)

    def with_overrides(self, **sections: Mapping[str, Any]) -> Config:
        """A copy with some keys changed, e.g. ``cfg.with_overrides(resolver={"kind": "qp"})``.

        Values are validated exactly as in a file.
        """
        data = self.to_dict()
        for name, values in sections.items():
            if name not in _SECTIONS:
                raise ConfigError(name, "unknown section", ", ".join(_SECTIONS))
            data[name] = {**data[name], **values}
        return Config.from_dict(data)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """The config as nested plain values (lists for tuples), TOML-compatible."""
        out: dict[str, dict[str, Any]] = {}
        for name in _SECTIONS:
            section = getattr(self, name)
            out[name] = {f.name: _plain(getattr(section, f.name)) for f in fields(section)}
        return out


def _plain(value: Any) -> Any:
    """Tuples (also nested) as lists."""
    return [_plain(v) for v in value] if isinstance(value, tuple) else value


def _coerce(key: str, value: Any, default: Any) -> Any:
    """Check ``value`` against the type of the field's default value."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(key, f"expected true or false, got {value!r}", "a boolean")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(key, f"expected an integer, got {value!r}", "an integer")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(key, f"expected a number, got {value!r}", "a number")
        if not math.isfinite(value):
            raise ConfigError(key, f"got {value!r}", "a finite number")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(key, f"expected a string, got {value!r}", "a string")
        return value
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(key, f"expected a list, got {value!r}", "a list")
        return tuple(value)
    raise AssertionError(f"no coercion for {key}")  # pragma: no cover - programming error


def _section_from_mapping(name: str, cls: type, values: Mapping[str, Any]) -> Any:
    defaults = cls()
    known = {f.name for f in fields(cls)}
    kwargs = {}
    for key, value in values.items():
        if key not in known:
            if (name, key) in _REMOVED:
                raise ConfigError(f"{name}.{key}", _REMOVED[(name, key)], ", ".join(sorted(known)))
            raise ConfigError(f"{name}.{key}", "unknown key", ", ".join(sorted(known)))
        default = getattr(defaults, key)
        coerced = _coerce(f"{name}.{key}", value, default)
        if key == "joint_weights":
            coerced = tuple(_coerce(f"{name}.{key}[{i}]", w, 1.0) for i, w in enumerate(coerced))
        elif key == "solvers":
            coerced = tuple(_coerce(f"{name}.{key}[{i}]", s, "") for i, s in enumerate(coerced))
        elif key == "q0":
            coerced = tuple(_coerce(f"{name}.{key}[{i}]", v, 1.0) for i, v in enumerate(coerced))
        elif key == "spheres":
            coerced = tuple(tuple(v) if isinstance(v, (list, tuple)) else v for v in coerced)
        kwargs[key] = coerced
    return replace(defaults, **kwargs)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


#: The markers around the generated block in docs/configuration.md.
REFERENCE_BEGIN, REFERENCE_END = "<!-- generated by vishard7_qp.config: begin -->", "<!-- generated: end -->"


def reference_toml() -> str:
    """Every section and key with its default and meaning, as annotated TOML (the block
    of docs/configuration.md), from the fields' :func:`setting` metadata."""
    lines: list[str] = []
    for section in fields(Config):
        lines.append(f"[{section.name}]")
        for f in fields(section.default_factory):  # type: ignore[arg-type]
            lines.append(f"{f.name} = {_toml_value(f.default)}  # {f.metadata['doc']}")
        lines.append("")
    return "```toml\n" + "\n".join(lines).rstrip() + "\n```\n"


def write_reference(path: str | Path) -> bool:
    """Put :func:`reference_toml` between the markers of ``path``; True if it changed."""
    path = Path(path)
    text = path.read_text()
    head, rest = text.split(REFERENCE_BEGIN, 1)
    _old, tail = rest.split(REFERENCE_END, 1)
    new = f"{head}{REFERENCE_BEGIN}\n{reference_toml()}{REFERENCE_END}{tail}"
    if new != text:
        path.write_text(new)
    return new != text


def packaged_file(folder: str, name: str) -> Path | None:
    """``folder/name`` as installed inside the package (``vishard7_qp/<folder>``) or, in a
    source checkout, beside it (``<folder>/`` of the repository); None where neither is."""
    here = Path(__file__).resolve().parent
    for candidate in (here / folder / name, here.parent / folder / name):
        if candidate.is_file():
            return candidate
    return None


def examples_dir() -> Path:
    """The folder of the example files (``panda.toml``, ``bridge_client.c``), installed
    with the package as ``vishard7_qp/examples`` (``examples/`` of a source checkout)."""
    found = packaged_file("examples", "panda.toml")
    # (not found: the package's own folder, which a caller's error then names)
    return found.parent if found else Path(__file__).resolve().parent / "examples"


def load_config(path: str | Path) -> Config:
    """Read and validate a TOML configuration file.

    Raises:
        ConfigFileError: the file is missing, a directory, unreadable, not UTF-8 text or
            not valid TOML.
        ConfigError: a key is unknown, mistyped or impossible.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        hint = ""
        packaged = examples_dir() / path.name
        if packaged.is_file() and packaged.resolve() != path.resolve():
            hint = f" (the example of that name is installed with the package: {packaged})"
        raise ConfigFileError(path, "no such file" + hint) from None
    except IsADirectoryError:
        raise ConfigFileError(path, "is a directory, not a TOML file") from None
    except OSError as exc:
        raise ConfigFileError(path, f"cannot be read ({exc.strerror or exc})") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ConfigFileError(path, "is not UTF-8 text (a TOML file is expected)") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigFileError(path, f"not valid TOML: {exc}") from None
    return Config.from_dict(data)

