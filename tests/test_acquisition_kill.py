"""An acquisition killed with SIGKILL leaves a recording with every frame committed before,
and loses at most the frames of the last ``[recording] flush_interval_s``; ``hil recover``
turns it into a file every HDF5 reader opens."""
from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest

from hil import cli
from hil.config import load_config
from hil.recording import needs_recovery, open_recording, recover_recording
from test_recording_tools import assert_dumps_with_hdf5_tools

ROOT = Path(__file__).resolve().parents[1]

# The child wraps RecordingWriter.write_frames to print, per call, the first frame, the frame
# count, the call's start and end (time.monotonic) and the committed count after it; on_frame
# prints each frame's checksum. Every time is the child's own, so the checks below hold however
# slowly the machine runs.
CHILD = textwrap.dedent(
    """
    import dataclasses
    import sys
    import time
    import hil
    from hil.bench import Bench
    from hil.config import load_config
    from hil.recording import writer as w

    print("hil", hil.__file__, flush=True)  # which hil this child runs
    out = sys.argv[1]
    original = w.RecordingWriter.write_frames

    def write_frames(self, **kw):
        t0 = time.monotonic()
        first = original(self, **kw)
        print("W", first, len(kw["valid"]), t0, time.monotonic(), self.frames_committed, flush=True)
        return first

    w.RecordingWriter.write_frames = write_frames
    cfg = load_config(None)  # the built-in default, unpaced: content must not depend on speed
    cfg = dataclasses.replace(cfg, mock=dataclasses.replace(cfg.mock, realtime=False))
    with Bench.open(cfg) as bench:
        def report(frame, targets):
            print("F", frame.index, int(frame.valid), float(abs(frame.iq).sum()), flush=True)
        bench.acquire(100000, out_path=out, on_frame=report)
    """
)

#: The default's longest wait for a commit, which the test holds the writer to.
INTERVAL_S = load_config(None).recording.flush_interval_s


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
    """A default-bench session killed once 8 frames are committed and 2 more were handed over:
    (recording, {index: (valid, checksum)} of the frames reported, [write calls])."""
    out = tmp_path_factory.mktemp("kill") / "killed.h5"
    # The child runs the tree under test, not whatever hil is installed elsewhere.
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        cwd=out.parent, env=env,
    )
    reported: dict[int, tuple[bool, float]] = {}
    writes: list[tuple[int, int, float, float, int]] = []

    def take(line: str) -> None:
        kind, *fields = line.split() or [""]
        if kind == "F":
            reported[int(fields[0])] = (fields[1] == "1", float(fields[2]))
        elif kind == "W":
            writes.append((int(fields[0]), int(fields[1]), float(fields[2]), float(fields[3]), int(fields[4])))

    try:
        first = child.stdout.readline().split(maxsplit=1)
        assert first and first[0] == "hil", child.stderr.read()
        imported = Path(first[1].strip()).resolve()
        committed_at = None
        for line in child.stdout:
            take(line)
            if committed_at is None and writes and writes[-1][4] >= 8:
                committed_at = len(writes)
            if committed_at is not None and len(writes) >= committed_at + 2:
                break
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    for line in child.stdout.read().split("\n")[:-1]:  # what it printed before the kill; a cut last line is left out
        take(line)
    assert imported == ROOT / "hil" / "__init__.py", f"child imported {imported}, not the tree under test"
    assert writes and writes[-1][4] >= 8, child.stderr.read()
    assert child.returncode == -signal.SIGKILL
    return out, reported, writes


def _assert_holds(path: Path, reported: dict[int, tuple[bool, float]], writes) -> None:
    committed = writes[-1][4]  # what the writer said was committed before the kill
    with open_recording(path) as rec:
        assert not rec.closed_cleanly
        assert rec.n_frames >= committed
        for index, (valid, checksum) in reported.items():
            if index < rec.n_frames:  # every committed frame is intact
                assert bool(rec.valid[index]) == valid
                np.testing.assert_allclose(float(np.abs(np.asarray(rec.iq[index])).sum()), checksum, rtol=1e-6)
        assert sum(1 for index in reported if index < rec.n_frames) >= 8


def test_sigkill_mid_acquisition_keeps_every_committed_frame(killed):
    out, reported, writes = killed
    _assert_holds(out, reported, writes)


def test_no_frame_waits_longer_than_the_flush_interval_for_its_commit(killed):
    out, _, writes = killed
    assert INTERVAL_S == 0.1  # the documented default
    for k, (_, _, start_k, _, committed_k) in enumerate(writes):
        for first_j, n_j, _, end_j, _ in writes[:k]:
            if end_j <= start_k - INTERVAL_S:  # handed over an interval before call k began
                assert committed_k >= first_j + n_j
    # so what the kill lost were frames of the last interval only
    with open_recording(out) as rec:
        kept = rec.n_frames
    last_start = writes[-1][2]
    lost = [w for w in writes if w[0] + w[1] > kept]
    assert all(end > last_start - INTERVAL_S for _, _, _, end, _ in lost)


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_killed_recording_recovered_opens_in_plain_h5py_with_every_frame(killed, tmp_path):
    out, reported, writes = killed
    with pytest.raises(OSError):  # the reason recovery exists
        h5py.File(out, "r")
    assert needs_recovery(out)
    before = _sha(out)
    fixed = recover_recording(out, tmp_path / "fixed.h5")
    assert _sha(out) == before  # the original is kept as it was
    assert not needs_recovery(fixed)
    with h5py.File(fixed, "r") as plain, h5py.File(out, "r", swmr=True) as orig:
        n = plain["frames/valid"].shape[0]
        assert n == orig["frames/valid"].shape[0] >= writes[-1][4]
        for name in ("frames/iq", "frames/valid", "frames/t0_s", "frames/status", "targets", "schedule/freq_hz",
                     "session/closed_cleanly"):
            a, b = np.asarray(plain[name][()]), np.asarray(orig[name][()])
            assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), name  # NaN-safe
        assert dict(plain.attrs)["config_toml"] == orig.attrs["config_toml"]
    _assert_holds(fixed, reported, writes)
    with open_recording(fixed) as rec, open_recording(out) as rec_orig:
        assert rec.n_frames == rec_orig.n_frames
        assert "recovered_utc" in rec.provenance


def test_a_killed_recording_recovered_dumps_with_the_hdf5_tools(killed, tmp_path):
    out, _, _ = killed
    assert_dumps_with_hdf5_tools(recover_recording(out, tmp_path / "fixed.h5"))


def test_hil_recover_in_place_and_refusals(killed, tmp_path, capsys):
    out, reported, writes = killed
    copy = tmp_path / "copy.h5"
    copy.write_bytes(out.read_bytes())
    assert cli.main(["recover", str(copy), "--in-place"]) == 0
    assert "recovered" in capsys.readouterr().out
    with h5py.File(copy, "r"):
        pass
    _assert_holds(copy, reported, writes)
    assert cli.main(["recover", str(copy)]) == 0  # nothing to do now, nothing written
    assert "nothing to recover" in capsys.readouterr().out
    assert not (tmp_path / "copy.recovered.h5").exists()
    taken = tmp_path / "taken.h5"
    taken.write_bytes(b"keep me")
    assert cli.main(["recover", str(out), "--out", str(taken)]) == 2
    assert "exists" in capsys.readouterr().err and taken.read_bytes() == b"keep me"
    assert cli.main(["recover", str(tmp_path / "absent.h5")]) == 2
    assert "not found" in capsys.readouterr().err
