"""The RF world's IF anti-alias filter against closed forms.

A single noise-free target's samples all have the modulus ``A |H(f_b)|`` with
``|H(f)| = 1 / sqrt(1 + (f / f_c)^(2N))`` (Butterworth), ``f_b`` the tone's instantaneous
frequency: on a constant code the Doppler ``2 v F / c`` exactly, on an ideal VCO's
staircase ramp of ``dF`` per tick ``m dF`` (``m`` the steps inside the delay window).
Tolerance: a 16-bit ADC's rounding, half an LSB per component (``2^-16`` of full scale).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from mocks.rf import ArrayGeometry, IfFilter, PointTarget, RfModelError, RfWorld, TickTables, VcoModel

C = 299_792_458.0
FS = 1.0e6          # sample rate: complex sampling, beat frequencies unambiguous in +-FS/2
LSB = 2.0 ** -15    # 16-bit full scale = 1


def _world(targets, filt, ideal=True):
    return RfWorld(targets=targets, array=ArrayGeometry(np.zeros(1)), vco=VcoModel(ideal=ideal),
                   noise_rms=0.0, adc_bits=16, seed=1, if_filter=filt)


def _tables(codes):
    n = len(codes)
    return TickTables(1.0 / FS, np.asarray(codes, np.uint16), np.zeros(n, np.uint8), np.ones(n, bool), 0.3e-6)


def test_the_response_is_the_butterworth_closed_form():
    f = np.linspace(-5e6, 5e6, 2001)
    for order in (1, 2, 4, 7):
        filt = IfFilter(order, 0.45 * FS)
        h = filt.response(f)
        np.testing.assert_allclose(np.abs(h), 1.0 / np.sqrt(1.0 + (f / (0.45 * FS)) ** (2 * order)), rtol=1e-12)
        np.testing.assert_allclose(h[::-1], np.conj(h), rtol=1e-12)  # real filter: H(-f) = conj H(f)
        assert abs(h[1000] - 1.0) < 1e-15  # DC passes unchanged
    assert abs(abs(IfFilter(4, 0.45 * FS).response(np.array([0.45 * FS]))[0]) - 2 ** -0.5) < 1e-12  # -3 dB


@pytest.mark.parametrize("order", [1, 4, 12])
def test_far_stopband_stays_finite_in_float32_and_is_the_closed_form_down_to_1e_8(order):
    filt = IfFilter(order, 1e4)
    f = np.array([-1e9, -3e7, 3e7, 1e9], np.float32)  # up to the VCO's whole range above a 10 kHz cutoff
    br, bi = filt.denominator(f.copy())
    mag2 = 1.0 / (br.astype(np.float64) ** 2 + bi.astype(np.float64) ** 2)
    assert np.all(np.isfinite(br)) and np.all(np.isfinite(bi))
    np.testing.assert_allclose(np.sqrt(mag2), np.maximum(filt.magnitude(f), 1e-8), rtol=1e-4)


@pytest.mark.parametrize("fraction", [0.05, -0.05, 0.75, -0.75, 1.5])
def test_a_doppler_tone_on_a_constant_code_gains_h_of_the_doppler(fraction):
    """fraction = f_D / FS: in the passband, and beyond FS/2 where it would alias."""
    vco = VcoModel(ideal=True)
    code = 30000
    f_d = fraction * FS
    v = f_d * C / (2.0 * vco.static_frequency(code))  # receding: positive beat frequency
    filt = IfFilter(4, 0.45 * FS)
    amp = 0.5
    world = _world([PointTarget(300.0, v, 0.0, amp)], filt)
    iq = world.synthesize_frame(_tables(np.full(256, code)), 0.0).iq
    # The exact Doppler of the model: f(t) - (1 - 2 v / c) f(t - tau) = 2 v F / c.
    expect = amp / math.sqrt(1.0 + (f_d / (0.45 * FS)) ** 8)
    np.testing.assert_allclose(np.abs(iq), expect, atol=LSB)
    assert expect > 0.999 * amp if abs(fraction) < 0.5 else expect < 0.13 * amp
    bare = _world([PointTarget(300.0, v, 0.0, amp)], None).synthesize_frame(_tables(np.full(256, code)), 0.0).iq
    h = filt.response(np.array([f_d]))[0]
    np.testing.assert_allclose(iq, bare * h, atol=2 * LSB)  # the phase of H too


def test_a_target_at_1_5_times_the_unambiguous_range_is_attenuated_by_the_stopband():
    """Ideal VCO staircase of 3 codes per tick: f_b = m dF with m the ticks in the window."""
    vco = VcoModel(ideal=True)
    codes = 1000 + 3 * np.arange(512)
    d_f = vco.static_frequency(1003) - vco.static_frequency(1000)
    gate = 0.3e-6
    filt = IfFilter(4, 0.45 * FS)
    for m in (2, 16):  # passband; f_b = 16 dF = 732 kHz = 1.46 FS/2
        tau = gate + (m - 0.5) / FS  # window start mid-tick, m steps back, for every sample
        world = _world([PointTarget(C * tau / 2.0, 0.0, 0.0, 0.5)], filt)
        iq = world.synthesize_frame(_tables(codes), 0.0).iq[m + 1:]  # window inside the ramp
        f_b = m * d_f
        np.testing.assert_allclose(np.abs(iq), 0.5 / math.sqrt(1.0 + (f_b / (0.45 * FS)) ** 8), atol=LSB)
    assert 1.4 < 16 * d_f / (FS / 2) < 1.5 and 0.5 / math.sqrt(1 + (16 * d_f / (0.45 * FS)) ** 8) < 0.075


def test_without_a_filter_the_aliased_target_keeps_its_full_amplitude():
    codes = 1000 + 3 * np.arange(512)
    tau = 0.3e-6 + 15.5 / FS
    iq = _world([PointTarget(C * tau / 2.0, 0.0, 0.0, 0.5)], None).synthesize_frame(_tables(codes), 0.0).iq
    np.testing.assert_allclose(np.abs(iq[17:]), 0.5, atol=LSB)


@pytest.mark.parametrize("order, cutoff, match", [(0, 1e6, "order=0"), (13, 1e6, "order=13"), (2.0, 1e6, "order=2.0"),
                                                  (4, 0.0, "cutoff_hz=0.0"), (4, math.nan, "cutoff_hz=nan")])
def test_a_bad_filter_is_refused(order, cutoff, match):
    with pytest.raises(RfModelError, match=match):
        IfFilter(order, cutoff)
    with pytest.raises(RfModelError, match="is not an IfFilter"):
        _world([], (4, 1e6))


def test_the_mock_keys_reach_the_world_inline_and_through_the_resolved_toml():
    """``[mock] if_filter_order / if_cutoff_hz``: the child of ``process = "separate"`` loads
    ``config.to_toml()``, so the keys must survive it; 0 (the default) builds no filter."""
    from benchutil import config_with

    from hil.config import load_config_text
    from hil.mockbench import start_mock_bench

    tcp = {name: "tcp" for name in ("modulator", "switch", "adc")}
    for mock, expect in (({"if_filter_order": 4, "if_cutoff_hz": 0.9e6}, (4, 0.9e6)), ({}, None)):
        cfg = load_config_text(config_with(mock=mock).to_toml())
        bench = start_mock_bench(cfg, kinds=tcp)
        try:
            filt = bench.world.if_filter
            assert (filt.order, filt.cutoff_hz) == expect if expect else filt is None
        finally:
            bench.close()
