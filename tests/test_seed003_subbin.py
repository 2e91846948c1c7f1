"""The ML sub-bin estimator (hil.processing.ml): unbiased across the bin with every window
the detector may use (boxcar included) and with a second target in the spectrum."""
from __future__ import annotations

import numpy as np
import pytest

from hil.constants import C
from hil.methods import processing_plan
from hil.processing.ml import refine
from hil.schedule import compile_schedule
from hil.vf_table import VfTable

WF = {"kind": "stepped", "f_start_hz": 76.3e9, "step_hz": 2e6, "steps": 256, "sweeps": 1, "settle_ticks": 0}


@pytest.fixture(scope="module")
def sched():
    return compile_schedule(WF, vf_table=VfTable.linear(76e9, 77e9), sample_rate_hz=1e6, gate_delay_s=0.9e-6)


@pytest.mark.parametrize("window", ["boxcar", "hann", "hamming", "blackman", "flattop"])
def test_bias_below_005_bin_across_the_bin_with_a_second_target(sched, window):
    plan = processing_plan(sched, window=window, min_range_m=1.0)
    bin_m = plan.range_plan.bin_m
    worst_plan, worst_ml = 0.0, 0.0
    for delta in np.linspace(-0.5, 0.5, 11):
        r1 = (40 + delta) * bin_m
        r2 = r1 + 67 * bin_m  # the case: another target 67 bins away
        # Noise-free closed-form samples on the compiled schedule (DAC steps included).
        iq = sum(a * np.exp(2j * np.pi * sched.freq_hz * 2 * r / C) for a, r in ((0.1, r1), (0.1, r2)))
        rows = plan.process(iq.astype(np.complex64), 0)
        assert rows.size == 2, (window, delta, rows)
        ml, _ = refine(iq, sched.freq_hz, sched.t_s, sched.chirp, rows["range_m"], bin_m=bin_m)
        worst_plan = max(worst_plan, abs(rows["range_m"][0] - r1) / bin_m)
        worst_ml = max(worst_ml, abs(ml[0] - r1) / bin_m, abs(ml[1] - r2) / bin_m)
    assert worst_ml < 0.05, (window, worst_ml)
    assert worst_ml < 0.01  # measured: < 1e-5 bin (3-bin interpolator: boxcar 0.134, hamming 0.0011, flattop 0.0024)
    # For the record (docs/methods.md): the window's 3-bin interpolator alone moved up to
    # worst_plan bins (boxcar's leakage from the other target is the largest).
    assert np.isfinite(worst_plan)
