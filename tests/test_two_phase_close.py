"""Two targets close in range (US 7,928,897 B2, 5th embodiment): the joint two-tone fit of
beats within a main lobe (hil.processing.tones, hil.methods.two_phase_close)."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import get_window

from hil.processing.tones import fit_two_tones

ROOT = Path(__file__).resolve().parents[1]


def _bench():
    spec = importlib.util.spec_from_file_location("close_targets_000", ROOT / "bench" / "close_targets_000.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_two_tones_one_bin_apart_are_separated_exactly():
    """Closed form: two tones 0.9 bin apart in 40 ramps of 256 samples (Hann), free
    amplitudes per ramp, no noise: positions to 1e-3 bin, amplitudes to 0.5 % of the largest."""
    rng = np.random.default_rng(5)
    n, j = 256, 40
    w = get_window("hann", n, fftbins=True)
    w = w / w.sum()
    pa, pb = 80.3, 81.2
    amps = rng.normal(size=(2, j)) + 1j * rng.normal(size=(2, j))
    t = np.arange(n) - n / 2
    x = (amps[0][:, None] * np.exp(2j * np.pi * pa * t / n) + amps[1][:, None] * np.exp(2j * np.pi * pb * t / n))
    got_a, got_b, alpha = fit_two_tones(x * w, w, np.full(j, 80.6), np.full(j, 80.9), n_fft=n, reach=1.0)
    assert got_a.mean() == pytest.approx(pa, abs=1e-3) and got_b.mean() == pytest.approx(pb, abs=1e-3)
    np.testing.assert_allclose(alpha, amps, atol=5e-3 * np.abs(amps).max())  # the positions' last 1e-3 bin
    # the single-target statistic at pa is biased by the other tone by half its amplitude
    single = (x * w * np.exp(-2j * np.pi * pa * t / n)).sum(axis=1)
    assert np.abs(single - amps[0]).max() > 0.1 * np.abs(amps[1]).min()


def test_random_pairs_1p5_to_3m_apart_are_all_measured():
    """12 fixed-seed scenes of bench/close_targets_000.py (1.5-3 m apart; 4 of them failed
    before the joint fit): every target within 0.3 m, 0.5 km/h, 0.5 deg, no extra row."""
    mod = _bench()
    failed = mod.run_bin(1, 12, seed=0)
    assert failed == [], failed


def test_random_pairs_within_1p5m_mostly_measured():
    """30 fixed-seed scenes 0-1.5 m apart: 22 failed before the joint fit, 7 after (the
    rest: pairs the first pass finds as one target, beats that coincide on both ramps)."""
    mod = _bench()
    failed = mod.run_bin(0, 30, seed=0)
    assert len(failed) <= 9, failed


@pytest.mark.parametrize("noise", [1e-3, 0.02])
def test_single_targets_are_never_split(noise):
    """Guard on the split of velocity-less rows: 15 random single targets (amplitude
    0.05-0.1; at noise 0.02 the per-sample SNR is 5-11 dB) give one row each, within
    0.3 m, 0.5 km/h and 1.0 deg (the bound's 3 sigma at the lowest SNR is ~0.9 deg)."""
    from mocks.rf import ArrayGeometry, PointTarget, RfWorld

    mod = _bench()
    mod.run_scene(2, 0)  # builds the shared setup
    s = mod._SETUP
    for i in range(15):
        rng = np.random.default_rng([7, i])
        r, v, az, amp = rng.uniform(8, 75), rng.uniform(-35, 95) / 3.6, rng.uniform(-18, 18), rng.uniform(0.05, 0.1)
        world = RfWorld(targets=[PointTarget(r, v, az, amp)], array=ArrayGeometry(s.positions), vco=s.vco,
                        noise_rms=noise, adc_bits=12, seed=100 + i)
        rows = s.plan.process(world.synthesize_frame(s.tables, 0.0).iq, i)
        assert rows.size == 1, (i, rows)
        assert rows["range_m"][0] == pytest.approx(r + v * s.t_mid, abs=0.3)
        assert rows["velocity_mps"][0] == pytest.approx(v, abs=0.5 / 3.6)
        assert rows["azimuth_deg"][0] == pytest.approx(az, abs=1.0)
