"""Offline and batch reprocessing: `hil process`, the Dask batch, I/Q recorded elsewhere."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from benchutil import FMCW_BENCH

from hil.batch import output_names
from hil.cli import main
from hil.constants import C
from hil.errors import ConfigError
from hil.offline import process_fmcw, read_targets_csv, reprocess_recording
from hil.recording import open_recording

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
FAST = ["--set", "mock.realtime=false", "--set", "mock.process=inline"]  # content: unpaced, inline


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """Two small recordings of different methods (FMCW default, stepped example)."""
    root = tmp_path_factory.mktemp("recs")
    assert main(["acquire", str(FMCW_BENCH), "--frames", "4", "--out", str(root / "fmcw"), *FAST, "--set", "waveform.chirps=16"]) == 0
    assert main(["acquire", str(EXAMPLES / "stepped.toml"), "--frames", "3", "--out", str(root / "stepped"),
                 *FAST]) == 0
    return [root / "fmcw" / "recording.h5", root / "stepped" / "recording.h5"]


def test_process_reproduces_the_recorded_targets_exactly(recordings, tmp_path, capsys):
    for rec_path in recordings:
        assert main(["process", str(rec_path), "--out", str(tmp_path / rec_path.parent.name)]) == 0
        assert "identical to the recorded targets" in capsys.readouterr().out
        out = tmp_path / rec_path.parent.name
        again = read_targets_csv(out / "recording.targets.csv")
        summary = json.loads((out / "recording.summary.json").read_text())
        with open_recording(rec_path) as rec:
            recorded = np.array(rec.targets)
        assert recorded.size > 0 and summary["matches_recorded"] is True and summary["targets"] == recorded.size
        # bit for bit, through the CSV (NaN velocity/azimuth included)
        assert again.tobytes() == recorded.tobytes()


def test_process_with_changed_settings_differs_and_writes_next_to_the_input(recordings, capsys):
    rec_path = recordings[0]
    looser = reprocess_recording(rec_path, overrides=["processing.pfa=0.01"])
    assert not looser.matches_recorded and looser.targets.size > looser.recorded_targets.size
    assert main(["process", str(rec_path), "--set", "processing.max_targets=1"]) == 0
    assert "differ from the recorded targets" in capsys.readouterr().out
    rows = read_targets_csv(rec_path.with_name("recording.targets.csv"))
    assert np.all(np.bincount(rows["frame"]) == 1)  # one target per frame, as set


def test_process_refuses_non_processing_overrides(recordings, capsys):
    assert main(["process", str(recordings[0]), "--set", "waveform.chirps=4"]) == 2
    assert "only processing.* keys" in capsys.readouterr().err
    with pytest.raises(ConfigError, match=r"processing\.pfa = 2"):
        reprocess_recording(recordings[0], overrides=["processing.pfa=2"])


def test_batch_on_a_dask_local_cluster_reports_a_corrupt_recording_and_runs_the_others(recordings, tmp_path):
    truncated = tmp_path / "truncated.h5"
    truncated.write_bytes(recordings[0].read_bytes()[:6000])  # a copy cut short
    garbage = tmp_path / "garbage.h5"
    garbage.write_bytes(b"not an HDF5 file")
    out = tmp_path / "out"
    inputs = [recordings[0], truncated, recordings[1], garbage]
    # In a child process: the cluster's threads and processes end with it.
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli", "process", *map(str, inputs), "--out", str(out), "--workers", "2"],
        capture_output=True, text=True, timeout=180, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert proc.returncode == 1, proc.stderr
    assert "2 of 4 recordings processed" in proc.stdout
    assert f"{truncated}: FAILED: RecordingError" in proc.stdout and "truncated file" in proc.stdout
    assert f"{garbage}: FAILED: RecordingError" in proc.stdout
    assert "Traceback" not in proc.stdout + proc.stderr
    # the two recordings share the stem "recording": their outputs are named by folder
    for rec_path in (recordings[0], recordings[1]):
        name = f"{rec_path.parent.name}_recording"
        summary = json.loads((out / f"{name}.summary.json").read_text())
        assert summary["matches_recorded"] is True
        with open_recording(rec_path) as rec:
            assert read_targets_csv(out / f"{name}.targets.csv").tobytes() == np.array(rec.targets).tobytes()
    assert sorted(p.name for p in out.iterdir()) == sorted(
        f"{d}_recording.{ext}" for d in ("fmcw", "stepped") for ext in ("targets.csv", "summary.json"))


def test_output_names_only_prefix_on_collision(tmp_path):
    a, b, c = tmp_path / "a" / "recording.h5", tmp_path / "b" / "recording.h5", tmp_path / "x.h5"
    assert output_names([a, c], None) == ["recording", "x"]
    assert output_names([a, b], None) == ["recording", "recording"]  # different folders: no clash
    assert output_names([a, b, c], tmp_path / "out") == ["a_recording", "b_recording", "x"]


# -- I/Q recorded elsewhere ------------------------------------------------------------
def test_process_fmcw_from_chirp_parameters_finds_closed_form_ranges():
    # s_n = A exp(j 2 pi f_n tau), f_n = f0 + n B / N (docs/conventions.md): independent of
    # the mock RF world and of any schedule.
    fs, f0, b, n, chirps = 2e6, 76.2e9, 400e6, 256, 8
    ranges, amps = np.array([12.3, 47.9]), np.array([0.1, 0.03])
    rng = np.random.default_rng(5)
    f_n = f0 + np.arange(n) * b / n
    tau = 2 * ranges / C
    beat = (amps[:, None] * np.exp(2j * np.pi * f_n[None, :] * tau[:, None])).sum(axis=0)
    iq = np.tile(beat, (chirps, 1)) + 1e-3 * (rng.standard_normal((chirps, n)) + 1j * rng.standard_normal((chirps, n)))
    targets = process_fmcw(iq.astype(np.complex64), sample_rate_hz=fs, f_start_hz=f0, bandwidth_hz=b, n_fft=1024,
                           chirp_interval_s=(n + 4) / fs, min_range_m=1.0)
    bin_m = C / (2 * b)  # 0.375 m
    assert targets.size == 2
    np.testing.assert_allclose(targets["range_m"], ranges, atol=0.05 * bin_m)
    np.testing.assert_allclose(targets["power_db"], 20 * np.log10(amps), atol=0.5)
    # fmcw_sawtooth measures velocity (Doppler over the chirps): these tones do not move.
    np.testing.assert_allclose(targets["velocity_mps"], 0.0, atol=0.05)


def test_process_fmcw_on_recorded_iq_agrees_with_the_live_processing(recordings):
    # The mock's I/Q processed from its chirp parameters alone (no V-f table, gate delay
    # or flyback): the same targets as live, to a small fraction of a bin.
    with open_recording(recordings[0]) as rec:
        iq, live = np.asarray(rec.iq[2]), rec.targets_of(2)
    targets = process_fmcw(iq.reshape(16, 256), sample_rate_hz=1e6, f_start_hz=76.2e9, bandwidth_hz=300e6)
    assert targets.size == live.size >= 2
    np.testing.assert_allclose(targets["range_m"], live["range_m"], atol=0.02 * C / (2 * 300e6))


def test_process_fmcw_rejects_bad_input():
    with pytest.raises(ConfigError, match="chirps, samples_per_chirp"):
        process_fmcw(np.zeros(256, np.complex64), sample_rate_hz=1e6, f_start_hz=76e9, bandwidth_hz=1e8)
    with pytest.raises(ConfigError, match="chirp_interval_s"):
        process_fmcw(np.zeros((2, 256), np.complex64), sample_rate_hz=1e6, f_start_hz=76e9, bandwidth_hz=1e8,
                     chirp_interval_s=100e-6)


def test_a_truncated_copy_is_refused_at_once_not_retried(recordings, tmp_path):
    # HDF5 in SWMR read mode skips its truncation check and then retries reads for minutes;
    # the reader refuses a cleanly closed file shorter than its superblock's end instead
    # (without the check this test hangs until the pytest timeout).
    from hil.errors import RecordingError

    data = recordings[1].read_bytes()
    for cut in (100, len(data) // 2, len(data) - 1):
        path = tmp_path / f"cut{cut}.h5"
        path.write_bytes(data[:cut])
        with pytest.raises(RecordingError, match=rf"truncated file: {cut} bytes on disk"):
            open_recording(path)
    whole = tmp_path / "whole.h5"
    whole.write_bytes(data)
    with open_recording(whole) as rec:  # an intact copy still opens
        assert rec.n_frames == 3
