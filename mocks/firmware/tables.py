"""Table storage of a mock board: offset-addressed upload, CRC check at commit."""
from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from firmware_protocol.messages import NakCode
from mocks.firmware.nak import NakReply


@dataclass
class CommittedTable:
    """A table the board may play."""

    table_kind: int
    entry_size: int
    data: bytes

    @property
    def n_entries(self) -> int:
        return len(self.data) // self.entry_size

    def as_array(self, dtype: str) -> np.ndarray:
        return np.frombuffer(self.data, dtype=dtype)


class _Upload:
    def __init__(self, table_kind: int, entry_size: int, n_entries: int) -> None:
        self.table_kind = table_kind
        self.entry_size = entry_size
        self.data = bytearray(entry_size * n_entries)
        self.written = np.zeros(len(self.data), dtype=bool)


class TableStore:
    """``slots`` tables of at most ``capacity`` entries of at most 4 bytes."""

    MAX_ENTRY_SIZE = 4

    def __init__(self, *, slots: int, capacity: int) -> None:
        self.slots = slots
        self.capacity = capacity
        self.committed: dict[int, CommittedTable] = {}
        self._uploads: dict[int, _Upload] = {}

    def _check_id(self, table_id: int) -> None:
        if not 0 <= table_id < self.slots:
            raise NakReply(NakCode.NO_SUCH_TABLE, table_id, f"table id {table_id} outside 0..{self.slots - 1}")

    def begin(self, table_id: int, table_kind: int, entry_size: int, n_entries: int) -> int:
        self._check_id(table_id)
        if not 1 <= entry_size <= self.MAX_ENTRY_SIZE:
            raise NakReply(NakCode.OUT_OF_RANGE, self.MAX_ENTRY_SIZE, f"entry size {entry_size} B outside 1..{self.MAX_ENTRY_SIZE}")
        if not 1 <= n_entries <= self.capacity:
            raise NakReply(NakCode.TABLE_OVERFLOW, self.capacity, f"{n_entries} entries requested, capacity is {self.capacity}")
        self._uploads[table_id] = _Upload(table_kind, entry_size, n_entries)
        return entry_size * n_entries

    def chunk(self, table_id: int, offset: int, data: bytes) -> None:
        self._check_id(table_id)
        up = self._uploads.get(table_id)
        if up is None:
            raise NakReply(NakCode.BAD_STATE, table_id, f"TABLE_CHUNK for table {table_id} without TABLE_BEGIN")
        end = offset + len(data)
        if end > len(up.data):
            raise NakReply(
                NakCode.TABLE_OVERFLOW, len(up.data), f"chunk {offset}..{end} runs past the table end ({len(up.data)} B)"
            )
        up.data[offset:end] = data
        up.written[offset:end] = True

    def commit(self, table_id: int, crc32: int, *, check=None) -> CommittedTable:
        """Check the received table against ``crc32`` (and ``check(table_id, table)``), then store it."""
        self._check_id(table_id)
        up = self._uploads.get(table_id)
        if up is None:
            raise NakReply(NakCode.BAD_STATE, table_id, f"TABLE_COMMIT for table {table_id} without TABLE_BEGIN")
        if not up.written.all():
            missing = int(np.argmin(up.written))
            raise NakReply(
                NakCode.TABLE_INCOMPLETE,
                int(up.written.sum()),
                f"table {table_id}: byte {missing} never written ({int(up.written.sum())} of {len(up.data)} B received)",
            )
        crc = zlib.crc32(up.data)
        if crc != crc32:
            del self._uploads[table_id]
            raise NakReply(
                NakCode.TABLE_CRC_MISMATCH, crc, f"table {table_id}: CRC 0x{crc:08x} received, commit says 0x{crc32:08x}"
            )
        table = CommittedTable(up.table_kind, up.entry_size, bytes(up.data))
        del self._uploads[table_id]
        if check is not None:
            check(table_id, table)
        self.committed[table_id] = table
        return table

    def get(self, table_id: int) -> CommittedTable:
        self._check_id(table_id)
        try:
            return self.committed[table_id]
        except KeyError:
            raise NakReply(NakCode.NO_SUCH_TABLE, table_id, f"table {table_id} has not been committed") from None
