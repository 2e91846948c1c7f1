"""The core messages every board speaks (ids 0x0000-0x00FF).

Id space: 0x0000-0x00FF core, 0x0100-0x01FF modulator, 0x0200-0x02FF RF switch,
0x0300-0x03FF ADC board, 0x0400-0x7FFF reserved, 0x8000-0xFFFF vendor/test.
Fields are appended only; never reorder or retype a field of a released message.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import Annotated

from firmware_protocol.schema import (
    F64,
    U8,
    U16,
    U32,
    U64,
    Bytes,
    Direction,
    Str,
    Unit,
    message,
)

REQ, RSP, STREAM = Direction.REQUEST, Direction.RESPONSE, Direction.STREAM


class MsgId(IntEnum):
    HELLO = 0x0001
    PING = 0x0002
    STATUS = 0x0003
    NAK = 0x0004
    TABLE_BEGIN = 0x0010
    TABLE_CHUNK = 0x0011
    TABLE_COMMIT = 0x0012
    TABLE_SELECT = 0x0013
    ARM = 0x0020
    TRIGGER = 0x0021
    ABORT = 0x0022
    STREAM_BLOCK = 0x0030


class BoardKind(IntEnum):
    """What a board is, as announced in HELLO."""

    UNKNOWN = 0
    MODULATOR = 1
    RF_SWITCH = 2
    ADC = 3


class NakCode(IntEnum):
    """Error codes carried by a NAK."""

    UNKNOWN_MESSAGE = 1  #: msg_id not implemented by this board (detail: the msg_id)
    BAD_PAYLOAD = 2  #: payload does not decode or a table has the wrong kind (detail: 0 or the table kind)
    BAD_STATE = 3  #: not allowed now (detail: the state, or the table id of a table never begun)
    OUT_OF_RANGE = 4  #: a value exceeds a capability (detail: the limit)
    TABLE_CRC_MISMATCH = 5  #: commit CRC differs from the received table (detail: computed CRC)
    TABLE_INCOMPLETE = 6  #: commit before all bytes arrived (detail: bytes received)
    TABLE_OVERFLOW = 7  #: too many entries (detail: capacity in entries) or chunk past the end (detail: table bytes)
    NO_SUCH_TABLE = 8  #: table id not defined or not committed (detail: table id)
    BUSY = 9  #: the board cannot take the request now
    INTERNAL = 10  #: firmware fault
    INCOMPATIBLE = 11  #: protocol version ranges do not overlap (detail: device max version)


class DeviceState(IntEnum):
    IDLE = 0
    ARMED = 1
    RUNNING = 2
    FAULT = 3


class StreamStatus(IntFlag):
    """Status bits of a STREAM_BLOCK."""

    NONE = 0
    OVERFLOW = 0x0001  #: the device's FIFO overflowed before this block (dropped > 0)
    CLIPPING = 0x0002  #: at least one sample of this block hit full scale
    FRAME_START = 0x0004  #: first block of a frame
    FRAME_END = 0x0008  #: last block of a frame


class SampleFormat(IntEnum):
    CI16 = 1  #: int16 I, int16 Q interleaved, little-endian (docs/conventions.md)


# --- HELLO ---------------------------------------------------------------------------
@message(MsgId.HELLO, "HELLO", REQ)
@dataclass(frozen=True)
class HelloRequest:
    """Host opens a session: its protocol version range and its schema hash."""

    proto_min: Annotated[int, U8] = 1
    proto_max: Annotated[int, U8] = 1
    schema_hash: Annotated[int, U64] = 0
    host: Annotated[str, Str] = ""


@message(MsgId.HELLO, "HELLO", RSP)
@dataclass(frozen=True)
class HelloResponse:
    """Board identity and capabilities."""

    proto_min: Annotated[int, U8] = 1
    proto_max: Annotated[int, U8] = 1
    fw_major: Annotated[int, U8] = 0
    fw_minor: Annotated[int, U8] = 0
    fw_patch: Annotated[int, U8] = 0
    board_kind: Annotated[int, U8] = 0
    schema_hash: Annotated[int, U64] = 0
    max_payload: Annotated[int, U16, Unit("B")] = 0
    table_slots: Annotated[int, U8] = 0
    table_capacity: Annotated[int, U32] = 0  #: entries per table
    capabilities: Annotated[int, U32] = 0  #: board-specific capability bits
    serial: Annotated[str, Str] = ""
    board_name: Annotated[str, Str] = ""


# --- PING / STATUS -------------------------------------------------------------------
@message(MsgId.PING, "PING", REQ)
@dataclass(frozen=True)
class PingRequest:
    """Liveness check; the board echoes ``nonce`` and ``data``."""

    nonce: Annotated[int, U32] = 0
    data: Annotated[bytes, Bytes] = b""


@message(MsgId.PING, "PING", RSP)
@dataclass(frozen=True)
class PingResponse:
    nonce: Annotated[int, U32] = 0
    data: Annotated[bytes, Bytes] = b""
    uptime_s: Annotated[float, F64, Unit("s")] = 0.0


@message(MsgId.STATUS, "STATUS", REQ)
@dataclass(frozen=True)
class StatusRequest:
    """Ask for the board's state and counters."""


@message(MsgId.STATUS, "STATUS", RSP)
@dataclass(frozen=True)
class StatusResponse:
    state: Annotated[int, U8] = 0  #: DeviceState
    selected_table: Annotated[int, U8] = 0
    requests: Annotated[int, U32] = 0  #: requests executed
    replays: Annotated[int, U32] = 0  #: repeated sequence numbers answered from the cache
    rx_errors: Annotated[int, U32] = 0  #: frames the board discarded (CRC, framing)
    naks: Annotated[int, U32] = 0
    frames_done: Annotated[int, U32] = 0


@message(MsgId.NAK, "NAK", RSP)
@dataclass(frozen=True)
class Nak:
    """Payload of every error response (flags RESPONSE|ERROR, msg_id of the request)."""

    code: Annotated[int, U16] = 0
    detail: Annotated[int, U32] = 0
    text: Annotated[str, Str] = ""


# --- tables --------------------------------------------------------------------------
@message(MsgId.TABLE_BEGIN, "TABLE_BEGIN", REQ)
@dataclass(frozen=True)
class TableBeginRequest:
    """Start uploading table ``table_id``: ``n_entries`` of ``entry_size`` bytes."""

    table_id: Annotated[int, U8] = 0
    table_kind: Annotated[int, U8] = 0  #: board-defined meaning (e.g. DAC codes)
    entry_size: Annotated[int, U8, Unit("B")] = 0
    n_entries: Annotated[int, U32] = 0


@message(MsgId.TABLE_BEGIN, "TABLE_BEGIN", RSP)
@dataclass(frozen=True)
class TableBeginResponse:
    table_id: Annotated[int, U8] = 0
    n_bytes: Annotated[int, U32, Unit("B")] = 0


@message(MsgId.TABLE_CHUNK, "TABLE_CHUNK", REQ)
@dataclass(frozen=True)
class TableChunkRequest:
    """Write ``data`` at byte ``offset`` of the table being uploaded (idempotent)."""

    table_id: Annotated[int, U8] = 0
    offset: Annotated[int, U32, Unit("B")] = 0
    data: Annotated[bytes, Bytes] = b""


@message(MsgId.TABLE_CHUNK, "TABLE_CHUNK", RSP)
@dataclass(frozen=True)
class TableChunkResponse:
    table_id: Annotated[int, U8] = 0
    offset: Annotated[int, U32, Unit("B")] = 0
    length: Annotated[int, U32, Unit("B")] = 0


@message(MsgId.TABLE_COMMIT, "TABLE_COMMIT", REQ)
@dataclass(frozen=True)
class TableCommitRequest:
    """Finish the upload: the board checks ``crc32`` over the whole table."""

    table_id: Annotated[int, U8] = 0
    crc32: Annotated[int, U32] = 0


@message(MsgId.TABLE_COMMIT, "TABLE_COMMIT", RSP)
@dataclass(frozen=True)
class TableCommitResponse:
    table_id: Annotated[int, U8] = 0
    crc32: Annotated[int, U32] = 0
    n_entries: Annotated[int, U32] = 0


@message(MsgId.TABLE_SELECT, "TABLE_SELECT", REQ)
@dataclass(frozen=True)
class TableSelectRequest:
    """Make committed table ``table_id`` the one played from the next frame on."""

    table_id: Annotated[int, U8] = 0


@message(MsgId.TABLE_SELECT, "TABLE_SELECT", RSP)
@dataclass(frozen=True)
class TableSelectResponse:
    table_id: Annotated[int, U8] = 0


# --- run control ---------------------------------------------------------------------
@message(MsgId.ARM, "ARM", REQ)
@dataclass(frozen=True)
class ArmRequest:
    """Prepare to play the selected table(s) on the next trigger."""

    n_frames: Annotated[int, U32] = 1


@message(MsgId.ARM, "ARM", RSP)
@dataclass(frozen=True)
class ArmResponse:
    state: Annotated[int, U8] = 0


@message(MsgId.TRIGGER, "TRIGGER", REQ)
@dataclass(frozen=True)
class TriggerRequest:
    """Start the armed run (issued to the clock master)."""

    n_frames: Annotated[int, U32] = 1


@message(MsgId.TRIGGER, "TRIGGER", RSP)
@dataclass(frozen=True)
class TriggerResponse:
    state: Annotated[int, U8] = 0
    first_frame: Annotated[int, U32] = 0


@message(MsgId.ABORT, "ABORT", REQ)
@dataclass(frozen=True)
class AbortRequest:
    """Stop any run and return to IDLE."""


@message(MsgId.ABORT, "ABORT", RSP)
@dataclass(frozen=True)
class AbortResponse:
    state: Annotated[int, U8] = 0


# --- streaming -----------------------------------------------------------------------
@message(MsgId.STREAM_BLOCK, "STREAM_BLOCK", STREAM)
@dataclass(frozen=True)
class StreamBlock:
    """A block of samples (flags STREAM; the frame's seq is the low 16 bits of block_counter)."""

    stream_id: Annotated[int, U8] = 0
    sample_format: Annotated[int, U8] = 0  #: SampleFormat
    status: Annotated[int, U16] = 0  #: StreamStatus bits
    sample_count: Annotated[int, U32] = 0
    block_counter: Annotated[int, U32] = 0  #: increments by one per block of this stream
    first_sample_index: Annotated[int, U64] = 0  #: index of the first sample since ARM
    dropped: Annotated[int, U32] = 0  #: samples the device dropped (FIFO overflow) since the previous block
    frame_index: Annotated[int, U32] = 0
    samples: Annotated[bytes, Bytes] = b""
    table_id: Annotated[int, U8] = 0  #: table the frame was played from (the tick line's table id)


def _stream_block_overhead() -> int:
    from firmware_protocol.schema import encode_payload

    return len(encode_payload(StreamBlock()))


#: STREAM_BLOCK payload bytes besides the samples (fixed fields + the samples' length prefix).
STREAM_BLOCK_OVERHEAD = _stream_block_overhead()

#: Offset of ``StreamBlock.status`` (u16, little-endian) in a STREAM_BLOCK payload: after
#: ``stream_id`` and ``sample_format``, one byte each. Fields are only ever appended, so it
#: never moves.
STREAM_BLOCK_STATUS_OFFSET = 2


def stream_block_status(payload: bytes) -> int:
    """``status`` of an encoded STREAM_BLOCK payload without decoding it (0 if too short).

    A glance for a reader thread that must tell a frame's last block (FRAME_END) from the
    others at the cost of two byte reads.
    """
    if len(payload) < STREAM_BLOCK_STATUS_OFFSET + 2:
        return 0
    return payload[STREAM_BLOCK_STATUS_OFFSET] | payload[STREAM_BLOCK_STATUS_OFFSET + 1] << 8
