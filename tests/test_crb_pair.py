"""The Cramér-Rao bound of two_phase for two targets (hil.processing.crb_pair)."""
from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from hil.config import load_config
from hil.processing.crb_pair import fisher, multi_target_crb, sample_model

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("accuracy_000", ROOT / "bench" / "accuracy_000.py")
accuracy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(accuracy)
NOISE_VAR = 2e-6  # 2 noise_rms^2, the examples' noise_rms 1e-3


@pytest.fixture(scope="module")
def setup():
    cfg = load_config(ROOT / "examples" / "two_phase.toml")
    return cfg.waveform, cfg.array.positions_m, sample_model(cfg.waveform, cfg.array.positions_m, 1e-6)


def test_far_apart_pair_equals_the_single_target_bound(setup):
    wf, pos, model = setup
    targets = [(20.0, 5.0, 3.0, 0.08), (60.0, -3.0, -10.0, 0.06)]
    got = multi_target_crb(model, targets, NOISE_VAR)
    for (r, v, az, a), (_, sv, saz) in zip(targets, got):
        snr_db = 10 * math.log10(a**2 / NOISE_VAR)
        ref_az, ref_v = accuracy.crb(wf, pos, 1e-6, snr_db, az)  # the closed form of docs/methods.md
        assert sv == pytest.approx(ref_v, rel=0.02)
        assert saz == pytest.approx(ref_az, rel=0.02)


def test_single_target_range_bound_is_the_beats_closed_form(setup):
    # one target, one beat per direction: var(omega) = 6 / (SNR_total N^2) per direction
    # (a tone's frequency in white noise, N samples, phase free), R = (w_up - w_down) / (2 kappa)
    wf, _, model = setup
    a = 0.08
    n, snaps = wf.samples_per_ramp, model.x_m.size // wf.samples_per_ramp // 2  # ramps per direction
    var_w = 6.0 / (a**2 / NOISE_VAR * snaps * n * (n**2 - 1))
    ref = math.sqrt(2 * var_w) / (2 * model.kappa)
    got = multi_target_crb(model, [(30.0, 5.0, 3.0, a)], NOISE_VAR)[0, 0]
    assert got == pytest.approx(ref, rel=0.02)


def _fd_fisher(model, targets, h):
    """Fisher of the explicit model (every snapshot amplitude a parameter) by central
    differences of the mean, the amplitudes then eliminated by the Schur complement."""
    t = np.asarray(targets, dtype=np.float64)
    lam = model.wavelength_m
    dirs = model.directions
    n_g = model.x_m.shape[0]
    amp0 = t[:, 3] * np.exp(1j * (4 * np.pi / lam) * t[:, 0])
    omega0 = {1: model.kappa * (t[:, 0] + model.k_mps * t[:, 1]), -1: -model.kappa * (t[:, 0] - model.k_mps * t[:, 1])}
    p0 = []
    for i in range(len(t)):
        p0 += [math.radians(t[i, 2]), t[i, 1]] + [omega0[d][i] for d in dirs]
    n_main = len(p0)
    p0 += [x for i in range(len(t)) for x in (amp0[i].real, amp0[i].imag) * n_g]
    p0 = np.array(p0)
    per = 2 + len(dirs)

    def mean(p):
        out = np.zeros(model.x_m.shape, complex)
        for i in range(len(t)):
            th, v, *om = p[i * per:(i + 1) * per]
            w = sum(np.where(model.ramp == d, o, 0.0) for d, o in zip(dirs, om))
            psi = w * model.idx - (2 * np.pi / lam) * model.x_m * np.sin(th) + (4 * np.pi / lam) * v * model.tau_s
            ab = p[n_main + 2 * n_g * i:n_main + 2 * n_g * (i + 1)].reshape(n_g, 2)
            out += (ab[:, 0] + 1j * ab[:, 1])[:, None] * np.exp(1j * psi)
        return out.ravel()

    cols = []
    for k in range(p0.size):
        step = h[k % per] if k < n_main else 1e-6
        e = np.zeros_like(p0)
        e[k] = step
        cols.append((mean(p0 + e) - mean(p0 - e)) / (2 * step))
    d = np.stack(cols, axis=1)
    j = 2 * np.real(d.conj().T @ d)
    a, b, c = j[:n_main, :n_main], j[:n_main, n_main:], j[n_main:, n_main:]
    return a - b @ np.linalg.solve(c, b.T)


def test_fisher_matches_finite_differences(setup):
    _, _, model = setup
    targets = [(30.0, 5.0, 3.0, 0.08), (30.05, 5.2, 2.7, 0.06)]  # within one cell: cross terms matter
    got = fisher(model, targets)
    ref = _fd_fisher(model, targets, h=(1e-6, 1e-5, 1e-7, 1e-7))
    scale = np.sqrt(np.outer(np.diag(ref), np.diag(ref)))
    assert np.max(np.abs(got - ref) / scale) < 1e-3
    # the cross terms between the targets are not negligible here, so the check has teeth
    assert np.max(np.abs(ref[:4, 4:]) / scale[:4, 4:]) > 0.01


def test_bound_grows_as_the_pair_closes(setup):
    _, _, model = setup
    # whole half-wavelengths in range (the pair's relative phase fixed; it swings the bound
    # otherwise, see multi_target_crb's ``phases``), and 2.5 deg per m in azimuth
    seps = np.array([150, 100, 75, 50, 35, 25, 15, 10, 5]) * model.wavelength_m / 2
    bounds = np.array([multi_target_crb(model, [(30.0, 5.0, 3.0, 0.08), (30.0 + s, 5.0, 3.0 + 2.5 * s, 0.06)],
                                        NOISE_VAR) for s in seps])
    assert np.all(np.isfinite(bounds))
    for col in (1, 2):  # velocity, azimuth of each target
        assert np.all(np.diff(bounds[:, :, col], axis=0) > 0), bounds[:, :, col]
    assert bounds[-1, 0, 2] > 2 * bounds[0, 0, 2]


def test_coincident_targets_are_not_separable(setup):
    _, _, model = setup
    got = multi_target_crb(model, [(30.0, 5.0, 3.0, 0.08), (30.0, 5.0, 3.0, 0.06)], NOISE_VAR)
    assert np.all(np.isinf(got))


def test_bad_targets_are_refused(setup):
    _, _, model = setup
    with pytest.raises(ValueError, match="amplitude"):
        multi_target_crb(model, [(30.0, 5.0, 3.0, 0.0)])
