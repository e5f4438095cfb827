"""vishard7_qp: redundancy resolution of the VISHARD7 haptic interface with collision
and singularity avoidance — the gradient projection of Komoguchi, Yano, Peer and Buss
(IROS 2008) and the same criteria as a weighted QP.

Quick start::

    import vishard7_qp as v7
    robot = v7.Vishard7()
    resolver = v7.make_resolver(robot, v7.Config())
    result = v7.simulate(robot, resolver, v7.scenarios.get("man_machine_yaw"))
    result.summary
"""

from __future__ import annotations

from . import constraints, scenarios
from .arms import Arm, build_arm
from .coal_pair import CoalDistancePair, add_sphere_obstacle
from .config import Config, RobotConfig, available_solvers, examples_dir, load_config
from .criteria import EscapeVelocity, Preference, PreferredVelocity, SingularityCriterion, collision_weight
from .errors import (
    ConcurrentUseError,
    ConfigError,
    ConfigFileError,
    InputError,
    ModelError,
    UnknownNameError,
    UnknownSolverError,
    Vishard7QPError,
)
from .proximity import DistancePair, Proximity, Witnesses
from .resolvers import GradientProjectionResolver, QPResolver, Resolver, StepResult, make_resolver
from .robot import Robot
from .simulation import SimulationResult, simulate
from .vishard7 import Vishard7

__version__ = "0.1.0"

__all__ = [
    "ConcurrentUseError",
    "Config",
    "ConfigError",
    "ConfigFileError",
    "DistancePair",
    "EscapeVelocity",
    "GradientProjectionResolver",
    "InputError",
    "ModelError",
    "Preference",
    "PreferredVelocity",
    "Proximity",
    "QPResolver",
    "Resolver",
    "Robot",
    "SimulationResult",
    "SingularityCriterion",
    "StepResult",
    "UnknownNameError",
    "UnknownSolverError",
    "Vishard7",
    "Vishard7QPError",
    "Witnesses",
    "available_solvers",
    "collision_weight",
    "constraints",
    "load_config",
    "examples_dir",
    "RobotConfig",
    "Arm",
    "build_arm",
    "CoalDistancePair",
    "add_sphere_obstacle",
    "make_resolver",
    "scenarios",
    "simulate",
]
