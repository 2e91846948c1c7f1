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
def _closed_form(cfg) -> dict[str, float | None]:
    w, fs = cfg.waveform, cfg.timing.sample_rate_hz
    if w.kind == "fmcw_sawtooth":
        n, b, per_chirp = w.samples_per_chirp, w.bandwidth_hz, w.samples_per_chirp + w.flyback_ticks
        frame = w.chirps * per_chirp / fs
        t_rep = len(w.elements) * per_chirp / fs if w.chirps > len(w.elements) else None
        lam = C / (w.f_start_hz + (n - 1) / n * b / 2)  # mean of the staircase f_start + k B / N
        m = len(range(0, w.chirps, len(w.elements)))  # chirps on element elements[0]
        out = {"range_resolution_m": C / (2 * b), "max_range_m": n * C / (2 * b),
               "range_bin_m": C / (2 * (cfg.processing.n_fft or n) * b / n), "frame_duration_s": frame,
               "chirp_repetition_s": t_rep,
               "unambiguous_velocity_mps": lam / (4 * t_rep) if t_rep else None,
               "velocity_resolution_mps": lam / (2 * m * t_rep) if t_rep else None, "samples": n * w.chirps}
    elif w.kind == "stepped":
        df = abs(w.step_hz)
        frame = w.sweeps * (w.flyback_ticks + w.steps * (w.settle_ticks + 1)) / fs
        out = {"range_resolution_m": C / (2 * w.steps * df), "max_range_m": C / (2 * df),
               "range_bin_m": C / (2 * (cfg.processing.n_fft or w.steps) * df), "frame_duration_s": frame,
               "chirp_repetition_s": None, "unambiguous_velocity_mps": None, "velocity_resolution_mps": None,
               "samples": w.steps * w.sweeps}
    else:
        pytest.skip(f"no closed form written for waveform kind {w.kind!r} yet")
    period = cfg.bench.frame_interval_s or frame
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
    # the framed stream carries every sample byte plus a small overhead
    wire, data = derived.adc_wire_rate_bps(cfg), derived.adc_data_rate_bps(cfg)
    assert data < wire < 1.05 * data


def test_default_figures_by_hand():
    # docs: 256 x 1.171875 MHz = 300 MHz -> 0.4997 m; 128 x 260 ticks at 1 MHz = 33.28 ms;
    # 4 elements x 260 us = 1.04 ms -> lambda / (4 T_rep) = 3.9266 mm / 4.16 ms = 0.944 m/s
    cfg = load_config(str(FMCW_BENCH))  # the FMCW bench that was the built-in default
    assert derived.range_resolution_m(cfg) == pytest.approx(0.49965, abs=1e-5)
    assert derived.frame_duration_s(cfg) == pytest.approx(33.28e-3)
    assert derived.unambiguous_velocity_mps(cfg) == pytest.approx(0.9439, abs=1e-4)
    assert derived.adc_data_rate_bps(cfg) == pytest.approx(4 * 32768 / 33.28e-3)
    assert math.isclose(tomllib.loads(cfg.to_toml())["waveform"]["bandwidth_hz"], 300e6)
