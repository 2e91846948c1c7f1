"""Driver of the VCO/DAC modulator board."""
from __future__ import annotations

import numpy as np

from drivers.boards.base import Board, CapabilityError
from firmware_protocol.boards import (
    ModConfigRequest,
    ModCounterRequest,
    ModCounterResponse,
    ModInfoRequest,
    ModInfoResponse,
    TableKind,
    TickSource,
)
from firmware_protocol.messages import BoardKind


class Modulator(Board):
    """The DAC driving the VCO: per-tick DAC code tables and a frequency counter."""

    KIND = BoardKind.MODULATOR
    NAME = "modulator"
    info: ModInfoResponse

    def read_info(self) -> ModInfoResponse:
        return self.client.request(ModInfoRequest())

    @property
    def max_code(self) -> int:
        return (1 << self.info.dac_bits) - 1

    def configure(self, *, tick_source: TickSource = TickSource.EXTERNAL, idle_code: int = 0) -> None:
        """Tick source (the ADC's shared clock normally) and the code held between frames."""
        self._limit("idle DAC code", idle_code, 0, self.max_code)
        self.client.request(ModConfigRequest(tick_source=int(tick_source), idle_code=idle_code))

    def upload_codes(self, table_id: int, codes: np.ndarray, *, tick_rate_hz: float) -> int:
        """Upload a per-tick DAC code table; checks the code range and the tick rate first."""
        codes = np.asarray(codes)
        if codes.size and (codes.min() < 0 or codes.max() > self.max_code):
            bad = int(codes.max() if codes.max() > self.max_code else codes.min())
            raise CapabilityError(
                f"modulator at {self.url}: DAC code {bad} outside 0..{self.max_code} ({self.info.dac_bits}-bit DAC)"
            )
        self._limit("tick rate", tick_rate_hz, 0.0, self.info.max_tick_rate_hz, " Hz")
        return self.upload(table_id, codes.astype(np.uint16), table_kind=TableKind.DAC_CODES)

    def read_counter(self, dac_code: int, gate_time_s: float) -> ModCounterResponse:
        """Hold ``dac_code`` and read the VCO frequency with the board's counter."""
        self._limit("DAC code", dac_code, 0, self.max_code)
        self._limit("counter gate time", gate_time_s, self.info.counter_gate_min_s, self.info.counter_gate_max_s, " s")
        # The board waits for the gate; give the request that long on top of the usual timeout.
        return self.client.request(
            ModCounterRequest(dac_code=int(dac_code), gate_time_s=gate_time_s),
            timeout=self.client.timeout + gate_time_s,
        )
