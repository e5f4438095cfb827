"""The QP of a tick, built apart from its solve: the problem's matrices, the velocity
dampers and limits that fill its rows, and the backends that solve it."""

from .backends import Backend, make_backend
from .problem import QPProblem

__all__ = ["Backend", "QPProblem", "make_backend"]
