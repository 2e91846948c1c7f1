"""CAN output in a session: `hil acquire` writes can.blf whose cycles decode to the recording's
targets; `hil can-decode`; [output.can] validation."""
from __future__ import annotations

import json

import can
import numpy as np
import pytest

from hil.cli import main
from hil.config import default_config_path, load_config_text
from hil.errors import ConfigError
from hil.output import decode_log, resolve_log_path
from hil.recording import open_recording

N_FRAMES = 4


def _default_unpaced(extra: str = "") -> str:
    text = default_config_path().read_text(encoding="utf-8")
    assert "\n[mock]\n" in text
    return text.replace("\n[mock]\n", "\n[mock]\nrealtime = false\n") + extra


def test_hil_acquire_writes_can_blf_that_decodes_to_the_recording(tmp_path, capsys):
    cfg = tmp_path / "fast.toml"
    cfg.write_text(_default_unpaced(), encoding="utf-8")
    out = tmp_path / "run"
    assert main(["acquire", str(cfg), "--frames", str(N_FRAMES), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "CAN output" in printed and "can.blf" in printed
    cycles = decode_log(out / "can.blf")
    with open_recording(out / "recording.h5") as rec:
        valid = np.flatnonzero(rec.valid)
        per_frame = {int(k): rec.targets_of(int(k)) for k in valid}
        recorded = json.loads(rec.session["outputs"])["can"]
    assert recorded["cycles"] == valid.size and recorded["log"] == str(out / "can.blf")
    assert valid.size >= 1 and cycles, "no valid frame or no cycle"
    # a cycle may only be missing if the summary says it was dropped (printed as DROPPED)
    assert len(cycles) == valid.size or "DROPPED" in printed
    assert {c.meas_counter for c in cycles} <= set(per_frame)
    for c in cycles:
        rows = per_frame[c.meas_counter]
        assert c.complete and c.n_objects == len(rows)
        got = sorted(o["Obj_DistLong"] for o in c.objects)
        want = sorted(np.where(np.isnan(rows["azimuth_deg"]), 1.0, np.cos(np.deg2rad(rows["azimuth_deg"])))
                      * rows["range_m"])
        np.testing.assert_allclose(got, want, atol=0.1 + 1e-6)   # 0.2 m quantisation
        # The default (two_phase) measures velocity and azimuth: every field of the mapping
        # DistLat = R sin(az), VrelLong = v cos(az), VrelLat = v sin(az), left positive.
        assert np.isfinite(rows["velocity_mps"]).all() and np.isfinite(rows["azimuth_deg"]).all()
        for row in rows:
            az = np.deg2rad(row["azimuth_deg"])
            obj = min(c.objects, key=lambda o: abs(o["Obj_DistLong"] - row["range_m"] * np.cos(az)))
            assert obj["Obj_DistLat"] == pytest.approx(row["range_m"] * np.sin(az), abs=0.1 + 1e-6)
            assert obj["Obj_VrelLong"] == pytest.approx(row["velocity_mps"] * np.cos(az), abs=0.125 + 1e-6)
            assert obj["Obj_VrelLat"] == pytest.approx(row["velocity_mps"] * np.sin(az), abs=0.125 + 1e-6)
        ids = [o["Obj_ID"] for o in c.objects]
        assert len(set(ids)) == len(ids) and all(0 <= i <= 255 for i in ids)

    assert main(["info", str(out / "recording.h5")]) == 0
    assert f"CAN output      {len(cycles)} of {valid.size} cycles sent" in capsys.readouterr().out

    assert main(["can-decode", str(out / "can.blf")]) == 0
    text = capsys.readouterr().out
    assert f"cycle {cycles[0].meas_counter}: {cycles[0].n_objects} objects" in text


def test_disabled_output_writes_no_log(tmp_path):
    cfg = tmp_path / "off.toml"
    cfg.write_text(_default_unpaced("\n[output.can]\nenabled = false\n"), encoding="utf-8")
    out = tmp_path / "run"
    assert main(["acquire", str(cfg), "--frames", "2", "--out", str(out)]) == 0
    assert (out / "recording.h5").exists() and not (out / "can.blf").exists()


def test_can_decode_of_a_missing_file_is_a_clear_error(tmp_path, capsys):
    assert main(["can-decode", str(tmp_path / "nope.blf")]) == 2
    assert "no such CAN log file" in capsys.readouterr().err


@pytest.mark.parametrize("table, message", [
    ('interface = "socketcann"', "output.can.interface = 'socketcann' must be one of"),
    ('log = "can.txt"', "output.can.log = 'can.txt' must end in .blf or .asc"),
    ("max_bus_load = 1.5", "output.can.max_bus_load = 1.5 must be"),
    ('priority = "closest"', "output.can.priority = 'closest' must be one of"),
    ("bitrate = 5", "output.can.bitrate = 5 must be >= 10000"),
    ("channel = true", "output.can.channel = true must be a string or an integer"),
    ("quallity = true", "did you mean output.can.quality?"),
])
def test_output_can_validation_names_the_key(table, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(".", r"\.")):
        load_config_text(_default_unpaced(f"\n[output.can]\n{table}\n"))


def test_output_can_defaults_and_round_trip():
    cfg = load_config_text(_default_unpaced('\n[output.can]\nchannel = 0\nlog = "out/can.asc"\nquality = true\n'))
    c = cfg.output.can
    assert (c.interface, c.channel, c.bitrate, c.max_bus_load, c.priority, c.quality) == (
        "virtual", 0, 500_000, 0.6, "nearest", True)
    assert load_config_text(cfg.to_toml()) == cfg


def test_relative_log_path_goes_next_to_the_recording(tmp_path):
    assert resolve_log_path("can.blf", tmp_path / "r" / "recording.h5") == tmp_path / "r" / "can.blf"
    assert resolve_log_path(str(tmp_path / "abs.asc"), None) == tmp_path / "abs.asc"
    assert resolve_log_path("can.blf", None) is None and resolve_log_path("", tmp_path / "x.h5") is None


def test_invalid_frames_are_never_output(tmp_path):
    from benchutil import config_with
    from hil.bench import Bench
    from mocks.phy.faults import FaultyByteEnd

    target = {"range_m": 17.0, "velocity_mps": 2.0, "azimuth_deg": 5.0, "amplitude": 0.2}
    cfg = config_with(links={"adc": "serial"}, waveform={"chirps": 32},
                      mock={"noise_rms": 0.0, "ideal_vco": True, "targets": [target], "realtime": False},
                      calibration={"mode": "linear", "f_min_hz": 76.0e9, "f_max_hz": 77.0e9},
                      output={"can": {"queue_cycles": 64}})
    with Bench.open(cfg) as bench:
        bench.mock.served["adc"].runner.wrap_end(lambda end: FaultyByteEnd(end, seed=3, bit_error_rate=3e-7))
        result = bench.acquire(30, out_path=tmp_path / "r.h5")
    assert result.ok and result.invalid_frames >= 1
    with open_recording(tmp_path / "r.h5") as rec:
        valid = set(np.flatnonzero(rec.valid).tolist())
    cycles = decode_log(tmp_path / "can.blf")
    assert [c.meas_counter for c in cycles] == sorted(valid)   # one cycle per valid frame, none for the others
    assert result.outputs["can"]["cycles"] == len(valid)


class DeadBus(can.BusABC):
    """An interface whose every transmit fails (bus off)."""

    def __init__(self):
        super().__init__(channel="dead")

    def send(self, msg, timeout=None):
        raise can.CanOperationError("bus off")

    def _recv_internal(self, timeout):
        return None, False


def test_bus_errors_reach_the_session_summary_and_the_recording(tmp_path):
    from dataclasses import replace

    from hil.acquisition import SessionResult, _close_outputs
    from hil.config import CanOutputSection
    from hil.output import CanObjectOutput, SessionOutputs
    from hil.processing import make_targets
    from hil.recording import RecordingWriter
    from hil.report import format_session
    from test_recording import session_inputs

    bus = DeadBus()
    outputs = SessionOutputs(CanObjectOutput(replace(CanOutputSection(), log=""), frame_period_s=0.033, bus=bus))
    for k in range(3):
        outputs.frame(k, k * 0.033, make_targets(k, [10.0], [-20.0]))
    writer = RecordingWriter(tmp_path / "r.h5", **session_inputs(64))
    result = SessionResult(path=tmp_path / "r.h5")
    _close_outputs(outputs, result, writer)
    writer.close()
    bus.shutdown()
    assert result.outputs["can"]["dropped_bus_error"] == 3 and result.outputs["can"]["cycles_sent"] == 0
    assert any("CAN output: 3 of 3 cycles dropped" in p for p in result.problems)
    assert "DROPPED 0 (queue full) + 3 (bus error)" in format_session(result)
    with open_recording(tmp_path / "r.h5") as rec:
        recorded = json.loads(rec.session["outputs"])
    assert recorded["can"]["dropped_bus_error"] == 3 and "bus off" in recorded["can"]["errors"][0]


def test_a_bus_that_cannot_be_opened_fails_the_session_before_any_frame(tmp_path):
    from benchutil import config_with
    from hil.bench import Bench
    from hil.output import OutputError

    cfg = config_with(mock={"realtime": False},
                      output={"can": {"interface": "serial", "channel": str(tmp_path / "no-such-tty")}})
    with Bench.open(cfg) as bench, pytest.raises(OutputError, match="output.can: cannot open interface 'serial'"):
        bench.acquire(2, out_path=tmp_path / "r.h5")
    with open_recording(tmp_path / "r.h5") as rec:
        assert rec.n_frames == 0 and not rec.closed_cleanly
        assert "cannot open interface" in rec.session["end_error"]
