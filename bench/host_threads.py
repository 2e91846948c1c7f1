"""Host CPU per frame by thread, in the steady state of one paced session (issue 11's split).

Runs the built-in default (or ``--config``) paced, as ``hil acquire`` does (mock boards in
their own process, recording, CAN object list), after a 5-frame warm-up session, and reads
every thread's CPU time (``/proc/self/task/<tid>/stat``) and voluntary / involuntary
context switches (``.../status``) at session frame ``--skip`` and at the last frame, from the
``on_frame`` callback: what opening and closing a session costs stays out. The ticks of
``stat`` are 10 ms, so a thread's figure is good to about 10 ms over the frames measured.
Beside it, the session's own stage times (``timing_s``, thread CPU, whole session).

Prints the split and, last, one JSON object: ``process_ms_per_frame``, ``threads`` (name ->
ms, voluntary, involuntary switches per frame), ``stages_ms``, ``load_average``.

Usage: ``python bench/host_threads.py [--frames 300] [--skip 10] [--config PATH] [--set KEY=VALUE ...]``
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import threading
import time
from pathlib import Path

from hil.bench import Bench
from hil.config import load_config

_TICK = os.sysconf("SC_CLK_TCK")


def snapshot() -> dict[int, tuple[str, float, int, int]]:
    """tid -> (thread name, CPU s, voluntary, involuntary switches) of this process's Python threads."""
    out = {}
    for t in threading.enumerate():
        try:
            stat = Path(f"/proc/self/task/{t.native_id}/stat").read_text().rsplit(")", 1)[1].split()
            status = Path(f"/proc/self/task/{t.native_id}/status").read_text()
        except OSError:
            continue  # ended meanwhile
        vol = int(status.split("\nvoluntary_ctxt_switches:")[1].split()[0])
        inv = int(status.split("nonvoluntary_ctxt_switches:")[1].split()[0])
        name = t.name.split(" ")[0] + (" " + t.name.rsplit(":", 1)[-1] if t.name.startswith("client") else "")
        out[t.native_id] = (name, (int(stat[11]) + int(stat[12])) / _TICK, vol, inv)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description="host CPU per frame by thread, steady state of a paced session")
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--skip", type=int, default=10, help="session frames before the measurement starts")
    parser.add_argument("--config", default=None, help="config file (default: the built-in default)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    if args.frames < args.skip + 2:
        parser.error("--frames must exceed --skip by at least 2")
    cfg = load_config(args.config, overrides=["mock.realtime=true", *args.set])
    marks: dict[str, tuple[dict, float]] = {}

    def on_frame(frame, targets) -> None:
        if frame.index in (args.skip, args.frames - 1):
            marks["a" if frame.index == args.skip else "b"] = (snapshot(), time.process_time())

    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp, Bench.open(cfg) as bench:
        bench.acquire(5, out_path=Path(tmp) / "warmup.h5")
        result = bench.acquire(args.frames, out_path=Path(tmp) / "recording.h5", on_frame=on_frame)
    (a, cpu_a), (b, cpu_b) = marks["a"], marks["b"]
    k = args.frames - 1 - args.skip
    threads: dict[str, list[float]] = {}
    for tid, (name, cpu, vol, inv) in b.items():
        if tid in a:
            row = threads.setdefault(name, [0.0, 0.0, 0.0])
            row[0] += (cpu - a[tid][1]) * 1e3 / k
            row[1] += (vol - a[tid][2]) / k
            row[2] += (inv - a[tid][3]) / k
    stages = {name: 1e3 * t / max(1, result.frames) for name, t in result.timing_s.items()}
    process_ms = (cpu_b - cpu_a) * 1e3 / k
    print(f"{result.frames} frames ({result.invalid_frames} invalid), {k} measured; load average {load:.2f}")
    print(f"whole process {process_ms:.3f} ms/frame")
    for name, (ms, vol, inv) in sorted(threads.items()):
        print(f"  {name:26s} {ms:7.3f} ms  voluntary {vol:5.2f}  involuntary {inv:5.2f} per frame")
    print("  session stages (thread CPU, whole session):", {s: round(v, 3) for s, v in stages.items()})
    print(json.dumps({"process_ms_per_frame": round(process_ms, 4),
                      "threads": {n: [round(x, 4) for x in v] for n, v in threads.items()},
                      "stages_ms": {s: round(v, 4) for s, v in stages.items()}, "frames": result.frames,
                      "invalid_frames": result.invalid_frames, "load_average": [round(load, 2),
                                                                              round(os.getloadavg()[0], 2)]}))


if __name__ == "__main__":
    main()
