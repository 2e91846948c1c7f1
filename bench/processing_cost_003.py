"""Host processing cost per frame of an example's method (the live plan, as ``hil acquire`` builds it).

Compiles the config's waveform (ideal V-f table: the cost does not depend on it), plays
``--frames`` frames of the config's mock scene through the RF world, and times the
method's ``plan.process_batch`` over batches of ``--batch`` frames (the session hands
short frames over in batches; 1 = ``plan.process`` frame by frame), after a warm-up, in
CPU time (``time.process_time``, BLAS limited to one thread as in a session: the
figure does not depend on the machine's other load as a wall clock would), ``--repeats``
times. Prints the median over repeats of the CPU ms/frame, the frame duration and their
ratio, and a JSON object on the last line.

``--set KEY=VALUE`` (repeatable) overrides the config as for ``hil acquire``; e.g. the
scene of ``bench/max_rate.py``'s frame-rate search is ``examples/stepped.toml --set
timing.sample_rate_hz=4e6 --set timing.gate_delay_s=0.2e-6``.

Usage: ``python bench/processing_cost_003.py examples/stepped.toml [--frames 64] [--batch 16] [--repeats 5] [--set KEY=VALUE]``
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from threadpoolctl import threadpool_limits

from hil.config import load_config
from hil.methods import processing_plan
from hil.schedule import compile_schedule
from hil.vf_table import VfTable
from mocks.rf import ArrayGeometry, PointTarget, RfWorld, TickTables, VcoModel


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config")
    parser.add_argument("--frames", type=int, default=64)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
    args = parser.parse_args()
    cfg = load_config(args.config, overrides=args.set)
    vco = VcoModel(ideal=True)
    rate, gate = cfg.timing.sample_rate_hz, cfg.timing.gate_delay_s
    sched = compile_schedule(cfg.waveform, vf_table=VfTable.linear(vco.f_min_hz, vco.f_max_hz),
                             sample_rate_hz=rate, gate_delay_s=gate)
    plan = processing_plan(sched, **cfg.processing.plan_options())
    tables = TickTables(tick_period_s=1 / rate, dac_code=sched.dac_code, element=sched.element,
                        sample_mask=sched.sample_mask, gate_delay_s=gate)
    targets = [PointTarget(t.range_m, t.velocity_mps, getattr(t, "azimuth_deg", 0.0), t.amplitude)
               for t in cfg.mock.targets]
    world = RfWorld(targets=targets, array=ArrayGeometry(np.asarray(cfg.array.positions_m, dtype=float)), vco=vco,
                    noise_rms=cfg.mock.noise_rms, adc_bits=16, seed=1)
    frames = np.stack([world.synthesize_frame(tables, k * sched.frame_duration_s).iq
                       for k in range(args.frames)]).astype(np.complex64)
    batch = max(1, args.batch)

    def run() -> list:
        if batch == 1:
            return [plan.process(iq, k) for k, iq in enumerate(frames)]
        return [rows for first in range(0, args.frames, batch)
                for rows in plan.process_batch(frames[first:first + batch], first)]

    with threadpool_limits(limits=1, user_api="blas"):
        found = run()  # warm-up
        per_frame = []
        for _ in range(max(1, args.repeats)):
            t0 = time.process_time()
            run()
            per_frame.append((time.process_time() - t0) / args.frames)
    ms = 1e3 * np.array(per_frame)
    frame_ms = 1e3 * sched.frame_duration_s
    out = {"config": args.config, "kind": sched.waveform["kind"], "frames": args.frames, "batch": batch,
           "repeats": len(ms), "median_ms_per_frame": round(float(np.median(ms)), 3),
           "min_ms_per_frame": round(float(ms.min()), 3),
           "frame_duration_ms": round(frame_ms, 3), "real_time_factor": round(frame_ms / float(np.median(ms)), 2),
           "targets_per_frame": round(float(np.mean([r.size for r in found])), 2), "scene_targets": len(targets)}
    print(f"{out['kind']}: {out['median_ms_per_frame']} CPU ms/frame median of {len(ms)} ({out['min_ms_per_frame']} min), "
          f"frame {out['frame_duration_ms']} ms, real-time factor {out['real_time_factor']}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
