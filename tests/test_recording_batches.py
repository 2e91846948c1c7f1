"""RecordingWriter.write_frames: a batch is recorded exactly as frame-by-frame writes, and
commits wait at most ``flush_interval_s`` (the clock of the writer is controlled here)."""
from __future__ import annotations

import h5py
import numpy as np
import pytest

from drivers.stream_assembly import FrameStatus
from hil.config import load_config
from hil.errors import ConfigError, RecordingError
from hil.recording import RecordingWriter, open_recording
from hil.recording import writer as writer_module
from test_recording import assert_frame_equal, frame_data, session_inputs

N = 256


def _batch(first: int, n: int, seed: int = 5) -> tuple[dict, list[dict]]:
    frames = [frame_data(seed, first + k, N) for k in range(n)]
    batch = {"t0_s": [f["t0_s"] for f in frames], "iq": np.stack([f["iq"] for f in frames]),
             "valid": [f["valid"] for f in frames], "status": [f["status"] for f in frames],
             "dropped_samples": [f["dropped_samples"] for f in frames], "targets": [f["targets"] for f in frames]}
    return batch, frames


def test_batches_record_exactly_what_single_frames_record(tmp_path):
    one, many = tmp_path / "one.h5", tmp_path / "many.h5"
    batch_a, frames_a = _batch(0, 5)
    batch_b, frames_b = _batch(5, 3)
    with RecordingWriter(one, **session_inputs(N)) as w:
        for f in frames_a + frames_b:
            w.write_frame(**f)
    with RecordingWriter(many, **session_inputs(N), flush_interval_s=0.1) as w:
        assert w.write_frames(**batch_a) == 0 and w.write_frames(**batch_b) == 5
        assert w.frames_written == 8
    with open_recording(many) as rec:
        assert rec.n_frames == 8 and rec.closed_cleanly
        for k, f in enumerate(frames_a + frames_b):
            assert_frame_equal(rec, k, f)
    with h5py.File(one, "r") as a, h5py.File(many, "r") as b:
        for name in ("frames/iq", "frames/valid", "frames/t0_s", "frames/status", "frames/dropped_samples",
                     "frames/n_targets", "targets"):
            assert a[name][()].tobytes() == b[name][()].tobytes(), name


def test_extents_grown_ahead_are_ignored_by_readers_and_cut_to_the_data_at_close(tmp_path):
    # The data phase's datasets grow in chunks of rows ahead of the data; frames/valid, the
    # commit marker, never does. Readers count what is committed, and close leaves every
    # dataset exactly as long as its data.
    path = tmp_path / "r.h5"
    frames = []
    with RecordingWriter(path, **session_inputs(N), flush_interval_s=0.0) as w:
        for k in range(3):
            batch, fs = _batch(len(frames), 2)
            w.write_frames(**batch)
            frames += fs
        with h5py.File(path, "r", swmr=True) as f:  # mid-session: what a reader, or a crash, sees
            assert f["frames/valid"].shape[0] == 6
            assert f["frames/t0_s"].shape[0] > 6 and f["frames/iq"].shape[0] > 6  # grown ahead
        with open_recording(path) as rec:
            assert rec.n_frames == 6 and len(rec.targets) == sum(len(fr["targets"]) for fr in frames)
            for k, fr in enumerate(frames):
                assert_frame_equal(rec, k, fr)
    n_rows = sum(len(fr["targets"]) for fr in frames)
    with h5py.File(path, "r") as f:
        lengths = {name: f[name].shape[0] for name in ("frames/iq", "frames/valid", "frames/t0_s", "frames/status",
                                                        "frames/dropped_samples", "frames/n_targets", "frames/table")}
        assert lengths == dict.fromkeys(lengths, 6) and f["targets"].shape[0] == n_rows > 0


def test_a_frame_waits_at_most_the_flush_interval_for_its_commit(tmp_path, monkeypatch):
    now = [100.0]
    monkeypatch.setattr(writer_module, "_clock", lambda: now[0])
    path = tmp_path / "r.h5"
    w = RecordingWriter(path, **session_inputs(N), flush_interval_s=0.1)

    def committed_on_disk() -> int:
        with h5py.File(path, "r", swmr=True) as f:  # what a reader, or a crash, would see
            return f["frames/valid"].shape[0]

    try:
        w.write_frames(**_batch(0, 2)[0])
        assert w.frames_committed == committed_on_disk() == 0  # written, not committed yet
        now[0] += 0.04
        w.write_frames(**_batch(2, 1)[0])
        assert w.commit_due() == committed_on_disk() == 0  # the oldest waited 0.04 s < 0.5 x 0.1 s
        now[0] += 0.02  # 0.06 s >= 0.5 x 0.1 s: due (the session looks at least every 0.025 s,
        # so a frame waits at most 0.075 s plus a wake-up: a quarter interval of margin)
        assert w.commit_due() == committed_on_disk() == 3
        w.write_frames(**_batch(3, 1)[0])
        assert committed_on_disk() == 3
        now[0] += 0.2  # a write long after: commits at once
        w.write_frames(**_batch(4, 1)[0])
        assert committed_on_disk() == 5
        w.write_event(t_s=0.0, frame=5, board="adc", kind="frame_invalid", detail="x")
    finally:
        w.close()
    with open_recording(path) as rec:
        assert rec.n_frames == 5 and rec.closed_cleanly and len(rec.events) == 1


def test_commit_true_commits_the_batch_at_once_whatever_the_deadline(tmp_path, monkeypatch):
    # The session's way for frames further apart than half the interval: no later batch could
    # share the commit, so it happens in the write itself.
    monkeypatch.setattr(writer_module, "_clock", lambda: 100.0)  # the deadline never comes
    path = tmp_path / "r.h5"
    with RecordingWriter(path, **session_inputs(N), flush_interval_s=10.0) as w:
        w.write_frames(**_batch(0, 2)[0])
        assert w.frames_committed == 0  # by the deadline: not yet
        w.write_frames(**_batch(2, 1)[0], commit=True)
        assert w.frames_committed == 3  # this batch and the one waiting
        with h5py.File(path, "r", swmr=True) as f:
            assert f["frames/valid"].shape[0] == 3


def test_flush_interval_zero_commits_every_batch(tmp_path):
    path = tmp_path / "z.h5"
    with RecordingWriter(path, **session_inputs(N)) as w:
        assert w.flush_interval_s == 0.0
        w.write_frames(**_batch(0, 3)[0])
        assert w.frames_committed == 3
        with open_recording(path) as live:
            assert live.n_frames == 3


def test_bad_batches_and_intervals_are_refused_and_write_nothing(tmp_path):
    with pytest.raises(RecordingError, match="flush_interval_s must be a finite number >= 0 s, got -1"):
        RecordingWriter(tmp_path / "a.h5", **session_inputs(N), flush_interval_s=-1)
    path = tmp_path / "b.h5"
    with RecordingWriter(path, **session_inputs(N), flush_interval_s=0.1) as w:
        batch, _ = _batch(0, 3)
        with pytest.raises(RecordingError, match=r"iq has shape \(3, 255\), expected \(n_frames, 256\)"):
            w.write_frames(**{**batch, "iq": batch["iq"][:, :255]})
        with pytest.raises(RecordingError, match=r"valid has shape \(2,\), expected \(3,\)"):
            w.write_frames(**{**batch, "valid": batch["valid"][:2]})
        with pytest.raises(RecordingError, match="frame 1: status -1 is not a uint32"):
            w.write_frames(**{**batch, "status": [0, -1, 0]})
        with pytest.raises(RecordingError, match="frame 2: dropped_samples -4 is negative"):
            w.write_frames(**{**batch, "dropped_samples": [0, 0, -4]})
        with pytest.raises(RecordingError, match="2 target lists for 3 frames"):
            w.write_frames(**{**batch, "targets": batch["targets"][:2]})
        assert w.frames_written == 0
    with open_recording(path) as rec:
        assert rec.n_frames == 0


def test_the_config_key_is_validated_and_defaults_to_a_tenth_of_a_second():
    assert load_config(None).recording.flush_interval_s == 0.1
    assert load_config(None, overrides=["recording.flush_interval_s=0"]).recording.flush_interval_s == 0.0
    with pytest.raises(ConfigError, match="recording.flush_interval_s"):
        load_config(None, overrides=["recording.flush_interval_s=-0.5"])
    with pytest.raises(ConfigError, match="recording.flush_interval_s"):
        load_config(None, overrides=["recording.flush_interval_s=20"])


def test_columns_of_good_frames_left_unwritten_read_as_zero_and_live_readers_see_every_column(tmp_path, monkeypatch):
    # status, dropped_samples and table are 0 on a good frame; a batch where they are all 0
    # does not write them (their rows read as the fill value), which a reader following the
    # session and the file after close must not notice, whatever comes after.
    now = [100.0]
    monkeypatch.setattr(writer_module, "_clock", lambda: now[0])
    path = tmp_path / "r.h5"
    frames = [frame_data(3, k, N) for k in range(6)]
    for k, fr in enumerate(frames):  # good frames, a bad one (4) amid them
        fr["status"], fr["dropped_samples"] = (int(FrameStatus.GAP), 17) if k == 4 else (0, 0)
    tables = [0, 0, 0, 0, 2, 0]
    with RecordingWriter(path, **session_inputs(N), flush_interval_s=0.1) as w:
        for k, fr in enumerate(frames):
            w.write_frames(t0_s=[fr["t0_s"]], iq=fr["iq"][None], valid=[fr["valid"]], status=[fr["status"]],
                           dropped_samples=[fr["dropped_samples"]], targets=[fr["targets"]], table=[tables[k]])
            if k == 1:
                assert w.commit_wait_s() == pytest.approx(0.075)  # frame 1 waits from its write
                now[0] += 0.06
                assert w.commit_due() == 2
                assert w.commit_wait_s() is None
                with open_recording(path) as live:  # mid-session: every column as long as valid
                    assert live.n_frames == 2
                    assert list(live.status[:2]) == [0, 0] and list(live.dropped_samples[:2]) == [0, 0]
    with open_recording(path) as rec, h5py.File(path, "r") as f:
        assert rec.n_frames == 6
        for k, fr in enumerate(frames):
            assert_frame_equal(rec, k, fr)
        assert f["frames/table"][()].tolist() == tables
        assert f["frames/status"].shape == f["frames/dropped_samples"].shape == (6,)


def test_the_commit_deadline_counts_from_the_oldest_frame_waiting(tmp_path, monkeypatch):
    now = [50.0]
    monkeypatch.setattr(writer_module, "_clock", lambda: now[0])
    with RecordingWriter(tmp_path / "d.h5", **session_inputs(N), flush_interval_s=0.2) as w:
        assert w.commit_wait_s() is None  # nothing waits
        w.write_frames(**_batch(0, 1)[0])
        now[0] += 0.05
        w.write_frames(**_batch(1, 1)[0])  # 0.05 s < 0.5 x 0.2 s: not due, still waiting
        assert w.frames_committed == 0
        assert w.commit_wait_s() == pytest.approx(0.15 - 0.05)  # 0.75 x 0.2 s after frame 0
        now[0] += 0.2
        assert w.commit_wait_s() < 0 and w.commit_due() == 2
