"""Frames over a link: COBS on byte streams, one frame per packet on packet links."""
from __future__ import annotations

import logging
import threading

from drivers.links.base import ByteLink, PacketLink
from firmware_protocol import Frame, ProtocolError, StreamDecoder, decode_frame, encode_frame, encode_stream
from firmware_protocol.frame import MAX_PAYLOAD, OVERHEAD
from firmware_protocol.stream import DecoderStats

log = logging.getLogger(__name__)


class FrameChannel:
    """Sends and receives :class:`~firmware_protocol.Frame` objects over a link.

    Writes are serialised by a lock so several threads may send. Only one thread should
    call :meth:`recv` (the client's reader).
    """

    def __init__(self, link: ByteLink | PacketLink) -> None:
        self.link = link
        self.stats = DecoderStats()
        self._write_lock = threading.Lock()
        self._warned = False  # the first bad frame has been logged as a warning
        if isinstance(link, ByteLink):
            # stream blocks' payloads as views of the decoded bytes: one copy less per block
            self._decoder: StreamDecoder | None = StreamDecoder(on_error=self._log_error, stream_views=True)
            self.stats = self._decoder.stats
            self.max_payload = MAX_PAYLOAD
        else:
            self._decoder = None
            self.max_payload = min(MAX_PAYLOAD, link.max_packet - OVERHEAD)

    @property
    def url(self) -> str:
        return self.link.url

    def _log_error(self, exc: ProtocolError) -> None:
        # Every bad frame is counted (stats); only the first is worth a warning, a noisy
        # link would otherwise flood the log.
        first, self._warned = not self._warned, True
        log.log(logging.WARNING if first else logging.DEBUG, "%s: discarded a bad frame%s: %s", self.link.url,
                "" if not first else " (further ones are counted, logged at debug level)", exc)

    def send(self, frame: Frame) -> None:
        """Send one frame."""
        with self._write_lock:
            if self._decoder is not None:
                self.link.write(encode_stream(frame))  # type: ignore[union-attr]
            else:
                self.link.send(encode_frame(frame))  # type: ignore[union-attr]

    def sync(self) -> None:
        """On a stream link, send a lone delimiter so the far decoder drops any partial frame."""
        if self._decoder is not None:
            with self._write_lock:
                self.link.write(b"\x00")  # type: ignore[union-attr]

    def recv(self, timeout: float) -> list[Frame]:
        """Frames completed within ``timeout`` seconds (possibly none)."""
        if self._decoder is not None:
            data = self.link.read(timeout)  # type: ignore[union-attr]
            return self._decoder.feed(data) if data else []
        packet = self.link.recv(timeout)  # type: ignore[union-attr]
        if packet is None:
            return []
        self.stats.bytes_in += len(packet)
        try:
            frame = decode_frame(packet)
        except ProtocolError as exc:
            self.stats.count(exc.kind)
            self.stats.discarded_bytes += len(packet)
            self._log_error(exc)
            return []
        self.stats.frames += 1
        return [frame]

    def close(self) -> None:
        self.link.close()
