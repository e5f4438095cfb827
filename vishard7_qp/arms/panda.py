"""The Franka Emika Panda from example-robot-data: the QP beyond VISHARD7.

:func:`load_panda` builds a 7-DOF :class:`~vishard7_qp.robot.Robot` (fingers locked)
with its collision meshes; :func:`panda_obstacle_demo` adds a sphere near the elbow's
path and returns the robot, its coal distance pairs, a start posture and a scenario in
which the end effector translates past it.
"""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import numpy as np
import pinocchio as pin

from .. import scenarios
from ..distances.coal import CoalDistancePair, add_sphere_obstacle
from ..errors import ModelError
from ..robot import Robot
from ..scenarios import Scenario

__all__ = ["panda_urdf", "panda_models", "load_panda", "panda_obstacle_demo", "PANDA_READY", "SPHERE_CENTER", "SPHERE_ON_PATH"]

#: The Panda's usual "ready" posture [rad].
PANDA_READY = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])


def _robots_dir() -> Path:
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as exc:  # pragma: no cover - a dependency
        raise ModelError("example-robot-data is not installed") from exc
    root = Path(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))
    if not root.is_dir():  # pragma: no cover - other packagings
        raise ModelError(f"example-robot-data robots not found at {root}")
    return root


def panda_urdf() -> Path:
    """Path of example-robot-data's panda.urdf."""
    return _robots_dir() / "panda_description" / "urdf" / "panda.urdf"


def panda_models(*, capsules: bool = False) -> tuple[pin.Model, pin.GeometryModel]:
    """The Panda's 7 arm joints (fingers locked closed) and its collision geometry: its
    meshes, or with ``capsules=True`` example-robot-data's capsules (a cylinder and two
    spheres per link, ``panda_collision.urdf``)."""
    root = _robots_dir()
    urdf = panda_urdf().with_name("panda_collision.urdf") if capsules else panda_urdf()
    model, collision, _ = pin.buildModelsFromUrdf(str(urdf), package_dirs=[str(root.parent.parent)])
    fingers = [model.getJointId(n) for n in ("panda_finger_joint1", "panda_finger_joint2")]
    q_ref = pin.neutral(model)
    arm, (arm_collision,) = pin.buildReducedModel(model, [collision], fingers, q_ref)
    return arm, arm_collision


def load_panda(frame: str = "panda_hand_tcp", *, capsules: bool = False) -> Robot:
    """The Panda of :func:`panda_models` as a :class:`~vishard7_qp.robot.Robot` with
    task frame ``frame``."""
    arm, arm_collision = panda_models(capsules=capsules)
    return Robot(arm, frame, geometry_model=arm_collision)


#: Centre [m] of the demo's sphere: 8 cm from the arm at the start; without avoidance
#: the forearm runs into it when the hand moves 0.3 m along +y.
SPHERE_CENTER = (0.05, 0.20, 0.80)


#: A sphere centre [m] on the hand's own path (0.1 m above the TCP, which moves 0.3 m along +y
#: to below it): the hard task cannot pass it. With the capsule model the hand starts
#: 0.128 m from it (at y = 0.20 it would start 0.031 m away, inside d_s).
SPHERE_ON_PATH = (0.307, 0.30, 0.60)


def panda_obstacle_demo(radius: float = 0.05, center: tuple[float, float, float] = SPHERE_CENTER, *,
                        capsules: bool = False) -> tuple[Robot, list[CoalDistancePair], np.ndarray, Scenario]:
    """A sphere of ``radius`` [m] at ``center`` and a 0.3 m hand translation past it.

    Returns (robot, pairs, q0, scenario): pairs of links 3-6 and the hand (meshes)
    against the sphere, or with ``capsules=True`` every capsule part of links 2-7, the
    hand and the fingers (33 pairs); the hand moves 0.3 m along +y (quintic, 3 s, then
    1 s hold) from :data:`PANDA_READY`.
    """
    robot = load_panda(capsules=capsules)
    q0 = PANDA_READY.copy()
    add_sphere_obstacle(robot, "sphere", center, radius)
    if capsules:
        gm = robot.geometry_model
        links = [g.name for g in gm.geometryObjects if g.name != "sphere" and not g.name.startswith(
            ("panda_link0", "panda_link1_"))]
        pairs = [CoalDistancePair(name, robot, name, "sphere") for name in links]
    else:
        pairs = [CoalDistancePair(link, robot, f"{link}_0", "sphere")
                 for link in ("panda_link3", "panda_link4", "panda_link5", "panda_link6", "panda_hand")]
    return robot, pairs, q0, scenarios.get("panda_past_sphere")
