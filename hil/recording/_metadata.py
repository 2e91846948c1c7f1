"""The fixed part of a recording, written once when it is created: provenance, the boards'
HELLO replies, the V-f calibration, the schedule(s) and the array geometry
(docs/recording-format.md). The frames, events and commit markers are
:class:`~hil.recording.writer.RecordingWriter`'s."""
from __future__ import annotations

import datetime as _dt
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from hil.errors import RecordingError
from hil.recording import format as fmt

#: One schedule as the writer takes it: (per-sample labels, per-tick tables, attributes).
ScheduleRecord = tuple[Mapping[str, np.ndarray], Mapping[str, np.ndarray], Mapping[str, Any]]


def utc_now() -> str:
    """The current UTC time, ISO 8601 with microseconds."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="microseconds")


def write_metadata(f: h5py.File, path: Path, n_samples: int, *, config_toml: str, provenance: Mapping[str, Any],
                   hello: Mapping[str, Mapping[str, Any]], calibration: Mapping[str, np.ndarray] | None,
                   schedule: ScheduleRecord, table_schedules: Sequence[ScheduleRecord],
                   positions_m: np.ndarray) -> None:
    """Write the root attributes, ``hello``, ``calibration``, ``schedule``, ``tables`` and
    ``array`` of a new recording; raise :class:`RecordingError` naming ``path`` on bad input."""
    where = str(path)
    f.attrs["format"] = fmt.FORMAT_NAME
    f.attrs["format_version"] = np.int64(fmt.FORMAT_VERSION)
    f.attrs["config_toml"] = config_toml
    fmt.write_attrs(f.attrs, _provenance_attrs(path, provenance), where=f"{where} provenance")

    hello_group = f.create_group("hello")
    for board, reply in hello.items():
        fmt.check_name(board, where=f"{where} hello")
        hello_group.attrs[board] = fmt.to_json(dict(reply), where=f"{where} hello[{board!r}]")

    if calibration is not None:
        cal = f.create_group("calibration")
        for name, table in calibration.items():
            cal.create_dataset(fmt.check_name(name, where=f"{where} calibration"), data=np.asarray(table))

    _write_schedule(f.create_group("schedule"), path, n_samples, *schedule)
    if table_schedules:
        tables = f.create_group("tables")
        for k, record in enumerate(table_schedules):
            _write_schedule(tables.create_group(str(k)), path, n_samples, *record)

    positions = np.asarray(positions_m, dtype=np.float64)
    if positions.ndim != 1 or positions.size == 0 or not np.all(np.isfinite(positions)):
        raise RecordingError(f"{where}: positions_m must be a non-empty finite 1-D array, got shape {positions.shape}")
    f.create_group("array").create_dataset("positions_m", data=positions)


def _provenance_attrs(path: Path, provenance: Mapping[str, Any]) -> dict[str, Any]:
    attrs = {k: v for k, v in provenance.items() if v is not None}
    clash = sorted(set(attrs) & fmt.RESERVED_ROOT_ATTRS)
    if clash:
        raise RecordingError(f"{path}: provenance keys {clash} are reserved root attributes")
    attrs.setdefault("created_utc", utc_now())
    attrs.setdefault("mock_seed", -1)
    return attrs


def _write_schedule(group: h5py.Group, path: Path, n_samples: int, labels: Mapping[str, np.ndarray],
                    ticks: Mapping[str, np.ndarray], attrs: Mapping[str, Any]) -> None:
    where = f"{path} schedule"
    missing = [name for name in fmt.REQUIRED_LABELS if name not in labels]
    if missing:
        raise RecordingError(f"{where}: labels {missing} are required (got {sorted(labels)})")
    for name, values in labels.items():
        if fmt.check_name(name, where=f"{where} labels") == "ticks":
            raise RecordingError(f"{where}: label name 'ticks' is reserved for the per-tick group")
        array = np.asarray(values)
        if array.shape != (n_samples,):
            raise RecordingError(
                f"{where}: label {name!r} has shape {array.shape}, expected ({n_samples},) (n_samples)")
        group.create_dataset(name, data=array)
    tick_group = group.create_group("ticks")
    lengths = {}
    for name, values in ticks.items():
        array = np.asarray(values)
        if array.ndim == 0:
            raise RecordingError(f"{where}: tick table {name!r} is a scalar, expected one row per tick")
        lengths[name] = array.shape[0]
        tick_group.create_dataset(fmt.check_name(name, where=f"{where} ticks"), data=array)
    if len(set(lengths.values())) > 1:
        raise RecordingError(f"{where}: tick tables disagree on the number of ticks: {lengths}")
    fmt.write_attrs(group.attrs, attrs, where=where)
