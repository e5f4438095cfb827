"""Break the maths on purpose and see which tests notice (issue "one truth in the code").

Each mutation is a text replacement in one source file of a scratch copy of HEAD (a git
worktree in a temporary folder); the named test files run against it (``pytest -q``, all
of them, the package imported from the copy), and the table lists which tests failed. A
mutation that no test catches "survives"; one that a single test catches is "weak" (the
goal: at least two tests aimed at each).

    python benchmarks/probes/mutations.py                 # every mutation (~1-2 min each:
    python benchmarks/probes/mutations.py limit_gain ...  # numba recompiles the kernels)

Writes benchmarks/results/mutations.md (the table of the last run).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
K = "vishard7_qp/kernels"  # a folder: the one module of it that holds the text

#: name: (file or folder, original text, mutated text, test files)
MUTATIONS = {
    "limit_gain_doubled": (K, "lb[k] = max(-vmax[k], min(gain * (low[k] - q[k]), 0.0))",
                           "lb[k] = max(-vmax[k], min(2.0 * gain * (low[k] - q[k]), 0.0))",
                           ["tests/test_formulas.py", "tests/test_qp.py"]),
    "return_pull_off": (K, "out[k] = min(gain * max(below, 0.0), rate) - min(gain * max(above, 0.0), rate)",
                        "out[k] = 0.0", ["tests/test_formulas.py", "tests/test_qp.py", "tests/test_safety.py"]),
    "return_rate_ignored": (K, "out[k] = min(gain * max(below, 0.0), rate) - min(gain * max(above, 0.0), rate)",
                            "out[k] = gain * max(below, 0.0) - gain * max(above, 0.0)",
                            ["tests/test_formulas.py", "tests/test_qp.py"]),
    "damper_safety_plus_1cm": (K, "GH[r, nv] = max(gain * (d - safety), -recover) + feat[i, F_DRIFT]",
                               "GH[r, nv] = max(gain * (d - safety - 0.01), -recover) + feat[i, F_DRIFT]",
                               ["tests/test_formulas.py", "tests/test_qp.py"]),
    "damper_drift_ignored": (K, "GH[r, nv] = max(gain * (d - safety), -recover) + feat[i, F_DRIFT]",
                             "GH[r, nv] = max(gain * (d - safety), -recover)",
                             ["tests/test_formulas.py", "tests/test_faithful.py"]),
    "recovery_cap_off": (K, "GH[r, nv] = max(gain * (d - safety), -recover) + feat[i, F_DRIFT]",
                         "GH[r, nv] = gain * (d - safety) + feat[i, F_DRIFT]",
                         ["tests/test_formulas.py", "tests/test_faithful.py"]),
    "c_sa_from_smallest": (K, "            top = max(top, c_ca[j])", "            top = c_ca[j] if j == 0 else min(top, c_ca[j])",
                           ["tests/test_formulas.py", "tests/test_gradient_projection.py", "tests/test_criteria.py"]),
    "per_tick_bound_off": (K, "            if fits:", "            if False:",
                           ["tests/test_faithful.py", "tests/test_damping.py", "tests/test_qp.py"]),
    "damped_rho_is_inverse_lambda2": (K, "rho = min(rho, 1.0 / (need - s2) if 2.0 * s2 >= need else max(4.0 * s2 / (need * need), RHO_MIN))",
                                      "rho = min(rho, 1.0 / (need - s2))",
                                      ["tests/test_faithful.py", "tests/test_damping.py", "tests/test_benchmarks.py"]),
    "giveway_cap_off": (K, "            cap = max(cap, -GH[r, nv])", "            cap = math.inf",
                        ["tests/test_faithful.py", "tests/test_kernels.py", "tests/test_benchmarks.py"]),
    "least_change_off": (K, "    mu = prm[P_CHANGE]\n    if mu <= 0.0", "    mu = 0.0\n    if mu <= 0.0",
                         ["tests/test_faithful.py", "tests/test_benchmarks.py"]),
    "least_change_off_reduced": (K, "    blend = mu > 0.0 and info[I_RATEBOX] != 0.0", "    blend = False",
                                 ["tests/test_reduced.py", "tests/test_panda.py", "tests/test_faithful.py"]),
    "smooth_level_off": (K, "            if info[I_RATEBOX] == 0.0 or prm[P_SOFT] == 0.0 or info[I_STILL] == 0.0:",
                         "            if True:", ["tests/test_faithful.py"]),
    "fallback_unscaled": ("vishard7_qp/resolvers/qp.py", "        return alpha * candidate", "        return candidate",
                          ["tests/test_safety.py", "tests/test_qp.py"]),
    "safe_velocity_zero": ("vishard7_qp/resolvers/qp.py", "        return alpha * candidate", "        return 0.0 * candidate",
                           ["tests/test_safety.py", "tests/test_qp.py"]),
    "broad_phase_ignores_obstacle_speed": (K, "            if gain * (d - safety) - vo >= shapes[j, S_SPEED]:",
                                           "            if gain * (d - safety) >= shapes[j, S_SPEED]:",
                                           ["tests/test_primitives.py"]),
    "broad_phase_ignores_c_ca": (K, "        if gain > 0.0 and d >= d_max:", "        if gain > 0.0:",
                                 ["tests/test_primitives.py"]),
    "general_backend_damped_ticks_kept": (K, "            if prm[P_DEFER] != 0.0:", "            if False:",
                                          ["tests/test_faithful.py"]),
    "singularity_xi_halved": (K, "    GH[r, nv] = xi * (margin - safety) / (influence - safety)",
                              "    GH[r, nv] = 0.5 * xi * (margin - safety) / (influence - safety)",
                              ["tests/test_qp.py", "tests/test_safety.py", "tests/test_constraints.py"]),
}


def _holder(where: Path, text: str) -> Path | None:
    """The file ``where`` is, or the one file of the folder ``where`` that holds ``text``."""
    if where.is_file():
        return where
    holders = [f for f in sorted(where.glob("*.py")) if text in f.read_text()]
    return holders[0] if len(holders) == 1 else None


def _run(tree: Path, tests: list[str]) -> tuple[list[str], str]:
    """The failed tests' names and pytest's last line."""
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rf", "-p", "no:cacheprovider", *tests],
                          cwd=tree, capture_output=True, text=True, env={"PYTHONPATH": str(tree), "PATH": "/usr/bin:/bin"})
    lines = [line for line in proc.stdout.splitlines() if line.strip()]
    last = lines[-1:] or ["(no output)"]
    if proc.returncode != 0 and not any(w in last[0] for w in ("failed", "error")):
        raise RuntimeError(f"the mutant did not run: {(proc.stdout + proc.stderr)[-400:]}")
    failed = [line.split()[1].split("::")[-1] for line in lines if line.startswith("FAILED ")]
    return failed, last[0].strip("= ")


def main(names: list[str]) -> None:
    chosen = names or list(MUTATIONS)
    rows = []
    with tempfile.TemporaryDirectory(prefix="mutants-") as tmp:
        tree = Path(tmp) / "tree"
        subprocess.run(["git", "worktree", "add", "--detach", str(tree), "HEAD"], cwd=ROOT, check=True,
                       capture_output=True)
        try:
            for name in chosen:
                where, old, new, tests = MUTATIONS[name]
                path = _holder(tree / where, old)
                src = path.read_text() if path else ""
                if src.count(old) != 1:
                    rows.append((name, "text not found once", ""))
                    continue
                path.write_text(src.replace(old, new))
                t0 = time.perf_counter()
                failed: list[str] = []
                try:
                    failed, last = _run(tree, [t for t in tests if (tree / t).exists()])
                    verdict = ("SURVIVES" if not failed else "weak: 1 test" if len(failed) == 1
                               else f"caught by {len(failed)}")
                except RuntimeError as exc:  # a mutant that does not compile is no evidence
                    verdict, last = "mutant broken", str(exc).splitlines()[-1][:80]
                path.write_text(src)
                rows.append((name, verdict, f"{', '.join(failed) or '-'} [{last}, {time.perf_counter() - t0:.0f} s]"))
                print(f"{name}: {rows[-1][1]}: {last}", flush=True)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, capture_output=True)
    out = ROOT / "benchmarks" / "results" / "mutations.md"
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip()
    day = time.strftime('%Y-%m-%d', time.gmtime())
    # a run of some mutations updates their rows and keeps the others' (each row says
    # on which commit it was run)
    kept = _read_rows(out) if names else {}
    for n, r, t in rows:
        kept[n] = (r, t, f"{commit} ({day})")
    order = [n for n in MUTATIONS if n in kept] + [n for n in kept if n not in MUTATIONS]
    lines = ["`python benchmarks/probes/mutations.py [NAME ...]`: each mutation applied alone to a scratch copy of",
             "HEAD; the test files named in the script run in full. SURVIVES: no test failed; weak: one did.", "",
             "| mutation | result | failed tests [pytest's summary, time] | run on |", "|---|---|---|---|"]
    lines += [f"| {n} | {kept[n][0]} | {kept[n][1]} | {kept[n][2]} |" for n in order]
    out.write_text("\n".join(lines) + "\n")
    print(out)


def _read_rows(path: Path) -> dict[str, tuple[str, str, str]]:
    """The rows of an earlier table: name -> (result, tests, run on)."""
    rows: dict[str, tuple[str, str, str]] = {}
    if not path.is_file():
        return rows
    for line in path.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
        if len(cells) == 4 and cells[0] not in ("mutation", "---") and not cells[0].startswith("-"):
            rows[cells[0]] = (cells[1], cells[2], cells[3])
    return rows

if __name__ == "__main__":
    main(sys.argv[1:])
