"""A resolver's own arrays handed to a compiled entry point as one int64 table of their
addresses and shapes (:class:`ArrayTable`), and the compiled side that reads them back
(:func:`f64_vector`, :func:`f64_matrix`, :func:`i64_vector`).

Why: numba's dispatcher unboxes every array argument of a call, about 0.1-0.2 µs each
on this project's machines (a call with 9 arrays 1.4-2.2 µs, with 3 arrays 0.6 µs:
``benchmarks/probes/call_cost.py``). The arrays a resolver owns (its workspace, pair
parameters, Jacobian, kept obstacle states) keep their memory for its life, so the hot
entry points take them as one table built at allocation, and the caller's q, twist or
obstacle state, which change every tick, as arrays.

The table holds raw addresses: it keeps a reference to every array it lists (the table
array's ``base`` owns them, so holding the table alone is safe), and whoever replaces one
of those arrays in the resolver must build a new table (the resolvers do it in one place
per table), or the tick works on the old one.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence

import numpy as np
from numba import carray, config, njit, types
from numba.extending import intrinsic

#: int64 entries per array in a table: address, rows, columns (1 for a vector).
SLOT = 3


def _pointer_at(dtype):
    """An intrinsic that makes the ``dtype`` pointer at an integer address."""

    def at(typingctx, address):
        sig = types.CPointer(dtype)(types.int64)

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(types.CPointer(dtype)))

        return sig, codegen

    at.__name__ = at.__qualname__ = f"pointer_at_{dtype}"  # (one name per intrinsic)
    return intrinsic(at)


_f64_at, _i64_at = _pointer_at(types.float64), _pointer_at(types.int64)


@njit(cache=True, inline="always")
def f64_vector(table, slot):
    """The float64 vector of ``slot`` of ``table`` (a view of the array listed there)."""
    k = SLOT * slot
    return carray(_f64_at(table[k]), (table[k + 1],))


@njit(cache=True, inline="always")
def f64_matrix(table, slot):
    """The C-ordered float64 matrix of ``slot`` of ``table``."""
    k = SLOT * slot
    return carray(_f64_at(table[k]), (table[k + 1], table[k + 2]))


@njit(cache=True, inline="always")
def i64_vector(table, slot):
    """The int64 vector of ``slot`` of ``table``."""
    k = SLOT * slot
    return carray(_i64_at(table[k]), (table[k + 1],))


if config.DISABLE_JIT:  # (NUMBA_DISABLE_JIT=1, for debugging and coverage: no pointers in Python)
    #: The arrays of every live table, by address (what the pure-Python readers return).
    _BY_ADDRESS: weakref.WeakValueDictionary = weakref.WeakValueDictionary()

    def f64_vector(table, slot):  # noqa: F811 (the compiled readers' pure-Python twins)
        return _BY_ADDRESS[int(table[SLOT * slot])].reshape(-1)

    def f64_matrix(table, slot):  # noqa: F811
        k = SLOT * slot
        return _BY_ADDRESS[int(table[k])].reshape((int(table[k + 1]), int(table[k + 2])))

    i64_vector = f64_vector


class _Keeper:
    """The owner of a table's int64 buffer and of the arrays it lists: the table is a
    view of it (its ``base``), so the table alone keeps them alive."""

    __slots__ = ("arrays", "buffer", "__array_interface__")

    def __init__(self, arrays: tuple, buffer: np.ndarray) -> None:
        self.arrays, self.buffer = arrays, buffer
        self.__array_interface__ = buffer.__array_interface__


class ArrayTable:
    """The addresses and shapes of ``arrays``, in order, as an int64 vector
    (:attr:`table`, what the compiled entry points take). The table holds a reference
    to each array (it is a view of an owner of them): while anyone holds the table, the
    memory it points to is theirs — keeping ``.table`` alone is enough.

    Raises:
        TypeError: an entry is not a writable C-contiguous float64 or int64 array of
            one or two dimensions (what the compiled readers can view).
    """

    __slots__ = ("arrays", "table")

    def __init__(self, arrays: Sequence[np.ndarray]) -> None:
        rows = []
        for i, a in enumerate(arrays):
            if not (type(a) is np.ndarray and a.dtype in (np.float64, np.int64) and a.ndim in (1, 2)
                    and a.flags.c_contiguous and a.flags.writeable):
                raise TypeError(f"table entry {i}: expected a writable C-contiguous float64 or int64 array of "
                                f"1 or 2 dimensions, got {type(a).__name__} {getattr(a, 'dtype', '')} "
                                f"{getattr(a, 'shape', '')}")
            rows.append((a.ctypes.data, a.shape[0], a.shape[1] if a.ndim == 2 else 1))
        #: The arrays listed.
        self.arrays = tuple(arrays)
        if config.DISABLE_JIT:
            for a in self.arrays:
                _BY_ADDRESS[a.ctypes.data] = a
        buffer = np.array(rows, dtype=np.int64).reshape(-1) if rows else np.zeros(0, dtype=np.int64)
        #: (SLOT × len(arrays),) int64: per array its address, rows and columns; its
        #: ``base`` holds the arrays.
        self.table = np.asarray(_Keeper(self.arrays, buffer))
