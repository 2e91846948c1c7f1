"""fmcw_sawtooth measures radial velocity (Doppler over each element's chirps) and
reports the range corrected for range-Doppler coupling, on the mock bench."""
from __future__ import annotations

import numpy as np

from benchutil import config_with
from hil.bench import Bench

# The case (60 m at 3 m/s read 60.20 m uncorrected), one beyond the per-element
# Doppler span (-5 m/s; span c / (2 f_c 4 T_chirp) = 1.89 m/s), one at rest, one fast.
SCENE = [
    {"range_m": 60.0, "velocity_mps": 3.0, "azimuth_deg": 0.0, "amplitude": 0.05},
    {"range_m": 20.0, "velocity_mps": -5.0, "azimuth_deg": 10.0, "amplitude": 0.05},
    {"range_m": 35.0, "velocity_mps": 0.0, "azimuth_deg": -20.0, "amplitude": 0.05},
    {"range_m": 45.0, "velocity_mps": 11.0, "azimuth_deg": 5.0, "amplitude": 0.05},
]


def test_fmcw_reports_velocity_and_coupling_corrected_range():
    cfg = config_with(mock={"realtime": False, "targets": SCENE})
    with Bench.open(cfg) as bench:
        result = bench.acquire(3)
    assert result.ok and result.invalid_frames == 0
    rows = result.targets_last_frame
    wf = cfg.waveform
    f_c = wf.f_start_hz + wf.bandwidth_hz / 2
    slope = wf.bandwidth_hz * cfg.timing.sample_rate_hz / wf.samples_per_chirp
    t_mid = 2.5 * result.frame_duration_s  # frame 2's centre, t = 0 at frame 0
    for t in SCENE:
        truth = t["range_m"] + t["velocity_mps"] * t_mid
        k = int(np.argmin(np.abs(rows["range_m"] - truth)))
        # Velocity resolution c / (2 f_c T_frame) = 0.059 m/s; sub-bin at ~40 dB SNR.
        assert abs(rows["velocity_mps"][k] - t["velocity_mps"]) < 0.05, (t, rows[k])
        # Uncorrected, the range would be v f_c / S too far (0.195 m at 3 m/s).
        assert abs(rows["range_m"][k] - truth) < 0.03, (t, rows[k], t["velocity_mps"] * f_c / slope)


def test_fmcw_velocity_of_a_single_chirp_per_element_is_nan():
    cfg = config_with(mock={"realtime": False, "targets": SCENE[:1]}, waveform={"chirps": 4})
    with Bench.open(cfg) as bench:
        result = bench.acquire(1)
    rows = result.targets_last_frame
    assert len(rows) >= 1 and np.all(np.isnan(rows["velocity_mps"]))
    # Without a velocity there is no coupling correction: the apparent range.
    assert np.min(np.abs(rows["range_m"] - (60.0 + 3.0 * 76.35e9 * 256e-6 / 300e6))) < 0.05


def test_doppler_plan_reads_a_slow_time_tone_and_unfold_picks_the_fold():
    from hil.processing.doppler import DopplerPlan, unfold

    plan = DopplerPlan(32, 1.04e-3, 76.35e9)
    rng = np.random.default_rng(5)
    for v in (-0.9, -0.31, 0.0, 0.42, 0.93):
        f_d = 2 * v * 76.35e9 / 299_792_458.0
        k = np.arange(32)
        x = np.exp(2j * np.pi * f_d * 1.04e-3 * k) * np.exp(1j * rng.uniform(0, 6.3, (1, 4, 1)))
        got = plan.velocity(x)[0]
        assert abs(got - v) < 1e-3 * plan.span_mps, (v, got)  # noise-free: interpolation only
    assert np.allclose(unfold([0.663, -0.33], [-4.9, 10.9], 1.888), [0.663 - 3 * 1.888, -0.33 + 6 * 1.888])
