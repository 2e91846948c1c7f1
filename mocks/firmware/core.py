"""Mock firmware core shared by every mock board.

It does what the real firmware's protocol layer does: HELLO, PING, STATUS, table storage
with a CRC check at commit, NAK on bad requests, and the replay cache that makes retries
safe (a repeated sequence number with the same request is answered from the cache, the
command is not executed again). Board classes add their own handlers.
"""
from __future__ import annotations

import logging
import threading
import time
import zlib
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Callable

from firmware_protocol import Frame, ProtocolError, decode_body, make_frame, schema_hash
from firmware_protocol.codec import frame_direction, nak_frame
from firmware_protocol.frame import MAX_PAYLOAD, PROTOCOL_VERSION
from firmware_protocol.messages import (
    AbortResponse,
    ArmResponse,
    BoardKind,
    DeviceState,
    HelloResponse,
    MsgId,
    Nak,
    NakCode,
    PingResponse,
    StatusResponse,
    TableBeginResponse,
    TableChunkResponse,
    TableCommitResponse,
    TableSelectResponse,
)
from firmware_protocol.schema import Direction
from mocks.firmware.nak import NakReply
from mocks.firmware.tables import TableStore

log = logging.getLogger(__name__)

Handler = Callable[[Any], Any]


@dataclass
class FirmwareFaults:
    """Behaviour switches used by tests (link-layer faults live in the link stand-ins).

    Attributes
    ----------
    silent : bool
        Receive and execute nothing, answer nothing (a hung board).
    drop_responses : int
        Execute the next N requests but lose their responses (as if on the wire).
    schema_hash : int or None
        Announce this schema hash in HELLO instead of the real one.
    """

    silent: bool = False
    drop_responses: int = 0
    schema_hash: int | None = None


class MockFirmware:
    """Protocol core of a mock board.

    Parameters
    ----------
    board_kind : BoardKind
    serial : str
        Serial number announced in HELLO.
    board_name : str
    table_slots, table_capacity : int
        Table memory: how many tables, and entries per table.
    max_payload : int
        Largest payload the board accepts; the runner lowers it to what the link carries.
    """

    FW_VERSION = (1, 0, 0)
    REPLAY_CACHE = 32

    def __init__(
        self,
        *,
        board_kind: BoardKind = BoardKind.UNKNOWN,
        serial: str = "MOCK0000",
        board_name: str = "mock board",
        table_slots: int = 4,
        table_capacity: int = 65536,
        max_payload: int = MAX_PAYLOAD,
        capabilities: int = 0,
    ) -> None:
        self.board_kind = board_kind
        self.serial = serial
        self.board_name = board_name
        self.max_payload = max_payload
        self.capabilities = capabilities
        self.tables = TableStore(slots=table_slots, capacity=table_capacity)
        self.selected_table = 0
        self.state = DeviceState.IDLE
        self.faults = FirmwareFaults()
        self.executed: dict[int, int] = {}  # msg_id -> times executed (not replayed)
        self.counters = {"requests": 0, "replays": 0, "rx_errors": 0, "naks": 0, "frames_done": 0}
        self.transmit: Callable[[Frame], None] = lambda frame: None  # set by the runner
        #: Total time (s) the link has made transmits wait for the host, if the link's end
        #: measures it (set by the runner); None: not known.
        self.link_wait_s: Callable[[], float] | None = None
        self.lock = threading.RLock()
        self._started = time.monotonic()
        self._replay: OrderedDict[int, tuple[int, int, Frame]] = OrderedDict()
        self.handlers: dict[int, Handler] = {
            MsgId.HELLO: self.on_hello,
            MsgId.PING: self.on_ping,
            MsgId.STATUS: self.on_status,
            MsgId.TABLE_BEGIN: self.on_table_begin,
            MsgId.TABLE_CHUNK: self.on_table_chunk,
            MsgId.TABLE_COMMIT: self.on_table_commit,
            MsgId.TABLE_SELECT: self.on_table_select,
            MsgId.ARM: self.on_arm,
            MsgId.ABORT: self.on_abort,
        }

    # ------------------------------------------------------------------ dispatch
    def handle_frame(self, frame: Frame) -> Frame | None:
        """Execute (or replay) one received frame and return the response to send, if any."""
        if self.faults.silent:
            return None
        if frame_direction(frame) is not Direction.REQUEST:
            self.counters["rx_errors"] += 1
            return None
        with self.lock:
            key = zlib.crc32(frame.payload)
            if frame.msg_id == MsgId.HELLO:
                self._replay.clear()  # a new session: old sequence numbers mean nothing
            cached = self._replay.get(frame.seq)
            if cached is not None and cached[0] == frame.msg_id and cached[1] == key:
                self.counters["replays"] += 1
                response: Frame | None = cached[2]
            else:
                response = self._execute(frame)
                self._replay[frame.seq] = (frame.msg_id, key, response)
                self._replay.move_to_end(frame.seq)
                while len(self._replay) > self.REPLAY_CACHE:
                    self._replay.popitem(last=False)
            if self.faults.drop_responses > 0:
                self.faults.drop_responses -= 1
                return None
            return response

    def _execute(self, frame: Frame) -> Frame:
        self.counters["requests"] += 1
        handler = self.handlers.get(frame.msg_id)
        try:
            if handler is None:
                raise NakReply(NakCode.UNKNOWN_MESSAGE, frame.msg_id, f"msg_id 0x{frame.msg_id:04x} not implemented by {self.board_name}")
            if len(frame.payload) > self.max_payload:
                raise NakReply(NakCode.OUT_OF_RANGE, self.max_payload, f"payload of {len(frame.payload)} B exceeds {self.max_payload} B")
            try:
                body = decode_body(frame)
            except ProtocolError as exc:
                raise NakReply(NakCode.BAD_PAYLOAD, 0, str(exc)) from None
            self.executed[frame.msg_id] = self.executed.get(frame.msg_id, 0) + 1
            reply = handler(body)
            return make_frame(reply, seq=frame.seq, node=frame.node)
        except NakReply as nak:
            self.counters["naks"] += 1
            log.debug("%s NAK %s: %s", self.board_name, nak.code, nak.text)
            return nak_frame(frame, Nak(code=nak.code, detail=nak.detail & 0xFFFFFFFF, text=nak.text))
        except Exception as exc:  # a firmware bug must not take the board off the link
            self.counters["naks"] += 1
            log.exception("%s: handler of msg_id 0x%04x failed", self.board_name, frame.msg_id)
            text = f"internal error in msg_id 0x{frame.msg_id:04x} handler: {type(exc).__name__}: {exc}"
            return nak_frame(frame, Nak(code=int(NakCode.INTERNAL), detail=frame.msg_id, text=text[:500]))

    def response_sent(self, frame: Frame) -> None:
        """Called by the runner once a response has gone out (boards that must answer
        before they act, like the ADC's TRIGGER, override it)."""

    def send_stream(self, body: Any, *, seq: int) -> None:
        """Send an unsolicited stream body to the host."""
        self.transmit(make_frame(body, seq=seq))

    # ------------------------------------------------------------------ core handlers
    def on_hello(self, req: Any) -> HelloResponse:
        if not (req.proto_min <= PROTOCOL_VERSION <= req.proto_max):
            raise NakReply(
                NakCode.INCOMPATIBLE, PROTOCOL_VERSION,
                f"board speaks protocol {PROTOCOL_VERSION}, host offers {req.proto_min}..{req.proto_max}",
            )
        major, minor, patch = self.FW_VERSION
        announced = self.faults.schema_hash if self.faults.schema_hash is not None else schema_hash()
        return HelloResponse(
            proto_min=PROTOCOL_VERSION, proto_max=PROTOCOL_VERSION,
            fw_major=major, fw_minor=minor, fw_patch=patch,
            board_kind=int(self.board_kind), schema_hash=announced,
            max_payload=self.max_payload, table_slots=self.tables.slots,
            table_capacity=self.tables.capacity, capabilities=self.capabilities,
            serial=self.serial, board_name=self.board_name,
        )

    def on_ping(self, req: Any) -> PingResponse:
        return PingResponse(nonce=req.nonce, data=req.data, uptime_s=time.monotonic() - self._started)

    def on_status(self, req: Any) -> StatusResponse:
        c = self.counters
        return StatusResponse(
            state=int(self.state), selected_table=self.selected_table, requests=c["requests"],
            replays=c["replays"], rx_errors=c["rx_errors"], naks=c["naks"], frames_done=c["frames_done"],
        )

    def _require_idle(self, what: str) -> None:
        if self.state not in (DeviceState.IDLE, DeviceState.FAULT):
            raise NakReply(NakCode.BAD_STATE, int(self.state), f"{what} not allowed while {self.state.name}")

    def on_table_begin(self, req: Any) -> TableBeginResponse:
        self._require_idle("TABLE_BEGIN")
        n = self.tables.begin(req.table_id, req.table_kind, req.entry_size, req.n_entries)
        return TableBeginResponse(table_id=req.table_id, n_bytes=n)

    def on_table_chunk(self, req: Any) -> TableChunkResponse:
        self._require_idle("TABLE_CHUNK")
        self.tables.chunk(req.table_id, req.offset, req.data)
        return TableChunkResponse(table_id=req.table_id, offset=req.offset, length=len(req.data))

    def on_table_commit(self, req: Any) -> TableCommitResponse:
        self._require_idle("TABLE_COMMIT")
        # The board checks the table before it replaces the committed one: a refused
        # table leaves the previous table of that slot in place.
        table = self.tables.commit(req.table_id, req.crc32, check=self.on_table_committed)
        return TableCommitResponse(table_id=req.table_id, crc32=req.crc32, n_entries=table.n_entries)

    def on_table_committed(self, table_id: int, table: Any) -> None:
        """Hook for boards that check a table's kind and size before it is stored (raise NakReply)."""

    def on_table_select(self, req: Any) -> TableSelectResponse:
        self._require_idle("TABLE_SELECT")
        self.tables.get(req.table_id)
        self.selected_table = req.table_id
        return TableSelectResponse(table_id=req.table_id)

    def on_arm(self, req: Any) -> ArmResponse:
        """Follower boards: play the selected committed table from the next tick line frame."""
        self._require_idle("ARM")
        self.tables.get(self.selected_table)
        self.state = DeviceState.ARMED
        return ArmResponse(state=int(self.state))

    def on_abort(self, req: Any) -> AbortResponse:
        self.state = DeviceState.IDLE
        return AbortResponse(state=int(self.state))
