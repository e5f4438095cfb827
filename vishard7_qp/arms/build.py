"""The arm a config's ``[robot]`` section names, built for the command line.

:func:`build_arm` makes the robot, its distance pairs and its start posture from
:class:`~vishard7_qp.config.RobotConfig`: VISHARD7 (its pairs come from the config's
``[geometry]``, its start posture from each scenario), example-robot-data's Panda, or
any URDF. For an arm other than VISHARD7 every collision geometry on a moving link is
paired with every sphere of ``robot.spheres``; with primitive shapes (the Panda's
capsule model) the compiled tick computes them all (docs/arms.md).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from ..config import RobotConfig
from ..distances.coal import CoalDistancePair, add_sphere_obstacle
from ..distances.pair import DistancePair
from ..errors import ConfigError
from ..robot import Robot

__all__ = ["Arm", "build_arm"]


class Arm(NamedTuple):
    """What :func:`build_arm` gives: the robot, its pairs (None: the resolver's own,
    VISHARD7's from ``[geometry]``) and the start posture (None: each scenario's, VISHARD7)."""

    robot: Robot
    pairs: list[DistancePair] | None
    q0: np.ndarray | None

    @property
    def is_vishard7(self) -> bool:
        return self.pairs is None


def build_arm(config: RobotConfig) -> Arm:
    """The arm of ``config`` (``[robot]``).

    Raises:
        ConfigError: the frame is not in the model, q0 has the wrong length or lies
            outside the joint limits, or the URDF cannot be read.
    """
    if config.model == "vishard7":
        from ..vishard7.model import Vishard7

        return Arm(Vishard7(), None, None)
    if config.model == "panda":
        from .panda import PANDA_READY, panda_models

        model, collision = panda_models(capsules=config.collision == "capsules")
        frame, default_q0 = config.frame or "panda_hand_tcp", PANDA_READY
    else:
        path = Path(config.model)
        if not path.is_file():
            raise ConfigError("robot.model", f"no URDF file at {path}", "a path to a readable .urdf file")
        try:
            # package:// URIs resolve against the URDF's folder and its ancestors
            dirs = [str(p) for p in path.resolve().parents]
            model, collision, _ = pin.buildModelsFromUrdf(str(path), package_dirs=dirs)
        except (RuntimeError, ValueError) as exc:
            raise ConfigError("robot.model", f"{path} could not be read ({exc})", "a valid URDF") from None
        frame, default_q0 = config.frame, None
    if not model.existFrame(frame):
        names = [f.name for f in model.frames][1:]
        raise ConfigError("robot.frame", f"no frame {frame!r} in {model.name!r}",
                          ", ".join(names[:12]) + (", ..." if len(names) > 12 else ""))
    robot = Robot(model, frame, geometry_model=collision)
    q0 = np.array(config.q0 if config.q0 else default_q0, dtype=float)
    if q0.shape != (robot.nv,):
        raise ConfigError("robot.q0", f"got {len(config.q0)} values", f"{robot.nv} values, one per joint")
    low, high = model.lowerPositionLimit, model.upperPositionLimit
    if np.any(q0 < low) or np.any(q0 > high):
        k = int(np.argmax((q0 < low) | (q0 > high)))
        raise ConfigError(f"robot.q0[{k}]", f"{q0[k]!r} is outside the joint's range",
                          f"[{low[k]:.4g}, {high[k]:.4g}]")
    obstacles = []
    for i, (x, y, z, radius) in enumerate(config.spheres):
        name = "sphere" if len(config.spheres) == 1 else f"sphere{i}"
        obstacles.append(add_sphere_obstacle(robot, name, (x, y, z), radius))
    gm = robot.geometry_model
    links = [g.name for g in gm.geometryObjects if g.parentJoint != 0 and g.name not in obstacles]
    pairs: list[DistancePair] = [
        CoalDistancePair(link if len(obstacles) == 1 else f"{link}/{obstacle}", robot, link, obstacle)
        for obstacle in obstacles for link in links]
    return Arm(robot, pairs, q0)

