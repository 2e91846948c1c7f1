"""bitreversed (US 8,232,914, claim 5): frequencies in bit-reversed order, radix-2 DIT FFT
on the samples as they arrive, checked against numpy.fft and the rearrange-then-FFT path."""
from __future__ import annotations

import numpy as np
import pytest

from hil.errors import ConfigError
from hil.methods import processing_plan
from hil.processing import RangePlan
from hil.processing.radix2 import bit_reverse_permutation, fft_bitreversed_input
from hil.schedule import compile_schedule
from hil.vf_table import VfTable


def test_bit_reverse_order_of_eight_is_the_seeds():
    assert bit_reverse_permutation(8).tolist() == [0, 4, 2, 6, 1, 5, 3, 7]  # FIG. 15


@pytest.mark.parametrize("n", [1, 2, 4, 64, 512, 2048])
def test_radix2_on_bitreversed_input_matches_numpy_fft(n):
    rng = np.random.default_rng(n)
    s = rng.standard_normal((3, n)) + 1j * rng.standard_normal((3, n))
    y = fft_bitreversed_input(s[:, bit_reverse_permutation(n)])
    ref = np.fft.fft(s, axis=-1)
    assert np.max(np.abs(y - ref)) < 1e-12 * n * max(1, np.log2(n))
    y32 = fft_bitreversed_input(s[:, bit_reverse_permutation(n)].astype(np.complex64))
    assert y32.dtype == np.complex64 and np.max(np.abs(y32 - ref)) < 2e-6 * np.sqrt(n) * max(1, np.log2(n))


def test_radix2_in_place_uses_the_callers_buffer_and_refuses_other_lengths():
    buf = (np.arange(16) + 0j).astype(np.complex64)
    assert fft_bitreversed_input(buf, overwrite_x=True) is buf
    with pytest.raises(ConfigError, match="power of two"):
        fft_bitreversed_input(np.zeros(12, complex))


def test_bitreversed_plan_spectrum_equals_rearrange_then_fft():
    wf = {"kind": "bitreversed", "f_start_hz": 76.3e9, "step_hz": 2e6, "steps": 128, "sweeps": 3}
    sched = compile_schedule(wf, vf_table=VfTable.linear(76e9, 77e9), sample_rate_hz=1e6, gate_delay_s=0.9e-6)
    np.testing.assert_allclose(sched.freq_hz[:4], [76.3e9 + k * 2e6 for k in (0, 64, 32, 96)], atol=8e3)  # DAC LSB
    rng = np.random.default_rng(1)
    iq = (rng.standard_normal(sched.n_samples) + 1j * rng.standard_normal(sched.n_samples)).astype(np.complex64)
    plan = processing_plan(sched)
    plan.process(iq, 0)
    reference = RangePlan(sched).spectrum(iq)  # gather by frequency, window, scipy FFT
    np.testing.assert_allclose(plan.last_profile.spectrum, reference, atol=2e-6)


def test_bitreversed_refuses_zero_padding_and_non_power_of_two_steps():
    wf = {"kind": "bitreversed", "f_start_hz": 76.3e9, "step_hz": 2e6, "steps": 128}
    sched = compile_schedule(wf, vf_table=VfTable.linear(76e9, 77e9), sample_rate_hz=1e6, gate_delay_s=0.9e-6)
    with pytest.raises(ConfigError, match="n_fft"):
        processing_plan(sched, n_fft=256)
    with pytest.raises(ConfigError, match="waveform.steps"):
        compile_schedule({**wf, "steps": 100}, vf_table=VfTable.linear(76e9, 77e9), sample_rate_hz=1e6,
                         gate_delay_s=0.9e-6)
