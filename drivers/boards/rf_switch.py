"""Driver of the RF antenna switch board."""
from __future__ import annotations

import numpy as np

from drivers.boards.base import Board, CapabilityError
from firmware_protocol.boards import SwConfigRequest, SwInfoRequest, SwInfoResponse, TableKind, TickSource
from firmware_protocol.messages import BoardKind


def element_segments(elements: np.ndarray) -> np.ndarray:
    """Run-length segments of a per-tick element array (bits 0-7 element, 8-31 tick count)."""
    elements = np.asarray(elements, dtype=np.int64)
    if elements.size == 0:
        return np.zeros(0, dtype=np.uint32)
    starts = np.flatnonzero(np.r_[True, elements[1:] != elements[:-1]])
    lengths = np.diff(np.r_[starts, elements.size])
    if lengths.max() > 0xFFFFFF:
        raise ValueError(f"a segment of {lengths.max()} ticks exceeds the 24-bit tick count")
    return (elements[starts].astype(np.uint32) | (lengths.astype(np.uint32) << 8)).astype(np.uint32)


class RFSwitch(Board):
    """Selects the receive element per tick from an element table."""

    KIND = BoardKind.RF_SWITCH
    NAME = "RF switch"
    info: SwInfoResponse

    def read_info(self) -> SwInfoResponse:
        return self.client.request(SwInfoRequest())

    @property
    def n_elements(self) -> int:
        return self.info.n_elements

    def configure(self, *, tick_source: TickSource = TickSource.EXTERNAL, idle_element: int = 0) -> None:
        self._limit("idle element", idle_element, 0, self.n_elements - 1)
        self.client.request(SwConfigRequest(tick_source=int(tick_source), idle_element=idle_element))

    def upload_elements(self, table_id: int, elements: np.ndarray, *, tick_rate_hz: float) -> int:
        """Upload the per-tick element selection, as segments when that is shorter."""
        elements = np.asarray(elements)
        if elements.size and (elements.min() < 0 or elements.max() >= self.n_elements):
            bad = int(elements.max() if elements.max() >= self.n_elements else elements.min())
            raise CapabilityError(
                f"RF switch at {self.url}: element {bad} outside 0..{self.n_elements - 1} ({self.n_elements} elements)"
            )
        self._limit("tick rate", tick_rate_hz, 0.0, self.info.max_tick_rate_hz, " Hz")
        segments = element_segments(elements)
        if segments.size * 4 < elements.size and segments.size <= self.info.max_segments:
            return self.upload(table_id, segments, table_kind=TableKind.ELEMENT_SEGMENTS)
        return self.upload(table_id, elements.astype(np.uint8), table_kind=TableKind.ELEMENT_PER_TICK)
