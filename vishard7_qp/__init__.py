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

from . import scenarios  # noqa: F401 (the registry: v7.scenarios.get)
from .arms import Arm, build_arm
from .config import Config, RobotConfig, available_solvers, examples_dir, load_config
from .distances import CoalDistancePair, DistancePair, Proximity, add_sphere_obstacle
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
from .kernels import warm_up
from .resolvers import (
    GradientProjectionResolver,
    QPResolver,
    Resolver,
    Status,
    StepResult,
    make_resolver,
)
from .resolvers.criteria import EscapeVelocity, Preference, PreferredVelocity, SingularityCriterion
from .robot import Robot
from .simulation import SimulationResult, simulate
from .vishard7 import Vishard7

__version__ = "0.1.0"

#: The public face: what a user of VISHARD7 or of another arm builds with. The
#: subpackages (``distances``, ``vishard7``, ``qp``, ``kernels``, ``resolvers``,
#: ``apps``) hold the rest; ``scenarios`` is the scenario registry (``v7.scenarios.get``).
__all__ = [
    # building
    "Config", "RobotConfig", "load_config", "available_solvers", "examples_dir",
    "Robot", "Vishard7", "Arm", "build_arm",
    "DistancePair", "Proximity", "CoalDistancePair", "add_sphere_obstacle",
    # resolving
    "Resolver", "QPResolver", "GradientProjectionResolver", "make_resolver", "StepResult", "Status",
    "PreferredVelocity", "Preference", "EscapeVelocity", "SingularityCriterion",
    # running
    "simulate", "SimulationResult", "warm_up",
    # errors
    "Vishard7QPError", "ConfigError", "ConfigFileError", "InputError", "ModelError", "UnknownNameError",
    "UnknownSolverError", "ConcurrentUseError",
]
