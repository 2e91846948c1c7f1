"""Helpers for tests that run the whole mock bench from a modified FMCW bench config.

The base is ``tests/data/fmcw_bench.toml`` (the FMCW sawtooth bench that was the built-in
default before the two_phase kind became it), so these tests keep an explicit config.
"""
from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

import tomli_w

from hil.config import load_config_text


FMCW_BENCH = Path(__file__).resolve().parent / "data" / "fmcw_bench.toml"


def default_config_dict() -> dict[str, Any]:
    """The FMCW bench config (``tests/data/fmcw_bench.toml``) as a dict."""
    return tomllib.loads(FMCW_BENCH.read_text())


def config_with(**sections: dict[str, Any]):
    """The FMCW bench config with whole sections or single keys replaced.

    ``config_with(mock={"noise_rms": 0.0}, links={...})`` merges keys into a section;
    a list value (``targets``) replaces the list.

    The mock runs unpaced (``mock.realtime = false``) unless the caller sets it: a test of
    content must not depend on how fast the machine is. Tests of real-time behaviour pass
    ``mock={"realtime": True}`` and control their own load.

    The mock bench runs inline (``mock.process = "inline"``, not "separate" as the built-in default)
    unless the caller sets it: on the ``[links]`` kinds (pty, USB backend, CAN virtual bus),
    with ``bench.mock`` the in-process :class:`~mocks.bench.MockBench` tests reach into.
    """
    d = copy.deepcopy(default_config_dict())
    d.setdefault("mock", {})["realtime"] = False
    d["mock"]["process"] = "inline"
    for name, values in sections.items():
        d.setdefault(name, {})
        d[name].update(values)
    return load_config_text(tomli_w.dumps(d), source="<test config>")
