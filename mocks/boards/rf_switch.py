"""Mock RF antenna switch: selects a receive element per tick from its element table."""
from __future__ import annotations

from typing import Any

import numpy as np

from firmware_protocol.boards import BoardMsgId, SwConfigResponse, SwInfoResponse, TableKind, TickSource
from firmware_protocol.messages import BoardKind, DeviceState, NakCode
from mocks.firmware.core import MockFirmware
from mocks.firmware.nak import NakReply
from mocks.firmware.tables import CommittedTable


def expand_segments(words: np.ndarray) -> np.ndarray:
    """Per-tick elements from segment words (bits 0-7 element, bits 8-31 tick count)."""
    words = np.asarray(words, dtype=np.uint32)
    return np.repeat((words & 0xFF).astype(np.uint8), (words >> 8).astype(np.int64))


class MockRfSwitch(MockFirmware):
    """The RF switch board: ``n_elements`` receive elements behind one switch tree."""

    MAX_TICK_RATE_HZ = 50e6

    def __init__(self, n_elements: int, *, settle_time_s: float = 50e-9, serial: str = "RFS-0001") -> None:
        super().__init__(board_kind=BoardKind.RF_SWITCH, serial=serial, board_name="mock RF antenna switch")
        self.n_elements = n_elements
        self.settle_time_s = settle_time_s
        self.tick_source = TickSource.EXTERNAL
        self.idle_element = 0
        self.handlers.update({
            BoardMsgId.SW_INFO: self.on_info,
            BoardMsgId.SW_CONFIG: self.on_config,
        })

    def on_info(self, req: Any) -> SwInfoResponse:
        return SwInfoResponse(
            n_elements=self.n_elements, settle_time_s=self.settle_time_s,
            max_tick_rate_hz=self.MAX_TICK_RATE_HZ, max_segments=self.tables.capacity,
        )

    def on_config(self, req: Any) -> SwConfigResponse:
        self._require_idle("SW_CONFIG")
        if req.tick_source not in (TickSource.EXTERNAL, TickSource.INTERNAL):
            raise NakReply(NakCode.OUT_OF_RANGE, 1, f"tick source {req.tick_source} unknown")
        if req.idle_element >= self.n_elements:
            raise NakReply(NakCode.OUT_OF_RANGE, self.n_elements - 1, f"element {req.idle_element} >= {self.n_elements}")
        self.tick_source = TickSource(req.tick_source)
        self.idle_element = req.idle_element
        return SwConfigResponse(tick_source=int(self.tick_source), idle_element=self.idle_element)

    def _elements(self, table: CommittedTable) -> np.ndarray:
        if table.table_kind == TableKind.ELEMENT_PER_TICK and table.entry_size == 1:
            return table.as_array("u1")
        if table.table_kind == TableKind.ELEMENT_SEGMENTS and table.entry_size == 4:
            return expand_segments(table.as_array("<u4"))
        raise NakReply(NakCode.BAD_PAYLOAD, table.table_kind, "switch tables are ELEMENT_PER_TICK (u8) or ELEMENT_SEGMENTS (u32)")

    def on_table_committed(self, table_id: int, table: CommittedTable) -> None:
        elements = self._elements(table)
        if elements.size == 0:
            raise NakReply(NakCode.BAD_PAYLOAD, 0, "element table plays no tick")
        if elements.max() >= self.n_elements:
            raise NakReply(NakCode.OUT_OF_RANGE, self.n_elements - 1, f"element {elements.max()} >= {self.n_elements}")

    def elements_for_frame(self, n_ticks: int, table: int | None = None) -> np.ndarray:
        """Element selected at each tick of the next frame (the table loops).

        ``table``: the id on the tick line (see ``MockModulator.codes_for_frame``).
        """
        if self.state is not DeviceState.ARMED and self.state is not DeviceState.RUNNING:
            return np.full(n_ticks, self.idle_element, dtype=np.uint8)
        entry = self.tables.committed.get(self.selected_table if table is None else table)
        if entry is None:
            self.counters["tick_line_errors"] = self.counters.get("tick_line_errors", 0) + 1
            return np.full(n_ticks, self.idle_element, dtype=np.uint8)
        return np.resize(self._elements(entry), n_ticks).astype(np.uint8)
