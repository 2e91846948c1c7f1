"""Spur-free dynamic range of the DAC code rounding, per seed-003 kind (docs/methods.md).

For each example's waveform (its sample rate and gate), a single target at ``--range``
(default 60 m: spurs grow with delay) is played noise-free through the RF world (ideal
VCO and a straight-line V-f table, so the DAC's whole codes are the only frequency error;
16-bit ADC), processed by the kind's range plan, and the SFDR read off the integrated
profile: the target's level over the strongest bin more than ``--guard`` bins (unpadded)
from it (the Hann window's own sidelobes are below -90 dB there). Once with nearest-code
rounding, once dithered (the kinds' default, hil.schedule.compile_schedule). The last two
columns: the same on the mock's nonlinear VCO (12 % bow, step transient, the examples' gate
delay) with the default counter calibration (33 points, 0.1 s gate, readings fitted as
``hil.calibration`` does), i.e. what the examples run with.

Prints a table and a JSON object on the last line.

Usage: ``python bench/dac_sfdr_003.py [--range 60] [--guard 12]``
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from hil.calibration import smooth_counter_readings
from hil.config import load_config
from hil.methods import METHODS, processing_plan
from hil.schedule import compile_schedule
from hil.vf_table import VfTable
from mocks.rf import ArrayGeometry, PointTarget, RfWorld, TickTables, VcoModel

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
CONFIGS = {"stepped": "stepped.toml", "stepped_seed": "stepped_seed.toml", "pn_stepped": "pn_stepped.toml",
           "bitreversed": "bitreversed.toml", "band_hop": "band_hop.toml", "two_period": "two_period.toml",
           "fmcw_pattern": "fmcw_pattern.toml", "dual_cw": "dual_cw.toml", "dual_cw_random": "dual_cw_random.toml",
           "fmcw_sawtooth": "fmcw.toml"}


def _counter_table(vco: VcoModel) -> VfTable:
    """The default counter calibration (33 points, 0.1 s gate) of ``vco``, as the bench does it."""
    codes = np.unique(np.round(np.linspace(0, vco.max_code, 33)).astype(np.int64))
    rng = np.random.default_rng(3)
    readings = np.array([vco.counter_reading(int(c), 0.1, rng) for c in codes])
    freqs, _ = smooth_counter_readings(codes, readings, vco.counter_prescaler / 0.1)
    return VfTable(codes, freqs)


def sfdr_db(cfg, range_m: float, guard: int, rounding: str, calibrated: bool = False) -> float:
    method = METHODS[cfg.waveform.kind]
    saved = method.waveform.code_rounding
    method.waveform.code_rounding = rounding
    try:
        vco = VcoModel(ideal=not calibrated)
        table = _counter_table(vco) if calibrated else VfTable.linear(vco.f_min_hz, vco.f_max_hz)
        rate, gate = cfg.timing.sample_rate_hz, cfg.timing.gate_delay_s
        sched = compile_schedule(cfg.waveform, vf_table=table, sample_rate_hz=rate, gate_delay_s=gate)
    finally:
        method.waveform.code_rounding = saved
    plan = processing_plan(sched, **cfg.processing.plan_options())
    tables = TickTables(tick_period_s=1 / rate, dac_code=sched.dac_code, element=sched.element,
                        sample_mask=sched.sample_mask, gate_delay_s=gate)
    n_el = len(cfg.array.positions_m)
    world = RfWorld(targets=[PointTarget(range_m, 0.0, 0.0, 0.3)], array=ArrayGeometry(np.zeros(n_el)), vco=vco,
                    noise_rms=0.0, adc_bits=16, seed=1)
    plan.process(world.synthesize_frame(tables, 0.0).iq, 0)
    rp = plan.range_plan
    power = plan.last_profile.power
    peak = int(np.argmax(power))
    d = np.abs((np.arange(rp.n_fft) - peak + rp.n_fft // 2) % rp.n_fft - rp.n_fft // 2)
    far = d > guard * rp.zero_pad
    return float(10 * np.log10(power[peak] / power[far].max()))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--range", type=float, default=60.0)
    parser.add_argument("--guard", type=int, default=12)
    args = parser.parse_args()
    out = {}
    print(f"{'kind':15s} {'nearest dB':>10s} {'dithered dB':>11s} {'cal. nearest':>12s} {'cal. dithered':>13s}")
    for name, file in CONFIGS.items():
        cfg = load_config(EXAMPLES / file)
        out[name] = {r: round(sfdr_db(cfg, args.range, args.guard, r), 1) for r in ("nearest", "dither")}
        out[name].update({f"calibrated_{r}": round(sfdr_db(cfg, args.range, args.guard, r, calibrated=True), 1)
                          for r in ("nearest", "dither")})
        print(f"{name:15s} {out[name]['nearest']:10.1f} {out[name]['dither']:11.1f} "
              f"{out[name]['calibrated_nearest']:12.1f} {out[name]['calibrated_dither']:13.1f}")
    print(json.dumps({"range_m": args.range, "guard_bins": args.guard, "sfdr_db": out}))


if __name__ == "__main__":
    main()
