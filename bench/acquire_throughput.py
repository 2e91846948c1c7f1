"""Acquisition throughput on the default mock bench.

Runs the built-in default config (``hil acquire`` with no arguments) for ``--frames``
frames with recording, after a short warm-up, and prints one JSON object on its last line:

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
- ``real_time_factor`` = frame duration / host time per frame.

Usage: ``python bench/acquire_throughput.py [--frames 200]``
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from hil.bench import Bench


def main() -> None:
    parser = argparse.ArgumentParser(description="acquisition throughput on the default mock bench")
    parser.add_argument("--frames", type=int, default=200)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp, Bench.open(None) as bench:
        bench.acquire(10)  # warm-up: first-call costs (imports, FFT plans, allocations)
        adc = bench.adc
        reader0 = adc.client.stats.reader_cpu_s
        t0 = time.perf_counter()
        result = bench.acquire(args.frames, out_path=Path(tmp) / "recording.h5")
        wall = time.perf_counter() - t0
        reader = adc.client.stats.reader_cpu_s - reader0
    assert result.ok and result.invalid_frames == 0, result.error or result.problems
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
    }
    for key, value in out.items():
        print(f"{key:20s} {value:10.4f}")
    print(json.dumps({k: round(v, 4) for k, v in out.items()}))


if __name__ == "__main__":
    main()
