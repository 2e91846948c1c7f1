"""Helpers for tests that run the whole mock bench from a modified default config."""
from __future__ import annotations

import copy
import tomllib
from importlib import resources
from typing import Any

import tomli_w

from hil.config import load_config_text


def default_config_dict() -> dict[str, Any]:
    text = resources.files("hil").joinpath("defaults/default.toml").read_text()
    return tomllib.loads(text)


def config_with(**sections: dict[str, Any]):
    """The default config with whole sections or single keys replaced.

    ``config_with(mock={"noise_rms": 0.0}, links={...})`` merges keys into a section;
    a list value (``targets``) replaces the list.

    The mock runs unpaced (``mock.realtime = false``) unless the caller sets it: a test of
    content must not depend on how fast the machine is. Tests of real-time behaviour pass
    ``mock={"realtime": True}`` and control their own load.

    The mock bench runs inline (``mock.process = "inline"``, not the default "separate")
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
