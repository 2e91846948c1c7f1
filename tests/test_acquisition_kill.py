"""An acquisition killed with SIGKILL leaves a recording with every frame flushed before."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

from benchutil import FMCW_BENCH
from hil.recording import open_recording

CHILD = textwrap.dedent(
    """
    import sys
    from hil.bench import Bench

    out, config = sys.argv[1], sys.argv[2]
    with Bench.open(config) as bench:
        def report(frame, targets):
            # on_frame runs after the frame was written and flushed
            print(frame.index, float(abs(frame.iq).sum()), flush=True)
        bench.acquire(100000, out_path=out, on_frame=report)
    """
)


def test_sigkill_mid_acquisition_keeps_every_flushed_frame(tmp_path: Path):
    out = tmp_path / "killed.h5"
    # the FMCW bench, unpaced: every frame valid whatever the machine's load
    config = tmp_path / "bench.toml"
    config.write_text(FMCW_BENCH.read_text().replace("[mock]\n", "[mock]\nrealtime = false\n", 1))
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(out), str(config)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        cwd=tmp_path, env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    reported: dict[int, float] = {}
    try:
        for line in child.stdout:
            index, checksum = line.split()
            reported[int(index)] = float(checksum)
            if len(reported) >= 8:
                break
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    assert len(reported) >= 8, child.stderr.read()
    assert child.returncode == -signal.SIGKILL
    with open_recording(out) as rec:
        assert not rec.closed_cleanly
        assert rec.n_frames >= len(reported)
        for index, checksum in reported.items():
            iq = np.asarray(rec.iq[index])
            assert rec.valid[index]
            np.testing.assert_allclose(float(np.abs(iq).sum()), checksum, rtol=1e-6)
