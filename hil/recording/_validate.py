"""Input checks of :class:`hil.recording.RecordingWriter`'s frame writes (nothing is written
until they pass), and the conversion of each input to its dataset's dtype."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hil.errors import RecordingError
from hil.recording import format as fmt


def check_batch_iq(path: Path, n_samples: int, iq: np.ndarray, first: int) -> np.ndarray:
    """A batch's I/Q, ``(n_frames, n_samples)`` complex, as C-contiguous complex64."""
    array = np.asarray(iq)
    if not np.iscomplexobj(array):
        raise RecordingError(f"{path} frame {first}: iq must be complex, got dtype {array.dtype}")
    if array.ndim != 2 or array.shape[1] != n_samples:
        raise RecordingError(f"{path} frames {first}..: iq has shape {array.shape}, expected "
                             f"(n_frames, {n_samples}) (n_samples)")
    return np.ascontiguousarray(array, dtype=np.complex64)


def batch_columns(path: Path, n: int, first: int, t0_s, valid, status, dropped_samples,
                  table=None) -> dict[str, np.ndarray]:
    """The per-frame columns of a batch in their file dtypes, checked (nothing written)."""
    def column(name: str, values, dtype, default) -> np.ndarray:
        if values is None:
            return np.full(n, default, dtype=dtype)
        raw = np.asarray(values)
        if raw.shape != (n,):
            raise RecordingError(f"{path} frames {first}..: {name} has shape {raw.shape}, expected ({n},)")
        return raw

    status_raw = column("status", status, np.int64, 0)
    if n and status_raw.dtype.kind not in "iu":  # bool, float, object (beyond 64 bits): not a bit set
        raise RecordingError(f"{path} frame {first}: status {status_raw.tolist()!r} is not a uint32 bit set")
    if n and (status_raw.min() < 0 or status_raw.max() >= 2**32):  # (min/max: cheap on the good path)
        bad = int(np.flatnonzero((status_raw < 0) | (status_raw >= 2**32))[0])
        raise RecordingError(f"{path} frame {first + bad}: status {status_raw[bad].item()!r} is not a uint32 bit set")
    dropped = column("dropped_samples", dropped_samples, np.int64, 0)
    if n and dropped.min() < 0:
        bad = int(np.flatnonzero(dropped < 0)[0])
        raise RecordingError(f"{path} frame {first + bad}: dropped_samples {dropped[bad].item()!r} is negative")
    return {
        "t0_s": np.ascontiguousarray(column("t0_s", t0_s, np.float64, 0.0), dtype="<f8"),
        "status": np.ascontiguousarray(status_raw, dtype="<u4"),
        "dropped_samples": np.ascontiguousarray(dropped, dtype="<i8"),
        "valid": np.ascontiguousarray(column("valid", valid, bool, False), dtype=bool),
        "table": np.ascontiguousarray(column("table", table, np.int16, 0), dtype="<i2"),
    }


def check_iq(path: Path, n_samples: int, iq: np.ndarray, index: int) -> np.ndarray:
    """One frame's I/Q, ``(n_samples,)`` complex, as C-contiguous complex64."""
    array = np.asarray(iq)
    if not np.iscomplexobj(array):
        raise RecordingError(f"{path} frame {index}: iq must be complex, got dtype {array.dtype}")
    if array.shape != (n_samples,):
        raise RecordingError(
            f"{path} frame {index}: iq has shape {array.shape}, expected ({n_samples},) (n_samples)")
    return np.ascontiguousarray(array, dtype=np.complex64)


def target_rows(path: Path, targets: np.ndarray | None, index: int) -> np.ndarray:
    """Frame ``index``'s target rows as :data:`fmt.TARGET_DTYPE` (absent fields NaN)."""
    if targets is None:
        return np.empty(0, dtype=fmt.TARGET_DTYPE)
    array = np.asarray(targets)
    if array.dtype == fmt.TARGET_DTYPE and array.ndim == 1:  # the processing's own rows: one copy
        rows = array.astype(fmt.TARGET_DTYPE, copy=True)
        rows["frame"] = index
        return rows
    names = array.dtype.names
    if names is None or array.ndim != 1:
        raise RecordingError(
            f"{path} frame {index}: targets must be a 1-D structured array, got dtype {array.dtype} "
            f"shape {array.shape}")
    unknown = sorted(set(names) - set(fmt.TARGET_DTYPE.names))
    if unknown:
        raise RecordingError(
            f"{path} frame {index}: unknown target fields {unknown} (allowed: {fmt.TARGET_DTYPE.names})")
    rows = np.empty(array.shape[0], dtype=fmt.TARGET_DTYPE)
    rows["frame"] = index
    for name in fmt.TARGET_FIELDS:
        rows[name] = array[name] if name in names else np.nan
    return rows
