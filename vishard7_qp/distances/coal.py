"""Distance pairs between collision geometries, computed by coal through pinocchio.

For robots other than VISHARD7 (the planar closed form of the paper does not apply):
a robot link's collision geometry against an obstacle geometry of the same pinocchio
``GeometryModel``. The witness point on the link moves with the link's joint, so its
Jacobian is J_p = J_v − [p − o]× J_ω from the joint's base-aligned Jacobian.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from ..errors import InputError, ModelError, UnknownNameError
from ..robot import Robot
from .pair import DistancePair, Proximity

__all__ = ["CoalDistancePair", "add_sphere_obstacle"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def add_sphere_obstacle(robot: Robot, name: str, center: Sequence[float], radius: float) -> str:
    """Add a fixed sphere [m] to the robot's geometry model (attached to the world).

    Returns the geometry's name. The robot's geometry data is rebuilt.
    """
    import coal

    if robot.geometry_model is None:
        raise ModelError("the robot has no geometry model; build it with one to add obstacles")
    if not radius > 0.0:
        raise InputError("radius", f"must be > 0 m, got {radius!r}")
    placement = pin.SE3(np.eye(3), np.asarray(center, dtype=float))
    obj = pin.GeometryObject(name, 0, placement, coal.Sphere(float(radius)))
    robot.geometry_model.addGeometryObject(obj)
    robot.geometry_data = robot.geometry_model.createData()
    return name


class CoalDistancePair(DistancePair):
    """Distance between a robot geometry and an obstacle geometry (coal).

    Args:
        name: Pair name (used in logs and summaries).
        robot: Robot whose ``geometry_model`` holds both geometries.
        link_geometry: Name of the robot's collision geometry (e.g. "panda_link4_0").
        obstacle_geometry: Name of the obstacle geometry (e.g. from
            :func:`add_sphere_obstacle`), attached to the world (static).
    """

    def __init__(self, name: str, robot: Robot, link_geometry: str, obstacle_geometry: str) -> None:
        gm = robot.geometry_model
        if gm is None:
            raise ModelError("the robot has no geometry model")
        names = [g.name for g in gm.geometryObjects]
        for geom in (link_geometry, obstacle_geometry):
            if not gm.existGeometryName(geom):
                raise UnknownNameError("geometry", geom, names)
        self.name = name
        i1, i2 = gm.getGeometryId(link_geometry), gm.getGeometryId(obstacle_geometry)
        if gm.geometryObjects[i2].parentJoint != 0:
            raise ModelError(f"obstacle {obstacle_geometry!r} must be attached to the world (joint 0)")
        gm.addCollisionPair(pin.CollisionPair(i1, i2))
        self.pair_index = gm.findCollisionPair(pin.CollisionPair(i1, i2))
        #: The obstacle geometry's name and index: ``Resolver.step(obstacles={name: ...})``
        #: moves it for that resolver.
        self.obstacle_geometry = obstacle_geometry
        self.obstacle_id = int(i2)
        self.joint = gm.geometryObjects[i1].parentJoint
        robot.geometry_data = gm.createData()

    def compute(self, robot: Robot) -> Proximity:
        result = pin.computeDistance(robot.geometry_model, robot.geometry_data, self.pair_index)
        p_link = np.array(result.getNearestPoint1())
        p_obs = np.array(result.getNearestPoint2())
        d = float(result.min_distance)
        diff = p_link - p_obs
        norm = math.sqrt(float(diff @ diff))
        if norm > 1e-12:
            normal = diff / norm if d >= 0.0 else -diff / norm
        else:  # touching: coal's normal points from the link to the obstacle
            normal = -np.array(result.normal)
        jac = pin.getJointJacobian(robot.model, robot.data, self.joint, _LWA)
        r = p_link - robot.data.oMi[self.joint].translation
        # v_p = v_o + ω × r = v_o − [r]× ω
        skew = np.array(((0.0, -r[2], r[1]), (r[2], 0.0, -r[0]), (-r[1], r[0], 0.0)))
        jac_p = jac[:3] - skew @ jac[3:]
        return Proximity(self.name, d, p_link, p_obs, normal, math.nan, jac_p, None)
