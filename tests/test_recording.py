"""Tests of the HDF5 session recording: round trip, crash safety, errors, summary.

Run as a script (``python tests/test_recording.py --child PATH SEED N_SAMPLES``) this
file is the writer process the SIGKILL test kills; the frame data comes from
:func:`frame_data` in both processes so the parent can recompute what was written.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import h5py
import numpy as np
import pytest

from hil.errors import HilError, RecordingError
from hil.recording import (
    FORMAT_NAME,
    TARGET_DTYPE,
    FrameStatus,
    RecordingWriter,
    git_revision,
    open_recording,
    provenance,
    summarize,
)

SEED = 20240611


def session_inputs(n_samples: int, seed: int = SEED) -> dict:
    """Keyword arguments for RecordingWriter, deterministic in ``seed``."""
    rng = np.random.default_rng(seed)
    n_ticks, per_tick = n_samples // 8, 8
    tick_element = np.arange(n_ticks, dtype=np.int16) % 4
    return {
        "config_toml": '[bench]\nmode = "mock"\nseed = 7\n\n[waveform]\nkind = "fmcw"\n',
        "provenance": {"package_version": "0.1.0", "git_revision": "abc123", "mock_seed": 7,
                       "created_utc": "2024-06-11T10:00:00+00:00", "host": "bench-pc"},
        "hello": {
            "vco": {"kind": "vco_dac", "serial": "V-0001", "fw_version": "1.2.3", "caps": [1, 2]},
            "switch": {"kind": "rf_switch", "serial": "S-0002", "fw_version": "0.9.0",
                       "n_elements": np.int64(4)},
            "adc": {"board_name": "ADC board", "serial": "A-0003", "fw_major": 2, "fw_minor": 0, "fw_patch": 1,
                    "url": "usb://1209:4d03", "info_bits": 12},
        },
        "schedule_labels": {
            "t_s": np.arange(n_samples) * 1e-6,
            "freq_hz": 24.0e9 + rng.uniform(0.0, 250e6, n_samples),
            "element": np.repeat(tick_element, per_tick),
            "phase": rng.uniform(-np.pi, np.pi, n_samples),
            "chirp": np.arange(n_samples, dtype=np.int32) // 32,
            "ramp": np.zeros(n_samples, dtype=np.int8),
            "index_in_chirp": np.arange(n_samples, dtype=np.int32) % 32,
        },
        "schedule_ticks": {
            "dac_code": rng.integers(0, 4096, n_ticks).astype(np.uint16),
            "element": tick_element,
            "sample_mask": rng.random((n_ticks, per_tick)) > 0.2,
        },
        "schedule_attrs": {"tick_period_s": 8e-6, "gate_delay_s": 1.5e-6,
                           "waveform": {"kind": "fmcw", "bandwidth_hz": 250e6, "chirps": [1, 2, 3]}},
        "positions_m": np.array([0.0, 6.2e-3, 12.4e-3, 18.6e-3]),
        "n_samples": n_samples,
        "calibration": {"codes": np.arange(0, 4096, 512, dtype=np.uint16),
                        "freqs_hz": np.linspace(24.0e9, 24.25e9, 8)},
    }


def frame_data(seed: int, index: int, n_samples: int) -> dict:
    """write_frame keyword arguments of frame ``index``, deterministic in ``seed``."""
    rng = np.random.default_rng([seed, index])
    iq = (rng.standard_normal(n_samples) + 1j * rng.standard_normal(n_samples)).astype(np.complex64)
    targets = np.zeros(index % 4, dtype=[("range_m", "f8"), ("velocity_mps", "f8"), ("azimuth_deg", "f8")])
    targets["range_m"] = rng.uniform(1.0, 100.0, targets.size)
    targets["velocity_mps"] = rng.uniform(-30.0, 30.0, targets.size)
    targets["azimuth_deg"] = np.where(rng.random(targets.size) > 0.5, rng.uniform(-40, 40, targets.size), np.nan)
    return {"t0_s": index * 4e-3 + rng.uniform(0, 1e-6), "iq": iq, "valid": index % 7 != 3,
            "status": int(FrameStatus.GAP if index % 5 == 1 else 0) | int(FrameStatus.CLIPPING * (index % 2)),
            "dropped_samples": index % 3, "targets": targets}


def assert_frame_equal(rec, index: int, expected: dict, *, check_valid: bool = True) -> None:
    """Frame ``index`` of ``rec`` holds exactly ``expected`` (NaN == NaN)."""
    np.testing.assert_array_equal(rec.iq[index], expected["iq"])
    assert rec.t0_s[index] == expected["t0_s"]
    assert rec.status[index] == expected["status"]
    assert rec.dropped_samples[index] == expected["dropped_samples"]
    if check_valid:
        assert rec.valid[index] == expected["valid"]
    rows = rec.targets_of(index)
    assert rows.size == expected["targets"].size and np.all(rows["frame"] == index)
    for name in ("range_m", "velocity_mps", "azimuth_deg"):
        np.testing.assert_array_equal(rows[name], expected["targets"][name])
    assert np.all(np.isnan(rows["power_db"]))  # not given -> NaN


def write_session(path: Path, n_frames: int, n_samples: int = 64, **overrides) -> dict:
    inputs = {**session_inputs(n_samples), **overrides}
    with RecordingWriter(path, **inputs) as writer:
        for i in range(n_frames):
            assert writer.write_frame(**frame_data(SEED, i, n_samples)) == i
        assert writer.frames_written == n_frames
    return inputs


# ---------------------------------------------------------------- round trip
def test_round_trip_is_exact(tmp_path: Path) -> None:
    path = tmp_path / "s.h5"
    inputs = write_session(path, n_frames=9)
    with open_recording(path) as rec:
        assert rec.attrs["format"] == FORMAT_NAME and rec.format_version == 1
        assert rec.config_toml == inputs["config_toml"]
        assert rec.provenance == inputs["provenance"]
        assert rec.hello["switch"]["n_elements"] == 4 and rec.hello["vco"]["caps"] == [1, 2]
        assert {k: v["serial"] for k, v in rec.hello.items()} == {"vco": "V-0001", "switch": "S-0002",
                                                                    "adc": "A-0003"}
        for table, stored in ((inputs["schedule_labels"], rec.schedule.labels),
                              (inputs["schedule_ticks"], rec.schedule.ticks),
                              (inputs["calibration"], rec.calibration)):
            assert stored.keys() == table.keys()
            for name, values in table.items():
                assert stored[name].dtype == values.dtype
                np.testing.assert_array_equal(stored[name], values)
        assert rec.schedule.attrs == inputs["schedule_attrs"]
        np.testing.assert_array_equal(rec.positions_m, inputs["positions_m"])
        assert rec.n_frames == 9 and rec.iq.shape == (9, 64) and rec.iq.dtype == np.complex64
        for i in range(9):
            assert_frame_equal(rec, i, frame_data(SEED, i, 64))
        expected_rows = sum(frame_data(SEED, i, 64)["targets"].size for i in range(9))
        assert rec.targets.dtype == TARGET_DTYPE and rec.targets.size == expected_rows
        np.testing.assert_array_equal(rec.iq[2:5], np.stack([frame_data(SEED, i, 64)["iq"] for i in (2, 3, 4)]))
        np.testing.assert_array_equal(rec.iq[-1], frame_data(SEED, 8, 64)["iq"])
        all_iq = np.asarray(rec.iq)
        assert all_iq.shape == (9, 64)
        np.testing.assert_array_equal(rec.iq[::-3], all_iq[::-3])
        assert rec.iq[5:5].shape == (0, 64)
        with pytest.raises(IndexError):
            rec.iq[9]
        assert rec.closed_cleanly
        assert rec.session["frames_committed"] == 9 and rec.session["end_error"] == ""


def test_hardware_mode_defaults_and_no_calibration(tmp_path: Path) -> None:
    path = tmp_path / "hw.h5"
    write_session(path, n_frames=1, provenance={"package_version": "0.1.0", "mock_seed": None},
                  calibration=None)
    with open_recording(path) as rec:
        assert rec.provenance["mock_seed"] == -1
        assert "git_revision" not in rec.provenance and rec.provenance["created_utc"].endswith("+00:00")
        assert rec.calibration is None


def test_gzip_compression_round_trips(tmp_path: Path) -> None:
    path = tmp_path / "z.h5"
    write_session(path, n_frames=3, compression="gzip")
    with open_recording(path) as rec:
        for i in range(3):
            assert_frame_equal(rec, i, frame_data(SEED, i, 64))


def test_exception_in_with_block_is_not_a_clean_close(tmp_path: Path) -> None:
    path = tmp_path / "abort.h5"
    with pytest.raises(KeyError), RecordingWriter(path, **session_inputs(64)) as writer:
        writer.write_frame(**frame_data(SEED, 0, 64))
        raise KeyError("operator pressed stop")
    with open_recording(path) as rec:
        assert rec.n_frames == 1 and not rec.closed_cleanly
        assert "operator pressed stop" in rec.session["end_error"]
        assert "aborted" in summarize(path)


def test_reader_ignores_a_frame_without_commit_marker(tmp_path: Path) -> None:
    # Mimic a writer killed between the data phase and the commit marker of frame 4.
    path = tmp_path / "torn.h5"
    write_session(path, n_frames=4)
    extra = frame_data(SEED, 3, 64)["targets"][:1]
    with h5py.File(path, "r+") as f:
        for name in ("iq", "t0_s", "status", "dropped_samples", "n_targets"):
            f["frames"][name].resize(5, axis=0)
        f["frames/n_targets"][4] = 1
        f["targets"].resize((f["targets"].shape[0] + 1,))
        f["targets"][-1] = (4, extra["range_m"][0], 0.0, 0.0, 0.0)
    with open_recording(path) as rec:
        assert rec.n_frames == 4 and len(rec.iq) == 4
        assert rec.targets["frame"].max() == 3
        assert rec.targets.size == sum(frame_data(SEED, i, 64)["targets"].size for i in range(4))


# ---------------------------------------------------------------- crash safety
def _child_main(path: str, seed: int, n_samples: int) -> None:
    import hil

    print("hil", hil.__file__, flush=True)  # which hil the child runs
    writer = RecordingWriter(path, **session_inputs(n_samples, seed))
    for i in range(100_000):  # bounded in case the parent dies without killing us
        writer.write_frame(**frame_data(seed, i, n_samples))
        print(i, flush=True)


@pytest.mark.timeout(60)
def test_sigkill_leaves_every_flushed_frame(tmp_path: Path) -> None:
    path, n_samples, wanted = tmp_path / "killed.h5", 1024, 5
    root = Path(__file__).resolve().parents[1]
    # The child must run the tree under test, not whatever hil is installed elsewhere.
    child = subprocess.Popen(
        [sys.executable, __file__, "--child", str(path), str(SEED), str(n_samples)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(root)})
    try:
        first = child.stdout.readline().split(maxsplit=1)
        assert first and first[0] == "hil", child.stderr.read()
        assert Path(first[1].strip()).resolve() == root / "hil" / "__init__.py", f"child imported {first[1]}"
        reported = []
        while len(reported) < wanted:
            line = child.stdout.readline()
            assert line, f"writer child exited early: {child.stderr.read()}"
            reported.append(int(line))
        # A reader can follow the file while the writer is alive (SWMR).
        with open_recording(path) as live:
            assert live.n_frames >= wanted and not live.closed_cleanly
            np.testing.assert_array_equal(live.iq[wanted - 1], frame_data(SEED, wanted - 1, n_samples)["iq"])
        child.send_signal(signal.SIGKILL)
    finally:
        child.kill()
        child.wait()
        child.stdout.close()
        child.stderr.close()
    assert child.returncode == -signal.SIGKILL
    assert reported == list(range(wanted))
    with open_recording(path) as rec:
        assert not rec.closed_cleanly and rec.session["closed_utc"] == ""
        assert rec.n_frames >= wanted
        for i in range(rec.n_frames):
            # Frames committed after the last report are complete too; only their
            # valid flag may still read as the fill value if the kill hit the commit.
            assert_frame_equal(rec, i, frame_data(SEED, i, n_samples), check_valid=i in reported)
    assert "Closed cleanly: no" in summarize(path)


# ---------------------------------------------------------------- bad inputs
def test_recording_error_is_in_the_hierarchy() -> None:
    assert issubclass(RecordingError, HilError) and issubclass(RecordingError, OSError)


def test_open_rejects_missing_foreign_and_future_files(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="not found") as info:
        open_recording(tmp_path / "nope.h5")
    assert "nope.h5" in str(info.value)
    (tmp_path / "text.h5").write_text("not hdf5")
    with pytest.raises(RecordingError, match="not a readable HDF5 file"):
        open_recording(tmp_path / "text.h5")
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f.attrs["format"] = "someone-elses-format"
    with pytest.raises(RecordingError, match="not a radar-hil recording.*someone-elses-format"):
        open_recording(tmp_path / "other.h5")
    write_session(tmp_path / "future.h5", n_frames=1)
    with h5py.File(tmp_path / "future.h5", "r+") as f:
        f.attrs["format_version"] = 99
    with pytest.raises(RecordingError, match=r"unsupported format_version 99 .*\[1\]"):
        open_recording(tmp_path / "future.h5")


def test_existing_output_needs_overwrite(tmp_path: Path) -> None:
    path = tmp_path / "s.h5"
    write_session(path, n_frames=2)
    with pytest.raises(RecordingError, match="exists"):
        RecordingWriter(path, **session_inputs(64))
    write_session(path, n_frames=1, overwrite=True)
    with open_recording(path) as rec:
        assert rec.n_frames == 1
    assert [p.name for p in tmp_path.iterdir()] == ["s.h5"]  # no partial file left


def test_bad_frames_raise_and_write_nothing(tmp_path: Path) -> None:
    path = tmp_path / "s.h5"
    with RecordingWriter(path, **session_inputs(64)) as writer:
        writer.write_frame(**frame_data(SEED, 0, 64))
        good = frame_data(SEED, 1, 64)
        with pytest.raises(RecordingError, match=r"frame 1: iq has shape \(63,\), expected \(64,\)"):
            writer.write_frame(**{**good, "iq": good["iq"][:63]})
        with pytest.raises(RecordingError, match="iq must be complex, got dtype float64"):
            writer.write_frame(**{**good, "iq": np.zeros(64)})
        with pytest.raises(RecordingError, match=r"unknown target fields \['snr'\]"):
            writer.write_frame(**{**good, "targets": np.zeros(1, dtype=[("snr", "f8")])})
        with pytest.raises(RecordingError, match="status -1 is not a uint32"):
            writer.write_frame(**{**good, "status": -1})
        assert writer.frames_written == 1
    with pytest.raises(RecordingError, match="after close"):
        writer.write_frame(**good)
    with open_recording(path) as rec:
        assert rec.n_frames == 1 and rec.iq[:].shape == (1, 64)


def test_bad_session_inputs_raise(tmp_path: Path) -> None:
    inputs = session_inputs(64)
    labels = dict(inputs["schedule_labels"])
    del labels["element"]
    with pytest.raises(RecordingError, match=r"labels \['element'\] are required"):
        RecordingWriter(tmp_path / "a.h5", **{**inputs, "schedule_labels": labels})
    labels = {**inputs["schedule_labels"], "phase": np.zeros(10)}
    with pytest.raises(RecordingError, match=r"label 'phase' has shape \(10,\), expected \(64,\)"):
        RecordingWriter(tmp_path / "b.h5", **{**inputs, "schedule_labels": labels})
    with pytest.raises(RecordingError, match="reserved root attributes"):
        RecordingWriter(tmp_path / "c.h5", **{**inputs, "provenance": {"format": "x"}})
    assert list(tmp_path.iterdir()) == []  # failed creation leaves nothing behind


# ---------------------------------------------------------------- summary, provenance
def test_summarize_reports_frames_boards_and_targets(tmp_path: Path) -> None:
    path = tmp_path / "s.h5"
    write_session(path, n_frames=8)
    text = summarize(path)
    last = frame_data(SEED, 7, 64)["targets"]  # 7 % 4 = 3 targets
    n_invalid = sum(not frame_data(SEED, i, 64)["valid"] for i in range(8))
    n_rows = sum(frame_data(SEED, i, 64)["targets"].size for i in range(8))
    assert f"Frames: 8 committed, {n_invalid} invalid" in text
    assert f"Targets: {n_rows} rows" in text and "Last frame (7) targets: 3" in text
    for value in last["range_m"]:
        assert f"{value:10.2f}" in text
    assert "adc: ADC board, serial A-0003, firmware 2.0.1, link usb://1209:4d03" in text
    assert "64 samples/frame, 8 ticks, 4 elements" in text and "Closed cleanly: yes" in text


def test_provenance_helper(tmp_path: Path) -> None:
    info = provenance(mock_seed=None, path=tmp_path)
    assert info["package_version"] == metadata.version("radar-hil")
    assert info["mock_seed"] == -1 and info["python_version"] == ".".join(map(str, sys.version_info[:3]))
    assert "git_revision" not in info  # tmp_path is not in a git work tree
    assert git_revision(tmp_path) == (None, None)
    assert provenance(mock_seed=5)["mock_seed"] == 5


if __name__ == "__main__" and sys.argv[1:2] == ["--child"]:
    _child_main(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]))
