"""Host processing cost per frame of an example's method (the live plan, as ``hil acquire`` builds it).

Compiles the config's waveform (ideal V-f table: the cost does not depend on it), plays
``--frames`` frames of the config's mock scene through the RF world, and times the
method's ``plan.process`` per frame (``time.perf_counter``, after one warm-up frame).
Prints the median and mean ms/frame, the frame duration and their ratio, and a JSON
object on the last line.

Usage: ``python bench/processing_cost_003.py examples/stepped.toml [--frames 50]``
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from hil.config import load_config
from hil.methods import processing_plan
from hil.schedule import compile_schedule
from hil.vf_table import VfTable
from mocks.rf import ArrayGeometry, PointTarget, RfWorld, TickTables, VcoModel


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config")
    parser.add_argument("--frames", type=int, default=50)
    args = parser.parse_args()
    cfg = load_config(args.config)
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
    frames = [world.synthesize_frame(tables, k * sched.frame_duration_s).iq for k in range(args.frames + 1)]
    plan.process(frames[0], 0)
    times, found = [], []
    for k, iq in enumerate(frames[1:], 1):
        t0 = time.perf_counter()
        rows = plan.process(iq, k)
        times.append(time.perf_counter() - t0)
        found.append(rows.size)
    ms = 1e3 * np.array(times)
    frame_ms = 1e3 * sched.frame_duration_s
    out = {"config": args.config, "kind": sched.waveform["kind"], "frames": args.frames,
           "median_ms_per_frame": round(float(np.median(ms)), 3), "mean_ms_per_frame": round(float(ms.mean()), 3),
           "frame_duration_ms": round(frame_ms, 3), "real_time_factor": round(frame_ms / float(np.median(ms)), 2),
           "targets_per_frame": round(float(np.mean(found)), 2), "scene_targets": len(targets)}
    print(f"{out['kind']}: {out['median_ms_per_frame']} ms/frame median ({out['mean_ms_per_frame']} mean), "
          f"frame {out['frame_duration_ms']} ms, real-time factor {out['real_time_factor']}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
