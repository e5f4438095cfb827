"""What a call of a compiled function costs for its arguments: numba's dispatcher unboxes
each array argument, so a kernel called once per tick with many of the resolver's arrays
pays for each of them. Times a kernel that does nothing but read one entry, called with
its arrays as arguments and with the same arrays as one table (``kernels.table``), min and
median of 5 rounds of 100,000 calls, ns a call.

    python benchmarks/probes/call_cost.py
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit

from vishard7_qp.kernels.table import ArrayTable, f64_matrix, f64_vector


@njit(cache=False)
def _nine(q, tw, a, b, c, d, e, f, g):
    return q[0] + tw[0] + a[0, 0] + g[0]


@njit(cache=False)
def _table(q, tw, table):
    return q[0] + tw[0] + f64_matrix(table, 0)[0, 0] + f64_vector(table, 6)[0]


@njit(cache=False)
def _two(q, tw):
    return q[0] + tw[0]


def _time(f, n=100_000) -> tuple[float, float]:
    for _ in range(2000):
        f()
    rounds = []
    for _ in range(5):
        t = time.perf_counter_ns()
        for _ in range(n):
            f()
        rounds.append((time.perf_counter_ns() - t) / n)
    return min(rounds), float(np.median(rounds))


def main() -> None:
    q, tw = np.ones(7), np.ones(6)
    arrays = [np.ones((6, 7)), np.ones((7, 13)), np.ones((4, 40)), np.ones((10, 40)), np.ones(3000), np.ones(30),
              np.ones(20)]
    table = ArrayTable(arrays).table
    for label, f in (("2 arrays (q, twist)", lambda: _two(q, tw)),
                     ("9 arrays (q, twist and 7 more)", lambda: _nine(q, tw, *arrays)),
                     ("q, twist and a table of the 7", lambda: _table(q, tw, table))):
        lo, med = _time(f)
        print(f"{label:32s} min {lo:6.0f} ns, median {med:6.0f} ns")


if __name__ == "__main__":
    main()
