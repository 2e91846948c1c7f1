"""Cheap checks of a recording file before HDF5 opens it.

HDF5 in SWMR read mode (which the reader needs for files whose writer was killed or is
still writing) skips its own truncation check, and on a truncated file it then retries
metadata reads for minutes instead of failing. A file whose superblock says it was
closed (no writer flags) but which is shorter than the end-of-file address stored in
that superblock can only be truncated (a copy cut short, a full disk): refuse it at once.
Files still flagged as open by a writer are left to the SWMR reader.
"""
from __future__ import annotations

import os
import struct
from pathlib import Path

from hil.errors import RecordingError

__all__ = ["check_not_truncated"]

_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def check_not_truncated(path: str | os.PathLike[str]) -> None:
    """Raise :class:`RecordingError` if ``path`` is a closed HDF5 file shorter than its stored end.

    Only superblock versions 2 and 3 at offset 0 (what the writer produces) are read;
    anything else passes unchecked (HDF5 reports it).
    """
    p = Path(path)
    try:
        with open(p, "rb") as f:
            head = f.read(64)
        size = p.stat().st_size
    except OSError:
        return  # the reader reports unreadable files itself
    if len(head) < 12 or head[:8] != _SIGNATURE or head[8] not in (2, 3):
        return
    width, flags = head[9], head[11]
    fmt = {4: "<I", 8: "<Q"}.get(width)
    if fmt is None or len(head) < 12 + 3 * width:
        return
    base, = struct.unpack_from(fmt, head, 12)
    eof, = struct.unpack_from(fmt, head, 12 + 2 * width)
    if flags == 0 and base + eof > size:
        raise RecordingError(f"{p}: truncated file: {size} bytes on disk, its HDF5 superblock (closed cleanly) "
                             f"ends at byte {base + eof}")
