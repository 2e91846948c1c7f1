"""Mock VCO/DAC modulator: plays a DAC-code table on the shared tick, counts the VCO."""
from __future__ import annotations

from typing import Any

import numpy as np

from firmware_protocol.boards import (
    BoardMsgId,
    ModConfigResponse,
    ModCounterResponse,
    ModInfoResponse,
    TableKind,
    TickSource,
)
from firmware_protocol.messages import BoardKind, DeviceState, NakCode
from mocks.firmware.core import MockFirmware
from mocks.firmware.nak import NakReply
from mocks.firmware.tables import CommittedTable
from mocks.rf.vco import VcoModel


class MockModulator(MockFirmware):
    """The modulator board: DAC driving the VCO, and a frequency counter on the VCO output."""

    MAX_TICK_RATE_HZ = 50e6
    COUNTER_GATE_S = (1e-4, 1.0)

    def __init__(self, vco: VcoModel, *, seed: int = 1, serial: str = "MOD-0001") -> None:
        super().__init__(board_kind=BoardKind.MODULATOR, serial=serial, board_name="mock VCO/DAC modulator")
        self.vco = vco
        self.tick_source = TickSource.EXTERNAL
        self.idle_code = 0
        self._rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0x4D4F44,)))
        self.handlers.update({
            BoardMsgId.MOD_INFO: self.on_info,
            BoardMsgId.MOD_CONFIG: self.on_config,
            BoardMsgId.MOD_COUNTER: self.on_counter,
        })

    def on_info(self, req: Any) -> ModInfoResponse:
        lo, hi = self.COUNTER_GATE_S
        return ModInfoResponse(
            dac_bits=self.vco.dac_bits, max_tick_rate_hz=self.MAX_TICK_RATE_HZ,
            counter_gate_min_s=lo, counter_gate_max_s=hi, counter_prescaler=self.vco.counter_prescaler,
        )

    def on_config(self, req: Any) -> ModConfigResponse:
        self._require_idle("MOD_CONFIG")
        if req.tick_source not in (TickSource.EXTERNAL, TickSource.INTERNAL):
            raise NakReply(NakCode.OUT_OF_RANGE, 1, f"tick source {req.tick_source} unknown")
        if req.idle_code > self.vco.max_code:
            raise NakReply(NakCode.OUT_OF_RANGE, self.vco.max_code, f"idle code {req.idle_code} > {self.vco.max_code}")
        self.tick_source = TickSource(req.tick_source)
        self.idle_code = req.idle_code
        return ModConfigResponse(tick_source=int(self.tick_source), idle_code=self.idle_code)

    def on_counter(self, req: Any) -> ModCounterResponse:
        self._require_idle("MOD_COUNTER")
        lo, hi = self.COUNTER_GATE_S
        if not lo <= req.gate_time_s <= hi:
            raise NakReply(NakCode.OUT_OF_RANGE, 0, f"gate time {req.gate_time_s:g} s outside {lo:g}..{hi:g} s")
        if req.dac_code > self.vco.max_code:
            raise NakReply(NakCode.OUT_OF_RANGE, self.vco.max_code, f"DAC code {req.dac_code} > {self.vco.max_code}")
        reading = self.vco.counter_reading(req.dac_code, req.gate_time_s, self._rng)
        counts = int(round(reading * req.gate_time_s / self.vco.counter_prescaler))
        return ModCounterResponse(dac_code=req.dac_code, gate_time_s=req.gate_time_s, counts=counts, freq_hz=reading)

    def on_table_committed(self, table_id: int, table: CommittedTable) -> None:
        if table.table_kind != TableKind.DAC_CODES or table.entry_size != 2:
            raise NakReply(NakCode.BAD_PAYLOAD, table.table_kind, "modulator tables hold u16 DAC codes (kind DAC_CODES)")
        codes = table.as_array("<u2")
        if codes.max(initial=0) > self.vco.max_code:
            raise NakReply(NakCode.OUT_OF_RANGE, self.vco.max_code, f"DAC code {codes.max()} > {self.vco.max_code}")

    def codes_for_frame(self, n_ticks: int, table: int | None = None) -> np.ndarray:
        """DAC codes the board plays in the next frame of ``n_ticks`` (the table loops).

        ``table``: the id the clock master drives on the tick line for this frame
        (ADC_TABLE_NEXT), None = the board's own selected table. An id the board holds no
        committed table for plays the idle code and counts ``tick_line_errors``.
        """
        if self.state is not DeviceState.ARMED and self.state is not DeviceState.RUNNING:
            return np.full(n_ticks, self.idle_code, dtype=np.uint16)
        entry = self.tables.committed.get(self.selected_table if table is None else table)
        if entry is None:
            self.counters["tick_line_errors"] = self.counters.get("tick_line_errors", 0) + 1
            return np.full(n_ticks, self.idle_code, dtype=np.uint16)
        codes = entry.as_array("<u2")
        return np.resize(codes, n_ticks).astype(np.uint16)
