"""The command line a bench engineer types."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hil.cli import main
from hil.recording import open_recording

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _printed_ranges(out: str) -> list[float]:
    """Ranges of the target table ``hil acquire`` prints for the last valid frame."""
    lines = out.split("Targets of the last valid frame:\n", 1)[1].splitlines()
    assert lines[0].split()[:3] == ["#", "range", "m"]
    rows = []
    for line in lines[1:]:
        if not line.strip():
            break
        rows.append(float(line.split()[1]))
    return rows


def _expected_ranges(rec, frame: int) -> tuple[list[float], float]:
    """Each scene target's range in ``frame``, and the range bin, from the closed form.

    Range at the frame's mid-sample time, plus - for a method that does not measure
    velocity, so cannot correct it - the range-Doppler coupling of a frequency ramp: the
    Doppler shift 2 v f_c / c reads as a range offset v f_c / (df/dt).
    """
    from hil.config import load_config_text
    from hil.constants import C

    cfg = load_config_text(rec.config_toml)
    labels = rec.schedule.labels
    first = labels["chirp"] == labels["chirp"][0]
    t, f = labels["t_s"][first], labels["freq_hz"][first]
    slope = np.polyfit(t, f, 1)[0]  # Hz/s along one chirp or sweep
    span = abs(f[-1] - f[0]) * f.size / (f.size - 1)
    t_mid = rec.t0_s[frame] + labels["t_s"].mean()
    f_c = labels["freq_hz"].mean()
    corrected = np.isfinite(rec.targets_of(frame)["velocity_mps"]).all()
    coupling = 0.0 if corrected else f_c / slope
    expected = [tg.range_m + tg.velocity_mps * (t_mid + coupling) for tg in cfg.mock.targets]
    return expected, C / (2 * span)


@pytest.mark.parametrize("name", ["fmcw.toml", "stepped.toml"])
def test_examples_acquire_and_print_the_scene_targets(tmp_path, capsys, name):
    # Unpaced: what is printed must not depend on how fast the machine is.
    assert main(["acquire", str(EXAMPLES / name), "--frames", "3", "--out", str(tmp_path),
                 "--set", "mock.realtime=false", "--set", "mock.process=inline"]) == 0
    out = capsys.readouterr().out
    assert "invalid frames  0" in out
    printed = _printed_ranges(out)
    with open_recording(tmp_path / "recording.h5") as rec:
        assert rec.n_frames == 3 and rec.closed_cleanly and rec.valid.all()
        np.testing.assert_allclose(printed, rec.targets_of(2)["range_m"], atol=5e-4)  # table = recording
        expected, bin_m = _expected_ranges(rec, 2)
    # Every scene target, and nothing else, within a quarter range bin of its closed-form range.
    assert len(printed) == len(expected), (printed, expected)
    for r in expected:
        assert min(abs(p - r) for p in printed) < 0.25 * bin_m, (r, printed, bin_m)


def test_info_summarises_a_recording(tmp_path, capsys):
    assert main(["acquire", "--frames", "2", "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    assert main(["info", str(tmp_path / "recording.h5")]) == 0
    out = capsys.readouterr().out
    assert "2 committed" in out and "mock ADC board" in out


def test_existing_recording_is_not_overwritten_without_the_flag(tmp_path, capsys):
    assert main(["acquire", "--frames", "1", "--out", str(tmp_path)]) == 0
    assert main(["acquire", "--frames", "1", "--out", str(tmp_path)]) == 2
    assert "already exists" in capsys.readouterr().err


def test_bad_config_is_one_clear_line_and_exit_code_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text((EXAMPLES / "fmcw.toml").read_text().replace("[timing]", "[timing]\nsample_rat_hz = 1e6", 1))
    assert main(["acquire", str(bad), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "timing.sample_rat_hz" in err and "sample_rate_hz" in err and "bad.toml" in err


def test_selftest_greets_the_three_mock_boards(capsys):
    assert main(["selftest"]) == 0
    out = capsys.readouterr().out
    assert "3 of 3 boards answered" in out
    for link in ("serial://", "can://", "usb://"):
        assert link in out


def test_devices_lists_without_crashing(capsys):
    assert main(["devices"]) == 0
    out = capsys.readouterr().out
    assert "Serial ports" in out and "USB devices" in out and "CAN interfaces" in out


def test_plot_writes_pngs_and_offline_reprocessing_reproduces_the_targets(tmp_path, capsys):
    from hil.plots import reprocess

    # fmcw.toml sets non-default processing (zero padding, range limits): the offline run
    # must use the recording's own settings to reproduce the online targets.
    assert main(["acquire", str(EXAMPLES / "fmcw.toml"), "--frames", "3", "--out", str(tmp_path)]) == 0
    rec_path = tmp_path / "recording.h5"
    assert main(["plot", str(rec_path), "--frame", "1", "--out", str(tmp_path / "plots")]) == 0
    assert main(["plot", str(rec_path), "--frame", "3", "--out", str(tmp_path / "plots")]) == 2  # 3 frames: 0..2
    assert "frame = 3 is out of range" in capsys.readouterr().err
    pngs = sorted((tmp_path / "plots").glob("*.png"))
    assert [p.name for p in pngs] == ["recording_calibration.png", "recording_iq.png", "recording_range_profile.png",
                                      "recording_targets.png"]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    with open_recording(rec_path) as rec:
        plan = reprocess(rec, 1)
        again = plan.process(np.asarray(rec.iq[1]), 1)
        np.testing.assert_array_equal(again["range_m"], rec.targets_of(1)["range_m"])


def test_missing_hardware_is_a_clear_error_naming_the_port(tmp_path, capsys):
    cfg = tmp_path / "hw.toml"
    cfg.write_text(
        # 4 KiB of samples every 50 ms fits the 92 kB/s of a 921600-baud serial link.
        '[bench]\nmode = "hardware"\nframe_interval_s = 0.05\n[links]\nmodulator = "serial:///dev/radar-hil-no-such-port"\n'
        'switch = "serial:///dev/radar-hil-no-such-port2"\nadc = "serial:///dev/radar-hil-no-such-port3"\n'
        '[waveform]\nkind = "fmcw_sawtooth"\nf_start_hz = 76.2e9\nbandwidth_hz = 300e6\n'
        'samples_per_chirp = 256\nchirps = 4\n[calibration]\nmode = "linear"\n'
    )
    assert main(["acquire", str(cfg), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "/dev/radar-hil-no-such-port" in err and "cannot open serial port" in err
    assert not (tmp_path / "recording.h5").exists()
