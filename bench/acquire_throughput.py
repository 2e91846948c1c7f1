"""Acquisition throughput on the mock bench: host CPU per frame and the whole bench's result.

Runs each config (default: the built-in one, as ``hil acquire`` with no arguments, and
``examples/stepped.toml``, 1.04 ms frames; ``--set`` overrides keys of every config) for
``--frames`` frames with recording and CAN output, after a short warm-up, ``--repeats``
times, and prints one JSON object on its last line: ``{"runs": [...], "summary": {...}}``.
Per run:

- the whole bench, wall clock: ``frames`` produced (the session's frames), ``frames_lost``
  (arrived invalid: gap, overflow), ``frames_per_s`` (frames per wall-clock second; the
  mock ADC streams in real time by default, so this is about the frame rate unless the
  bench falls behind) against ``clock_frames_per_s`` (1 / frame interval);
- ``host_cpu_ms_per_frame``: CPU time of the host per frame, **all host threads**: the
  host process's ``time.process_time()`` when the mock runs in its own process
  (``[mock] process = "separate"``, the built-in default); inline, the mock's threads are
  in the same process, so the host threads (main, client readers, CAN sender) are summed
  from ``/proc/self/task`` instead; ``host_threads_ms`` splits it by thread;
- ``mock_cpu_ms_per_frame``: the mock server child's CPU per frame (separate only);
- ``real_time_factor`` = frame duration / host CPU per frame;
- ``stages_ms``: the session's own split of the main thread's time (link decode and
  assembly, processing, recording, output) and ``reader_ms`` (client reader threads);
- ``latency_ms``: median / p99 / max of each frame's last block at the host -> targets
  recorded and output; ``frames_per_batch``.

Usage: ``python bench/acquire_throughput.py [CONFIG ...] [--frames N] [--repeats R] [--set KEY=VALUE ...]``
(``default`` names the built-in config).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import threading
import time
from pathlib import Path

from hil.bench import Bench
from hil.config import load_config

ROOT = Path(__file__).resolve().parents[1]
_TICK = os.sysconf("SC_CLK_TCK")


def _stat_cpu_s(path: Path) -> float:
    """User + system CPU time in a /proc .../stat file, 0 if it is gone."""
    try:
        fields = path.read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / _TICK


class ThreadCpu:
    """CPU time of every Python thread of this process while it runs, by thread name.

    A sampling thread reads ``/proc/self/task/<tid>/stat`` every ``period_s``, so threads
    that start and end within the measurement (the session's CAN sender) are counted too,
    up to their last sample.
    """

    def __init__(self, period_s: float = 0.2) -> None:
        self.period_s = period_s
        self.first: dict[int, float] = {}
        self.last: dict[int, float] = {}
        self.names: dict[int, str] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bench-sampler", daemon=True)
        self.own_cpu_s = 0.0  #: the sampler's own CPU time (not the bench's subject)

    def _sample(self) -> None:
        for t in threading.enumerate():
            tid = t.native_id
            if tid is None or t is self._thread:
                continue
            cpu = _stat_cpu_s(Path(f"/proc/self/task/{tid}/stat"))
            if cpu == 0.0 and tid in self.last:
                continue  # gone between enumerate and the read
            self.names[tid] = t.name.split(" ")[0]
            self.first.setdefault(tid, 0.0 if self._started else cpu)  # born later: from 0
            self.last[tid] = cpu

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self._sample()
        self.own_cpu_s = time.thread_time()

    def __enter__(self) -> "ThreadCpu":
        self._started = False
        self._sample()  # the threads alive now start from their current CPU time
        self._started = True
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self._sample()

    def by_name(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for tid, cpu in self.last.items():
            name = self.names[tid]
            out[name] = out.get(name, 0.0) + cpu - self.first.get(tid, 0.0)
        return out


def _host_thread(name: str) -> bool:
    """Threads of the host (the rest, inline, are the mock boards and the RF world)."""
    return name in ("MainThread", "client-reader", "can-output")


def run_once(config: str | None, frames: int, overrides: list[str]) -> dict:
    cfg = load_config(config, overrides=overrides)
    with tempfile.TemporaryDirectory() as tmp, Bench.open(cfg) as bench:
        bench.acquire(10)  # warm-up: first-call costs (imports, FFT plans, allocations)
        child = getattr(bench.mock, "pid", None)
        readers = [b.client for b in bench.boards.values()]
        reader0 = sum(c.stats.reader_cpu_s for c in readers)
        cpu0, child0 = time.process_time(), _stat_cpu_s(Path(f"/proc/{child}/stat")) if child else 0.0
        with ThreadCpu() as sampler:
            t0 = time.perf_counter()
            result = bench.acquire(frames, out_path=Path(tmp) / "recording.h5")
            wall = time.perf_counter() - t0
        cpu = time.process_time() - cpu0
        child_cpu = (_stat_cpu_s(Path(f"/proc/{child}/stat")) - child0) if child else 0.0
        reader = sum(c.stats.reader_cpu_s for c in readers) - reader0
    n = result.frames
    threads = {k: v / n * 1e3 for k, v in sampler.by_name().items()}
    separate = child is not None
    # separate: the whole host process (less the bench's own sampler); inline: the host's threads
    host = (cpu - sampler.own_cpu_s) / n * 1e3 if separate else \
        sum(v for k, v in threads.items() if _host_thread(k))
    interval = cfg.bench.frame_interval_s or result.frame_duration_s
    stages = {k: v / n * 1e3 for k, v in result.timing_s.items()}
    lat = getattr(result, "latency_s", {})  # (absent before batching: the same script measures older trees)
    return {
        "config": config or "default", "mock_process": cfg.mock.process if cfg.bench.mode == "mock" else "-",
        "frames": n, "frames_lost": result.invalid_frames, "frames_per_s": n / wall,
        "clock_frames_per_s": 1.0 / interval, "frame_duration_ms": result.frame_duration_s * 1e3,
        "host_cpu_ms_per_frame": host, "host_process_cpu_ms_per_frame": cpu / n * 1e3,
        "mock_cpu_ms_per_frame": child_cpu / n * 1e3,
        "real_time_factor": result.frame_duration_s * 1e3 / host if host > 0 else float("inf"),
        "host_threads_ms": {k: round(v, 4) for k, v in sorted(threads.items()) if _host_thread(k) or not separate},
        "stages_ms": {**{k: round(v, 4) for k, v in stages.items()}, "reader_ms": round(reader / n * 1e3, 4)},
        "latency_ms": {k: round(lat[k] * 1e3, 3) for k in ("median", "p99", "max")} if lat.get("n") else {},
        "frames_per_batch": n / max(1, getattr(result, "batches", n)),
        "can_cycles": result.outputs.get("can", {}).get("cycles", 0),
        "error": result.error,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description="acquisition throughput on the mock bench")
    parser.add_argument("configs", nargs="*", help="bench configs ('default' = the built-in one); "
                        "default: default and examples/stepped.toml")
    parser.add_argument("--frames", type=int, default=0, help="frames per run (default: 200 for the built-in "
                        "config, 2000 for others)")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    configs = args.configs or ["default", str(ROOT / "examples" / "stepped.toml")]
    runs = []
    for _ in range(args.repeats):
        for config in configs:
            name = None if config == "default" else config
            frames = args.frames or (200 if name is None else 2000)
            r = run_once(name, frames, args.set)
            runs.append(r)
            print(f"{r['config']:40s} {r['mock_process']:8s} frames {r['frames']:5d} lost {r['frames_lost']:5d} "
                  f"{r['frames_per_s']:8.1f}/s (clock {r['clock_frames_per_s']:.1f}) host {r['host_cpu_ms_per_frame']:.3f}"
                  f" ms/frame RTF {r['real_time_factor']:.1f} mock {r['mock_cpu_ms_per_frame']:.2f} ms/frame "
                  f"latency {r['latency_ms']} batch {r['frames_per_batch']:.1f}", flush=True)
    summary = {}
    for config in {r["config"] for r in runs}:
        mine = [r for r in runs if r["config"] == config]
        summary[config] = {
            "host_cpu_ms_per_frame_median": statistics.median(r["host_cpu_ms_per_frame"] for r in mine),
            "real_time_factor_median": statistics.median(r["real_time_factor"] for r in mine),
            "frames_lost": [r["frames_lost"] for r in mine],
            "frames_per_s": [round(r["frames_per_s"], 1) for r in mine],
        }
    print(json.dumps({"runs": runs, "summary": summary}))


if __name__ == "__main__":
    main()
