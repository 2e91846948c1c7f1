"""Array DSP of the switched-array radar (hil.processing.angle) against closed forms and
the worked numbers of US 7,928,897 B2."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hil.constants import C
from hil.processing import angle

LAM = C / 76.5e9  # the band centre of the seed's 76-77 GHz radar
KMH = 1 / 3.6


def test_seed_worked_numbers_fig6():
    """FIG. 6: theta1 = -5.00 deg, theta2 = -13.47 deg, d = 1.46 lambda, dt = 0.05 ms give
    30.0 km/h, candidates 141.1 km/h apart; in -40..100 km/h only 30.0 remains."""
    u1, u2 = np.sin(np.radians([-5.00, -13.47]))
    d, dt = 1.46 * LAM, 0.05e-3
    cands = angle.velocity_candidates(u1, u2, spacing_m=d, delta_t_s=dt, wavelength_m=LAM, n=np.arange(-2, 3))
    assert cands[2] / KMH == pytest.approx(30.0, abs=0.05)
    np.testing.assert_allclose(np.diff(cands) / KMH, 141.1, atol=0.05)
    v = angle.select_velocity(u1, u2, spacing_m=d, delta_t_s=dt, wavelength_m=LAM,
                              v_min_mps=-40 * KMH, v_max_mps=100 * KMH)
    assert v / KMH == pytest.approx(30.0, abs=0.05)
    # Eq. 12: sin(theta) candidates lambda / d apart; only one inside +-20 deg, the scene's 5 deg
    # (the printed two-decimal angles leave ~0.1 deg: the true azimuth amplifies by T1 / dt)
    s = angle.true_azimuth_candidates(u1, v, interval_s=1e-3, spacing_m=d, wavelength_m=LAM, n=np.arange(-8, 9))
    np.testing.assert_allclose(np.diff(s), 1 / 1.46)
    inside = np.degrees(np.arcsin(s[np.abs(s) <= math.sin(math.radians(20))]))
    assert inside.size == 1 and inside[0] == pytest.approx(5.0, abs=0.15)
    theta = angle.select_true_azimuth(u1, v, interval_s=1e-3, spacing_m=d, wavelength_m=LAM,
                                      azimuth_min_deg=-20, azimuth_max_deg=20)
    assert theta == pytest.approx(inside[0])


def test_seed_numbers_at_76_ghz_differ_as_stated():
    """At 76.0 GHz the same angles give 30.2 km/h and 142.0 km/h spacing (the issue's note)."""
    lam = C / 76.0e9
    u1, u2 = np.sin(np.radians([-5.00, -13.47]))
    v = angle.velocity_candidates(u1, u2, spacing_m=1.46 * lam, delta_t_s=0.05e-3, wavelength_m=lam, n=[0, 1])
    assert v[0] / KMH == pytest.approx(30.2, abs=0.05) and (v[1] - v[0]) / KMH == pytest.approx(142.0, abs=0.05)


@pytest.mark.parametrize("kind", angle.SPECTRA)
def test_spectra_peak_at_the_source_and_read_its_power(kind):
    """One source of power p in white noise: both spectra peak at its sine and read p + s2/M."""
    rng = np.random.default_rng(3)
    x = np.array([0.0, 2, 4, 7, 10]) * 1.46 * LAM  # unequal spacing, d the GCD
    u0, p, s2, k = 0.21, 4.0, 0.01, 4000
    amp = np.sqrt(p) * np.exp(2j * np.pi * rng.random(k))
    noise = (rng.standard_normal((k, 5)) + 1j * rng.standard_normal((k, 5))) * np.sqrt(s2 / 2)
    snaps = amp[:, None] * angle.mode_vectors(u0, x, LAM) + noise
    cov = angle.sample_covariance(snaps, loading=0.01)
    grid = np.linspace(-0.5, 0.5, 721, endpoint=False) * LAM / (1.46 * LAM)  # one period lambda/d
    spec = angle.directional_spectrum(kind, cov, angle.mode_vectors(grid, x, LAM))
    top = angle.spectrum_peaks(spec, periodic=True, max_peaks=1)[0]
    fun = lambda u: angle.directional_spectrum(kind, cov, angle.mode_vectors(u, x, LAM))  # noqa: E731
    u, level = angle.refine_peak(fun, grid[top], grid[1] - grid[0])
    assert u == pytest.approx(u0, abs=2e-4)
    # loading 1% of tr/M adds ~ 0.01 (p + s2) / M to the noise floor seen by Capon
    assert level == pytest.approx(p + s2 / 5, rel=0.05)


def test_loaded_covariance_is_invertible_with_one_snapshot():
    snaps = angle.mode_vectors([0.1], np.arange(5) * 0.006, LAM)
    cov = angle.sample_covariance(snaps, loading=0.01)
    assert np.linalg.cond(cov) <= 1 + 5 / 0.01 + 1e-6
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.inv(angle.sample_covariance(np.vstack([snaps, snaps])))


def test_expression_b_maps_virtual_sine_back():
    assert angle.virtual_to_real_sine(0.5, spacing_m=0.4 * LAM, virtual_spacing_m=0.8 * LAM) == pytest.approx(1.0)
