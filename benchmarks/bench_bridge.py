"""Round trip of the UDP bridge as a device loop sees it (docs/bridge.md).

Starts ``vishard7-qp serve`` (qp, defaults) on a free loopback port, then

* the C client (examples/bridge_client.c, built with cc) at 1 kHz for ``--seconds``:
  round trip p50, p99, p99.9, max, replies, deadline misses (no reply in 0.8 ms) and
  replies later than 500 µs;
* the Python client (``vishard7_qp.bridge.Client``) paced at 1 kHz for ``--python-ticks``.

    python benchmarks/bench_bridge.py                    # 60 s C loop, spin server (~1.5 min)
    python benchmarks/bench_bridge.py --poll block --seconds 10
    python benchmarks/bench_bridge.py --client-wait poll   # the C client sleeps in poll()
    python benchmarks/bench_bridge.py --seconds 3600 --python-ticks 1000   # an hour's soak

Writes bridge.json and bridge.md to ``--out`` (default results/bench/).
"""

from __future__ import annotations

import argparse
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import common
import numpy as np

import vishard7_qp as v7
from vishard7_qp.bridge import Client

ROOT = Path(__file__).resolve().parent.parent


def _serve(poll: str, keep_gc: bool = False, cpu: int | None = None, realtime: bool = False,
           resolver: str = "qp") -> tuple[subprocess.Popen, int]:
    proc = subprocess.Popen([sys.executable, "-m", "vishard7_qp", "serve", "--port", "0", "--poll", poll,
                             "--resolver", resolver]
                            + (["--keep-gc"] if keep_gc else []) + ([] if cpu is None else ["--cpu", str(cpu)])
                            + (["--realtime"] if realtime else []),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    if "udp://127.0.0.1:" not in line:
        raise SystemExit(f"the server did not start: {line}{proc.stderr.read()}")
    return proc, int(line.split("udp://127.0.0.1:")[1].split()[0])


def c_client(port: int, seconds: float, cpu: int | None = None, wait: str = "spin") -> dict:
    """The C loop's own report, parsed (pinned to ``cpu`` when given; ``wait``: its
    --wait, spin or poll for the reply)."""
    if shutil.which("cc") is None:
        return {"skipped": "no C compiler (cc)"}
    with tempfile.TemporaryDirectory() as tmp:
        exe = Path(tmp) / "bridge_client"
        subprocess.run(["cc", "-O2", "-Wall", str(ROOT / "examples" / "bridge_client.c"), "-lm", "-o", str(exe)],
                       check=True)
        pin = (lambda: os.sched_setaffinity(0, {cpu})) if cpu is not None else None
        out = subprocess.run([str(exe), "--port", str(port), "--seconds", str(seconds), "--wait", wait],
                             capture_output=True,
                             text=True, check=True, timeout=seconds + 60, preexec_fn=pin).stdout
    num = r"([-0-9.eEnaif]+)"
    m = re.search(r"ticks (\d+) replies (\d+) errors (\d+)", out)
    r = re.search(rf"p50 {num} p99 {num} p99.9 {num} max {num}", out)
    d = re.search(r"deadline misses: (\d+) without a reply .*?, (\d+) over", out)
    return {"ticks": int(m[1]), "replies": int(m[2]), "errors": int(m[3]), "p50_us": float(r[1]),
            "p99_us": float(r[2]), "p999_us": float(r[3]), "max_us": float(r[4]), "no_reply": int(d[1]),
            "over_500us": int(d[2]), "report": out}


def _rss_kib(pid: int) -> int | None:
    """The process's resident set size [KiB] (Linux /proc), None elsewhere."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


class RssSampler:
    """The server's resident memory every ``every_s`` seconds while the C loop runs (a
    soak: flat over the run, or growing)."""

    def __init__(self, pid: int, every_s: float) -> None:
        import threading

        self.pid, self.every_s = pid, every_s
        self.samples: list[tuple[float, int]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        t0 = time.monotonic()
        while not self._stop.is_set():
            rss = _rss_kib(self.pid)
            if rss is not None:
                self.samples.append((time.monotonic() - t0, rss))
            self._stop.wait(self.every_s)

    def __enter__(self) -> RssSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        rss = _rss_kib(self.pid)
        if rss is not None:
            self.samples.append((self.samples[-1][0] if self.samples else 0.0, rss))

    def summary(self) -> dict:
        if not self.samples:
            return {"samples": 0}
        values = [r for _, r in self.samples]
        # after the first minute (allocations of the first ticks) to the end
        late = [r for t, r in self.samples if t >= 60.0] or values
        return {"samples": len(values), "first_kib": values[0], "last_kib": values[-1], "max_kib": max(values),
                "growth_after_60s_kib": late[-1] - late[0], "every_s": self.every_s}


def python_client(port: int, ticks: int) -> dict:
    """The Python client at 1 kHz (absolute deadlines by sleeping to the next ms)."""
    robot = v7.Vishard7()
    q = robot.posture_from_handle((0.30, 0.0), -math.pi / 2)
    rtt = np.empty(ticks)
    lost = 0
    with Client(port=port, timeout=0.0008) as client:
        start = time.perf_counter()
        for k in range(ticks):
            twist = np.array([0.0, 0.05 * math.sin(math.pi * k * 1e-3), 0.0, 0.0, 0.0,
                              0.3 * math.sin(0.5 * math.pi * k * 1e-3)])
            t0 = time.perf_counter()
            try:
                out = client.step(q, twist)
                rtt[k] = (time.perf_counter() - t0) * 1e6
                q = q + 1e-3 * out.qdot
            except v7.Vishard7QPError:
                rtt[k] = math.nan
                lost += 1
            wait = start + (k + 1) * 1e-3 - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
    ok = rtt[np.isfinite(rtt)]
    return {"ticks": ticks, "no_reply": lost, **{f"{n}_us": float(np.percentile(ok, p)) for n, p in
                                                   (("p50", 50), ("p99", 99), ("p999", 99.9), ("max", 100))}}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="length of the C client's 1 kHz loop (default 60)")
    parser.add_argument("--python-ticks", type=int, default=5000, help="ticks of the Python client (default 5000)")
    parser.add_argument("--poll", choices=("spin", "block"), default="spin", help="the server's --poll (default spin)")
    parser.add_argument("--keep-gc", action="store_true", help="the server's --keep-gc (default: gc frozen and off)")
    parser.add_argument("--server-cpu", type=int, default=None, help="the server's --cpu (default: not pinned)")
    parser.add_argument("--client-cpu", type=int, default=None, help="pin the C client to this core (default: not)")
    parser.add_argument("--resolver", choices=v7.config.RESOLVER_KINDS, default="qp",
                        help="the server's resolver (default qp; before 2026-12-16 18:40 the bench ran "
                             "serve's own default, gp, while its table said qp)")
    parser.add_argument("--server-realtime", action="store_true",
                        help="the server's --realtime (SCHED_FIFO where permitted; default: normal priority)")
    parser.add_argument("--client-wait", choices=("spin", "poll"), default="spin",
                        help="how the C client waits for a reply: spin (busy, default) or poll (sleeps)")
    parser.add_argument("--out", default=str(common.RESULTS),
                        help="results folder (default: results/bench/, untracked; the committed ones: "
                             "benchmarks/results)")
    args = parser.parse_args(argv)
    if not args.seconds > 0 or args.python_ticks < 1:
        parser.error("--seconds must be > 0 and --python-ticks >= 1")
    proc, port = _serve(args.poll, args.keep_gc, args.server_cpu, args.server_realtime, args.resolver)
    try:
        with RssSampler(proc.pid, max(1.0, min(30.0, args.seconds / 60.0))) as rss:
            c = c_client(port, args.seconds, args.client_cpu, args.client_wait)
        py = python_client(port, args.python_ticks)
    finally:
        proc.terminate()
        server_report = proc.communicate(timeout=20)[0].strip().splitlines()[-1]
    payload = {"environment": common.environment(), "resolver": args.resolver, "poll": args.poll,
               "client_wait": args.client_wait,
               "keep_gc": args.keep_gc, "c": c, "python": py, "server_rss": rss.summary(),
               "server": server_report}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    common.write_json(out / "bridge.json", payload)
    env = payload["environment"]
    pinned = "".join(f", {n} {v}" for n, v in (("server --cpu", args.server_cpu), ("C client on core", args.client_cpu))
                     if v is not None) + (", server --realtime" if args.server_realtime else "")
    lines = [f"# UDP bridge round trip (server --poll {args.poll}{', --keep-gc' if args.keep_gc else ''}{pinned}, "
             f"C client --wait {args.client_wait})", "",
             common.environment_markdown(env), "", f"Loopback, 1 kHz; the {args.resolver} resolver with the defaults.", "",
             "| client | ticks | no reply | p50 [µs] | p99 [µs] | p99.9 [µs] | max [µs] | over 500 µs |",
             "|---|---|---|---|---|---|---|---|"]
    if "skipped" not in c:
        lines.append(f"| C (examples/bridge_client.c) | {c['ticks']} | {c['no_reply']} | {c['p50_us']:.0f} | "
                     f"{c['p99_us']:.0f} | {c['p999_us']:.0f} | {c['max_us']:.0f} | {c['over_500us']} |")
    lines.append(f"| Python (bridge.Client) | {py['ticks']} | {py['no_reply']} | {py['p50_us']:.0f} | "
                 f"{py['p99_us']:.0f} | {py['p999_us']:.0f} | {py['max_us']:.0f} | – |")
    r = payload["server_rss"]
    if r.get("samples"):
        lines += ["", f"Server resident memory during the C loop ({r['samples']} samples every {r['every_s']:g} s): "
                      f"{r['first_kib']} KiB at the start, {r['last_kib']} KiB at the end, max {r['max_kib']} KiB; "
                      f"growth after the first minute (the whole run if shorter) {r['growth_after_60s_kib']} KiB."]
    lines += ["", f"Server: {server_report}"]
    (out / "bridge.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
