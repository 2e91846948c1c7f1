"""Make a crashed session's recording open in every HDF5 reader (``hil recover``).

A writer killed before it closed its file leaves the superblock's "open for write" (SWMR)
status flag set: the project's reader (SWMR read mode) opens the file, but plain
``h5py.File(path)``, h5dump, HDFView and MATLAB refuse it. Clearing that flag in place
needs HDF5's private ``h5clear`` machinery, which h5py does not expose; instead the file
is read in SWMR mode and every object is copied (HDF5's own ``H5Ocopy``, through
``h5py.Group.copy``: data, chunking, extents, attributes) into a fresh file in the same
format (:data:`hil.recording.writer.LIBVER`) that is then closed properly. Nothing is
dropped or changed: uncommitted trailing rows stay beyond ``frames/valid`` exactly as in
the original, and ``session/closed_cleanly`` stays false, so the reader sees the same
committed frames and still reports the unclean end. The one addition is a root attribute
``recovered_utc`` (shown among the provenance).
"""
from __future__ import annotations

import datetime as _dt
import os
from pathlib import Path

import h5py

from hil.errors import RecordingError
from hil.recording import format as fmt
from hil.recording.writer import LIBVER

__all__ = ["needs_recovery", "recover_recording"]


def needs_recovery(path: str | os.PathLike[str]) -> bool:
    """Whether a plain (non-SWMR) HDF5 open of ``path`` is refused, i.e. it was left open for write.

    Raises
    ------
    RecordingError
        If ``path`` is missing or no readable HDF5 file even in SWMR mode.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: recording file not found (or not a regular file)")
    try:
        with h5py.File(path, "r"):
            return False
    except OSError:
        pass
    try:
        with h5py.File(path, "r", swmr=True):
            return True
    except OSError as exc:
        raise RecordingError(f"{path}: not a readable HDF5 file ({exc})") from exc


def recover_recording(path: str | os.PathLike[str], out: str | os.PathLike[str] | None = None, *,
                      in_place: bool = False, overwrite: bool = False) -> Path:
    """Copy a crashed recording into a file every HDF5 reader opens.

    Parameters
    ----------
    path : str or os.PathLike
        The recording left by a killed writer.
    out : str or os.PathLike, optional
        Where to write the recovered file; default ``<stem>.recovered.h5`` beside ``path``.
    in_place : bool, default False
        Replace ``path`` itself (atomically, once the copy is complete) instead.
    overwrite : bool, default False
        Replace an existing ``out``.

    Returns
    -------
    pathlib.Path
        The recovered file (``path`` itself when ``in_place``).

    Raises
    ------
    RecordingError
        If ``path`` is not a radar-hil recording, ``out`` exists (without ``overwrite``)
        or names ``path``, or the copy fails (the original is then untouched).
    """
    src = Path(path)
    if in_place and out is not None:
        raise RecordingError(f"{src}: give either an output path or in_place, not both")
    dest = src if in_place else Path(out) if out is not None else src.with_name(f"{src.stem}.recovered.h5")
    if not in_place:
        if dest.resolve() == src.resolve():
            raise RecordingError(f"{dest}: the output would replace the original; use in_place to do that")
        if dest.exists() and not overwrite:
            raise RecordingError(f"{dest}: output file exists (pass overwrite to replace it)")
    needs_recovery(src)  # missing / unreadable files are refused with their reason
    tmp = dest.with_name(f".{dest.name}.{os.getpid()}.recovering")
    try:
        with h5py.File(src, "r", swmr=True) as f_in:
            if f_in.attrs.get("format") != fmt.FORMAT_NAME:
                raise RecordingError(f"{src}: not a radar-hil recording (format attribute "
                                     f"{f_in.attrs.get('format')!r})")
            with h5py.File(tmp, "w", libver=LIBVER) as f_out:
                for key in f_in.attrs:  # same value, same HDF5 type (fixed/variable strings)
                    f_out.attrs.create(key, f_in.attrs[key], dtype=f_in.attrs.get_id(key).dtype)
                for name in f_in:
                    f_in.copy(f_in[name], f_out, name)
                f_out.attrs["recovered_utc"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        os.replace(tmp, dest)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, RecordingError):
            raise
        raise RecordingError(f"{src}: recovery failed, original left as it was: {exc}") from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return dest
