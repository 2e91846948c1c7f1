"""Crash-safe, frame-by-frame writer of a session recording (HDF5, SWMR).

Every object is created up front, then the file switches to SWMR write mode; from then
on a frame is appended in two flushed phases (data, then the ``frames/valid`` commit
marker), so a process killed at any instant leaves a file whose committed frames are
complete. See ``docs/recording-format.md`` for the layout and the ordering argument.
"""

from __future__ import annotations

import datetime as _dt
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import h5py
import numpy as np

from hil.errors import RecordingError
from hil.recording import format as fmt
from hil.recording._append import Appender

#: File format bounds: the HDF5 1.10 format, the oldest with SWMR, which the HDF5 1.10
#: tools (h5dump, h5ls), MATLAB and HDFView open; "latest" under h5py's HDF5 2.0 writes
#: objects they show as *ERROR* (docs/recording-format.md, "File format version").
LIBVER = ("v110", "v110")

_FRAME_COLUMNS = (
    # (dataset name under frames/, dtype)
    ("t0_s", "<f8"),
    ("status", "<u4"),
    ("dropped_samples", "<i8"),
    ("n_targets", "<u4"),
    ("table", "<i2"),
)


def _utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="microseconds")


class RecordingWriter:
    """Write one session to one HDF5 file, one flushed frame at a time.

    Parameters
    ----------
    path : str or os.PathLike
        Output file. Created through a hidden ``.<name>.<pid>.partial`` file in the same
        directory that is renamed into place once the layout is complete, so ``path``
        never names a half-initialised file.
    config_toml : str
        The resolved configuration text of the session.
    provenance : Mapping[str, Any]
        Root attributes describing where the data came from, e.g. the output of
        :func:`hil.recording.provenance`. ``created_utc`` is filled in when absent;
        ``mock_seed`` is stored as -1 when absent or ``None`` (hardware mode).
    hello : Mapping[str, Mapping[str, Any]]
        Each board's HELLO reply, keyed by board name; stored as JSON text.
    schedule_labels : Mapping[str, numpy.ndarray]
        Per-sample labels of one frame, each of length ``n_samples``; must include
        ``t_s``, ``freq_hz`` and ``element``.
    schedule_ticks : Mapping[str, numpy.ndarray]
        Per-tick tables (e.g. ``dac_code``, ``element``, ``sample_mask``), all with the
        same first dimension.
    schedule_attrs : Mapping[str, Any]
        Schedule scalars (``tick_period_s``, ``gate_delay_s``) and descriptions
        (``waveform`` as a mapping, stored as JSON).
    positions_m : numpy.ndarray
        Receive element positions along the array axis, metres (conventions.md).
    n_samples : int
        Samples per frame; every ``iq`` row must have this length.
    calibration : Mapping[str, numpy.ndarray], optional
        Calibration tables, e.g. V-f points ``codes`` and ``freqs_hz``.
    overwrite : bool, default False
        Replace an existing ``path`` instead of raising.
    compression : {None, "gzip", "lzf"}, default None
        Filter for ``frames/iq`` only. Off by default: noisy I/Q barely compresses and
        the filter costs more than the whole uncompressed write (see the format doc).
    table_schedules : sequence of (labels, ticks, attrs), optional
        Every table preloaded on the boards for per-frame selection (table id = index),
        stored as ``tables/<id>`` like ``schedule``; ``frames/table`` says which one
        each frame played. Empty (default): the session played ``schedule`` only.

    Raises
    ------
    RecordingError
        If ``path`` exists and ``overwrite`` is false, an input is malformed, or HDF5
        cannot create the file.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        config_toml: str,
        provenance: Mapping[str, Any],
        hello: Mapping[str, Mapping[str, Any]],
        schedule_labels: Mapping[str, np.ndarray],
        schedule_ticks: Mapping[str, np.ndarray],
        schedule_attrs: Mapping[str, Any],
        positions_m: np.ndarray,
        n_samples: int,
        calibration: Mapping[str, np.ndarray] | None = None,
        overwrite: bool = False,
        compression: str | None = None,
        table_schedules: Sequence[tuple[Mapping[str, np.ndarray], Mapping[str, np.ndarray], Mapping[str, Any]]] = (),
    ) -> None:
        self.path = Path(path)
        self._table_schedules = list(table_schedules)
        if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 1:
            raise RecordingError(f"{self.path}: n_samples must be a positive integer, got {n_samples!r}")
        if compression not in (None, "gzip", "lzf"):
            raise RecordingError(f"{self.path}: compression must be None, 'gzip' or 'lzf', got {compression!r}")
        if not isinstance(config_toml, str):
            raise RecordingError(f"{self.path}: config_toml must be str, got {type(config_toml).__name__}")
        if self.path.exists() and not overwrite:
            raise RecordingError(f"{self.path}: output file exists (pass overwrite=True to replace it)")
        self.n_samples = int(n_samples)
        self.frames_written = 0
        self._n_target_rows = 0
        self._closed = False
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.partial")
        try:
            self._file = h5py.File(tmp, "w", libver=LIBVER)
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot create recording: {exc}") from exc
        try:
            self._build(config_toml, provenance, hello, schedule_labels, schedule_ticks,
                        schedule_attrs, positions_m, calibration, compression)
            # SWMR forbids creating objects from here on; everything exists already.
            self._file.swmr_mode = True
            os.replace(tmp, self.path)
        except BaseException as exc:
            self._file.close()
            tmp.unlink(missing_ok=True)
            if isinstance(exc, OSError) and not isinstance(exc, RecordingError):
                raise RecordingError(f"{self.path}: cannot create recording: {exc}") from exc
            raise

    # ------------------------------------------------------------------ layout
    def _build(
        self,
        config_toml: str,
        provenance: Mapping[str, Any],
        hello: Mapping[str, Mapping[str, Any]],
        labels: Mapping[str, np.ndarray],
        ticks: Mapping[str, np.ndarray],
        schedule_attrs: Mapping[str, Any],
        positions_m: np.ndarray,
        calibration: Mapping[str, np.ndarray] | None,
        compression: str | None,
    ) -> None:
        f, where = self._file, str(self.path)
        f.attrs["format"] = fmt.FORMAT_NAME
        f.attrs["format_version"] = np.int64(fmt.FORMAT_VERSION)
        f.attrs["config_toml"] = config_toml
        fmt.write_attrs(f.attrs, self._provenance_attrs(provenance), where=f"{where} provenance")

        hello_group = f.create_group("hello")
        for board, reply in hello.items():
            fmt.check_name(board, where=f"{where} hello")
            hello_group.attrs[board] = fmt.to_json(dict(reply), where=f"{where} hello[{board!r}]")

        if calibration is not None:
            cal = f.create_group("calibration")
            for name, table in calibration.items():
                cal.create_dataset(fmt.check_name(name, where=f"{where} calibration"), data=np.asarray(table))

        self._build_schedule(f.create_group("schedule"), labels, ticks, schedule_attrs)
        if self._table_schedules:
            tables = f.create_group("tables")
            for k, (t_labels, t_ticks, t_attrs) in enumerate(self._table_schedules):
                self._build_schedule(tables.create_group(str(k)), t_labels, t_ticks, t_attrs)

        positions = np.asarray(positions_m, dtype=np.float64)
        if positions.ndim != 1 or positions.size == 0 or not np.all(np.isfinite(positions)):
            raise RecordingError(f"{where}: positions_m must be a non-empty finite 1-D array, got shape {positions.shape}")
        f.create_group("array").create_dataset("positions_m", data=positions)

        frames = f.create_group("frames")
        n = self.n_samples
        self._iq = frames.create_dataset(
            "iq", shape=(0, n), maxshape=(None, n), dtype=np.complex64, chunks=(1, n),
            compression=compression,
        )
        self._direct_iq = compression is None
        self._columns = {
            name: Appender(frames.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype,
                                                  chunks=(fmt.FRAME_CHUNK,)))
            for name, dtype in _FRAME_COLUMNS
        }
        # Reused one-element write buffers, in each dataset's own dtype.
        self._buffers = {name: np.zeros(1, dtype=dtype) for name, dtype in _FRAME_COLUMNS}
        self._buffers["valid"] = np.zeros(1, dtype=bool)
        self._valid = Appender(frames.create_dataset("valid", shape=(0,), maxshape=(None,), dtype=bool,
                                                      chunks=(fmt.FRAME_CHUNK,), fillvalue=False))
        self._targets = Appender(f.create_dataset("targets", shape=(0,), maxshape=(None,),
                                                   dtype=fmt.TARGET_DTYPE, chunks=(fmt.TARGET_CHUNK,)))

        self._events = Appender(f.create_dataset("events", shape=(0,), maxshape=(None,),
                                                  dtype=fmt.EVENT_DTYPE, chunks=(fmt.EVENT_CHUNK,)))
        self.events_written = 0
        session = f.create_group("session")
        self._closed_cleanly = session.create_dataset("closed_cleanly", data=np.bool_(False))
        self._frames_committed = session.create_dataset("frames_committed", data=np.int64(0))
        self._closed_utc = session.create_dataset("closed_utc", data=np.bytes_(b""), dtype=f"S{fmt.UTC_LEN}")
        self._end_error = session.create_dataset("end_error", data=np.bytes_(b""), dtype=f"S{fmt.ERROR_LEN}")
        self._outputs = session.create_dataset("outputs", data=np.bytes_(b""), dtype=f"S{fmt.OUTPUTS_LEN}")

    def _provenance_attrs(self, provenance: Mapping[str, Any]) -> dict[str, Any]:
        attrs = {k: v for k, v in provenance.items() if v is not None}
        clash = sorted(set(attrs) & fmt.RESERVED_ROOT_ATTRS)
        if clash:
            raise RecordingError(f"{self.path}: provenance keys {clash} are reserved root attributes")
        attrs.setdefault("created_utc", _utc_now())
        attrs.setdefault("mock_seed", -1)
        return attrs

    def _build_schedule(
        self,
        group: h5py.Group,
        labels: Mapping[str, np.ndarray],
        ticks: Mapping[str, np.ndarray],
        attrs: Mapping[str, Any],
    ) -> None:
        where = f"{self.path} schedule"
        missing = [name for name in fmt.REQUIRED_LABELS if name not in labels]
        if missing:
            raise RecordingError(f"{where}: labels {missing} are required (got {sorted(labels)})")
        for name, values in labels.items():
            if fmt.check_name(name, where=f"{where} labels") == "ticks":
                raise RecordingError(f"{where}: label name 'ticks' is reserved for the per-tick group")
            array = np.asarray(values)
            if array.shape != (self.n_samples,):
                raise RecordingError(
                    f"{where}: label {name!r} has shape {array.shape}, expected ({self.n_samples},) (n_samples)")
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

    # ------------------------------------------------------------------ frames
    def write_frame(
        self,
        *,
        t0_s: float,
        iq: np.ndarray,
        valid: bool,
        status: int = 0,
        dropped_samples: int = 0,
        targets: np.ndarray | None = None,
        table: int = 0,
    ) -> int:
        """Append one frame and flush it; return its index.

        Parameters
        ----------
        t0_s : float
            Time of the frame's first tick, seconds since the session's first tick.
        iq : numpy.ndarray
            Complex samples, shape ``(n_samples,)``; stored as complex64.
        valid : bool
            Whether the acquisition layer trusts the samples.
        status : int, default 0
            :class:`FrameStatus` bit flags, ``0 <= status < 2**32``.
        dropped_samples : int, default 0
            Samples lost in or before this frame (>= 0).
        targets : numpy.ndarray, optional
            1-D structured array whose fields are a subset of ``range_m``,
            ``velocity_mps``, ``azimuth_deg``, ``power_db`` (and optionally ``frame``,
            which is overwritten); absent fields are stored as NaN.
        table : int, default 0
            Table the boards played the frame from (``tables/<table>``; -1 = unknown,
            no block of the frame arrived).

        Returns
        -------
        int
            Index of the frame, which is committed (visible to readers and surviving a
            crash) when this returns.

        Raises
        ------
        RecordingError
            On a closed writer, malformed input (nothing is written then) or an HDF5
            write failure.
        """
        if self._closed:
            raise RecordingError(f"{self.path}: write_frame after close")
        i = self.frames_written
        row = self._check_iq(iq, i)
        rows = self._target_rows(targets, i)
        if isinstance(status, bool) or not 0 <= int(status) < 2**32:
            raise RecordingError(f"{self.path} frame {i}: status {status!r} is not a uint32 bit set")
        if int(dropped_samples) < 0:
            raise RecordingError(f"{self.path} frame {i}: dropped_samples {dropped_samples!r} is negative")
        values = {"t0_s": float(t0_s), "status": int(status), "dropped_samples": int(dropped_samples),
                  "n_targets": rows.size, "table": int(table)}
        try:
            # Phase 1: every per-frame dataset except the commit marker, flushed.
            # Low-level h5py calls: the high-level ds[i] = x costs ~50 us per dataset.
            self._iq.id.set_extent((i + 1, self.n_samples))
            if self._direct_iq:
                # One chunk per frame: write it straight to the file, past the cache.
                self._iq.id.write_direct_chunk((i, 0), row.tobytes())
            else:
                self._iq[i] = row
            for name, appender in self._columns.items():
                buffer = self._buffers[name]
                buffer[0] = values[name]
                appender.append(i, buffer)
            if rows.size:
                self._targets.append(self._n_target_rows, rows)
            self._file.flush()
            # Phase 2: extend the commit marker last; the frame exists once this lands.
            self._buffers["valid"][0] = bool(valid)
            self._valid.append(i, self._buffers["valid"])
            self._valid.flush()
        except (OSError, RuntimeError, ValueError) as exc:
            raise RecordingError(f"{self.path} frame {i}: HDF5 write failed: {exc}") from exc
        self._n_target_rows += rows.size
        self.frames_written = i + 1
        return i

    def write_event(self, *, t_s: float, frame: int, board: str, kind: str, detail: str = "") -> int:
        """Append one fault/recovery event (flushed at once); return its index.

        Raises
        ------
        RecordingError
            On a closed writer or an HDF5 write failure.
        """
        if self._closed:
            raise RecordingError(f"{self.path}: write_event after close")
        row = np.zeros(1, dtype=fmt.EVENT_DTYPE)
        row[0] = (float(t_s), int(frame), board.encode("utf-8", "replace")[:16],
                  kind.encode("utf-8", "replace")[:24], detail.encode("utf-8", "replace")[:200])
        i = self.events_written
        try:
            self._events.append(i, row)
            self._events.flush()
        except (OSError, RuntimeError, ValueError) as exc:
            raise RecordingError(f"{self.path} event {i}: HDF5 write failed: {exc}") from exc
        self.events_written = i + 1
        return i

    def _check_iq(self, iq: np.ndarray, index: int) -> np.ndarray:
        array = np.asarray(iq)
        if not np.iscomplexobj(array):
            raise RecordingError(f"{self.path} frame {index}: iq must be complex, got dtype {array.dtype}")
        if array.shape != (self.n_samples,):
            raise RecordingError(
                f"{self.path} frame {index}: iq has shape {array.shape}, expected ({self.n_samples},) (n_samples)")
        return np.ascontiguousarray(array, dtype=np.complex64)

    def _target_rows(self, targets: np.ndarray | None, index: int) -> np.ndarray:
        if targets is None:
            return np.empty(0, dtype=fmt.TARGET_DTYPE)
        array = np.asarray(targets)
        names = array.dtype.names
        if names is None or array.ndim != 1:
            raise RecordingError(
                f"{self.path} frame {index}: targets must be a 1-D structured array, got dtype {array.dtype} "
                f"shape {array.shape}")
        unknown = sorted(set(names) - set(fmt.TARGET_DTYPE.names))
        if unknown:
            raise RecordingError(
                f"{self.path} frame {index}: unknown target fields {unknown} (allowed: {fmt.TARGET_DTYPE.names})")
        rows = np.empty(array.shape[0], dtype=fmt.TARGET_DTYPE)
        rows["frame"] = index
        for name in fmt.TARGET_FIELDS:
            rows[name] = array[name] if name in names else np.nan
        return rows

    def write_outputs(self, summaries: Mapping[str, Any]) -> None:
        """Record the session outputs' summaries (``{"can": {...}}``) as JSON in ``session/outputs``.

        Summaries longer than ``OUTPUTS_LEN`` bytes are stored without their ``errors`` lists.
        """
        where = f"{self.path} session/outputs"
        text = fmt.to_json(dict(summaries), where=where).encode("utf-8")
        if len(text) > fmt.OUTPUTS_LEN:
            slim = {k: {kk: vv for kk, vv in v.items() if kk != "errors"} if isinstance(v, Mapping) else v
                    for k, v in summaries.items()}
            text = fmt.to_json(slim, where=where).encode("utf-8")
        if len(text) > fmt.OUTPUTS_LEN:
            raise RecordingError(f"{where}: summary of {len(text)} bytes exceeds {fmt.OUTPUTS_LEN}")
        self._outputs[()] = np.bytes_(text)

    # ------------------------------------------------------------------ close
    def close(self) -> None:
        """Record a clean end of session and close the file (idempotent)."""
        self._finish(error=None)

    def close_with_error(self, error: str) -> None:
        """End the session recording why it ended early; ``closed_cleanly`` stays False."""
        self._finish(error=error)

    def _finish(self, error: str | None) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._frames_committed[()] = np.int64(self.frames_written)
            self._closed_utc[()] = np.bytes_(_utc_now().encode("ascii")[: fmt.UTC_LEN])
            if error is not None:
                self._end_error[()] = np.bytes_(error.encode("utf-8", "replace")[: fmt.ERROR_LEN])
            self._file.flush()
            # Written last, so closed_cleanly=True implies the fields above are final.
            if error is None:
                self._closed_cleanly[()] = np.bool_(True)
        except (OSError, RuntimeError) as exc:
            raise RecordingError(f"{self.path}: closing the recording failed: {exc}") from exc
        finally:
            self._file.close()

    @property
    def closed(self) -> bool:
        """True once :meth:`close` has run."""
        return self._closed

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        # An exception ends the session without the clean-close mark, but says why.
        self._finish(None if exc is None else f"{type(exc).__name__}: {exc}")
