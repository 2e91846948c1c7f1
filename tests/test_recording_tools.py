"""Recordings open in the deployed HDF5 readers: the HDF5 1.10 command-line tools.

Debian's ``hdf5-tools`` (h5ls, h5dump, HDF5 1.10) stand in for MATLAB and HDFView, which
link older HDF5 libraries than the HDF5 2.0 inside h5py. In CI (``CI=true``) the tools
must be there (``.ci/run`` installs them); elsewhere the tests skip and say why.
"""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import h5py
import numpy as np
import pytest

from test_recording import SEED, frame_data, write_session


def tool(name: str) -> str:
    """Path of an HDF5 command-line tool; fail in CI, skip elsewhere, when it is missing."""
    path = shutil.which(name)
    if path is None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"{name} not found: CI must install Debian's hdf5-tools (see .ci/run)")
        pytest.skip(f"{name} not installed (Debian hdf5-tools, HDF5 1.10: apt-get install hdf5-tools)")
    return path


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(args, capture_output=True, text=True, timeout=60)


#: Datasets larger than this are dumped as a subset (the first 64 values of the first row):
#: printing a whole 32768-sample I/Q frame as text takes seconds and shows nothing more.
SUBSET_ABOVE = 100_000


def datasets(path: Path) -> dict[str, tuple[int, ...]]:
    """Every dataset of the file and its shape."""
    found: dict[str, tuple[int, ...]] = {}
    with h5py.File(path, "r", swmr=True) as f:
        f.visititems(lambda name, obj: found.__setitem__("/" + name, obj.shape) if isinstance(obj, h5py.Dataset)
                     else None)
    return found


def dump_args(name: str, shape: tuple[int, ...]) -> list[str]:
    if not shape or int(np.prod(shape)) <= SUBSET_ABOVE:
        return ["-d", name]
    count = [1] * (len(shape) - 1) + [min(64, shape[-1])]
    return ["-d", name, "-s", ",".join("0" * len(shape)), "-c", ",".join(map(str, count))]


def assert_dumps_with_hdf5_tools(path: Path) -> None:
    """h5ls -r lists every dataset without *ERROR*, and h5dump dumps each one."""
    names = datasets(path)
    assert {"/frames/iq", "/frames/valid", "/targets", "/session/closed_cleanly"} <= set(names)
    listing = run(tool("h5ls"), "-r", str(path))
    assert listing.returncode == 0 and "ERROR" not in listing.stdout + listing.stderr, listing.stdout
    listed = {line.split()[0] for line in listing.stdout.splitlines() if " Dataset " in line}
    assert listed == set(names)
    for name, shape in names.items():
        dump = run(tool("h5dump"), *dump_args(name, shape), str(path))
        assert dump.returncode == 0 and "ERROR" not in dump.stdout + dump.stderr, (name, dump.stderr)
        assert "DATA {" in dump.stdout, name
    header = run(tool("h5dump"), "-H", str(path))  # the whole file's structure, every object
    assert header.returncode == 0 and "ERROR" not in header.stdout + header.stderr


def test_every_dataset_of_a_recording_dumps_with_the_hdf5_1_10_tools(tmp_path: Path) -> None:
    path = tmp_path / "r.h5"
    write_session(path, n_frames=6)
    assert_dumps_with_hdf5_tools(path)
    # The values survive too: h5dump prints what was written.
    dump = run(tool("h5dump"), "-d", "/frames/dropped_samples", str(path)).stdout
    expected = ", ".join(str(frame_data(SEED, i, 64)["dropped_samples"]) for i in range(6))
    assert f"(0): {expected}" in dump, dump
