"""Protocol client: requests matched to responses by sequence number, streams on the side.

Policy lives here once for every board: timeouts (float seconds), retries, sequence
numbers, NAK translation, the HELLO compatibility check. A background reader thread takes
frames off the link; responses wake the waiting request, stream frames go to a bounded
queue (or a handler).

The stream queue never drops a frame: when it is full the reader waits for the consumer,
so it stops reading the link and the board sees backpressure (a USB device NAKs, a tty
fills), as a host that cannot keep up does on hardware. A real-time board then overflows
its own FIFO and announces the dropped samples; nothing is lost silently on the host.
While the reader waits, responses queued behind the stream frames wait too, so a
consumer must not block on a request while the queue is full; :meth:`Client.discarding_streams`
lets the reader throw stream frames away (counted) while the session tears down.

Retries are safe because a board answers a repeated sequence number from its replay cache
instead of executing the command again (``docs/protocol.md``, "Retries").
"""
from __future__ import annotations

import contextlib
import itertools
from collections import deque
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

from drivers.errors import DeviceError, HandshakeError, LinkError, LinkTimeoutError, NakError
from drivers.framing import FrameChannel
from drivers.stream_queue import StreamQueue
from drivers.links.base import ByteLink, PacketLink
from firmware_protocol import Frame, ProtocolError, decode_body, make_frame, schema_hash
from firmware_protocol.frame import PROTOCOL_VERSION
from firmware_protocol.messages import BoardKind, HelloRequest, HelloResponse, Nak, NakCode
from firmware_protocol.schema import spec_of

log = logging.getLogger(__name__)

#: How long the reader waits per link read at most; bounds how fast close() returns on a
#: link that cannot interrupt a waiting read (the link's ``max_read_wait_s`` may lower it,
#: or raise it when :meth:`~drivers.links.base.ByteLink.interrupt` ends the wait).
_POLL_S = 0.05


@dataclass
class ClientStats:
    requests: int = 0
    retries: int = 0
    timeouts: int = 0
    naks: int = 0
    late_responses: int = 0  #: responses that came after their request gave up
    stream_frames: int = 0
    stream_waits: int = 0  #: times the reader waited for the consumer (backpressure, nothing lost)
    stream_discarded: int = 0  #: stream frames thrown away on purpose (:meth:`Client.discarding_streams`)
    reader_cpu_s: float = 0.0  #: CPU time of the reader thread reading, decoding and dispatching
    link_errors: list[str] = field(default_factory=list)


class PendingRequest:
    """A request in flight: its frame (resent as is on retry) and, once here, the response."""

    __slots__ = ("name", "msg_id", "seq", "frame", "event", "response")

    def __init__(self, name: str, msg_id: int, seq: int, frame: Frame) -> None:
        self.name = name
        self.msg_id = msg_id
        self.seq = seq
        self.frame = frame
        self.event = threading.Event()
        self.response: Frame | None = None


class Client:
    """Talks the protocol to one board over one link.

    Parameters
    ----------
    link : ByteLink or PacketLink
        An open link (see :func:`drivers.links.open_link`). The client owns it from now on.
    timeout : float
        Seconds to wait for each attempt's response.
    retries : int
        Extra attempts after a timeout (same sequence number, so never executed twice).
    stream_handler : callable, optional
        Called in the reader thread with each stream :class:`Frame`. When absent, stream
        frames go to :attr:`streams`.
    stream_queue_size : int
        Bound of :attr:`streams` (a :class:`~drivers.stream_queue.StreamQueue`): a full
        queue makes the reader wait (backpressure), except while a request waits for its
        response.
    """

    def __init__(
        self,
        link: ByteLink | PacketLink,
        *,
        timeout: float = 0.5,
        retries: int = 2,
        stream_handler: Callable[[Frame], None] | None = None,
        stream_queue_size: int = 4096,
        node: int = 0,
    ) -> None:
        if timeout <= 0:
            raise ValueError(f"timeout must be > 0 s, got {timeout!r}")
        if retries < 0:
            raise ValueError(f"retries must be >= 0, got {retries!r}")
        self.channel = FrameChannel(link)
        # an idle reader wakes once per poll: as seldom as close() allows
        self._poll_s = float(getattr(link, "max_read_wait_s", _POLL_S))
        self.timeout = timeout
        self.retries = retries
        self.node = node
        self.stream_handler = stream_handler
        self.streams: StreamQueue[Frame] = StreamQueue(stream_queue_size, lambda: bool(self._pending))
        self.stats = ClientStats()
        self.hello: HelloResponse | None = None
        self._seq = itertools.count(1)
        self._pending: dict[int, PendingRequest] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._discard_streams = 0  # > 0 while discarding_streams() is active
        self._fatal: DeviceError | None = None
        self._reader = threading.Thread(target=self._read_loop, name=f"client-reader {link.url}", daemon=True)
        self._reader.start()

    # ------------------------------------------------------------------ public API
    @property
    def url(self) -> str:
        return self.channel.url

    @property
    def who(self) -> str:
        """The board and its link, for messages: ``mock ADC board (serial ADC-0001) at usb://...``."""
        if self.hello is None:
            return self.url
        return f"{self.hello.board_name or 'board'} (serial {self.hello.serial}) at {self.url}"

    @property
    def max_payload(self) -> int:
        """Largest payload both the link and the board accept (after HELLO)."""
        limit = self.channel.max_payload
        if self.hello is not None and self.hello.max_payload:
            limit = min(limit, self.hello.max_payload)
        return limit

    def connect(
        self,
        *,
        expect_kind: BoardKind | None = None,
        strict_schema: bool = True,
        host: str = "radar-hil",
    ) -> HelloResponse:
        """Exchange HELLO and check that both sides can talk.

        Raises
        ------
        HandshakeError
            The version ranges do not overlap, the schema hashes differ (with
            ``strict_schema``), or the board is not of ``expect_kind``. The message gives both
            sides' values.
        """
        self.channel.sync()
        ours = schema_hash()
        try:
            hello = self.request(
                HelloRequest(proto_min=PROTOCOL_VERSION, proto_max=PROTOCOL_VERSION, schema_hash=ours, host=host)
            )
        except NakError as exc:
            if exc.code == NakCode.INCOMPATIBLE:
                raise HandshakeError(
                    f"{self.url}: board refused protocol version {PROTOCOL_VERSION}: {exc.text}"
                ) from exc
            raise
        if not (hello.proto_min <= PROTOCOL_VERSION <= hello.proto_max):
            raise HandshakeError(
                f"{self.url}: board speaks protocol versions {hello.proto_min}..{hello.proto_max},"
                f" host speaks {PROTOCOL_VERSION}"
            )
        if hello.schema_hash != ours:
            msg = (
                f"{self.url}: schema mismatch: board {hello.board_name or '?'} (serial {hello.serial}, firmware"
                f" {hello.fw_major}.{hello.fw_minor}.{hello.fw_patch}) has schema 0x{hello.schema_hash:016x},"
                f" host has 0x{ours:016x}; update the firmware or the host package"
            )
            if strict_schema:
                raise HandshakeError(msg)
            log.warning("%s (continuing: strict_schema=False)", msg)
        if expect_kind is not None and hello.board_kind != expect_kind:
            raise HandshakeError(
                f"{self.url}: expected a {BoardKind(expect_kind).name} board, found"
                f" {_kind_name(hello.board_kind)} (serial {hello.serial})"
            )
        self.hello = hello
        return hello

    def request(self, body: Any, *, timeout: float | None = None, retries: int | None = None) -> Any:
        """Send a request body and return the decoded response body.

        Raises
        ------
        NakError
            The board answered with a NAK (code, detail and text attached).
        LinkTimeoutError
            No response after all attempts.
        LinkError
            The link failed.
        """
        return self.wait(self.submit(body), timeout=timeout, retries=retries)

    def request_pipelined(self, bodies: Iterable[Any], *, window: int = 4, timeout: float | None = None) -> list[Any]:
        """Send requests keeping up to ``window`` in flight; return their responses in order.

        Used for bulk transfers (table chunks) where a round trip per request would leave
        the link idle. Each request is retried on its own like :meth:`request`.
        """
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window!r}")
        results: list[Any] = []
        in_flight: deque[PendingRequest] = deque()
        try:
            for body in bodies:
                if len(in_flight) >= window:
                    results.append(self.wait(in_flight.popleft(), timeout=timeout))
                in_flight.append(self.submit(body))
            while in_flight:
                results.append(self.wait(in_flight.popleft(), timeout=timeout))
        finally:
            for req in in_flight:
                self._forget(req)
        return results

    def submit(self, body: Any) -> "PendingRequest":
        """Send the first attempt of a request; collect the answer with :meth:`wait`."""
        self._raise_if_dead()
        spec = spec_of(body)
        seq = next(self._seq) & 0xFFFF
        req = PendingRequest(spec.name, spec.msg_id, seq, make_frame(body, seq=seq, node=self.node))
        with self._lock:
            self._pending[seq] = req
        self.streams.wake()  # a reader waiting on a full stream queue must read on for the answer
        self.stats.requests += 1
        try:
            self.channel.send(req.frame)
        except BaseException:
            self._forget(req)
            raise
        return req

    def wait(self, req: "PendingRequest", *, timeout: float | None = None, retries: int | None = None) -> Any:
        """Wait for the response to a submitted request, resending it on timeout."""
        timeout = self.timeout if timeout is None else timeout
        retries = self.retries if retries is None else retries
        try:
            for attempt in range(retries + 1):
                if attempt:
                    self._raise_if_dead()
                    self.stats.retries += 1
                    log.info("%s: %s seq %d: no response, retry %d/%d", self.url, req.name, req.seq, attempt, retries)
                    self.channel.send(req.frame)
                if req.event.wait(timeout):
                    break
            else:
                self._raise_if_dead()
                self.stats.timeouts += 1
                raise LinkTimeoutError(
                    f"{self.who}: no response to {req.name} (seq {req.seq}) after {retries + 1} attempt(s)"
                    f" of {timeout:g} s"
                )
        finally:
            self._forget(req)
        response = req.response
        if response is None:  # woken by a link failure, not by a response
            self._raise_if_dead()
            raise LinkError(f"{self.url}: {req.name} (seq {req.seq}) ended without a response")
        try:
            decoded = decode_body(response)
        except ProtocolError as exc:
            raise DeviceError(f"{self.url}: undecodable response to {req.name} (seq {req.seq}): {exc}") from exc
        if isinstance(decoded, Nak):
            self.stats.naks += 1
            raise NakError(
                f"{self.url}: {req.name} refused: {_nak_name(decoded.code)} (detail {decoded.detail}): {decoded.text}",
                code=decoded.code,
                detail=decoded.detail,
                text=decoded.text,
            )
        return decoded

    def _forget(self, req: "PendingRequest") -> None:
        with self._lock:
            if self._pending.get(req.seq) is req:
                del self._pending[req.seq]

    def close(self) -> None:
        """Stop the reader and close the link."""
        self._stop.set()
        if self._reader.is_alive() and self._reader is not threading.current_thread():
            self.channel.link.interrupt()  # a reader waiting on the link returns now
        self._reader.join(timeout=2.0)
        self.channel.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @contextlib.contextmanager
    def discarding_streams(self):
        """Within this block, stream frames are thrown away (and counted), queued ones too.

        For tearing a run down: the reader keeps reading the link, so responses behind a
        flood of stream frames arrive even though nobody consumes the stream any more.
        """
        with self._lock:
            self._discard_streams += 1
        try:
            self._discard_queued()
            yield self
        finally:
            with self._lock:
                self._discard_streams -= 1
            self._discard_queued()

    def _discard_queued(self) -> None:
        self.stats.stream_discarded += self.streams.clear()

    @property
    def failure(self) -> DeviceError | None:
        """The link error that stopped the reader, if any (the client is unusable then)."""
        return self._fatal

    # ------------------------------------------------------------------ reader
    def _raise_if_dead(self) -> None:
        if self._fatal is not None:
            raise self._fatal

    def _read_loop(self) -> None:
        while not self._stop.is_set():
            t0 = time.thread_time()  # CPU time of this thread only: blocking waits cost nothing
            try:
                for frame in self.channel.recv(self._poll_s):
                    self._dispatch(frame)
            except Exception as exc:  # any failure here ends the reader: make it visible
                if self._stop.is_set():
                    return
                self._die(exc if isinstance(exc, LinkError) else LinkError(
                    f"{self.url}: reader stopped by {type(exc).__name__}: {exc}"))
                return
            self.stats.reader_cpu_s += time.thread_time() - t0

    def _die(self, exc: LinkError) -> None:
        self._fatal = exc
        self.stats.link_errors.append(str(exc))
        log.error("%s: link failed: %s", self.url, exc)
        with self._lock:
            waiting = list(self._pending.values())
        for p in waiting:
            p.event.set()  # wake requests so they see the failure

    def _dispatch(self, frame: Frame) -> None:
        if frame.is_stream:
            self.stats.stream_frames += 1
            if self.stream_handler is not None:
                self.stream_handler(frame)
                return
            self._queue_stream(frame)
            return
        if not frame.is_response:
            log.warning("%s: ignoring a request frame from the device (msg_id 0x%04x)", self.url, frame.msg_id)
            return
        if frame.node != self.node:
            self.stats.late_responses += 1  # a response meant for another node on a shared link
            return
        with self._lock:
            pending = self._pending.get(frame.seq)
        if pending is None or pending.msg_id != frame.msg_id or pending.event.is_set():
            self.stats.late_responses += 1
            return
        pending.response = frame
        pending.event.set()


    def _giving_up(self) -> bool:
        """Whether a reader waiting for room in the stream queue should stop waiting."""
        return self._stop.is_set() or self._discard_streams > 0

    def _queue_stream(self, frame: Frame) -> None:
        """Queue a stream frame, waiting while the queue is full (never dropping it)."""
        if self._discard_streams:
            self.stats.stream_discarded += 1
            return
        outcome = self.streams.put(frame, give_up=self._giving_up)
        if outcome == "waited":
            self.stats.stream_waits += 1
        elif outcome == "gave_up":
            self.stats.stream_discarded += 1


def _kind_name(kind: int) -> str:
    try:
        return BoardKind(kind).name
    except ValueError:
        return f"unknown kind {kind}"


def _nak_name(code: int) -> str:
    try:
        return NakCode(code).name
    except ValueError:
        return f"NAK code {code}"
