"""Acquisition throughput on the mock bench.

Runs a config (default: the built-in one, as ``hil acquire`` with no arguments; ``--set``
overrides keys, e.g. ``--set mock.process=separate``) for ``--frames`` frames with
recording, after a short warm-up, and prints one JSON object on its last line:

- ``frames_per_s``: frames per wall-clock second of the whole run. The mock ADC board
  streams in real time by default (``[mock] realtime``), so this is about the frame rate
  unless the host falls behind; it shows the run kept up, not how fast the host is;
- ``host_ms_per_frame`` = ``link_decode_ms`` + ``processing_ms`` + ``recording_ms`` +
  ``output_ms``: host CPU time per frame (``time.thread_time`` of the threads doing the
  work), i.e. excluding the mock's own signal synthesis in its threads. ``link_decode_ms``
  covers reading the links, COBS/CRC/message decoding and frame assembly (client reader
  thread + consumer); ``output_ms`` the CAN object list's tracking, capping and encoding on
  the acquisition thread (its sending thread is not counted; see ``bench/can_output.py``);
- ``frame_duration_ms``: ticks per frame / sample rate;
- ``real_time_factor`` = frame duration / host time per frame;
- ``frames_lost``: frames of the run that arrived invalid (gap, overflow);
- ``host_process_cpu_ms``: CPU time of the whole host process per frame (every thread:
  with ``[mock] process = "inline"`` this includes the mock boards and the RF world, with
  ``"separate"`` it does not);
- ``mock_process_cpu_ms``: CPU time of the mock server child per frame (separate only).

Usage: ``python bench/acquire_throughput.py [CONFIG] [--frames 200] [--set KEY=VALUE ...]``
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from hil.bench import Bench
from hil.config import load_config


def _child_cpu_s(pid: int | None) -> float:
    """User + system CPU time of process ``pid`` so far (Linux /proc), 0 if none."""
    if pid is None:
        return 0.0
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> None:
    parser = argparse.ArgumentParser(description="acquisition throughput on the mock bench")
    parser.add_argument("config", nargs="?", help="bench config (default: the built-in one)")
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    cfg = load_config(args.config, overrides=args.set)
    with tempfile.TemporaryDirectory() as tmp, Bench.open(cfg) as bench:
        bench.acquire(10)  # warm-up: first-call costs (imports, FFT plans, allocations)
        adc = bench.adc
        child = getattr(bench.mock, "pid", None)
        reader0 = adc.client.stats.reader_cpu_s
        cpu0, child0 = time.process_time(), _child_cpu_s(child)
        t0 = time.perf_counter()
        result = bench.acquire(args.frames, out_path=Path(tmp) / "recording.h5")
        wall = time.perf_counter() - t0
        cpu, child_cpu = time.process_time() - cpu0, _child_cpu_s(child) - child0
        reader = adc.client.stats.reader_cpu_s - reader0
    assert result.ok, result.error
    n = result.frames
    link = (result.timing_s["link_decode"] + reader) / n * 1e3
    proc = result.timing_s["processing"] / n * 1e3
    rec = result.timing_s["recording"] / n * 1e3
    output = result.timing_s.get("output", 0.0) / n * 1e3
    host = link + proc + rec + output
    out = {
        "frames": n,
        "frames_per_s": n / wall,
        "host_ms_per_frame": host,
        "link_decode_ms": link,
        "processing_ms": proc,
        "recording_ms": rec,
        "output_ms": output,
        "frame_duration_ms": result.frame_duration_s * 1e3,
        "real_time_factor": result.frame_duration_s * 1e3 / host,
        "frames_lost": result.invalid_frames,
        "host_process_cpu_ms": cpu / n * 1e3,
        "mock_process_cpu_ms": child_cpu / n * 1e3,
    }
    for key, value in out.items():
        print(f"{key:20s} {value:10.4f}")
    print(json.dumps({k: round(v, 4) for k, v in out.items()}))


if __name__ == "__main__":
    main()
