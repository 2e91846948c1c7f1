"""Schedule compiler, waveform descriptions and the V-f table."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from hil.errors import ConfigError
from hil.schedule import (
    WAVEFORMS,
    FmcwSawtooth,
    Schedule,
    SteppedSweep,
    compile_schedule,
    waveform_from_dict,
)
from hil.vf_table import VfTable

FS = 1e6
T = 1.0 / FS
GATE = 0.6e-6
F_MIN, F_MAX, BAND = 76e9, 77e9, 1e9
CODE_MAX = 65535
BOW = 0.12  # V-f curvature: f = F_MIN + BAND * (u + BOW u (1 - u)), u = code / CODE_MAX


def bowed_freq(u: np.ndarray) -> np.ndarray:
    return F_MIN + BAND * (u + BOW * u * (1.0 - u))


def bowed_code(freq: np.ndarray) -> np.ndarray:
    """Closed-form inverse of bowed_freq: BOW u^2 - (1 + BOW) u + x = 0, smaller root."""
    x = (np.asarray(freq) - F_MIN) / BAND
    u = ((1 + BOW) - np.sqrt((1 + BOW) ** 2 - 4 * BOW * x)) / (2 * BOW)
    return u * CODE_MAX


@pytest.fixture(scope="module")
def bowed() -> VfTable:
    codes = np.linspace(0, CODE_MAX, 33).round().astype(int)
    return VfTable(codes, bowed_freq(codes / CODE_MAX))


def compile_(waveform, vf):
    return compile_schedule(waveform, vf_table=vf, sample_rate_hz=FS, gate_delay_s=GATE)


BENCH_FMCW = FmcwSawtooth(76.2e9, 300e6, 256, 16, flyback_ticks=4)


# ---------------------------------------------------------------- FMCW sawtooth
def test_fmcw_counts_and_sample_times(bowed):
    s = compile_(BENCH_FMCW, bowed)
    assert (s.n_ticks, s.n_samples) == (16 * (4 + 256), 16 * 256)
    assert s.frame_duration_s == pytest.approx(s.n_ticks * T, rel=1e-15)
    chirp, n = np.divmod(np.arange(s.n_samples), 256)
    tick = chirp * 260 + 4 + n  # closed-form layout: 4 flyback ticks then 256 samples per chirp
    np.testing.assert_allclose(s.t_s, tick * T + GATE, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(s.chirp, chirp)
    np.testing.assert_array_equal(s.index_in_chirp, n)
    np.testing.assert_array_equal(s.ramp, 1)
    np.testing.assert_array_equal(s.phase, 0)


def test_fmcw_frequency_linear_after_nonlinear_vf_mapping(bowed):
    s = compile_(BENCH_FMCW, bowed)
    n = s.index_in_chirp
    ideal = 76.2e9 + n * 300e6 / 256
    # Bound: the largest frequency step between adjacent codes of the true curve (max
    # slope (1 + BOW) BAND / CODE_MAX; fmcw_sawtooth rounds dithered, to one of the two
    # codes either side), plus 1 % for the PCHIP model error.
    bound = (1 + BOW) * BAND / CODE_MAX * 1.01
    assert np.max(np.abs(s.freq_hz - ideal)) <= bound
    # The codes invert the true (closed-form) curve to within one LSB (plus the model's error).
    assert np.max(np.abs(s.dac_code[s.sample_mask] - bowed_code(ideal))) <= 1.01
    # Within each chirp the codes strictly increase (step >> 1 LSB).
    codes = s.dac_code[s.sample_mask].reshape(16, 256).astype(int)
    assert np.all(np.diff(codes, axis=1) > 0)
    np.testing.assert_array_equal(s.tick_freq_hz[s.sample_mask], s.freq_hz)


def test_fmcw_flyback_ticks_gated_off_at_start_frequency(bowed):
    s = compile_(BENCH_FMCW, bowed)
    per_chirp = s.sample_mask.reshape(16, 260)
    assert not per_chirp[:, :4].any() and per_chirp[:, 4:].all()
    codes = s.dac_code.reshape(16, 260)
    # The flyback settles at f_start's code (dithered rounding: one of the two either side).
    assert np.all(codes[:, :5] == codes[:, :1])
    assert np.all(np.abs(codes[:, 0].astype(int) - int(bowed.code_for(76.2e9))) <= 1)


def test_element_cycling_one_element_per_chirp(bowed):
    s = compile_(dataclasses.replace(BENCH_FMCW, chirps=7, elements=(0, 2, 1)), bowed)
    expected_chirp = np.array([0, 2, 1, 0, 2, 1, 0])
    assert np.all(s.element.reshape(7, 260) == expected_chirp[:, None])  # also during flyback
    np.testing.assert_array_equal(s.sample_element, expected_chirp[s.chirp])


# ---------------------------------------------------------------- stepped sweep
def test_stepped_counts_layout_and_frequencies(bowed):
    w = SteppedSweep(76.3e9, 4e6, 64, sweeps=3, settle_ticks=2, elements=(1, 0), flyback_ticks=5)
    s = compile_(w, bowed)
    per_sweep = 5 + 64 * 3
    assert (s.n_ticks, s.n_samples) == (3 * per_sweep, 3 * 64)
    sweep, n = np.divmod(np.arange(s.n_samples), 64)
    tick = sweep * per_sweep + 5 + n * 3 + 2  # sample on the last tick of each step
    np.testing.assert_allclose(s.t_s, tick * T + GATE, rtol=0, atol=1e-15)
    bound = (1 + BOW) * BAND / CODE_MAX * 1.01  # dithered rounding: within one code step
    assert np.max(np.abs(s.freq_hz - (76.3e9 + n * 4e6))) <= bound
    np.testing.assert_array_equal(s.ramp, 0)
    np.testing.assert_array_equal(s.index_in_chirp, n)
    np.testing.assert_array_equal(s.sample_element, np.array([1, 0, 1])[sweep])
    # Settle ticks hold the step's code, gated off.
    step_codes = s.dac_code.reshape(3, per_sweep)[:, 5:].reshape(3, 64, 3)
    assert np.all(step_codes == step_codes[:, :, -1:])
    assert not s.sample_mask.reshape(3, per_sweep)[:, 5:].reshape(3, 64, 3)[:, :, :2].any()


# ---------------------------------------------------------------- descriptions
@pytest.mark.parametrize("kind, field, value", [
    ("fmcw_sawtooth", "samples_per_chirp", 1),
    ("fmcw_sawtooth", "samples_per_chirp", 2.5),
    ("fmcw_sawtooth", "chirps", 0),
    ("fmcw_sawtooth", "bandwidth_hz", -1e6),
    ("fmcw_sawtooth", "f_start_hz", float("nan")),
    ("fmcw_sawtooth", "flyback_ticks", -1),
    ("fmcw_sawtooth", "elements", []),
    ("fmcw_sawtooth", "elements", [0, 256]),
    ("fmcw_sawtooth", "element_per", "sample"),
    ("stepped", "step_hz", 0.0),
    ("stepped", "steps", True),
    ("stepped", "settle_ticks", -2),
])
def test_bad_description_names_the_field(kind, field, value):
    base = {"fmcw_sawtooth": BENCH_FMCW.to_dict(), "stepped": SteppedSweep(76.3e9, 4e6, 64).to_dict()}[kind]
    with pytest.raises(ConfigError, match=rf"waveform\.{field}\b"):
        waveform_from_dict({**base, field: value})


def test_from_dict_unknown_key_kind_and_missing_field():
    d = BENCH_FMCW.to_dict()
    with pytest.raises(ConfigError, match=r"waveform\.chirp_count"):
        waveform_from_dict({**d, "chirp_count": 3})
    with pytest.raises(ConfigError, match=r"waveform\.kind.*'triangle'"):
        waveform_from_dict({**d, "kind": "triangle"})
    with pytest.raises(ConfigError, match=r"waveform\.kind"):
        waveform_from_dict({k: v for k, v in d.items() if k != "kind"})
    with pytest.raises(ConfigError, match=r"waveform\.bandwidth_hz"):
        waveform_from_dict({k: v for k, v in d.items() if k != "bandwidth_hz"})


def test_description_round_trip_and_registry():
    assert set(WAVEFORMS) >= {"fmcw_sawtooth", "stepped"}
    for w in (BENCH_FMCW, SteppedSweep(76.3e9, -4e6, 64, elements=[3, 1])):
        assert waveform_from_dict(w.to_dict()) == w
    s = compile_(BENCH_FMCW.to_dict(), VfTable.linear(F_MIN, F_MAX))
    assert s.waveform == BENCH_FMCW.to_dict()


def test_frequency_outside_vf_range_names_the_value(bowed):
    w = dataclasses.replace(BENCH_FMCW, f_start_hz=76.8e9)  # top of the chirp > 77 GHz
    first_bad = 76.8e9 + np.ceil((77e9 - 76.8e9) / (300e6 / 256)) * 300e6 / 256
    with pytest.raises(ConfigError, match=re.escape(f"{first_bad / 1e9:.6f} GHz")) as info:
        compile_(w, bowed)
    assert "76.000000 GHz" in str(info.value) and "77.000000 GHz" in str(info.value)


@pytest.mark.parametrize("kwargs, name", [
    ({"sample_rate_hz": 0.0, "gate_delay_s": GATE}, "sample_rate_hz"),
    ({"sample_rate_hz": FS, "gate_delay_s": 1.0e-6}, "gate_delay_s"),
    ({"sample_rate_hz": FS, "gate_delay_s": -1e-9}, "gate_delay_s"),
])
def test_bad_clock_or_gate_delay(kwargs, name, bowed):
    with pytest.raises(ConfigError, match=name):
        compile_schedule(BENCH_FMCW, vf_table=bowed, **kwargs)


def test_schedule_labels_tables_and_rebuild(bowed):
    s = compile_(SteppedSweep(76.3e9, 4e6, 32, sweeps=2, elements=(0, 1)), bowed)
    labels, ticks = s.labels(), s.ticks()
    assert set(labels) == {"t_s", "freq_hz", "element", "phase", "chirp", "ramp", "index_in_chirp"}
    assert all(v.shape == (s.n_samples,) for v in labels.values())
    assert all(v.shape == (s.n_ticks,) for v in ticks.values())
    with pytest.raises(ValueError):
        s.freq_hz[0] = 0.0  # read-only
    again = Schedule.from_tables(ticks, labels, tick_period_s=s.tick_period_s, gate_delay_s=s.gate_delay_s,
                                 waveform=s.waveform)
    for name, value in labels.items():
        np.testing.assert_array_equal(again.labels()[name], value)
    with pytest.raises(ConfigError, match="sample_mask"):
        Schedule.from_tables({**ticks, "sample_mask": np.ones(s.n_ticks, dtype=bool)}, labels,
                             tick_period_s=T, gate_delay_s=GATE, waveform={})


# ---------------------------------------------------------------- V-f table
def test_vf_round_trip_every_code(bowed):
    codes = np.arange(CODE_MAX + 1)
    back = bowed.code_for(bowed.freq_for(codes)).astype(int)
    assert back.dtype == int and np.max(np.abs(back - codes)) <= 1
    # The model follows the true curve to well under one LSB of frequency.
    assert np.max(np.abs(bowed.freq_for(codes) - bowed_freq(codes / CODE_MAX))) < 0.1 * BAND / CODE_MAX


def test_vf_linear_end_points():
    vf = VfTable.linear(F_MIN, F_MAX, dac_bits=12)
    assert (vf.f_min_hz, vf.f_max_hz) == (F_MIN, F_MAX)
    np.testing.assert_array_equal(vf.code_for([F_MIN, F_MAX, F_MIN + BAND * 1000.2 / 4095]), [0, 4095, 1000])
    assert vf.code_for(76.5e9).dtype == np.uint16


@pytest.mark.parametrize("codes, freqs, name", [
    ([0, 100, 200, 300], [76e9, 76.3e9, 76.2e9, 77e9], r"freqs_hz\[2\]"),
    ([0, 100, 100, 300], [76e9, 76.3e9, 76.5e9, 77e9], r"codes\[2\]"),
    ([0, 100, 70000], [76e9, 76.3e9, 77e9], r"codes\[2\]"),
    ([0, 100.5, 300], [76e9, 76.3e9, 77e9], r"codes\[1\]"),
])
def test_vf_rejects_bad_points_naming_the_index(codes, freqs, name):
    with pytest.raises(ConfigError, match=name):
        VfTable(codes, freqs)


def test_vf_out_of_range_names_frequency_and_range(bowed):
    with pytest.raises(ConfigError, match=r"77\.100000 GHz.*\[76\.000000 GHz, 77\.000000 GHz\]"):
        bowed.code_for([76.5e9, 77.1e9])
    with pytest.raises(ConfigError, match="DAC code"):
        bowed.freq_for(70000)
