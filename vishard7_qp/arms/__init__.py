"""Redundant arms other than VISHARD7, built from a config: a URDF, its coal pairs and
obstacles (:func:`build_arm`); the Franka Panda ready-made."""

from .build import Arm, build_arm

__all__ = ["Arm", "build_arm"]
