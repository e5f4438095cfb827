"""Distance pairs: closest points, unit normal and the Jacobians behind them.

A :class:`DistancePair` turns the robot's current kinematics into a typed
:class:`Proximity`. The same proximities feed the escape-velocity criterion of the
gradient-projection resolvers (paper eqs. 16-18) and the velocity dampers of the QP
(docs/formulation.md §5), so both schemes see exactly the same geometry.

Robot-agnostic: VISHARD7's planar pairs are in :mod:`vishard7_qp.vishard7.pairs`, the
coal pairs of any URDF in :mod:`vishard7_qp.distances.coal`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from ..robot import Robot

__all__ = ["Proximity", "Witnesses", "as_witnesses", "DistancePair", "CompiledPair"]


class Proximity(NamedTuple):
    """Closest approach of one robot link to one obstacle at the current posture.

    Attributes:
        name: Name of the pair, e.g. ``"machine"`` or ``"human"``.
        distance: Distance d [m] between the two closest points.
        point: Closest point on the robot link [m], shape (k,) with k = 2 (planar) or 3.
        obstacle_point: Closest point on the obstacle [m], shape (k,).
        normal: Unit vector from ``obstacle_point`` to ``point``, shape (k,).
        s: Parameter of ``point`` along the link segment (paper eq. 3), NaN if none.
        jacobian: Velocity of ``point`` as a function of q̇, shape (k, nv).
        obstacle_jacobian: Velocity of ``obstacle_point`` as a function of q̇, shape
            (k, nv), or None for a static obstacle (the column).
    """

    name: str
    distance: float
    point: np.ndarray
    obstacle_point: np.ndarray
    normal: np.ndarray
    s: float
    jacobian: np.ndarray
    obstacle_jacobian: np.ndarray | None = None

    def distance_rate_row(self) -> np.ndarray:
        """Row r (nv,) with ḋ = r · q̇ = nᵀ (J_cp − J_o) q̇  [m/s per unit q̇]."""
        jac = self.jacobian if self.obstacle_jacobian is None else self.jacobian - self.obstacle_jacobian
        return self.normal @ jac


class Witnesses(NamedTuple):
    """The candidate closest features of one pair, k of them, as distances and rows.

    A pair of convex bodies is as close as its closest feature: a vertex of one body
    against the other body. Each such feature moves smoothly with q, while the
    closest one switches (a face of link 4 turning parallel to a face of the column).
    A damper row per feature keeps every one of them, hence the clearance, and a q̇
    that stays continuous through the switch. A pair with one feature (the paper's
    point model, coal pairs) has k = 1. A feature with ``distance = +inf`` is unused
    this tick (its rows are zero), which keeps k constant from tick to tick.

    Attributes:
        distance: (k,) signed distance of each feature [m] (negative: penetration).
        link_row: (k, nv) nᵀ J_p: the link point's velocity along the normal per unit
            q̇. H_CA of the feature is ``link_row (d_f − d)/d_f`` (paper eq. 18).
        rate_row: (k, nv) nᵀ (J_p − J_o): ḋ = rate_row @ q̇ [m/s per unit q̇].
    """

    distance: np.ndarray
    link_row: np.ndarray
    rate_row: np.ndarray

    @classmethod
    def from_proximity(cls, prox: Proximity) -> Witnesses:
        """The one-feature witnesses of a single closest approach."""
        return cls(np.array((prox.distance,)), (prox.normal @ prox.jacobian)[None, :],
                   prox.distance_rate_row()[None, :])


def as_witnesses(item: Proximity | Witnesses) -> Witnesses:
    """``item`` as :class:`Witnesses` (a :class:`Proximity` becomes one feature)."""
    return item if isinstance(item, Witnesses) else Witnesses.from_proximity(item)


class DistancePair(ABC):
    """One robot link against one obstacle; :meth:`compute` after ``robot.update``."""

    name: str
    #: Number of features :meth:`evaluate` reports (constant for a pair).
    witness_count: int = 1

    @abstractmethod
    def compute(self, robot: Robot) -> Proximity:
        """The pair's closest approach at the robot's current (updated) posture."""

    def evaluate(self, robot: Robot) -> tuple[Proximity, Witnesses]:
        """The closest approach and every candidate feature (one: the closest)."""
        prox = self.compute(robot)
        return prox, Witnesses.from_proximity(prox)


@runtime_checkable
class CompiledPair(Protocol):
    """A pair whose features the compiled tick computes itself (VISHARD7's closed-form
    link 4): ``kernel_spec()`` gives its kind (``kernels.PAIR_*``) and its parameter row
    (``kernels.N_PP`` columns, ``kernels.PP_*``), or None where it must take the generic
    path (a segment that is not the closed-form link 4)."""

    def kernel_spec(self) -> tuple[int, list[float]] | None: ...
