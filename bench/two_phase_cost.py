"""Host cost of the two_phase processing (US 7,928,897 B2): ms per frame of ``TwoPhasePlan.process``.

For each scene the frames are synthesised once up front by the mock RF world (the
example's ``[mock]`` VCO, noise and ADC; every frame at ``t = 0`` with its own noise seed,
so the geometry stays what the scene says), then processed one after the other by the
kind's plan built from the example's ``[processing]`` options; the figure is the median
over frames of the process CPU time of ``plan.process`` (``time.process_time``: the host
CPU that ``real_time_factor`` counts, all threads; the wall-clock median is printed too),
BLAS on one thread as in a session. On the shared 2-core VM the figures of one run can
be 1.5 times those of another: compare versions in alternating runs.

Then the same frames again the way a session meets them (the **cold** figure): a
``--sleep-ms`` wait (default 60 ms, about the default frame) before each call, the thread
CPU time (``time.thread_time``) around it. While the thread sleeps, the VM's caches lose
the code and data the call runs through, and the call pays for them afresh: the cold
median is about twice the hot one (docs/architecture.md, "host path"). ``--sleep-ms 0``
skips it.
Scenes:

* every ``examples/two_phase*.toml`` with its own targets (``two_phase_variable``: its base
  schedule, no tracks);
* ``two_phase_60s``: the default config as ``bench/max_rate.py`` runs it for 60 s (its
  targets move on and on: they cross, leave the unambiguous range and alias), one world,
  the frames taken evenly over those 60 s;
* ``two_phase_run``: the first frames of a default run, back to back from ``t = 0`` as
  ``hil acquire`` plays them (the first two targets cross at ~1.5 s: frames 21-25 take the
  close-pair path; ``--frames 300`` for the 18 s of ``hil acquire --frames 300``);
* ``close_*``: the default schedule with two targets whose beats share the window's main
  lobe (the close-pair path of :mod:`hil.methods.two_phase_close`).

Prints one line per scene and a JSON object on the last line:
``{"ms_per_frame": {scene: median}, "mean_ms": {...}, "p90_ms": {...}, "cold_ms_per_frame": {...},
"frames": n, "seed": s, "sleep_ms": w}``.

Usage: ``python bench/two_phase_cost.py [--frames 40] [--seed 0] [--scene NAME ...] [--sleep-ms 60]``
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from hil.config import load_config
from hil.methods import processing_plan
from hil.schedule import compile_schedule
from hil.vf_table import VfTable
from mocks.rf import ArrayGeometry, PointTarget, RfWorld, TickTables, VcoModel

ROOT = Path(__file__).resolve().parents[1]
KMH = 1 / 3.6
EXAMPLES = ("two_phase", "two_phase_wide", "two_phase_unequal", "two_phase_virtual", "two_phase_variable")
# (range m, velocity m/s, azimuth deg, amplitude) on the default schedule
CLOSE = {
    "close_0.8m": [(30.0, 30 * KMH, 5.0, 0.1), (30.8, 60 * KMH, -10.0, 0.07)],
    "close_2.5m": [(40.0, -20 * KMH, -8.0, 0.08), (42.5, 50 * KMH, 12.0, 0.06)],
}


def _scene(name: str):
    """(config, targets) of a scene name."""
    if name in ("two_phase_60s", "two_phase_run"):
        name = "two_phase"
    if name in CLOSE:
        return load_config(ROOT / "examples" / "two_phase.toml"), CLOSE[name]
    cfg = load_config(ROOT / "examples" / f"{name}.toml")
    return cfg, [(t.range_m, t.velocity_mps, t.azimuth_deg, t.amplitude) for t in cfg.mock.targets]


def frames_and_plan(name: str, n_frames: int, seed: int):
    """(plan, [iq of each frame]) of one scene."""
    cfg, targets = _scene(name)
    m = cfg.mock
    vco = VcoModel(ideal=m.ideal_vco, **dict(m.vco))
    codes = np.linspace(0, vco.max_code, 257).round()
    vf = VfTable(codes, vco.static_frequency(codes))
    sched = compile_schedule(cfg.waveform, vf_table=vf, sample_rate_hz=cfg.timing.sample_rate_hz,
                             gate_delay_s=cfg.timing.gate_delay_s)
    tables = TickTables(sched.tick_period_s, sched.dac_code, sched.element, sched.sample_mask, sched.gate_delay_s)
    iq = []
    if name == "two_phase_60s":
        world = RfWorld(targets=[PointTarget(*t) for t in targets], array=ArrayGeometry(cfg.array.positions_m),
                        vco=vco, noise_rms=m.noise_rms, adc_bits=m.adc_bits, seed=int(seed))
        duration = tables.duration_s
        starts = np.linspace(0.0, 60.0 - duration, n_frames) // duration * duration
        iq = [world.synthesize_frame(tables, float(t)).iq for t in starts]
    if name == "two_phase_run":
        world = RfWorld(targets=[PointTarget(*t) for t in targets], array=ArrayGeometry(cfg.array.positions_m),
                        vco=vco, noise_rms=m.noise_rms, adc_bits=m.adc_bits, seed=int(seed))
        iq = [f.iq for f in world.synthesize_frames(tables, [k * tables.duration_s for k in range(n_frames)])]
    for k in range(n_frames if not iq else 0):
        world = RfWorld(targets=[PointTarget(*t) for t in targets],
                        array=ArrayGeometry(cfg.array.positions_m, tx_positions_m=cfg.array.tx_positions_m),
                        vco=vco, noise_rms=m.noise_rms, adc_bits=m.adc_bits, seed=int(seed) * 1000 + k)
        iq.append(world.synthesize_frame(tables, 0.0).iq)
    return processing_plan(sched, **cfg.processing.plan_options()), iq, len(targets)


def measure(name: str, n_frames: int, seed: int, sleep_s: float = 0.0) -> dict:
    with threadpool_limits(limits=1, user_api="blas"):  # as in a session (hil.acquisition)
        return _measure(name, n_frames, seed, sleep_s)


def _measure(name: str, n_frames: int, seed: int, sleep_s: float = 0.0) -> dict:
    plan, iq, n_targets = frames_and_plan(name, n_frames, seed)
    plan.process(iq[0], 0)  # warm-up (imports, caches)
    cpu, wall, rows = [], [], []
    for k, x in enumerate(iq):
        c0, t0 = time.process_time(), time.perf_counter()
        out = plan.process(x, k)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        rows.append(out.size)
    cold = []
    for k, x in enumerate(iq if sleep_s > 0 else []):  # each call after an idle wait, as in a session
        time.sleep(sleep_s)
        c0 = time.thread_time()
        plan.process(x, k)
        cold.append(time.thread_time() - c0)
    ms, wall_ms = 1e3 * np.asarray(cpu), 1e3 * np.asarray(wall)
    return {"median": float(np.median(ms)), "mean": float(ms.mean()), "p90": float(np.percentile(ms, 90)),
            "max": float(ms.max()), "wall_median": float(np.median(wall_ms)), "rows": float(np.mean(rows)),
            "targets": n_targets, "cold_median": float(1e3 * np.median(cold)) if cold else float("nan")}


def main() -> None:
    parser = argparse.ArgumentParser(description="two_phase: processing cost per frame")
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scene", action="append", help=f"one of {list(EXAMPLES) + ['two_phase_60s', 'two_phase_run'] + list(CLOSE)} (default all)")
    parser.add_argument("--sleep-ms", type=float, default=60.0,
                        help="idle wait before each call of the cold pass (0: no cold pass)")
    args = parser.parse_args()
    names = args.scene or list(EXAMPLES) + ["two_phase_60s", "two_phase_run"] + list(CLOSE)
    med, mean, p90, cold = {}, {}, {}, {}
    for name in names:
        r = measure(name, args.frames, args.seed, args.sleep_ms / 1e3)
        keys = ("median", "mean", "p90", "cold_median")
        med[name], mean[name], p90[name], cold[name] = (round(r[k], 3) for k in keys)
        print(f"{name:20s} CPU {r['median']:6.2f} ms/frame median, mean {r['mean']:6.2f}, p90 {r['p90']:6.2f}, "
              f"max {r['max']:6.2f} (wall median {r['wall_median']:6.2f}); cold {r['cold_median']:6.2f}; "
              f"rows {r['rows']:.2f} per frame ({r['targets']} targets)")
    print(json.dumps({"ms_per_frame": med, "mean_ms": mean, "p90_ms": p90, "cold_ms_per_frame": cold,
                      "frames": args.frames, "seed": args.seed, "sleep_ms": args.sleep_ms}))


if __name__ == "__main__":
    main()
