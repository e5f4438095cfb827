"""Robot-agnostic distance pairs: the typed closest approach (:class:`Proximity`), the
pair interface (:class:`DistancePair`), coal pairs of any URDF, the primitive shapes and
the feature layout the compiled kernels read."""

from .coal import CoalDistancePair, add_sphere_obstacle
from .pair import DistancePair, Proximity, Witnesses, as_witnesses

__all__ = ["CoalDistancePair", "DistancePair", "Proximity", "Witnesses", "add_sphere_obstacle", "as_witnesses"]
