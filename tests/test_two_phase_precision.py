"""The two_phase processing's single-precision path held to its float64 reference, row by row.

The default plan runs its per-ramp stages (window, range FFT, power integration, the second
pass's DTFT) in complex64/float32 and its array stages in float64; ``precision="double"``
runs the same arithmetic in complex128/float64 throughout. Single precision's rounding
(~6e-8 relative per sample, ~4e-6 at most in the 60-ramp power sums) is ~70 dB below the 12-bit ADC's quantisation step of the mock bench, so
the rows may differ only by rounding carried through the fits: the tolerances below are
~17-160 times the largest differences seen on these scenes, four frames each (4.9e-6 deg,
2.2e-7 m/s, 5.7e-7 m, 6.1e-7 dB), and far below what the method resolves (tenths of a
degree, ~0.1 m/s, ~0.01 m).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.fft

from hil.config import load_config
from hil.errors import ConfigError
from hil.methods.two_phase_plan import TwoPhasePlan, _integrate
from hil.processing import angle_batch
from hil.processing.detect import Detector
from hil.processing import range as range_module
from hil.processing.range import fft_rows
from hil.schedule import compile_schedule
from two_phase_world import KMH, make_world
from mocks.rf import TickTables

ROOT = Path(__file__).resolve().parents[1]
TOLERANCE = {"range_m": 1e-5, "velocity_mps": 2e-5, "azimuth_deg": 5e-4, "power_db": 1e-4}
SCENES = {  # example config, targets (range m, velocity m/s, azimuth deg, amplitude) or None: its own
    "default": ("two_phase", None),
    "wide": ("two_phase_wide", None),
    "unequal": ("two_phase_unequal", None),
    "virtual": ("two_phase_virtual", None),
    "signs_and_ends": ("two_phase", [(6.0, -10.0, -18.0, 0.08), (78.0, 26.0, 18.0, 0.06),
                                     (35.0, 0.0, 0.0, 0.05)]),
    "close_pair": ("two_phase", [(30.0, 30 * KMH, 5.0, 0.1), (30.8, 60 * KMH, -10.0, 0.07)]),
}


def _plans_and_frames(name, n_frames=2):
    example, targets = SCENES[name]
    cfg = load_config(ROOT / "examples" / f"{example}.toml")
    if targets is None:
        targets = [(t.range_m, t.velocity_mps, t.azimuth_deg, t.amplitude) for t in cfg.mock.targets]
    world, vf = make_world(targets, cfg.array.positions_m, noise_rms=cfg.mock.noise_rms, seed=3,
                           tx_positions=cfg.array.tx_positions_m)
    sched = compile_schedule(cfg.waveform, vf_table=vf, sample_rate_hz=cfg.timing.sample_rate_hz,
                             gate_delay_s=cfg.timing.gate_delay_s)
    tables = TickTables(sched.tick_period_s, sched.dac_code, sched.element, sched.sample_mask, sched.gate_delay_s)
    iq = [world.synthesize_frame(tables, k * tables.duration_s).iq for k in range(n_frames)]
    options = cfg.processing.plan_options()
    return TwoPhasePlan(sched, **options), TwoPhasePlan(sched, precision="double", **options), iq


@pytest.mark.parametrize("name", list(SCENES))
def test_single_precision_rows_are_the_float64_rows(name):
    single, double, iq = _plans_and_frames(name)
    n_measured = 0
    for k, x in enumerate(iq):
        got, want = single.process(x, k), double.process(x, k)
        assert got.size == want.size, f"frame {k}: {got.size} rows, the float64 reference has {want.size}"
        for field in ("velocity_mps", "azimuth_deg"):
            np.testing.assert_array_equal(np.isnan(got[field]), np.isnan(want[field]))
        for field, tol in TOLERANCE.items():
            np.testing.assert_allclose(got[field], want[field], rtol=0, atol=tol, err_msg=f"frame {k}: {field}")
        n_measured += int(np.isfinite(want["velocity_mps"]).sum())
    assert n_measured >= 2  # the scene's targets are measured (velocity and azimuth), not only ranged


def test_the_default_is_single_precision_and_a_bad_precision_is_refused():
    single, double, iq = _plans_and_frames("default", n_frames=1)
    assert single._sides(np.asarray(iq[0], np.complex64))[0].spectrum.dtype == np.complex64
    assert double._sides(np.asarray(iq[0], np.complex128))[0].spectrum.dtype == np.complex128
    with pytest.raises(ConfigError, match="precision = 'half'"):
        TwoPhasePlan(single.schedule, precision="half")


@pytest.mark.parametrize("dtype, rtol", [(np.complex64, 4e-6), (np.complex128, 1e-13)])  # 60 ulps of the sum
def test_ramp_integration_is_the_detectors(dtype, rtol):
    rng = np.random.default_rng(4)
    spectra = (rng.standard_normal((2, 60, 256)) + 1j * rng.standard_normal((2, 60, 256))).astype(dtype)
    want = np.stack([Detector.integrate(s.astype(np.complex128)) for s in spectra])
    np.testing.assert_allclose(_integrate(spectra), want, rtol=rtol)


@pytest.mark.parametrize("dtype", [np.complex64, np.complex128])
@pytest.mark.parametrize("shape", [(256,), (12, 256), (2, 3, 40)])
def test_fft_rows_is_scipy_fft_of_each_row(dtype, shape):
    rng = np.random.default_rng(5)
    x = (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)).astype(dtype)
    got = fft_rows(x)
    assert got.dtype == dtype
    np.testing.assert_array_equal(got, scipy.fft.fft(x, axis=-1, workers=1))


def test_inverse_is_numpy_inv_and_refuses_a_singular_matrix():
    rng = np.random.default_rng(6)
    x = rng.standard_normal((7, 6, 5)) + 1j * rng.standard_normal((7, 6, 5))
    covs = np.matmul(x.transpose(0, 2, 1), x.conj()) / 6 + 0.01 * np.eye(5)
    np.testing.assert_array_equal(angle_batch.inverse(covs), np.linalg.inv(covs))
    singular = covs.copy()
    singular[3] = np.outer(x[3, 0], x[3, 0].conj())  # rank one
    singular[3, :, 0] = singular[3, :, 1] = 0.0
    with pytest.raises(np.linalg.LinAlgError), np.errstate(invalid="ignore"):
        angle_batch.inverse(singular)


def test_window_kernel_interpolation_is_numpys():
    rng = np.random.default_rng(7)
    xp = np.sort(rng.uniform(-1, 1, 50))
    fp = rng.standard_normal(50)
    for x in (rng.uniform(-1.5, 1.5, 200), 0.25, np.array([[-2.0, 0.0], [0.3, 2.0]])):
        np.testing.assert_array_equal(range_module._interp(x, xp, fp), np.interp(x, xp, fp))
