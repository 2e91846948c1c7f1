"""Board-specific messages: modulator (0x01xx), RF switch (0x02xx), ADC board (0x03xx).

Tables are uploaded with the core TABLE_* messages; ``TableKind`` says what a table holds.
Every board also answers its ``*_INFO`` request with its capabilities, which the drivers
check before sending anything.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Annotated

from firmware_protocol.schema import F64, U8, U16, U32, Direction, Unit, message

REQ, RSP = Direction.REQUEST, Direction.RESPONSE


class BoardMsgId(IntEnum):
    MOD_INFO = 0x0100
    MOD_CONFIG = 0x0101
    MOD_COUNTER = 0x0102
    SW_INFO = 0x0200
    SW_CONFIG = 0x0201
    ADC_INFO = 0x0300
    ADC_CONFIG = 0x0301
    ADC_TABLE_NEXT = 0x0302


class TableKind(IntEnum):
    """What a table's entries mean (``TABLE_BEGIN.table_kind``)."""

    GENERIC = 0
    DAC_CODES = 1  #: modulator: u16 DAC code per tick
    ELEMENT_PER_TICK = 2  #: RF switch: u8 element index per tick
    ELEMENT_SEGMENTS = 3  #: RF switch: u32 per segment, bits 0-7 element, bits 8-31 tick count
    SAMPLE_MASK = 4  #: ADC: u8 per tick, 1 = open the reception gate and take a sample


class TickSource(IntEnum):
    EXTERNAL = 0  #: the shared trigger/clock line driven by the ADC board (normal)
    INTERNAL = 1  #: the board's own oscillator (stand-alone tests)


# --- modulator -----------------------------------------------------------------------
@message(BoardMsgId.MOD_INFO, "MOD_INFO", REQ)
@dataclass(frozen=True)
class ModInfoRequest:
    """Ask the modulator for its capabilities."""


@message(BoardMsgId.MOD_INFO, "MOD_INFO", RSP)
@dataclass(frozen=True)
class ModInfoResponse:
    dac_bits: Annotated[int, U8] = 16
    max_tick_rate_hz: Annotated[float, F64, Unit("Hz")] = 0.0
    counter_gate_min_s: Annotated[float, F64, Unit("s")] = 0.0
    counter_gate_max_s: Annotated[float, F64, Unit("s")] = 0.0
    counter_prescaler: Annotated[int, U32] = 1  #: VCO frequency is divided by this before counting


@message(BoardMsgId.MOD_CONFIG, "MOD_CONFIG", REQ)
@dataclass(frozen=True)
class ModConfigRequest:
    """Tick source and the DAC code held while no frame plays."""

    tick_source: Annotated[int, U8] = 0
    idle_code: Annotated[int, U16] = 0


@message(BoardMsgId.MOD_CONFIG, "MOD_CONFIG", RSP)
@dataclass(frozen=True)
class ModConfigResponse:
    tick_source: Annotated[int, U8] = 0
    idle_code: Annotated[int, U16] = 0


@message(BoardMsgId.MOD_COUNTER, "MOD_COUNTER", REQ)
@dataclass(frozen=True)
class ModCounterRequest:
    """Hold ``dac_code``, let the VCO settle, count its frequency for ``gate_time_s``."""

    dac_code: Annotated[int, U16] = 0
    gate_time_s: Annotated[float, F64, Unit("s")] = 1e-3


@message(BoardMsgId.MOD_COUNTER, "MOD_COUNTER", RSP)
@dataclass(frozen=True)
class ModCounterResponse:
    dac_code: Annotated[int, U16] = 0
    gate_time_s: Annotated[float, F64, Unit("s")] = 0.0
    counts: Annotated[int, U32] = 0  #: prescaled cycles counted in the gate
    freq_hz: Annotated[float, F64, Unit("Hz")] = 0.0  #: counts * prescaler / gate_time_s


# --- RF switch -----------------------------------------------------------------------
@message(BoardMsgId.SW_INFO, "SW_INFO", REQ)
@dataclass(frozen=True)
class SwInfoRequest:
    """Ask the RF switch for its capabilities."""


@message(BoardMsgId.SW_INFO, "SW_INFO", RSP)
@dataclass(frozen=True)
class SwInfoResponse:
    n_elements: Annotated[int, U8] = 0
    settle_time_s: Annotated[float, F64, Unit("s")] = 0.0  #: after a switch, before the path is stable
    max_tick_rate_hz: Annotated[float, F64, Unit("Hz")] = 0.0
    max_segments: Annotated[int, U32] = 0


@message(BoardMsgId.SW_CONFIG, "SW_CONFIG", REQ)
@dataclass(frozen=True)
class SwConfigRequest:
    tick_source: Annotated[int, U8] = 0
    idle_element: Annotated[int, U8] = 0


@message(BoardMsgId.SW_CONFIG, "SW_CONFIG", RSP)
@dataclass(frozen=True)
class SwConfigResponse:
    tick_source: Annotated[int, U8] = 0
    idle_element: Annotated[int, U8] = 0


# --- ADC board -----------------------------------------------------------------------
@message(BoardMsgId.ADC_INFO, "ADC_INFO", REQ)
@dataclass(frozen=True)
class AdcInfoRequest:
    """Ask the ADC board for its capabilities."""


@message(BoardMsgId.ADC_INFO, "ADC_INFO", RSP)
@dataclass(frozen=True)
class AdcInfoResponse:
    channels: Annotated[int, U8] = 2  #: 2 = complex I/Q
    bits: Annotated[int, U8] = 12
    min_sample_rate_hz: Annotated[float, F64, Unit("Hz")] = 0.0
    max_sample_rate_hz: Annotated[float, F64, Unit("Hz")] = 0.0
    max_block_samples: Annotated[int, U32] = 0
    sample_formats: Annotated[int, U32] = 0  #: bit (1 << SampleFormat) per supported format
    max_ticks_per_frame: Annotated[int, U32] = 0


@message(BoardMsgId.ADC_CONFIG, "ADC_CONFIG", REQ)
@dataclass(frozen=True)
class AdcConfigRequest:
    """Sample clock (= tick rate), gate delay within the tick, frame and block sizes."""

    sample_rate_hz: Annotated[float, F64, Unit("Hz")] = 0.0
    gate_delay_s: Annotated[float, F64, Unit("s")] = 0.0
    ticks_per_frame: Annotated[int, U32] = 0
    frame_interval_s: Annotated[float, F64, Unit("s")] = 0.0  #: start-to-start; >= ticks / rate
    block_samples: Annotated[int, U32] = 1024
    sample_format: Annotated[int, U8] = 1


@message(BoardMsgId.ADC_CONFIG, "ADC_CONFIG", RSP)
@dataclass(frozen=True)
class AdcConfigResponse:
    sample_rate_hz: Annotated[float, F64, Unit("Hz")] = 0.0
    gate_delay_s: Annotated[float, F64, Unit("s")] = 0.0
    ticks_per_frame: Annotated[int, U32] = 0
    frame_interval_s: Annotated[float, F64, Unit("s")] = 0.0
    block_samples: Annotated[int, U32] = 0
    sample_format: Annotated[int, U8] = 0


@message(BoardMsgId.ADC_TABLE_NEXT, "ADC_TABLE_NEXT", REQ)
@dataclass(frozen=True)
class AdcTableNextRequest:
    """During a run: play committed table ``table_id`` from the next frame boundary on.

    The ADC board (clock master) latches the id at the start of the next frame it has not
    begun and drives it on the shared tick line's table-select lines; the followers play
    their committed table of that id on the same frame. No re-arm, no upload: every board
    holds the candidate tables under the same ids (docs/protocol.md 8.1).
    """

    table_id: Annotated[int, U8] = 0


@message(BoardMsgId.ADC_TABLE_NEXT, "ADC_TABLE_NEXT", RSP)
@dataclass(frozen=True)
class AdcTableNextResponse:
    table_id: Annotated[int, U8] = 0
    first_frame: Annotated[int, U32] = 0  #: the earliest frame that can play it (the next not yet begun)
