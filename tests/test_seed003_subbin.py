"""The live plans' sub-bin estimate (hil.processing.ml, inside every seed-003 plan):
unbiased across the bin with every window the detector may use (boxcar included) and
with a second target in the spectrum, and efficient (at the Cramér-Rao bound)."""
from __future__ import annotations

import numpy as np
import pytest

from hil.constants import C
from hil.methods import processing_plan
from hil.processing.crb import range_rate_crb
from hil.schedule import compile_schedule
from hil.vf_table import VfTable
from mocks.rf import ArrayGeometry, PointTarget, RfWorld, TickTables, VcoModel

WF = {"kind": "stepped", "f_start_hz": 76.3e9, "step_hz": 2e6, "steps": 256, "sweeps": 1, "settle_ticks": 0}


@pytest.fixture(scope="module")
def sched():
    return compile_schedule(WF, vf_table=VfTable.linear(76e9, 77e9), sample_rate_hz=1e6, gate_delay_s=0.9e-6)


@pytest.mark.parametrize("second", [0.1, 0.01])  # an equal neighbour, and one 20 dB weaker
@pytest.mark.parametrize("window", ["boxcar", "hann", "hamming", "blackman", "flattop"])
def test_bias_below_001_bin_across_the_bin_with_a_second_target(sched, window, second):
    plan = processing_plan(sched, window=window, min_range_m=1.0)
    bin_m = plan.range_plan.bin_m
    worst = 0.0
    for delta in np.linspace(-0.5, 0.5, 11):
        r1 = (40 + delta) * bin_m
        r2 = r1 + 67 * bin_m  # the case: another target 67 bins away
        # Noise-free closed-form samples on the compiled schedule (DAC steps included).
        iq = sum(a * np.exp(2j * np.pi * sched.freq_hz * 2 * r / C) for a, r in ((0.1, r1), (second, r2)))
        rows = plan.process(iq.astype(np.complex64), 0)
        assert rows.size == 2, (window, delta, rows)
        worst = max(worst, abs(rows["range_m"][0] - r1) / bin_m, abs(rows["range_m"][1] - r2) / bin_m)
    # The issue asks < 0.05 bin; measured < 1e-4 bin (the windows' 3-bin interpolator that
    # the plans used before moved up to 0.134 bin with boxcar, 0.0024 with flat-top).
    assert worst < 0.01, (window, worst)


@pytest.mark.parametrize("wf, rate, gate, with_rate", [
    (WF, 1e6, 0.9e-6, False),
    ({"kind": "fmcw_sawtooth", "f_start_hz": 76.2e9, "bandwidth_hz": 300e6, "samples_per_chirp": 128,
      "chirps": 16, "elements": [0]}, 1e6, 0.6e-6, True),
])
def test_the_live_plan_reaches_the_cramer_rao_bound(wf, rate, gate, with_rate):
    # 60 seeded trials at 15 dB per-sample SNR, random range over the bin and rate: RMSE
    # within 1.3x the bound (the plan's estimate, nothing added; the 3-bin interpolator on
    # Hann gave 1.4-2x). 60 trials: +-9 % on an RMSE.
    vco = VcoModel(ideal=True)
    sched = compile_schedule(wf, vf_table=VfTable.linear(vco.f_min_hz, vco.f_max_hz), sample_rate_hz=rate,
                             gate_delay_s=gate)
    plan = processing_plan(sched, min_range_m=1.0)
    snr = 10 ** 1.5
    crb_r, crb_v = range_rate_crb(sched.freq_hz, sched.t_s, plan.ml.groups, snr, rate=with_rate)
    tables = TickTables(tick_period_s=1 / rate, dac_code=sched.dac_code, element=sched.element,
                        sample_mask=sched.sample_mask, gate_delay_s=gate)
    rng = np.random.default_rng(5)
    dr, dv = [], []
    for k in range(60):
        r0, v = rng.uniform(10, 50), (rng.uniform(-3, 3) if with_rate else 0.0)
        world = RfWorld(targets=[PointTarget(r0, v, 0.0, 0.1)], array=ArrayGeometry(np.array([0.0])), vco=vco,
                        noise_rms=0.1 / np.sqrt(2 * snr), adc_bits=16, seed=k)
        rows = plan.process(world.synthesize_frame(tables, 0.0).iq, 0)
        i = int(np.argmin(np.abs(rows["range_m"] - r0)))
        dr.append(rows["range_m"][i] - (r0 + v * sched.t_s.mean()))
        dv.append(rows["velocity_mps"][i] - v)
    assert np.sqrt(np.mean(np.square(dr))) < 1.3 * crb_r
    if with_rate:
        assert np.sqrt(np.mean(np.square(dv))) < 1.3 * crb_v
