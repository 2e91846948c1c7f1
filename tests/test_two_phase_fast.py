"""The vectorised pieces of the two_phase processing against their one-at-a-time or
closed-form references (the batched paths must give the same numbers, only faster)."""
from __future__ import annotations

import numpy as np
import pytest

from hil.constants import C
from hil.methods import processing_plan
from hil.processing import angle, angle_batch, tones
from two_phase_world import frames, seed_waveform

LAM = C / 76.5e9
X = np.array([0.0, 1, 2, 3, 4]) * 1.46 * LAM


def _covs(rng, n, k=12, m=5):
    x = rng.standard_normal((n, k, m)) + 1j * rng.standard_normal((n, k, m))
    return np.stack([angle.sample_covariance(s, loading=0.01) for s in x])


@pytest.mark.parametrize("periodic", [True, False])
def test_batch_spectrum_peaks_are_spectrum_peaks_row_by_row(periodic):
    rng = np.random.default_rng(7)
    spectra = rng.random((40, 64)) ** 3  # many local maxima of different heights
    spectra[3] = 1.0  # flat: no peak
    rows, idx = angle_batch.batch_spectrum_peaks(spectra, periodic=periodic, max_peaks=3, min_relative=0.2)
    for r in range(spectra.shape[0]):
        want = angle.spectrum_peaks(spectra[r], periodic=periodic, max_peaks=3, min_relative=0.2)
        assert idx[rows == r].tolist() == want.tolist()


@pytest.mark.parametrize("kind", angle.SPECTRA)
def test_product_spectra_are_the_spectra_of_each_covariance(kind):
    rng = np.random.default_rng(8)
    covs = _covs(rng, 19)  # more than one chunk of 8
    modes = angle.mode_vectors(np.linspace(-0.4, 0.4, 97), X, LAM)
    got = angle_batch.product_spectra(kind, covs, angle_batch.mode_products(modes))
    want = np.stack([angle.directional_spectrum(kind, c, modes) for c in covs])
    np.testing.assert_allclose(got, want, rtol=1e-10)


@pytest.mark.parametrize("kind", angle.SPECTRA)
def test_refine_peaks_is_refine_peak_on_each_covariance(kind):
    rng = np.random.default_rng(9)
    covs = _covs(rng, 6)
    grid = np.linspace(-0.17, 0.17, 128)
    step = grid[1] - grid[0]
    modes = angle.mode_vectors(grid, X, LAM)
    starts = [grid[int(np.argmax(angle.directional_spectrum(kind, c, modes)))] for c in covs]
    u, level = angle_batch.refine_peaks(kind, covs, starts, step, positions_m=X, wavelength_m=LAM, zooms=2)
    for q, c in enumerate(covs):
        fun = lambda s: angle.directional_spectrum(kind, c, angle.mode_vectors(s, X, LAM))  # noqa: E731
        u_ref, level_ref = angle.refine_peak(fun, starts[q], step, zooms=2)
        assert u[q] == pytest.approx(u_ref, abs=1e-12)
        assert level[q] == pytest.approx(level_ref, rel=1e-10)


@pytest.mark.parametrize("u2, paired", [(-0.1, True), (0.3, False)])
def test_one_by_one_pairing_is_the_eq1_window(u2, paired):
    """A single peak per phase pairs exactly when an Eq. 1 candidate lies in [v_min, v_max] (+5 %):
    a tracked target's window, narrower than the candidates' spacing (39 m/s)."""
    kw = dict(spacing_m=1.46 * LAM, delta_t_s=50e-6, wavelength_m=LAM, v_min_mps=0.0, v_max_mps=10.0)
    v = float(angle.select_velocity(-0.087, u2, **kw))
    span = kw["v_max_mps"] - kw["v_min_mps"]
    assert (kw["v_min_mps"] - 0.05 * span <= v <= kw["v_max_mps"] + 0.05 * span) is paired
    pairs, ambiguous = angle.pair_peaks([-0.087], [1.0], [0.01], [u2], [0.8], [0.012], ambiguity_db=3.0, **kw)
    assert pairs == ([(0, 0)] if paired else []) and ambiguous is False


def test_plan_dtft_is_the_windowed_dtft():
    """The plan's snapshot kernel (coarse x fine factors, float32) against the direct float64 sum."""
    sched, iq = frames(seed_waveform(cycles=2), [(30.0, 8.0, 5.0, 0.1)], X)
    plan = processing_plan(sched, min_range_m=2.0)
    windowed = iq[0][plan._up].astype(np.complex128) * plan._window
    rng = np.random.default_rng(10)
    pos = 40.0 + rng.uniform(-3, 3, (3, windowed.shape[0]))
    for sign in (1.0, -1.0):
        got = plan._dtft(windowed.astype(np.complex64), pos, sign)
        n = windowed.shape[1]
        kernel = np.exp(-2j * np.pi * sign * pos[..., None] / plan.n_fft * (np.arange(n) - n / 2))
        want = (kernel * windowed).sum(axis=-1)
        # float32 rounding of the kernel: errors a few 1e-7 of what the ramp's samples sum to
        assert np.all(np.abs(got - want) <= 1e-6 * np.abs(windowed).sum(axis=-1))


def test_tone_fit_demodulation_is_the_direct_exponential():
    rng = np.random.default_rng(11)
    f = rng.uniform(-0.5, 0.5, 7)
    for n in (256, 250, 97):  # a square, a composite and a prime length
        got = tones._cis_ramps(f, n)
        want = np.exp(-2j * np.pi * np.multiply.outer(f, np.arange(n) - n / 2.0))
        assert np.max(np.abs(got - want)) < 1e-13
