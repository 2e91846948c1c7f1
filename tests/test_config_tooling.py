"""Config tooling: --set overrides, `hil config show/validate`, derived quantities vs closed forms."""
from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest

from benchutil import FMCW_BENCH

from hil import derived
from hil.cli import main
from hil.config import load_config, load_config_text
from hil.constants import C
from hil.errors import ConfigError

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
CONFIGS = [None, *sorted(str(p) for p in EXAMPLES.glob("*.toml"))]
REL = 1e-12  # closed forms and the tick-plan derivation agree to rounding


# -- overrides ---------------------------------------------------------------------
def test_set_overrides_dotted_keys_with_toml_values():
    cfg = load_config(str(FMCW_BENCH), overrides=["mock.noise_rms=0.01", "bench.frames=5", "processing.window=hamming",
                                 'recording.out_dir="runs/x y"', "mock.targets[1].range_m=40",
                                 "waveform.elements=[0, 1]", "mock.realtime=false"])
    assert cfg.mock.noise_rms == 0.01 and cfg.bench.frames == 5 and cfg.processing.window == "hamming"
    assert cfg.recording.out_dir == "runs/x y" and cfg.mock.targets[1].range_m == 40.0
    assert cfg.waveform.elements == (0, 1) and cfg.mock.realtime is False
    # the default writes [array] as spacing_m/n_elements; positions_m replaces that form
    cfg = load_config(str(FMCW_BENCH), overrides=["array.positions_m=[0.0, 0.002, 0.005, 0.009]"])
    assert cfg.array.positions == (0.0, 0.002, 0.005, 0.009)
    # a table the file lacks is created; the recorded config carries the override
    cfg = load_config(str(EXAMPLES / "stepped.toml"), overrides=["processing.n_fft=512"])
    assert cfg.processing.n_fft == 512
    assert load_config_text(cfg.to_toml()) == cfg


@pytest.mark.parametrize("override, named", [
    ("mock.noise_rmss=0.01", "mock.noise_rmss: unknown key (did you mean mock.noise_rms?)"),
    ("mock.noise_rms=loud", "mock.noise_rms = 'loud' must be a number"),
    ("bench.frames=0", "bench.frames = 0 must be >= 1"),
    ("timing.sample_rate_hz=1e6x", "'1e6x' is not a TOML value"),
    ("mock.targets[7].range_m=3", "mock.targets[7] does not exist"),
    ("bench.mode.kind=1", "bench.mode is a value, not a table"),
    ("noise_rms=0.1", "names no key inside a section"),
    ("mock.noise_rms", "expected KEY=VALUE"),
])
def test_bad_override_is_a_config_error_naming_it(override, named):
    with pytest.raises(ConfigError) as info:
        load_config(overrides=[override])
    msg = str(info.value)
    assert named in msg and "<built-in default>" in msg
    if "=" in override and "not a TOML value" not in msg:
        assert f"--set {override}" in msg  # which --set did it


def test_cli_set_error_is_exit_2_without_traceback(tmp_path, capsys):
    assert main(["acquire", "--set", "mock.noise_rms=loud", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "mock.noise_rms = 'loud'" in err and "--set mock.noise_rms=loud" in err and "Traceback" not in err
    assert not (tmp_path / "recording.h5").exists()


def test_acquire_applies_set_to_the_built_in_default(tmp_path, capsys):
    assert main(["acquire", "--frames", "1", "--out", str(tmp_path), "--set", "mock.realtime=false",
                 "--set", "mock.noise_rms=0.01", "--set", "waveform.cycles=2"]) == 0
    from hil.recording import open_recording

    with open_recording(tmp_path / "recording.h5") as rec:
        cfg = load_config_text(rec.config_toml)
        assert cfg.mock.noise_rms == 0.01 and cfg.waveform.cycles == 2
        # two_phase: 2 phases x 2 cycles x 5 elements x (up + down ramp of samples_per_ramp)
        assert rec.n_samples == 2 * 2 * 5 * 2 * cfg.waveform.samples_per_ramp


# -- hil config --------------------------------------------------------------------
@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: Path(c).name if c else "default")
def test_config_show_prints_resolved_toml_and_derived_quantities(config, capsys):
    assert main(["config", "show", *([config] if config else [])]) == 0
    out = capsys.readouterr().out
    cfg = load_config(config)
    assert load_config_text(out) == cfg  # derived lines are comments: the output still loads
    for q in derived.derive(cfg):
        assert f"# {q.label}" in out and q.shown() in out
    assert "range resolution" in out and "ADC sample data" in out


def test_config_validate_exit_status(tmp_path, capsys):
    assert main(["config", "validate", str(EXAMPLES / "fmcw.toml")]) == 0
    assert "valid" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text((EXAMPLES / "fmcw.toml").read_text().replace("chirps = 32", "chirps = -1"))
    assert main(["config", "validate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "waveform.chirps" in err and "bad.toml" in err
    assert main(["config", "validate", str(EXAMPLES / "fmcw.toml"), "--set", "waveform.chirps=0"]) == 2
    assert "--set waveform.chirps=0" in capsys.readouterr().err


# -- derived quantities against the closed forms -------------------------------------
# Written from the waveforms' fields and the seeds' formulas (US 8,232,914: range
# resolution c / (2 B), maximum range c / (2 df), Doppler span; Eq. 2 dual-CW phase span
# c / (2 f_dev), Eq. 14 / 19 rate per bin. US 7,928,897: theta_cal = asin(lambda / (2 d))
# (Eq. 17), velocity ambiguity lambda / (2 dt) (Eq. 7)); hil.derived reads the tick plan.
_NOT_THESE = ("chirp_repetition_s", "unambiguous_velocity_mps", "velocity_resolution_mps", "look_interval_s",
              "rate_per_range_bin_mps", "phase_range_span_m", "switch_delta_s", "theta_cal_rad",
              "velocity_ambiguity_mps")


def _repeated(n_per_element: int, ticks_per_sweep: int, w, fs: float, lam: float) -> dict[str, float | None]:
    """Doppler over sweeps repeated on the elements in turn: T_rep, +-lambda / (4 T_rep), lambda / (2 M T_rep)."""
    k = len(w.elements) if hasattr(w, "elements") else 1
    t_rep = k * ticks_per_sweep / fs if n_per_element > k else None
    m = len(range(0, n_per_element, k))
    return {"chirp_repetition_s": t_rep, "unambiguous_velocity_mps": lam / (4 * t_rep) if t_rep else None,
            "velocity_resolution_mps": lam / (2 * m * t_rep) if t_rep else None}


def _closed_form(cfg) -> dict[str, float | None]:
    w, fs = cfg.waveform, cfg.timing.sample_rate_hz
    out: dict[str, float | None] = dict.fromkeys(_NOT_THESE)
    if w.kind == "fmcw_sawtooth":
        n, b, per_chirp = w.samples_per_chirp, w.bandwidth_hz, w.samples_per_chirp + w.flyback_ticks
        frame = w.chirps * per_chirp / fs
        lam = C / (w.f_start_hz + (n - 1) / n * b / 2)  # mean of the staircase f_start + k B / N
        out |= {"range_resolution_m": C / (2 * b), "max_range_m": n * C / (2 * b),
                "range_bin_m": C / (2 * (cfg.processing.n_fft or n) * b / n), "samples": n * w.chirps}
        out |= _repeated(w.chirps, per_chirp, w, fs, lam)
    elif w.kind in ("stepped", "pn_stepped", "bitreversed", "band_hop"):
        df = abs(w.step_hz)
        flyback = w.flyback_ticks if w.kind in ("stepped", "band_hop") else 0
        per_sweep = flyback + w.steps * (w.settle_ticks + 1)
        frame = w.sweeps * per_sweep / fs
        out |= {"range_resolution_m": C / (2 * w.steps * df), "max_range_m": C / (2 * df),
                "range_bin_m": C / (2 * (cfg.processing.n_fft or w.steps) * df), "samples": w.steps * w.sweeps}
        if w.kind != "stepped":  # stepped measures range only
            lam = C / (w.f_start_hz + (w.steps - 1) / 2 * df)
            out |= _repeated(w.sweeps, per_sweep, w, fs, lam)
    elif w.kind in ("dual_cw", "dual_cw_random"):
        df = w.step_hz
        per_sweep = w.flyback_ticks + 2 * w.steps * (w.settle_ticks + 1)  # lower and upper sample per step
        frame = w.sweeps * per_sweep / fs
        lam = C / (w.f_start_hz + (w.steps - 1) / 2 * df + w.f_dev_hz / 2)
        out |= {"range_resolution_m": C / (2 * w.steps * df), "max_range_m": C / (2 * df),
                "range_bin_m": C / (2 * (cfg.processing.n_fft or w.steps) * df), "samples": 2 * w.steps * w.sweeps,
                "phase_range_span_m": C / (2 * w.f_dev_hz), "dual_cw_offset_hz": w.f_dev_hz}
        out |= _repeated(w.sweeps, per_sweep, w, fs, lam)
    elif w.kind in ("two_period", "fmcw_pattern"):
        df = w.step_hz
        per_period = w.flyback_ticks + w.steps * (w.settle_ticks + 1)
        frame = 2 * w.pairs * per_period / fs
        lam = C / (w.f_start_hz + (w.steps - 1) / 2 * df)
        out |= {"range_resolution_m": C / (2 * w.steps * df), "max_range_m": C / (2 * df),
                "range_bin_m": C / (2 * (cfg.processing.n_fft or w.steps) * df), "samples": 2 * w.pairs * w.steps}
        if w.kind == "two_period":  # Eq. 14: Rate = c dfp / (2 n df), one bin dfp = 1 / T
            t = per_period / fs
            out |= {"look_interval_s": t, "rate_per_range_bin_mps": C / (2 * w.steps * df * t)}
        else:  # Eq. 19: Rate = (fp- - fp+) c / (4 f_c), one bin 1 / T of the n steps' sampling time
            out |= {"rate_per_range_bin_mps": lam / (4 * w.steps * (w.settle_ticks + 1) / fs)}
    elif w.kind == "two_phase":
        assert w.shape in ("triangle", "sawtooth") and not w.high_speed, "closed form written for these"
        n, b = w.samples_per_ramp, w.bandwidth_hz
        ramps = 2 if w.shape == "triangle" else 1
        cycle_slots = w.slots[-1] + 1
        # phase 1 at T1, phase 2 at T2 = T1 + dt; with several preloaded tables every table is
        # padded to the longest (the largest dt), so each frame lasts that long
        delta_max = max(getattr(w, "table_delta_ticks", None) or [w.delta_ticks])
        frame = w.cycles * cycle_slots * (2 * w.interval_ticks + delta_max) / fs
        lam = C / (w.f_start_hz + b / 2)
        d = w.virtual_spacing_m or w.element_spacing_m
        dt = w.delta_ticks / fs
        out |= {"range_resolution_m": C / (2 * b), "max_range_m": n * C / (2 * b),
                "range_bin_m": C / (2 * (cfg.processing.n_fft or n) * b / n),
                "samples": 2 * w.cycles * len(w.elements) * ramps * n,
                "switch_interval_s": w.interval_ticks / fs, "switch_delta_s": dt,
                "theta_cal_rad": math.asin(lam / (2 * d)), "velocity_ambiguity_mps": lam / (2 * dt)}
    else:
        raise AssertionError(f"no closed form for waveform kind {w.kind!r}: write one")
    period = cfg.bench.frame_interval_s or frame
    out["frame_duration_s"] = frame
    out["frame_period_s"] = period
    out["adc_data_rate_bps"] = 4 * out.pop("samples") / period
    return out


@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: Path(c).name if c else "default")
def test_derived_quantities_match_closed_forms(config):
    cfg = load_config(config)
    expected = _closed_form(cfg)
    for key, value in expected.items():
        got = getattr(derived, key)(cfg)
        if value is None:
            assert got is None, key
        else:
            assert got == pytest.approx(value, rel=REL), key
    # what `hil config show` prints: every quantity the kind has, and none the kind lacks
    shown = {q.key: q.value for q in derived.derive(cfg)}
    for key, value in expected.items():
        if value is not None:
            assert shown[key] == pytest.approx(value, rel=REL), key
        elif key in _NOT_THESE:
            assert shown.get(key) is None, key
    # the framed stream carries every sample byte plus a small overhead
    wire, data = derived.adc_wire_rate_bps(cfg), derived.adc_data_rate_bps(cfg)
    assert data < wire < 1.05 * data


def test_two_phase_figures_by_hand():
    # examples/two_phase.toml: lambda = c / 76.5 GHz = 3.9188 mm, d = 5.72153 mm = 1.46 lambda,
    # theta_cal = asin(3.9188 / 11.4431) = 20.03 deg (docs/methods.md); dt = 50 us ->
    # lambda / (2 dt) = 39.19 m/s; B = 300 MHz -> c / (2 B) = 0.4997 m
    cfg = load_config(str(EXAMPLES / "two_phase.toml"))
    assert math.degrees(derived.theta_cal_rad(cfg)) == pytest.approx(20.03, abs=0.005)
    assert derived.velocity_ambiguity_mps(cfg) == pytest.approx(39.19, abs=0.005)
    assert derived.range_resolution_m(cfg) == pytest.approx(0.4997, abs=1e-4)
    assert derived.unambiguous_velocity_mps(cfg) is None  # no Doppler over repeated chirps
    virtual = load_config(str(EXAMPLES / "two_phase_virtual.toml"))  # d' = 3.135085 mm
    assert math.degrees(derived.theta_cal_rad(virtual)) == pytest.approx(
        math.degrees(math.asin(3.91883e-3 / (2 * 3.135085e-3))), abs=0.01)


def test_dual_cw_and_two_look_figures_by_hand():
    # dual_cw: f_dev = 300 kHz -> c / (2 f_dev) = 499.65 m; two sweeps of 513 ticks at 100 kHz
    cfg = load_config(str(EXAMPLES / "dual_cw.toml"))
    assert derived.phase_range_span_m(cfg) == pytest.approx(499.65, abs=0.01)
    assert derived.chirp_repetition_s(cfg) == pytest.approx(5.13e-3)
    # two_period: 0.29279 m per bin over T = 2.57 ms -> 113.9 m/s per bin (Eq. 14)
    cfg = load_config(str(EXAMPLES / "two_period.toml"))
    assert derived.rate_per_range_bin_mps(cfg) == pytest.approx(0.29279 / 2.57e-3, rel=1e-4)
    assert derived.unambiguous_velocity_mps(cfg) is None


def test_default_figures_by_hand():
    # docs: 256 x 1.171875 MHz = 300 MHz -> 0.4997 m; 128 x 260 ticks at 1 MHz = 33.28 ms;
    # 4 elements x 260 us = 1.04 ms -> lambda / (4 T_rep) = 3.9266 mm / 4.16 ms = 0.944 m/s
    cfg = load_config(str(FMCW_BENCH))  # the FMCW bench that was the built-in default
    assert derived.range_resolution_m(cfg) == pytest.approx(0.49965, abs=1e-5)
    assert derived.frame_duration_s(cfg) == pytest.approx(33.28e-3)
    assert derived.unambiguous_velocity_mps(cfg) == pytest.approx(0.9439, abs=1e-4)
    assert derived.adc_data_rate_bps(cfg) == pytest.approx(4 * 32768 / 33.28e-3)
    assert math.isclose(tomllib.loads(cfg.to_toml())["waveform"]["bandwidth_hz"], 300e6)


# -- loads: link, host, CAN bus ----------------------------------------------------------
def test_config_show_warns_when_the_link_cannot_carry_the_data(capsys):
    # 921600 baud carries 92 kB/s; the stepped example produces 3.9 MB/s
    hw = ["bench.mode=\"hardware\"", "bench.allow_overflow=true", 'links.modulator="serial:///dev/ttyACM0"',
          'links.switch="can://socketcan/can0?tx=0x610&rx=0x611"', 'links.adc="serial:///dev/ttyACM1?baud=921600"']
    assert main(["config", "show", str(EXAMPLES / "stepped.toml"), *sum((["--set", o] for o in hw), [])]) == 0
    out, err = capsys.readouterr()
    cfg = load_config(str(EXAMPLES / "stepped.toml"), overrides=hw)
    load = derived.adc_link_load(cfg)
    assert load == pytest.approx(derived.adc_data_rate_bps(cfg) / 92160.0, rel=1e-9) and load > 1
    assert "# WARNING: ADC link load" in out and "the board will drop samples" in out
    assert "WARNING: ADC link load" in err


def test_host_load_is_the_cost_model_over_the_frame_period(monkeypatch, capsys):
    from hil import host_cost

    monkeypatch.setattr(host_cost, "COSTS", {"default": (1e-3, 1e-6)})
    cfg = load_config(str(EXAMPLES / "stepped.toml"))  # 1024 samples per 1.04 ms frame
    expected = (1e-3 + 1e-6 * 1024) / 1.04e-3
    assert derived.host_load(cfg).load == pytest.approx(expected, rel=1e-9)
    assert main(["config", "show", str(EXAMPLES / "stepped.toml")]) == 0
    out, err = capsys.readouterr()
    assert "# WARNING: host load (one core)" in out and "cannot keep up" in err
    assert main(["config", "show", str(EXAMPLES / "stepped.toml"), "--set", "bench.frame_interval_s=0.01"]) == 0
    out, err = capsys.readouterr()
    assert "WARNING" not in out and not err  # 0.2 of a core at 100 frames/s


def test_can_bus_load_is_the_outputs_own_budget_rule():
    from hil.output.busload import worst_case_bits

    cfg = load_config(str(EXAMPLES / "stepped.toml"))  # 1.04 ms frames at 500 kbit/s, 60 % budget
    load, cap = derived.can_bus_load(cfg)
    # One cycle per max(frame, min_cycle_s = 5 ms): budget 1500 bits for the 4-byte Obj_0_Status
    # (95 bits worst case) and the 8-byte Obj_1_General (135 each).
    cycle_s = max(1.04e-3, cfg.output.can.min_cycle_s)
    budget = 0.6 * 500_000 * cycle_s
    assert cap == int((budget - worst_case_bits(4)) // worst_case_bits(8)) == 10
    assert load == pytest.approx((95 + 135 * cap) / (500_000 * cycle_s))
    # without the cycle limit the 1.04 ms frame leaves room for one object
    load1, cap1 = derived.can_bus_load(load_config(str(EXAMPLES / "stepped.toml"),
                                                   overrides=["output.can.min_cycle_s=0"]))
    assert cap1 == 1 and load1 == pytest.approx((95 + 135) / (500_000 * 1.04e-3))
    assert derived.can_bus_load(load_config(str(EXAMPLES / "stepped.toml"),
                                            overrides=["output.can.enabled=false"])) is None


def test_an_unpaced_mock_run_is_not_warned_and_acquire_warns_before_it_starts(monkeypatch, tmp_path, capsys):
    from hil import host_cost

    monkeypatch.setattr(host_cost, "COSTS", {"default": (1e-3, 1e-6)})  # 1.95 cores for stepped
    stepped = str(EXAMPLES / "stepped.toml")
    assert main(["config", "show", stepped, "--set", "mock.realtime=false"]) == 0
    out, err = capsys.readouterr()
    assert "host load (one core)" in out and "WARNING" not in out and not err  # the boards wait for the host
    # paced: told on standard error before the run (one frame, so speed does not matter)
    assert main(["acquire", stepped, "--frames", "1", "--out", str(tmp_path / "paced")]) == 0
    out, err = capsys.readouterr()
    assert "hil acquire: WARNING: host load (one core) 1.95" in err
    assert main(["acquire", stepped, "--frames", "1", "--set", "mock.realtime=false", "--out",
                 str(tmp_path / "run")]) == 0
    assert "WARNING" not in capsys.readouterr().err
