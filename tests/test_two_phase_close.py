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


@pytest.mark.parametrize("seed", [0, 2])
def test_random_pairs_1p5_to_3m_apart_are_all_measured(seed):
    """12 fixed-seed scenes of bench/close_targets_000.py (1.5-3 m apart; with seed 0, 4 of
    them failed before the joint fit; seed 2 was not used in the development): every target
    within 0.3 m, 0.5 km/h, 0.5 deg, no extra row."""
    mod = _bench()
    failed = mod.run_bin(1, 12, seed=seed)
    assert failed == [], failed


def test_random_pairs_within_1p5m_resolvable_mostly_measured():
    """30 scenes 0-1.5 m apart of seed 2, a seed the close-pair work was not tuned on (seed 0
    was): at most 2 of the pairs resolvable by bench/close_targets_000.resolvable (more than
    a Rayleigh cell apart in up beat, down beat or apparent angle) fail (1 did: scene 21).
    Unresolvable pairs (scenes 0 and 24 failed) are not asserted: no processing of one
    frame separates them."""
    mod = _bench()
    failed = mod.run_bin(0, 30, seed=2)
    resolvable = [i for i in failed
                  if mod.resolvable(mod.separations(mod.run_scene(0, i, seed=2)[0], mod._SETUP.plan.waveform))]
    assert len(resolvable) <= 2, (resolvable, failed)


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


@pytest.mark.parametrize("coherent", [False, True])
def test_two_plane_waves_from_a_covariance(coherent):
    """Closed form: two plane waves 0.12 apart in sine on the seed's array (a beamwidth
    is 0.137), 12 snapshots, noise 1e-3: both sines to 1e-3, incoherent or coherent."""
    from hil.constants import C
    from hil.processing.angle import mode_vectors, two_source_fit

    lam = C / 76.5e9
    x = np.arange(5) * 1.46 * lam
    rng = np.random.default_rng(1)
    a = mode_vectors([0.05, 0.17], x, lam).T
    s = rng.normal(size=(2, 12)) + 1j * rng.normal(size=(2, 12))
    if coherent:
        s[1] = 0.7 * s[0]
    snaps = a @ s + 1e-3 * (rng.normal(size=(5, 12)) + 1j * rng.normal(size=(5, 12)))
    cov = snaps @ snaps.conj().T / 12
    u, power = two_source_fit(cov, np.linspace(-0.342, 0.342, 128), positions_m=x, wavelength_m=lam,
                              min_separation=0.03)
    np.testing.assert_allclose(u, [0.05, 0.17], atol=1e-3)
    np.testing.assert_allclose(power, np.mean(np.abs(s) ** 2, axis=1), rtol=0.05)


SAME_CELL = {
    "same-range-same-velocity": [(40.0, 10.0, -8.0, 0.08), (40.05, 10.0, 9.0, 0.07)],
    "same-range-0.1mps": [(25.0, -5.0, 12.0, 0.08), (25.0, -5.1, -3.0, 0.06)],
    "0.1m-0.2mps": [(60.0, 20.0, 0.0, 0.08), (60.1, 20.2, 14.0, 0.08)],
}


@pytest.mark.parametrize("scene", SAME_CELL)
def test_targets_at_one_range_and_velocity_are_split_in_angle(scene):
    """Beats that coincide on both ramp directions (cars side by side): the first pass
    reports two velocity-less rows (each cell ambiguous); two plane waves fitted to each
    phase's covariance give both targets (0.3 m, 0.5 km/h, 0.5 deg)."""
    from mocks.rf import ArrayGeometry, PointTarget, RfWorld

    mod = _bench()
    mod.run_scene(2, 0)
    s = mod._SETUP
    targets = SAME_CELL[scene]
    world = RfWorld(targets=[PointTarget(*t) for t in targets], array=ArrayGeometry(s.positions), vco=s.vco,
                    noise_rms=1e-3, adc_bits=12, seed=5)
    rows = s.plan.process(world.synthesize_frame(s.tables, 0.0).iq, 0)
    failed, errs = mod.evaluate(rows, targets, s.t_mid)
    assert not failed, (rows, errs)
