"""Table upload: TABLE_BEGIN, offset-addressed TABLE_CHUNKs, TABLE_COMMIT with the CRC."""
from __future__ import annotations

import zlib
from typing import Callable

import numpy as np

from drivers.client import Client
from drivers.errors import DeviceError
from firmware_protocol.messages import (
    TableBeginRequest,
    TableChunkRequest,
    TableCommitRequest,
    TableSelectRequest,
)

#: TABLE_CHUNK payload bytes besides the data: table_id u8, offset u32, data length u32.
_CHUNK_OVERHEAD = 9
#: Largest chunk sent even when the link allows more (keeps retries cheap).
MAX_CHUNK = 16384


class TableCapacityError(DeviceError, ValueError):
    """A table does not fit the board's announced capabilities."""


def upload_table(
    client: Client,
    table_id: int,
    entries: np.ndarray,
    *,
    table_kind: int = 0,
    window: int = 4,
    progress: Callable[[int, int], None] | None = None,
) -> int:
    """Upload ``entries`` (a 1-D array of 1-, 2- or 4-byte integers) as table ``table_id``.

    The data is sent little-endian in chunks sized to the link and the board, with up to
    ``window`` chunks in flight; the commit carries the CRC-32 of the whole table, so a
    table corrupted anywhere on the way is refused by the board (:class:`NakError`).

    Returns the CRC-32 of the committed table.

    Raises
    ------
    TableCapacityError
        The table is larger than the board's ``table_capacity`` or ``table_id`` is beyond
        its ``table_slots`` (checked against HELLO before anything is sent).
    """
    arr = np.ascontiguousarray(entries)
    if arr.size == 0:
        raise ValueError(f"table {table_id} is empty: a board table needs at least one entry")
    if arr.ndim != 1 or arr.dtype.kind not in "iu" or arr.dtype.itemsize not in (1, 2, 4):
        raise TypeError(f"table entries must be a 1-D array of 1/2/4-byte integers, got {arr.dtype} {arr.shape}")
    hello = client.hello
    if hello is not None:
        if arr.size > hello.table_capacity:
            raise TableCapacityError(
                f"{client.url}: table {table_id} has {arr.size} entries, board capacity is {hello.table_capacity}"
            )
        if table_id >= hello.table_slots:
            raise TableCapacityError(
                f"{client.url}: table id {table_id} beyond the board's {hello.table_slots} table slots"
            )
    data = arr.astype(arr.dtype.newbyteorder("<"), copy=False).tobytes()
    client.request(
        TableBeginRequest(table_id=table_id, table_kind=table_kind, entry_size=arr.dtype.itemsize, n_entries=arr.size)
    )
    chunk = min(MAX_CHUNK, client.max_payload - _CHUNK_OVERHEAD)
    offsets = range(0, len(data), chunk)

    def bodies():
        for i, off in enumerate(offsets):
            if progress is not None:
                progress(i, len(offsets))
            yield TableChunkRequest(table_id=table_id, offset=off, data=data[off : off + chunk])

    client.request_pipelined(bodies(), window=window)
    crc = zlib.crc32(data)
    client.request(TableCommitRequest(table_id=table_id, crc32=crc))
    return crc


def select_table(client: Client, table_id: int) -> None:
    """Make a committed table the active one."""
    client.request(TableSelectRequest(table_id=table_id))
