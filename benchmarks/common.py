"""Shared by the benchmark scripts: environment record, progress bar, result paths."""

from __future__ import annotations

import datetime as _dt
import importlib.metadata
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

#: The committed results (written only when asked: ``--out benchmarks/results``).
COMMITTED = Path(__file__).resolve().parent / "results"
#: Where a benchmark writes by default: outside the tracked tree (``/results/`` is ignored).
RESULTS = Path(__file__).resolve().parent.parent / "results" / "bench"

PACKAGES = ("vishard7-qp", "pin", "numpy", "scipy", "qpsolvers", "osqp", "proxsuite", "daqp", "quadprog",
            "clarabel", "piqp", "pin-pink", "matplotlib")


def cpu_model() -> str:
    """The CPU's model name (Linux /proc/cpuinfo, else platform)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def environment() -> dict[str, Any]:
    """Versions, CPU, Python and date, recorded in every results file."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "date_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "openblas_coretype": os.environ.get("OPENBLAS_CORETYPE"),
        "packages": versions,
    }


def environment_markdown(env: dict[str, Any]) -> str:
    """One paragraph naming the environment, for the top of a Markdown report."""
    pk = ", ".join(f"{k} {v}" for k, v in env["packages"].items() if v)
    return (f"Measured {env['date_utc']} on {env['cpu']} ({env['cores']} cores), Python {env['python']}, "
            f"{env['platform']}. Packages: {pk}.\n")


def write_json(path: Path, payload: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=2, default=float) + "\n")


class Progress:
    """A text progress bar on stderr (no dependency).

    On a terminal it redraws one line; otherwise (a log file, CI) it prints a line at
    every tenth of the work, so long runs still show they are alive.
    """

    def __init__(self, total: int, label: str = "", enabled: bool = True) -> None:
        self.total, self.label, self.enabled = max(total, 1), label, enabled
        self.tty = sys.stderr.isatty()
        self.done = 0
        self.start = time.perf_counter()

    def step(self, note: str = "") -> None:
        self.done += 1
        if not self.enabled:
            return
        frac = self.done / self.total
        elapsed = time.perf_counter() - self.start
        eta = elapsed / frac - elapsed
        line = f"{self.label} {self.done}/{self.total} {elapsed:5.0f}s eta {eta:4.0f}s {note[:40]}"
        if self.tty:
            bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
            end = "\n" if self.done >= self.total else ""
            sys.stderr.write(f"\r[{bar}] {line:80s}{end}")
        elif self.done == self.total or int(10 * frac) != int(10 * (self.done - 1) / self.total):
            sys.stderr.write(line + "\n")
        sys.stderr.flush()


def write_outputs(out: str | Path, name: str, payload: dict[str, Any], markdown: str) -> None:
    """``out/name.json`` and ``out/name.md`` (the folder made), and the table printed."""
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    write_json(folder / f"{name}.json", payload)
    (folder / f"{name}.md").write_text(markdown)
    print(markdown)
