"""Re-run the qp runs that failed a criterion in the committed 10,000-run sweep
(benchmarks/results/sweep_10k/sweep.json.gz): uncommanded motion over 5 mm/s or
0.02 rad/s, coal clearance below d_s - 1 mm, and 20 of those with a per-tick change over
0.5; prints, per group, what the current code gives on the same runs.

    python benchmarks/probes/recheck_sweep_failures.py        # ~2 min on 2 cores
"""

from __future__ import annotations

import gzip
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import bench_compare as bc  # noqa: E402

import vishard7_qp as v7  # noqa: E402


def main() -> None:
    d = json.load(gzip.open(Path(__file__).resolve().parents[1] / "results" / "sweep_10k" / "sweep.json.gz"))
    qp = [c[1] for c in d["summaries"]]
    unf = [s["scenario"] for s in qp if s["max_uncommanded_linear"] > 5e-3 or s["max_uncommanded_angular"] > 0.02]
    low = [s["scenario"] for s in sorted(qp, key=lambda s: s["min_clearance_coal"]) if s["min_clearance_coal"] < 0.049]
    jump = [s["scenario"] for s in qp if s["max_qdot_change"] > 0.5 and s["scenario"] not in unf][:20]
    names = set(unf) | set(low) | set(jump)
    robot = v7.Vishard7()
    cases = []
    for sc, q0 in bc.candidates(31, robot):
        if sc.name in names:
            cases.append((sc, q0, (("gp-sa", None), ("qp", None)), v7.Config().to_dict()))
            if len(cases) == len(names): break
    with ProcessPoolExecutor(2) as ex:
        out = {r[1]["scenario"]: r[1] for r in ex.map(bc._run_case, cases) if r is not None}
    for label, group in (("unfaithful before", unf), ("below d_s before", low), ("jump > 0.5 before", jump)):
        g = [out[n] for n in group if n in out]
        print(f"{label}: {len(group)} runs; now: max uncommanded {max(s['max_uncommanded_linear'] for s in g):.4f} m/s "
              f"{max(s['max_uncommanded_angular'] for s in g):.4f} rad/s, below d_s (coal) {sum(s['min_clearance_coal'] < 0.049 for s in g)}, "
              f"min coal {min(s['min_clearance_coal'] for s in g):.4f}, runs with dq > 0.5: {sum(s['max_qdot_change'] > 0.5 for s in g)}, max dq {max(s['max_qdot_change'] for s in g):.2f}")


if __name__ == "__main__":
    main()
