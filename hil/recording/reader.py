"""Reader of session recordings, including files left behind by a killed writer.

The file is opened in SWMR read mode, which is what lets HDF5 open a file whose writer
died (or is still running). Only *committed* frames are exposed: the committed count is
the length of ``frames/valid`` (the writer extends it last), clamped by the lengths of
the other per-frame datasets; longer datasets and target rows of uncommitted frames are
ignored.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import h5py
import numpy as np

from hil.errors import RecordingError
from hil.recording import format as fmt
from hil.recording.integrity import check_not_truncated


@dataclass(frozen=True)
class RecordedSchedule:
    """The schedule stored in a recording.

    Attributes
    ----------
    labels : dict of str to numpy.ndarray
        Per-sample labels of one frame (``t_s``, ``freq_hz``, ``element``, ...).
    ticks : dict of str to numpy.ndarray
        Per-tick tables (``dac_code``, ``element``, ``sample_mask``, ...).
    attrs : dict of str to Any
        Scalars and descriptions (``tick_period_s``, ``gate_delay_s``, ``waveform``).
    """

    labels: dict[str, np.ndarray] = field(default_factory=dict)
    ticks: dict[str, np.ndarray] = field(default_factory=dict)
    attrs: dict[str, Any] = field(default_factory=dict)


class IQFrames:
    """Lazy view of the committed rows of ``frames/iq``.

    ``view[i]`` reads one frame, ``view[a:b]`` a block, ``numpy.asarray(view)`` (or
    ``view[:]``) all of them; indices past the committed count do not exist.
    """

    def __init__(self, dataset: h5py.Dataset, n_frames: int) -> None:
        self._dataset = dataset
        self._n = n_frames

    def __len__(self) -> int:
        return self._n

    @property
    def shape(self) -> tuple[int, int]:
        """``(n_frames, n_samples)`` of the committed part."""
        return (self._n, int(self._dataset.shape[1]))

    @property
    def dtype(self) -> np.dtype:
        """Always complex64."""
        return self._dataset.dtype

    def __getitem__(self, key: int | slice) -> np.ndarray:
        if isinstance(key, slice):
            rows = range(*key.indices(self._n))
            if not rows:
                return np.empty((0, self.shape[1]), dtype=self.dtype)
            if rows.step == 1:
                return self._dataset[rows.start: rows.stop]
            # h5py wants increasing indices: read the covering block, pick locally.
            low = min(rows)
            return self._dataset[low: max(rows) + 1][np.asarray(rows) - low]
        index = int(key)
        if not -self._n <= index < self._n:
            raise IndexError(f"frame {key} out of range: {self._n} committed frames")
        return self._dataset[index % self._n]

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        data = self[:]
        return data if dtype is None else data.astype(dtype)


class Recording:
    """Read access to one session recording; use :func:`open_recording` or :meth:`open`.

    Attributes
    ----------
    path : pathlib.Path
    attrs : dict
        Every root attribute, decoded.
    config_toml : str
    provenance : dict
        Root attributes other than ``format``, ``format_version`` and ``config_toml``.
    hello : dict of str to dict
        Each board's HELLO reply.
    format_version : int
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise RecordingError(f"{self.path}: recording file not found (or not a regular file)")
        check_not_truncated(self.path)  # SWMR mode would hang on it instead of failing
        try:
            # SWMR read mode opens files whose writer was killed or is still writing.
            self._file = h5py.File(self.path, "r", swmr=True)
        except OSError as exc:
            raise RecordingError(f"{self.path}: not a readable HDF5 file ({exc})") from exc
        try:
            self._check_format()
            self.attrs = fmt.read_attrs(self._file.attrs)
            self.format_version = int(self.attrs["format_version"])
            self.config_toml: str = self.attrs["config_toml"]
            self.provenance = {k: v for k, v in self.attrs.items() if k not in fmt.RESERVED_ROOT_ATTRS}
            hello_attrs = self._file["hello"].attrs
            self.hello: dict[str, dict[str, Any]] = {k: json.loads(v) for k, v in hello_attrs.items()}
            self.refresh()
        except KeyError as exc:
            self._file.close()
            raise RecordingError(f"{self.path}: malformed recording, missing object: {exc}") from exc
        except BaseException:
            self._file.close()
            raise

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> Recording:
        """Open ``path``; same as :func:`open_recording`."""
        return cls(path)

    def _check_format(self) -> None:
        found = self._file.attrs.get("format")
        if isinstance(found, bytes):
            found = found.decode("utf-8", "replace")
        if found != fmt.FORMAT_NAME:
            raise RecordingError(
                f"{self.path}: not a radar-hil recording (root attribute format={found!r}, "
                f"expected {fmt.FORMAT_NAME!r})")
        version = self._file.attrs.get("format_version")
        if isinstance(version, np.generic):
            version = version.item()
        if not isinstance(version, int) or version not in fmt.SUPPORTED_VERSIONS:
            raise RecordingError(
                f"{self.path}: unsupported format_version {version!r} "
                f"(this reader supports {sorted(fmt.SUPPORTED_VERSIONS)})")

    # ------------------------------------------------------------------ frames
    def refresh(self) -> int:
        """Re-read the committed frame count (for a file still being written).

        Returns
        -------
        int
            The number of committed frames.
        """
        frames = self._file["frames"]
        columns = [frames[name] for name in ("valid", "iq", "t0_s", "status", "dropped_samples", "n_targets")]
        columns += [frames["table"]] if "table" in frames else []  # absent in files of before table select
        for ds in columns + [self._file["targets"]]:
            ds.refresh()
        # valid is extended last by the writer: its length is the commit count.
        self.n_frames = min(int(ds.shape[0]) for ds in columns)
        self._cache: dict[str, np.ndarray] = {}
        return self.n_frames

    def _column(self, name: str) -> np.ndarray:
        if name not in self._cache:
            self._cache[name] = self._file["frames"][name][: self.n_frames]
        return self._cache[name]

    @property
    def iq(self) -> IQFrames:
        """Lazy complex64 frames, shape ``(n_frames, n_samples)``."""
        return IQFrames(self._file["frames/iq"], self.n_frames)

    @property
    def n_samples(self) -> int:
        """Samples per frame."""
        return int(self._file["frames/iq"].shape[1])

    @property
    def t0_s(self) -> np.ndarray:
        """Start time of each committed frame, seconds."""
        return self._column("t0_s")

    @property
    def valid(self) -> np.ndarray:
        """Validity flag of each committed frame."""
        return self._column("valid")

    @property
    def status(self) -> np.ndarray:
        """:class:`FrameStatus` bits of each committed frame (uint32)."""
        return self._column("status")

    @property
    def dropped_samples(self) -> np.ndarray:
        """Samples lost in or before each committed frame."""
        return self._column("dropped_samples")

    @property
    def n_targets(self) -> np.ndarray:
        """Number of target rows of each committed frame."""
        return self._column("n_targets")

    @property
    def targets(self) -> np.ndarray:
        """Target rows of the committed frames (structured, :data:`TARGET_DTYPE`)."""
        if "targets" not in self._cache:
            n_rows = int(np.sum(self.n_targets, dtype=np.int64))
            rows = self._file["targets"][:n_rows]
            self._cache["targets"] = rows[rows["frame"] < self.n_frames]
        return self._cache["targets"]

    def targets_of(self, frame: int) -> np.ndarray:
        """Target rows of one committed frame."""
        if not -self.n_frames <= frame < self.n_frames:
            raise IndexError(f"frame {frame} out of range: {self.n_frames} committed frames")
        if "target_stop" not in self._cache:
            self._cache["target_stop"] = np.cumsum(self.n_targets, dtype=np.int64)
        frame %= self.n_frames
        stop = int(self._cache["target_stop"][frame])
        return self.targets[stop - int(self.n_targets[frame]): stop]

    # ------------------------------------------------------------------ static parts
    @property
    def events(self) -> np.ndarray:
        """Fault and recovery events (:data:`~hil.recording.format.EVENT_DTYPE`), oldest first;
        empty for recordings made before events were recorded."""
        if "events" not in self._file:
            return np.zeros(0, dtype=fmt.EVENT_DTYPE)
        ds = self._file["events"]
        ds.refresh()  # the file may still be being written (SWMR)
        return ds[()]

    @property
    def schedule(self) -> RecordedSchedule:
        """Per-sample labels, per-tick tables and schedule attributes."""
        group = self._file["schedule"]
        labels = {k: v[()] for k, v in group.items() if isinstance(v, h5py.Dataset)}
        ticks = {k: v[()] for k, v in group["ticks"].items()}
        return RecordedSchedule(labels=labels, ticks=ticks, attrs=fmt.read_attrs(group.attrs))

    @property
    def table(self) -> np.ndarray:
        """Table each committed frame was played from (int16; -1 = unknown; all 0 in files
        written before per-frame table selection)."""
        if "table" not in self._file["frames"]:
            return np.zeros(self.n_frames, dtype=np.int16)
        return self._column("table")

    @property
    def table_schedules(self) -> list[RecordedSchedule]:
        """The schedules of every table preloaded for per-frame selection (index = table
        id); empty when the session played ``schedule`` only."""
        if "tables" not in self._file:
            return []
        group = self._file["tables"]
        return [self._schedule_group(group[str(k)]) for k in range(len(group))]

    @staticmethod
    def _schedule_group(group: h5py.Group) -> RecordedSchedule:
        labels = {k: v[()] for k, v in group.items() if isinstance(v, h5py.Dataset)}
        ticks = {k: v[()] for k, v in group["ticks"].items()}
        return RecordedSchedule(labels=labels, ticks=ticks, attrs=fmt.read_attrs(group.attrs))

    @property
    def positions_m(self) -> np.ndarray:
        """Receive element positions along the array axis, metres."""
        return self._file["array/positions_m"][()]

    @property
    def calibration(self) -> dict[str, np.ndarray] | None:
        """Calibration tables, or None when the session had none."""
        if "calibration" not in self._file:
            return None
        return {k: v[()] for k, v in self._file["calibration"].items()}

    @property
    def closed_cleanly(self) -> bool:
        """True only if the writer's :meth:`~RecordingWriter.close` completed."""
        ds = self._file["session/closed_cleanly"]
        ds.refresh()
        return bool(ds[()])

    @property
    def session(self) -> dict[str, Any]:
        """End-of-session record: closed_cleanly, frames_committed, closed_utc, end_error."""
        group = self._file["session"]
        out: dict[str, Any] = {}
        for name, ds in group.items():
            ds.refresh()
            value = ds[()]
            out[name] = value.decode("utf-8", "replace") if isinstance(value, bytes) else value.item()
        return out

    @property
    def file_size(self) -> int:
        """Size of the file on disk, bytes."""
        return self.path.stat().st_size

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Close the file (idempotent)."""
        self._file.close()

    def __enter__(self) -> Recording:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def open_recording(path: str | os.PathLike[str]) -> Recording:
    """Open a recording for reading.

    Parameters
    ----------
    path : str or os.PathLike
        A file written by :class:`RecordingWriter`, possibly by a writer that crashed
        or is still running.

    Returns
    -------
    Recording
        Usable as a context manager.

    Raises
    ------
    RecordingError
        If the file is missing, is not HDF5, is not a radar-hil recording, or has an
        unsupported ``format_version``.
    """
    return Recording(path)
