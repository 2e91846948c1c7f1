"""Stream-link framing: ``COBS(frame) 0x00``.

:func:`encode_stream` turns a frame into its wire bytes; :class:`StreamDecoder` cuts frames
out of an arbitrary chunked byte stream. The decoder owns no port: feed it whatever a link
read returned.

Resynchronisation: every frame ends with 0x00 and COBS guarantees no 0x00 inside, so after
garbage, a lost or flipped byte or a truncated frame, at most the bytes up to the next
delimiter are lost. A corrupted frame fails its COBS structure or its CRC and is counted,
never delivered.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from cobs import cobs

from firmware_protocol.errors import FramingError, OversizeError, ProtocolError
from firmware_protocol.frame import MAX_PAYLOAD, OVERHEAD, Frame, decode_frame, encode_frame

DELIMITER = b"\x00"


def cobs_max_encoded(n: int) -> int:
    """Upper bound of the COBS-encoded size of ``n`` bytes (one code byte per 254 bytes)."""
    return n + n // 254 + 1


def encode_stream(frame: Frame) -> bytes:
    """Wire bytes of ``frame`` on a stream link: COBS encoding followed by 0x00."""
    return cobs.encode(encode_frame(frame)) + DELIMITER


@dataclass
class DecoderStats:
    """Counters of a :class:`StreamDecoder` (cumulative since creation)."""

    frames: int = 0
    bytes_in: int = 0
    discarded_bytes: int = 0
    errors: dict[str, int] = field(default_factory=dict)

    @property
    def error_count(self) -> int:
        return sum(self.errors.values())

    def count(self, kind: str) -> None:
        self.errors[kind] = self.errors.get(kind, 0) + 1


class StreamDecoder:
    """Incremental decoder of ``COBS(frame) 0x00`` streams.

    Parameters
    ----------
    max_payload : int
        Largest payload accepted. A frame whose encoded size could exceed it is dropped as
        soon as that is known, without buffering the rest (the decoder skips to the next
        delimiter).
    on_error : callable, optional
        Called with each :class:`ProtocolError` (after it is counted), e.g. to log it.
    stream_views : bool, default False
        Give STREAM frames' payloads as read-only memoryviews of the decoded bytes instead
        of copies (:func:`~firmware_protocol.frame.decode_frame`).

    Examples
    --------
    >>> dec = StreamDecoder()
    >>> wire = encode_stream(Frame(msg_id=2, seq=7, payload=b"hi"))
    >>> [f.seq for f in dec.feed(wire[:3]) + dec.feed(wire[3:])]
    [7]
    """

    def __init__(
        self,
        *,
        max_payload: int = MAX_PAYLOAD,
        on_error: Callable[[ProtocolError], None] | None = None,
        stream_views: bool = False,
    ) -> None:
        self.max_payload = max_payload
        self.stream_views = stream_views
        self.max_encoded = cobs_max_encoded(max_payload + OVERHEAD)
        self.on_error = on_error
        self.stats = DecoderStats()
        self._buf = bytearray()
        self._skipping = False  # inside an oversize frame: drop up to the next delimiter

    @property
    def buffered(self) -> int:
        """Bytes held waiting for a delimiter."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget any partial frame (e.g. after the link was reopened)."""
        self.stats.discarded_bytes += len(self._buf)
        self._buf.clear()
        self._skipping = False

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        """Consume ``data`` and return the complete, valid frames it finished."""
        data = bytes(data)
        self.stats.bytes_in += len(data)
        out: list[Frame] = []
        buf = self._buf
        start = 0
        end = len(data)
        while start < end:
            idx = data.find(0, start)
            if idx < 0:
                self._hold(data, start, end)
                break
            if self._skipping:
                self.stats.discarded_bytes += idx - start
                self._skipping = False
            elif buf:
                buf += data[start:idx]
                chunk = bytes(buf)
                buf.clear()
                self._decode_chunk(chunk, out)
            elif idx > start:
                self._decode_chunk(data[start:idx], out)
            # idx == start with nothing buffered: an empty frame, i.e. a sync delimiter.
            start = idx + 1
        return out

    def _hold(self, data: bytes, start: int, end: int) -> None:
        """Buffer a partial frame, or start skipping it once it is provably oversize."""
        n = end - start
        if self._skipping:
            self.stats.discarded_bytes += n
            return
        if len(self._buf) + n > self.max_encoded:
            self._error(
                OversizeError(
                    f"frame exceeds {self.max_encoded} encoded bytes (max payload {self.max_payload}):"
                    " dropped up to the next delimiter"
                )
            )
            self.stats.discarded_bytes += len(self._buf) + n
            self._buf.clear()
            self._skipping = True
            return
        self._buf += data[start:end]

    def _decode_chunk(self, chunk: bytes, out: list[Frame]) -> None:
        if len(chunk) > self.max_encoded:
            self.stats.discarded_bytes += len(chunk)
            self._error(OversizeError(f"frame of {len(chunk)} encoded bytes exceeds {self.max_encoded}"))
            return
        try:
            raw = cobs.decode(chunk)
        except cobs.DecodeError as exc:
            self.stats.discarded_bytes += len(chunk)
            self._error(FramingError(f"COBS decoding of a {len(chunk)}-byte chunk failed: {exc}"))
            return
        try:
            frame = decode_frame(raw, max_payload=self.max_payload, stream_views=self.stream_views)
        except ProtocolError as exc:
            self.stats.discarded_bytes += len(chunk)
            self._error(exc)
            return
        self.stats.frames += 1
        out.append(frame)

    def _error(self, exc: ProtocolError) -> None:
        self.stats.count(exc.kind)
        if self.on_error is not None:
            self.on_error(exc)
