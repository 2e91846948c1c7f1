"""Crash-safe writer of a session recording (HDF5, SWMR), a batch of frames at a time.

Every object is created up front, then the file switches to SWMR write mode; from then
on frames are appended in two flushed phases (data, then the ``frames/valid`` commit
marker), so a process killed at any instant leaves a file whose committed frames are
complete. Commits happen at most every ``flush_interval_s`` (a frame waits at most that
long), so a crash loses at most that interval's frames. See ``docs/recording-format.md``
for the layout and the ordering argument.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import h5py
import numpy as np

from hil.errors import RecordingError
from hil.recording import format as fmt
from hil.recording._append import Appender
from hil.recording._metadata import utc_now, write_metadata
from hil.recording._validate import batch_columns, check_batch_iq, check_iq, target_rows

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
#: Columns that are 0 on a good frame: not written while every waiting value is 0 (their
#: rows read as the fill value, 0). t0_s and n_targets are always written.
_ZERO_SKIPPED = frozenset(("status", "dropped_samples", "table"))


_clock = time.monotonic  # when frames were written (commit deadlines); tests control it
_IQ_GROW = 64  # frames/iq rows added ahead per extension (chunks are allocated only when written)




class RecordingWriter:
    """Write one session to one HDF5 file, committing frames at a bounded interval.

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
    flush_interval_s : float, default 0.0
        The longest a frame stays uncommitted (``[recording] flush_interval_s``), i.e. what
        a crash can lose; 0 commits every write (see :meth:`write_frames`).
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
        flush_interval_s: float = 0.0,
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
        if isinstance(flush_interval_s, bool) or not isinstance(flush_interval_s, (int, float)) \
                or not 0.0 <= flush_interval_s < float("inf"):
            raise RecordingError(f"{self.path}: flush_interval_s must be a finite number >= 0 s, "
                                 f"got {flush_interval_s!r}")
        self.flush_interval_s = float(flush_interval_s)
        self.frames_written = 0  #: frames handed to the writer
        self.frames_committed = 0  #: frames a reader (or a crash) sees
        self._pending_valid: list[np.ndarray] = []  # commit markers of frames written, not committed
        # the small columns and target rows of those frames, written by the commit (one write
        # per dataset for every batch waiting instead of one per batch)
        self._pending_columns: list[dict[str, np.ndarray]] = []
        self._pending_rows: list[np.ndarray] = []
        self._pending_since = 0.0
        self._n_target_rows = 0  # target rows handed over
        self._target_rows_on_file = 0  # of which written (the rest wait for the commit)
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
        f = self._file
        write_metadata(f, self.path, self.n_samples, config_toml=config_toml, provenance=provenance, hello=hello,
                       calibration=calibration, schedule=(labels, ticks, schedule_attrs),
                       table_schedules=self._table_schedules, positions_m=positions_m)

        frames = f.create_group("frames")
        n = self.n_samples
        self._iq = frames.create_dataset(
            "iq", shape=(0, n), maxshape=(None, n), dtype=np.complex64, chunks=(1, n),
            compression=compression,
        )
        self._direct_iq = compression is None
        # Extents of the data phase grow ahead (one set_extent per chunk of rows instead of
        # per batch) and are cut to the data at close; frames/valid, the commit marker,
        # always has exactly the committed rows (docs/recording-format.md, "Write order").
        self._iq_appender = Appender(self._iq, grow=_IQ_GROW)
        self._columns = {
            name: Appender(frames.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype,
                                                  chunks=(fmt.FRAME_CHUNK,)), grow=fmt.FRAME_CHUNK)
            for name, dtype in _FRAME_COLUMNS
        }
        self._valid = Appender(frames.create_dataset("valid", shape=(0,), maxshape=(None,), dtype=bool,
                                                      chunks=(fmt.FRAME_CHUNK,), fillvalue=False))
        self._targets = Appender(f.create_dataset("targets", shape=(0,), maxshape=(None,),
                                                   dtype=fmt.TARGET_DTYPE, chunks=(fmt.TARGET_CHUNK,)),
                                 grow=fmt.TARGET_CHUNK)

        self._events = Appender(f.create_dataset("events", shape=(0,), maxshape=(None,),
                                                  dtype=fmt.EVENT_DTYPE, chunks=(fmt.EVENT_CHUNK,)))
        self.events_written = 0
        session = f.create_group("session")
        self._closed_cleanly = session.create_dataset("closed_cleanly", data=np.bool_(False))
        self._frames_committed = session.create_dataset("frames_committed", data=np.int64(0))
        self._closed_utc = session.create_dataset("closed_utc", data=np.bytes_(b""), dtype=f"S{fmt.UTC_LEN}")
        self._end_error = session.create_dataset("end_error", data=np.bytes_(b""), dtype=f"S{fmt.ERROR_LEN}")
        self._outputs = session.create_dataset("outputs", data=np.bytes_(b""), dtype=f"S{fmt.OUTPUTS_LEN}")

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
        """Append one frame; return its index (see :meth:`write_frames`).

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
            Index of the frame. With ``flush_interval_s = 0`` (the default) it is committed
            (visible to readers and surviving a crash) when this returns.

        Raises
        ------
        RecordingError
            On a closed writer, malformed input (nothing is written then) or an HDF5
            write failure.
        """
        if self._closed:
            raise RecordingError(f"{self.path}: write_frame after close")
        array = check_iq(self.path, self.n_samples, iq, self.frames_written)  # (n_samples,); write_frames takes a 2-D batch
        return self.write_frames(t0_s=[t0_s], iq=array[None], valid=[valid], status=[status],
                                 dropped_samples=[dropped_samples], targets=[targets], table=[table])

    def write_frames(
        self,
        *,
        t0_s: Sequence[float] | np.ndarray,
        iq: np.ndarray,
        valid: Sequence[bool] | np.ndarray,
        status: Sequence[int] | np.ndarray | None = None,
        dropped_samples: Sequence[int] | np.ndarray | None = None,
        targets: Sequence[np.ndarray | None] | None = None,
        table: Sequence[int] | np.ndarray | None = None,
        commit: bool = False,
    ) -> int:
        """Append a batch of consecutive frames; return the first index.

        The batch's I/Q (phase 1) is written at once, in one HDF5 write; its small columns
        and target rows wait in memory with its commit markers. Its commit (the waiting
        columns and rows, one write per dataset for every batch waiting, then a flush,
        then the ``frames/valid`` marker, flushed) happens when the oldest uncommitted
        frame has waited ``0.5 * flush_interval_s``, at once with ``flush_interval_s = 0``
        or ``commit=True``, else at a later write, :meth:`commit_due`, :meth:`commit` or
        close (docs/recording-format.md, "Write order and the commit rule").

        Parameters
        ----------
        t0_s, valid, status, dropped_samples : sequences of length ``n_frames``
            Per frame, as for :meth:`write_frame` (``status`` and ``dropped_samples``
            default to 0).
        iq : numpy.ndarray
            Complex samples, shape ``(n_frames, n_samples)``.
        targets : sequence of numpy.ndarray or None, optional
            Each frame's target rows, as for :meth:`write_frame`.
        table : sequence of int, optional
            Each frame's table, as for :meth:`write_frame` (default 0).
        commit : bool, default False
            Commit at once, whatever the deadline: for a caller that knows no later batch
            could share the commit (frames further apart than the deadline), which then
            costs no separate wake-up and runs while HDF5's code is still in the caches.

        Raises
        ------
        RecordingError
            On a closed writer, malformed input (nothing of the batch is written then) or
            an HDF5 write failure.
        """
        if self._closed:
            raise RecordingError(f"{self.path}: write_frames after close")
        first = self.frames_written
        rows_iq = check_batch_iq(self.path, self.n_samples, iq, first)
        n = rows_iq.shape[0]
        columns = batch_columns(self.path, n, first, t0_s, valid, status, dropped_samples, table)
        targets = [None] * n if targets is None else list(targets)
        if len(targets) != n:
            raise RecordingError(f"{self.path} frames {first}..: {len(targets)} target lists for {n} frames")
        rows = [target_rows(self.path, t, first + k) for k, t in enumerate(targets)]
        columns["n_targets"] = np.array([r.size for r in rows], dtype=np.uint32)
        if n == 0:
            return first
        all_rows = rows[0] if n == 1 else np.concatenate(rows)
        try:
            # Phase 1 (data): the I/Q now, one write (low-level h5py calls: the high-level
            # ds[i:j] = x costs ~50 us per dataset); the small columns and the target rows
            # wait in memory for the commit, which writes them before any commit marker.
            if self._direct_iq and n == 1:
                # One chunk per frame: write it straight to the file, past the cache.
                self._iq_appender.reserve(first + 1)
                self._iq.id.write_direct_chunk((first, 0), memoryview(rows_iq).cast("B"))  # no copy
            else:
                self._iq_appender.append(first, rows_iq)
        except (OSError, RuntimeError, ValueError) as exc:
            raise RecordingError(f"{self.path} frames {first}..{first + n - 1}: HDF5 write failed: {exc}") from exc
        self._n_target_rows += all_rows.size
        self.frames_written = first + n
        if not self._pending_valid:
            self._pending_since = _clock()
        self._pending_valid.append(columns.pop("valid"))
        self._pending_columns.append(columns)
        if all_rows.size:
            self._pending_rows.append(all_rows)
        if commit:
            self.commit()
        else:
            self.commit_due()
        return first

    def commit_due(self) -> int:
        """Commit the uncommitted frames if the oldest has waited ``0.5 * flush_interval_s``
        (the session calls this at every batch and at the latest :meth:`commit_wait_s` later,
        so a frame waits at most ``0.75 * flush_interval_s`` plus the thread's wake-up delay:
        the quarter left is the margin that keeps ``flush_interval_s`` true on a busy
        machine); return the committed count."""
        if self._pending_valid and _clock() - self._pending_since >= 0.5 * self.flush_interval_s:
            return self.commit()
        return self.frames_committed

    def commit_wait_s(self) -> float | None:
        """Seconds until the oldest uncommitted frame will have waited ``0.75 *
        flush_interval_s``: the latest the next :meth:`commit_due` may come (<= 0: now);
        ``None`` when every frame written is committed.

        A session that calls :meth:`commit_due` at every batch needs a turn of its own only
        then: frames further apart than half the interval but closer than three quarters
        (the built-in default: 61.5 ms frames, 0.1 s) are committed two at a time, at the
        second one's batch, with no wake-up between frames.
        """
        if not self._pending_valid:
            return None
        return self._pending_since + 0.75 * self.flush_interval_s - _clock()

    def commit(self) -> int:
        """Commit every frame written so far (its waiting columns and target rows, a flush, then
        the ``frames/valid`` marker, flushed).

        Returns
        -------
        int
            The committed frame count (what a reader or a crash sees from now on).
        """
        if not self._pending_valid:
            return self.frames_committed
        first = self.frames_committed
        flags = self._pending_valid[0] if len(self._pending_valid) == 1 else np.concatenate(self._pending_valid)
        try:
            self._write_pending(first)
            self._file.flush()  # phase 1 on the file before any commit marker
            # Phase 2: extend the commit marker last; the frames exist once this lands.
            self._valid.append(first, flags)
            self._valid.flush()
        except (OSError, RuntimeError, ValueError) as exc:
            raise RecordingError(f"{self.path} frames {first}..{first + flags.size - 1}: HDF5 commit failed: "
                                 f"{exc}") from exc
        self._pending_valid.clear()
        self.frames_committed = first + flags.size
        return self.frames_committed

    def _write_pending(self, first: int) -> None:
        """Phase 1's rest for every frame waiting from ``first`` on: the small columns and
        the target rows, one write per dataset. A column whose waiting values are all 0 (a
        good frame's ``status``, ``dropped_samples``, ``table``) is not written: its rows
        exist already (grown ahead) and read as 0, the fill value, until written."""
        batches = self._pending_columns
        for name, _ in _FRAME_COLUMNS:
            values = batches[0][name] if len(batches) == 1 else np.concatenate([b[name] for b in batches])
            if name in _ZERO_SKIPPED and not values.any():
                self._columns[name].reserve(first + values.size)
            else:
                self._columns[name].append(first, values)
        if self._pending_rows:
            rows = self._pending_rows
            all_rows = rows[0] if len(rows) == 1 else np.concatenate(rows)
            self._targets.append(self._target_rows_on_file, all_rows)
            self._target_rows_on_file += all_rows.size
            rows.clear()
        batches.clear()

    def write_event(self, *, t_s: float, frame: int, board: str, kind: str, detail: str = "") -> int:
        """Append one fault/recovery event (flushed at once); return its index.

        Raises
        ------
        RecordingError
            On a closed writer or an HDF5 write failure.
        """
        return self.write_events([{"t_s": t_s, "frame": frame, "board": board, "kind": kind, "detail": detail}])

    def write_events(self, events: Sequence[Mapping[str, Any]]) -> int:
        """Append events (mappings with the keys of :meth:`write_event`) in one write,
        flushed at once; return the index of the first.

        Raises
        ------
        RecordingError
            On a closed writer or an HDF5 write failure.
        """
        if self._closed:
            raise RecordingError(f"{self.path}: write_event after close")
        i = self.events_written
        if not events:
            return i
        rows = np.zeros(len(events), dtype=fmt.EVENT_DTYPE)
        for k, e in enumerate(events):
            rows[k] = (float(e["t_s"]), int(e["frame"]), str(e["board"]).encode("utf-8", "replace")[:16],
                       str(e["kind"]).encode("utf-8", "replace")[:24],
                       str(e.get("detail", "")).encode("utf-8", "replace")[:200])
        try:
            self._events.append(i, rows)
            self._events.flush()
        except (OSError, RuntimeError, ValueError) as exc:
            raise RecordingError(f"{self.path} event {i}: HDF5 write failed: {exc}") from exc
        self.events_written = i + rows.size
        return i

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
            self.commit()
            for appender in (self._iq_appender, *self._columns.values()):  # the rows grown ahead go
                appender.trim(self.frames_written)
            self._targets.trim(self._n_target_rows)
            self._frames_committed[()] = np.int64(self.frames_written)
            self._closed_utc[()] = np.bytes_(utc_now().encode("ascii")[: fmt.UTC_LEN])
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
