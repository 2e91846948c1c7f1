"""An acquisition killed with SIGKILL leaves a recording with every frame flushed before,
which ``hil recover`` turns into a file every HDF5 reader opens."""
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
from hil.recording import needs_recovery, open_recording, recover_recording
from test_recording_tools import assert_dumps_with_hdf5_tools

ROOT = Path(__file__).resolve().parents[1]

CHILD = textwrap.dedent(
    """
    import dataclasses
    import sys
    import hil
    from hil.bench import Bench
    from hil.config import load_config

    print("hil", hil.__file__, flush=True)  # which hil this child runs
    out = sys.argv[1]
    cfg = load_config(None)  # the built-in default, unpaced: content must not depend on speed
    cfg = dataclasses.replace(cfg, mock=dataclasses.replace(cfg.mock, realtime=False))
    with Bench.open(cfg) as bench:
        def report(frame, targets):
            # on_frame runs after the frame was written and flushed
            print(frame.index, int(frame.valid), float(abs(frame.iq).sum()), flush=True)
        bench.acquire(100000, out_path=out, on_frame=report)
    """
)


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
    """A default-bench session killed after 8 reported frames: (recording, {index: (valid, checksum)})."""
    out = tmp_path_factory.mktemp("kill") / "killed.h5"
    # The child runs the tree under test, not whatever hil is installed elsewhere.
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        cwd=out.parent, env=env,
    )
    reported: dict[int, tuple[bool, float]] = {}
    try:
        first = child.stdout.readline().split(maxsplit=1)
        assert first and first[0] == "hil", child.stderr.read()
        imported = Path(first[1].strip()).resolve()
        for line in child.stdout:
            index, valid, checksum = line.split()
            reported[int(index)] = (valid == "1", float(checksum))
            if len(reported) >= 8:
                break
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    assert imported == ROOT / "hil" / "__init__.py", f"child imported {imported}, not the tree under test"
    assert len(reported) >= 8, child.stderr.read()
    assert child.returncode == -signal.SIGKILL
    return out, reported


def _assert_holds(path: Path, reported: dict[int, tuple[bool, float]]) -> None:
    with open_recording(path) as rec:
        assert not rec.closed_cleanly
        assert rec.n_frames >= len(reported)
        for index, (valid, checksum) in reported.items():
            assert bool(rec.valid[index]) == valid
            np.testing.assert_allclose(float(np.abs(np.asarray(rec.iq[index])).sum()), checksum, rtol=1e-6)


def test_sigkill_mid_acquisition_keeps_every_flushed_frame(killed):
    out, reported = killed
    _assert_holds(out, reported)


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_killed_recording_recovered_opens_in_plain_h5py_with_every_frame(killed, tmp_path):
    out, reported = killed
    with pytest.raises(OSError):  # the reason recovery exists
        h5py.File(out, "r")
    assert needs_recovery(out)
    before = _sha(out)
    fixed = recover_recording(out, tmp_path / "fixed.h5")
    assert _sha(out) == before  # the original is kept as it was
    assert not needs_recovery(fixed)
    with h5py.File(fixed, "r") as plain, h5py.File(out, "r", swmr=True) as orig:
        n = plain["frames/valid"].shape[0]
        assert n == orig["frames/valid"].shape[0] >= len(reported)
        for name in ("frames/iq", "frames/valid", "frames/t0_s", "frames/status", "targets", "schedule/freq_hz",
                     "session/closed_cleanly"):
            a, b = np.asarray(plain[name][()]), np.asarray(orig[name][()])
            assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), name  # NaN-safe
        assert dict(plain.attrs)["config_toml"] == orig.attrs["config_toml"]
    _assert_holds(fixed, reported)
    with open_recording(fixed) as rec, open_recording(out) as rec_orig:
        assert rec.n_frames == rec_orig.n_frames
        assert "recovered_utc" in rec.provenance


def test_a_killed_recording_recovered_dumps_with_the_hdf5_tools(killed, tmp_path):
    out, _ = killed
    assert_dumps_with_hdf5_tools(recover_recording(out, tmp_path / "fixed.h5"))


def test_hil_recover_in_place_and_refusals(killed, tmp_path, capsys):
    out, reported = killed
    copy = tmp_path / "copy.h5"
    copy.write_bytes(out.read_bytes())
    assert cli.main(["recover", str(copy), "--in-place"]) == 0
    assert "recovered" in capsys.readouterr().out
    with h5py.File(copy, "r"):
        pass
    _assert_holds(copy, reported)
    assert cli.main(["recover", str(copy)]) == 0  # nothing to do now, nothing written
    assert "nothing to recover" in capsys.readouterr().out
    assert not (tmp_path / "copy.recovered.h5").exists()
    taken = tmp_path / "taken.h5"
    taken.write_bytes(b"keep me")
    assert cli.main(["recover", str(out), "--out", str(taken)]) == 2
    assert "exists" in capsys.readouterr().err and taken.read_bytes() == b"keep me"
    assert cli.main(["recover", str(tmp_path / "absent.h5")]) == 2
    assert "not found" in capsys.readouterr().err
