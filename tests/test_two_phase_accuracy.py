"""A small seeded version of bench/accuracy_000.py: the RMSE of the true azimuth and of the
velocity sits at the Cramer-Rao bound of docs/methods.md (rectangular range window, where
the method loses nothing) and within sqrt(1.5) of it with the Hann window."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from two_phase_world import KMH, frames, seed_waveform
from hil.methods import processing_plan

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("accuracy_000", ROOT / "bench" / "accuracy_000.py")
accuracy = importlib.util.module_from_spec(spec)
spec.loader.exec_module(accuracy)


@pytest.mark.parametrize("window, low, high", [("boxcar", 0.75, 1.3), ("hann", 0.95, 1.55)])
def test_rmse_at_the_bound(window, low, high):
    from two_phase_world import D_SEED as D  # noqa: N811

    w = seed_waveform(cycles=4)
    pos = np.arange(5) * D
    r0, v0, az0, amp, snr_db = 30.0, 30 * KMH, 5.0, 0.1, 20.0
    noise = amp / np.sqrt(2 * 10 ** (snr_db / 10))
    err_az, err_v = [], []
    plan = None
    for trial in range(40):
        sched, iq = frames(w, [(r0, v0, az0, amp)], pos, noise_rms=noise, seed=500 + trial, ideal_vco=True)
        plan = plan or processing_plan(sched, min_range_m=2.0, window=window)
        row = plan.process(iq[0], 0)[0]
        err_az.append(row["azimuth_deg"] - az0)
        err_v.append(row["velocity_mps"] - v0)
    crb_az, crb_v = accuracy.crb(w, pos, 1e-6, snr_db, az0)
    ratio_az = np.sqrt(np.mean(np.square(err_az))) / crb_az
    ratio_v = np.sqrt(np.mean(np.square(err_v))) / crb_v
    assert low < ratio_az < high and low < ratio_v < high, (ratio_az, ratio_v)
