"""CAN object-list output cost and bus load for 64 targets.

Feeds ``--frames`` frames of 64 moving targets (range, radial velocity and azimuth all
measured) through the session's CAN output (:class:`hil.output.CanObjectOutput`: tracker,
priority cap, cantools encoding, sending thread, BLF log) on python-can's virtual bus at
the default ``[output.can]`` settings (500 kbit/s, 60 % budget) and the default frame
period, and prints one JSON object on its last line:

- ``encode_send_ms_per_frame``: wall-clock time from the first frame handed over to the
  last frame sent and logged (``close()`` returned), per frame: tracking, encoding, sending
  and logging together, whichever thread did them;
- ``caller_ms_per_frame``: of that, the time the acquisition thread spends in
  ``frame()`` (tracking, cap, encoding, queueing);
- ``frame_period_ms``: the default config's frame period; target:
  ``encode_send_ms_per_frame`` below a tenth of it;
- ``bus_load``: measured share of 500 kbit/s at that frame period (exact stuffed frame
  lengths of what was sent); ``worst_case_bus_load``: the budgeted bound at the object cap;
- ``objects_per_cycle``, ``cycles_sent``, ``dropped``.

Frames are handed over back to back (faster than the radar's frame rate), so the queue
is sized to hold them all: the figure is the output's throughput, not a queue test.

Usage: ``python bench/can_output.py [--frames 300]``
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from hil.config import load_config
from hil.output import CanObjectOutput
from hil.processing import make_targets

N_TARGETS = 64


def main() -> None:
    parser = argparse.ArgumentParser(description="CAN object-list output cost for 64 targets")
    parser.add_argument("--frames", type=int, default=300)
    args = parser.parse_args()
    cfg = load_config()
    plan = cfg.waveform.tick_plan()
    period = cfg.bench.frame_interval_s or plan.n_ticks / cfg.timing.sample_rate_hz
    section = replace(cfg.output.can, channel=f"bench-can-{os.getpid()}", queue_cycles=args.frames + 1)

    rng = np.random.default_rng(64)
    r0 = np.sort(rng.uniform(320.0, 450.0, N_TARGETS))  # stays in 20 .. 750 m over 300 frames: all 64 sent
    v = rng.uniform(-30.0, 30.0, N_TARGETS)
    az = rng.uniform(-50.0, 50.0, N_TARGETS)
    p = rng.uniform(-60.0, -10.0, N_TARGETS)
    frames = []
    for k in range(args.frames):
        r = r0 + v * k * period
        keep = r > 1.0
        frames.append(make_targets(k, r[keep], p[keep], velocity_mps=v[keep], azimuth_deg=az[keep]))

    with tempfile.TemporaryDirectory() as tmp:
        out = CanObjectOutput(section, frame_period_s=period, log_path=Path(tmp) / "can.blf")
        caller = 0.0
        t0 = time.perf_counter()
        for k, rows in enumerate(frames):
            t1 = time.perf_counter()
            out.frame(k, k * period, rows)
            caller += time.perf_counter() - t1
        summary = out.close()
        wall = time.perf_counter() - t0

    result = {
        "frames": args.frames,
        "targets": N_TARGETS,
        "encode_send_ms_per_frame": round(wall / args.frames * 1e3, 4),
        "caller_ms_per_frame": round(caller / args.frames * 1e3, 4),
        "frame_period_ms": round(period * 1e3, 3),
        "bus_load": round(summary["bus_load"], 4),
        "worst_case_bus_load": round(summary["worst_case_bus_load"], 4),
        "bitrate": summary["bitrate"],
        "objects_per_cycle": summary["objects_queued"] / max(1, summary["cycles"]),
        "max_objects": summary["max_objects"],
        "cycles_sent": summary["cycles_sent"],
        "dropped": summary["dropped_queue_full"] + summary["dropped_bus_error"],
    }
    print(f"{args.frames} frames of {N_TARGETS} targets through the CAN output on the virtual bus")
    print(f"  encode+send {result['encode_send_ms_per_frame']:.3f} ms/frame (acquisition thread "
          f"{result['caller_ms_per_frame']:.3f} ms), frame period {result['frame_period_ms']} ms")
    print(f"  bus load {result['bus_load']:.1%} measured, {result['worst_case_bus_load']:.1%} worst case at "
          f"{result['bitrate']} bit/s")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
