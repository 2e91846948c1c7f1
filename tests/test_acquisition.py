"""End-to-end acquisition on the mock bench: every board on its link, through the drivers,
into a recording, checked against closed forms."""
from __future__ import annotations

import tomllib

import numpy as np
import pytest
import tomli_w

from benchutil import FMCW_BENCH, config_with
from hil.bench import Bench
from hil.config import default_config_path, load_config_text
from hil.constants import C
from hil.recording import open_recording


def _closed_form(rec, target, frame):
    """Beat signal per docs/conventions.md from the recorded schedule and array alone."""
    sched = rec.schedule.labels
    x = rec.positions_m[sched["element"].astype(int)]
    t = rec.t0_s[frame] + sched["t_s"]
    r = target["range_m"] + target["velocity_mps"] * t
    tau = (2 * r - x * np.sin(np.radians(target["azimuth_deg"]))) / C
    return target["amplitude"] * np.exp(2j * np.pi * sched["freq_hz"] * tau)


def _ncorr(a, b):
    return abs(np.vdot(a, b)) / (np.linalg.norm(a) * np.linalg.norm(b))


@pytest.mark.parametrize(
    "target",
    [
        {"range_m": 15.0, "velocity_mps": 0.0, "azimuth_deg": 0.0, "amplitude": 0.1},
        {"range_m": 22.0, "velocity_mps": -12.0, "azimuth_deg": 20.0, "amplitude": 0.2},
    ],
    ids=["stationary", "moving"],
)
def test_recorded_iq_matches_the_closed_form_beat_phase(tmp_path, target):
    # Ideal VCO: linear 76..77 GHz, which the linear V-f table describes exactly, so the
    # recorded freq_hz is the transmitted frequency (the counter's +-1 count would not be).
    cfg = config_with(  # unpaced: three suites at once on two cores must not drop frames here
        mock={"noise_rms": 0.0, "ideal_vco": True, "targets": [target], "realtime": False},
        calibration={"mode": "linear", "f_min_hz": 76.0e9, "f_max_hz": 77.0e9},
    )
    with Bench.open(cfg) as bench:
        # Two sessions on one bench: each starts with the scene as configured (t = 0).
        results = [bench.acquire(4, out_path=tmp_path / f"r{i}.h5") for i in range(2)]
    for i, result in enumerate(results):
        assert result.ok and result.frames == 4 and result.invalid_frames == 0
        with open_recording(tmp_path / f"r{i}.h5") as rec:
            assert rec.n_frames == 4 and rec.closed_cleanly
            for k in range(4):
                iq, ref = np.asarray(rec.iq[k]), _closed_form(rec, target, k)
                # The issue asks >= 0.99; only 12-bit quantisation (~54 dB SNR) separates them.
                corr = _ncorr(iq, ref)
                assert corr >= 0.9999, f"session {i} frame {k}: normalised correlation {corr:.6f}"
                gain = abs(np.vdot(ref, iq)) / np.vdot(ref, ref).real
                assert abs(gain - 1) < 1e-3, f"session {i} frame {k}: amplitude ratio {gain:.5f}"
            # Frames follow each other back to back on the ADC's clock.
            np.testing.assert_allclose(
                np.diff(rec.t0_s), rec.schedule.attrs["tick_period_s"] * rec.schedule.ticks["dac_code"].size)


def test_default_bench_reports_the_scene_velocities_and_true_azimuths(tmp_path):
    """The built-in default (two_phase, the seed's parameters) end to end: range at the
    frame centre, velocity (Eq. 1) and true azimuth (Eq. 12) of every scene target."""
    d = tomllib.loads(default_config_path().read_text(encoding="utf-8"))
    d["mock"]["realtime"] = False  # unpaced: the outcome must not depend on the machine's load
    with Bench.open(load_config_text(tomli_w.dumps(d), source="<default, unpaced>")) as bench:
        assert bench.config.waveform.kind == "two_phase"
        result = bench.acquire(3, out_path=tmp_path / "r.h5")
        truth = [(t.range_m, t.velocity_mps, t.azimuth_deg) for t in bench.config.mock.targets]
    assert result.ok and result.invalid_frames == 0
    rows = result.targets_last_frame
    assert rows.size == len(truth), rows
    t_mid = 2.5 * result.frame_duration_s
    for r0, v, az in truth:
        row = rows[np.argmin(np.abs(rows["range_m"] - (r0 + v * t_mid)))]
        assert row["range_m"] == pytest.approx(r0 + v * t_mid, abs=0.1)
        assert row["velocity_mps"] == pytest.approx(v, abs=0.1)
        assert row["azimuth_deg"] == pytest.approx(az, abs=0.3)


def test_fmcw_bench_reports_the_scene_targets(tmp_path):
    d = tomllib.loads(FMCW_BENCH.read_text())
    d["mock"]["realtime"] = False  # unpaced: the outcome must not depend on the machine's load
    d["mock"]["process"] = "inline"  # a test of content: the boards in this process, on [links]
    with Bench.open(load_config_text(tomli_w.dumps(d), source=str(FMCW_BENCH))) as bench:
        result = bench.acquire(3, out_path=tmp_path / "r.h5")
        bin_m = C / (2 * bench.config.waveform.bandwidth_hz)
        truth = [(t.range_m, t.velocity_mps, t.amplitude) for t in bench.config.mock.targets]
    assert result.ok and result.invalid_frames == 0
    found = result.targets_last_frame
    # Exactly the scene: no spurious detections (DAC spurs, sidelobes, mirrors).
    assert found.size == len(truth), found
    # Frame 2 is centred 2.5 frame durations after t = 0. The FMCW beat's Doppler shift
    # 2 v f_c / c (a range offset v f_c T_chirp / B) is corrected with the measured velocity.
    t_mid = 2.5 * result.frame_duration_s
    for r0, v, amplitude in truth:
        expected = r0 + v * t_mid
        k = int(np.argmin(np.abs(found["range_m"] - expected)))
        assert abs(found["range_m"][k] - expected) < 0.1 * bin_m, (expected, found)
        assert abs(found["velocity_mps"][k] - v) < 0.1, (v, found)
        # power_db is the scalloping-corrected tone level in dB full scale: 20 log10(A).
        assert abs(found["power_db"][k] - 20 * np.log10(amplitude)) < 1.0, (amplitude, found)


ASSIGNMENTS = [
    {"modulator": "serial", "switch": "can", "adc": "usb"},  # the usual wiring
    {"modulator": "can", "switch": "usb", "adc": "serial"},
    {"modulator": "usb", "switch": "serial", "adc": "can"},
    {"modulator": "serial", "switch": "serial", "adc": "serial"},
    {"modulator": "usb", "switch": "usb", "adc": "usb"},
    {"modulator": "can", "switch": "can", "adc": "can"},
]


@pytest.mark.parametrize("links", ASSIGNMENTS, ids=lambda d: "-".join(d.values()))
def test_every_link_assignment_acquires_correctly(tmp_path, links):
    target = {"range_m": 18.0, "velocity_mps": 3.0, "azimuth_deg": -15.0, "amplitude": 0.1}
    # 8 chirps every 20 ms (0.4 MB/s of samples) fit every link; the default 33 ms cycle
    # (3.9 MB/s) would overflow an ADC on CAN, which test_link_faults checks.
    cfg = config_with(
        links=links, bench={"frames": 3, "frame_interval_s": 0.02}, waveform={"chirps": 8},
        mock={"noise_rms": 0.0, "ideal_vco": True, "targets": [target]},
        calibration={"mode": "linear", "f_min_hz": 76.0e9, "f_max_hz": 77.0e9},
    )
    with Bench.open(cfg) as bench:
        assert [b.url.split(":")[0] for b in bench.boards.values()] == list(links.values())
        result = bench.acquire(out_path=tmp_path / "r.h5")
    assert result.ok and result.frames == 3 and result.invalid_frames == 0
    with open_recording(tmp_path / "r.h5") as rec:
        for k in range(3):
            iq, ref = np.asarray(rec.iq[k]), _closed_form(rec, target, k)
            # Only 12-bit quantisation separates them (0.99999x); sampling at the wrong
            # instant (a gate delay ignored) already costs 0.9986.
            corr = _ncorr(iq, ref)
            assert corr >= 0.9999, f"{links} frame {k}: normalised correlation {corr:.6f}"


def test_a_board_limit_is_a_config_error_naming_key_limit_and_value():
    from hil.errors import ConfigError

    cfg = config_with(timing={"sample_rate_hz": 40e6, "gate_delay_s": 1e-8})
    with pytest.raises(ConfigError) as info:
        Bench.open(cfg)
    text = str(info.value)
    assert "timing.sample_rate_hz" in text and "4e+07" in text and "2e+07" in text and "<test config>" in text


def test_an_adc_that_stays_away_ends_the_session_with_the_recording_intact(tmp_path):
    cfg = config_with(mock={"targets": [{"range_m": 15.0, "amplitude": 0.1}]}, bench={"reconnect_s": 0.5})
    with Bench.open(cfg) as bench:
        device = bench.mock.served["adc"].extra

        def unplug_after_three(frame, targets):
            if frame.index == 2:
                device.unplug()

        result = bench.acquire(50, out_path=tmp_path / "r.h5", on_frame=unplug_after_three, stall_timeout_s=1.0)
    assert not result.ok
    assert "did not come back within 0.5 s" in result.error and "disconnected" in result.error, result.error
    with open_recording(tmp_path / "r.h5") as rec:
        assert rec.n_frames >= 3 and not rec.closed_cleanly
        assert rec.session["end_error"] == result.error[: len(rec.session["end_error"])]
        assert rec.valid[:3].all()
        kinds = [(e["board"], e["kind"]) for e in rec.events]
        assert (b"adc", b"link_lost") in kinds and (b"adc", b"gave_up") in kinds, kinds


def test_sampling_before_the_switch_settles_is_refused():
    from hil.errors import ConfigError

    # No flyback ticks: the element changes on a sampled tick; 20 ns gate < 50 ns settling.
    cfg = config_with(waveform={"flyback_ticks": 0}, timing={"gate_delay_s": 2e-8})
    with pytest.raises(ConfigError, match=r"tick 0 comes 2e-08 s after the RF switch changed element at tick 0"):
        Bench.open(cfg)


def test_a_table_over_board_capacity_is_a_config_error_before_any_upload():
    from hil.errors import ConfigError

    cfg = config_with(waveform={"chirps": 256})  # 256 x 260 ticks = 66560 > 65536 entries
    with pytest.raises(ConfigError, match=r"waveform \(modulator DAC table\).*66560 entries, board capacity is 65536"):
        Bench.open(cfg)


@pytest.mark.parametrize("interval_s", [0.05, 0.2])
def test_frames_with_idle_time_between_them_match_the_closed_form(tmp_path, interval_s):
    target = {"range_m": 20.0, "velocity_mps": -8.0, "azimuth_deg": 12.0, "amplitude": 0.2}
    cfg = config_with(
        bench={"frame_interval_s": interval_s}, waveform={"chirps": 8},
        mock={"noise_rms": 0.0, "ideal_vco": True, "targets": [target]},
        calibration={"mode": "linear", "f_min_hz": 76.0e9, "f_max_hz": 77.0e9},
    )
    with Bench.open(cfg) as bench:
        result = bench.acquire(4, out_path=tmp_path / "r.h5")
    assert result.ok and result.invalid_frames == 0, result.error
    with open_recording(tmp_path / "r.h5") as rec:
        np.testing.assert_allclose(np.diff(rec.t0_s), interval_s)
        for k in range(4):
            assert _ncorr(np.asarray(rec.iq[k]), _closed_form(rec, target, k)) >= 0.9999


def test_settling_is_checked_on_every_tick_within_the_settle_time_and_across_frames():
    from types import SimpleNamespace

    from hil.bench import check_switch_settling
    from hil.errors import ConfigError

    def sched(element, mask):
        return SimpleNamespace(tick_period_s=1e-6, gate_delay_s=0.6e-6,
                               element=np.array(element, np.uint8), sample_mask=np.array(mask, bool))

    # Settle 2 us: tick 3 switched and gated off, but tick 4's sample is 1.6 us after the switch.
    with pytest.raises(ConfigError, match=r"tick 4 comes 1.6e-06 s after .* tick 3"):
        check_switch_settling(sched([0, 0, 0, 1, 1, 1, 1, 0], [0, 1, 1, 0, 1, 1, 1, 0]), 2e-6, source="<t>")
    # Ticks 3 and 4 closed: fine within the frame, but the frame wraps from element 1 to 0 at tick 0.
    with pytest.raises(ConfigError, match=r"tick 1 comes 1.6e-06 s after .* tick 0"):
        check_switch_settling(sched([0, 0, 0, 1, 1, 1, 1, 1], [0, 1, 1, 0, 0, 1, 1, 1]), 2e-6, source="<t>")
    # Every sample >= 2.6 us after a switch.
    check_switch_settling(sched([0, 0, 0, 1, 1, 1, 1, 1], [0, 0, 1, 0, 0, 1, 1, 1]), 2e-6, source="<t>")
