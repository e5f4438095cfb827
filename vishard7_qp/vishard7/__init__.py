"""The VISHARD7 device: its model and closed-form kinematics, its clearance model
(link 4 against the column and the operator's arm) and its planar distance pairs."""

from .model import (
           Q6,
           ClearanceShapes,
           Link4Segment,
           Vishard7,
           Vishard7Geometry,
           link4_point_jacobian,
           urdf_path,
)

__all__ = ["ClearanceShapes", "Link4Segment", "Q6", "Vishard7", "Vishard7Geometry", "link4_point_jacobian",
           "urdf_path"]
