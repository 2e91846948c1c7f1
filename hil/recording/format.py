"""Names, dtypes and attribute encoding shared by the recording writer and reader.

The layout itself is described in ``docs/recording-format.md``; this module is its
single source of truth in code.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np

from drivers.stream_assembly import FrameStatus as _FrameStatus
from hil.errors import RecordingError

FORMAT_NAME = "radar-hil-recording"
"""Value of the root attribute ``format``."""

FORMAT_VERSION = 1
"""Value of the root attribute ``format_version`` written by this package."""

SUPPORTED_VERSIONS = frozenset({1})
"""``format_version`` values the reader understands."""

RESERVED_ROOT_ATTRS = frozenset({"format", "format_version", "config_toml", "json_attrs"})
"""Root attributes that are not provenance."""

JSON_ATTRS = "json_attrs"
"""Per-object attribute listing (as a JSON list) the attributes stored as JSON text."""

TARGET_FIELDS = ("range_m", "velocity_mps", "azimuth_deg", "power_db")
"""Float fields of a target row, NaN where the processing method does not measure."""

TARGET_DTYPE = np.dtype([("frame", "<i8")] + [(name, "<f8") for name in TARGET_FIELDS])
"""Row type of the ``targets`` dataset."""

REQUIRED_LABELS = ("t_s", "freq_hz", "element")
"""Per-sample schedule labels every recording has."""

FRAME_CHUNK = 512
"""Chunk length (frames) of the small per-frame datasets."""

TARGET_CHUNK = 1024
"""Chunk length (rows) of the ``targets`` dataset."""

UTC_LEN = 32

EVENT_DTYPE = np.dtype([("t_s", "<f8"), ("frame", "<i8"), ("board", "S16"), ("kind", "S24"), ("detail", "S200")])
"""One fault or recovery event: seconds since the session started, the session frame it
concerns (-1: none), the board, what happened, and a free-text detail (UTF-8, cut)."""

EVENT_CHUNK = 64
"""Byte length of the fixed-length ``session/closed_utc`` string."""

ERROR_LEN = 256
"""Byte length of the fixed-length ``session/end_error`` string."""

OUTPUTS_LEN = 4096
"""Byte length of the fixed-length ``session/outputs`` JSON string."""


# One definition of the status bits, shared with the frame assembler that sets them.
FrameStatus = _FrameStatus


def _json_default(value: Any) -> Any:
    """Convert the numpy and bytes values found in HELLO replies and attrs."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (bytes, bytearray, memoryview)):
        return bytes(value).hex()
    raise TypeError(f"type {type(value).__name__} is not JSON-serialisable")


def to_json(value: Any, *, where: str) -> str:
    """Serialise ``value`` to JSON text, naming ``where`` when it cannot.

    numpy scalars and arrays become numbers and lists; bytes become hex strings.
    """
    try:
        return json.dumps(value, default=_json_default)
    except (TypeError, ValueError) as exc:
        raise RecordingError(f"{where}: cannot store value as JSON: {exc}") from exc


def _is_native(value: Any) -> bool:
    """True when h5py stores ``value`` as an attribute that reads back equal."""
    if isinstance(value, (str, bool, int, float, np.generic)):
        return True
    return isinstance(value, np.ndarray) and value.dtype.kind in "biufc" and value.size > 0


def write_attrs(attrs: Any, values: Mapping[str, Any], *, where: str) -> None:
    """Store ``values`` in the h5py attribute manager ``attrs``.

    Scalars, strings and non-empty numeric arrays are stored natively; mappings,
    lists, tuples, ``None`` and empty arrays as JSON text, their names listed in the
    ``json_attrs`` attribute so the reader decodes them.
    """
    json_names = []
    for name, value in values.items():
        if not isinstance(name, str) or not name or name == JSON_ATTRS:
            raise RecordingError(f"{where}: invalid attribute name {name!r}")
        if _is_native(value):
            attrs[name] = value
        else:
            attrs[name] = to_json(value, where=f"{where} attribute {name!r}")
            json_names.append(name)
    if json_names:
        attrs[JSON_ATTRS] = json.dumps(json_names)


def read_attrs(attrs: Any, *, skip: frozenset[str] = frozenset()) -> dict[str, Any]:
    """Read an h5py attribute manager written by :func:`write_attrs`.

    numpy scalars come back as Python scalars; JSON-encoded values are decoded.
    """
    json_names = set(json.loads(attrs[JSON_ATTRS])) if JSON_ATTRS in attrs else set()
    out: dict[str, Any] = {}
    for name, value in attrs.items():
        if name == JSON_ATTRS or name in skip:
            continue
        if name in json_names:
            out[name] = json.loads(value)
        elif isinstance(value, np.generic):
            out[name] = value.item()
        elif isinstance(value, bytes):
            out[name] = value.decode("utf-8")
        else:
            out[name] = value
    return out


def check_name(name: Any, *, where: str) -> str:
    """Return ``name`` if it is usable as one HDF5 link name, else raise."""
    if not isinstance(name, str) or not name or "/" in name or name in (".", ".."):
        raise RecordingError(f"{where}: invalid name {name!r} (need a non-empty string without '/')")
    return name
