"""SIGKILL at chosen moments of writing a batch of frames: the recording always holds exactly the
frames committed before, reads with the project's reader, and recovers into a plain HDF5 file.

The child commits every batch (``[recording] flush_interval_s = 0``), so "committed before" is
every frame of the batches before the one being written; tests/test_acquisition_kill.py covers
the bounded interval of the default."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest

from hil.recording import open_recording, recover_recording

ROOT = Path(__file__).resolve().parents[1]

# The child kills itself inside RecordingWriter.write_frames of the batch holding frame
# KILL_FRAME, right after the append named by KILL_AFTER: "t0_s" (the first column: mid
# phase 1) or "targets" (the batch's target rows written, its commit marker not yet). It
# prints "KILL <first frame of that batch>" first.
CHILD = textwrap.dedent(
    """
    import dataclasses, os, signal, sys
    import numpy as np
    from hil.bench import Bench
    from hil.config import load_config
    from hil.recording import writer as w

    out, kill_frame, kill_after = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    original = w.Appender.append
    state = {"batch": (-1, 0)}

    def append(self, start, data):
        original(self, start, data)
        names = data.dtype.names or ()
        what = "targets" if "range_m" in names else ("t0_s" if data.dtype == np.float64 else "")
        if what == "t0_s":
            state["batch"] = (start, len(data))
        first, n = state["batch"]
        if first <= kill_frame < first + n and what == kill_after:
            print("KILL", first, flush=True)
            os.kill(os.getpid(), signal.SIGKILL)

    w.Appender.append = append
    cfg = load_config(None)
    cfg = dataclasses.replace(cfg, mock=dataclasses.replace(cfg.mock, realtime=False),
                              recording=dataclasses.replace(cfg.recording, flush_interval_s=0.0))
    with Bench.open(cfg) as bench:
        def report(frame, targets):
            print(frame.index, len(targets), float(abs(frame.iq).sum()), flush=True)
        bench.acquire(50, out_path=out, on_frame=report)
    """
)


@pytest.mark.parametrize("kill_frame, kill_after", [(0, "t0_s"), (3, "targets")],
                         ids=["during-the-first-frame", "while-targets-are-written"])
def test_a_kill_mid_frame_keeps_exactly_the_committed_frames(tmp_path, kill_frame, kill_after):
    out = tmp_path / "killed.h5"
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(ROOT)}
    child = subprocess.run([sys.executable, "-c", CHILD, str(out), str(kill_frame), kill_after],
                           capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120)
    assert child.returncode == -signal.SIGKILL, child.stderr[-2000:]
    lines = [line.split() for line in child.stdout.splitlines()]
    assert lines[-1][0] == "KILL"
    first = int(lines[-1][1])  # the batch being written when the kill came starts here
    assert first <= kill_frame
    reported = {int(a): (int(n), float(c)) for a, n, c in lines[:-1]}
    assert sorted(reported) == list(range(first))  # on_frame runs after a batch is committed
    with open_recording(out) as rec:
        assert rec.n_frames == first and not rec.closed_cleanly  # the half-written batch is not there
        for k, (n_targets, checksum) in reported.items():
            assert rec.valid[k] and rec.n_targets[k] == n_targets == len(rec.targets_of(k))
            np.testing.assert_allclose(float(np.abs(np.asarray(rec.iq[k])).sum()), checksum, rtol=1e-6)
    fixed = recover_recording(out, tmp_path / "fixed.h5")
    with h5py.File(fixed, "r") as plain:  # every HDF5 reader opens it after recovery
        assert plain["frames/valid"].shape[0] == first
    with open_recording(fixed) as rec:
        assert rec.n_frames == first
