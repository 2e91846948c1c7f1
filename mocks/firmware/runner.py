"""Runs a mock firmware on a device-side link end, in a thread of its own."""
from __future__ import annotations

import logging
import threading

from firmware_protocol import Frame, ProtocolError, StreamDecoder, decode_frame, encode_frame, encode_stream
from firmware_protocol.frame import OVERHEAD
from mocks.firmware.core import MockFirmware
from mocks.phy.base import DeviceByteEnd, DevicePacketEnd
from mocks.phy.link_faults import FaultInjector, LinkFaults

log = logging.getLogger(__name__)

_POLL_S = 0.05


class BoardRunner:
    """Connects a :class:`MockFirmware` to a device end and serves requests.

    The firmware's ``transmit`` is wired to the end, so stream blocks and responses share
    one write lock, as they share one wire.
    """

    def __init__(self, firmware: MockFirmware, end: DeviceByteEnd | DevicePacketEnd, *, url: str) -> None:
        self.firmware = firmware
        self.end = end
        self.url = url
        self._write_lock = threading.Lock()
        self._stop = threading.Event()
        self.injector: FaultInjector | None = None
        #: Off the link (a pulled cable on a link without its own unplug): nothing goes either way.
        self.detached = False
        if isinstance(end, DevicePacketEnd):
            firmware.max_payload = min(firmware.max_payload, end.max_packet - OVERHEAD)
            self._decoder: StreamDecoder | None = None
        else:
            self._decoder = StreamDecoder(on_error=self._on_rx_error)
        firmware.transmit = self.transmit
        if hasattr(end, "write_wait_s"):
            firmware.link_wait_s = lambda: self.end.write_wait_s  # type: ignore[union-attr]
        self._thread = threading.Thread(target=self._serve, name=f"mock {firmware.board_name}", daemon=True)

    def wrap_end(self, wrap) -> None:
        """Replace the device end by ``wrap(end)`` (e.g. a :class:`~mocks.phy.faults.FaultyByteEnd`)."""
        with self._write_lock:
            self.end = wrap(self.end)

    def start(self) -> "BoardRunner":
        self._thread.start()
        return self

    def inject_faults(self, faults: LinkFaults) -> FaultInjector:
        """Damage this link's frames as ``faults`` says, from now on (seeded per board)."""
        self.injector = FaultInjector(faults, stream=self._decoder is not None, name=self.firmware.board_name)
        return self.injector

    def transmit(self, frame: Frame) -> None:
        wire = encode_stream(frame) if self._decoder is not None else encode_frame(frame)
        with self._write_lock:
            if self.detached:
                return
            if self.injector is not None:
                self.injector.transmit(wire, self._send, tag=("stream", frame.seq) if frame.is_stream else None,
                                       error_frame=getattr(self.end, "send_error_frame", None))
            else:
                self._send(wire)

    def _send(self, wire: bytes) -> bool | None:
        if self._decoder is not None:
            return self.end.write(wire)  # type: ignore[union-attr]
        return self.end.send(wire)  # type: ignore[union-attr]

    def _on_rx_error(self, exc: ProtocolError) -> None:
        self.firmware.counters["rx_errors"] += 1

    def _receive(self) -> list[Frame]:
        if self._decoder is not None:
            data = self.end.read(_POLL_S)  # type: ignore[union-attr]
            if not data or self.detached:
                return []
            if self.injector is not None:
                data = self._damage_stream(data)
            return self._decoder.feed(data)
        packet = self.end.recv(_POLL_S)  # type: ignore[union-attr]
        if packet is None or self.detached:
            return []
        if self.injector is not None:
            packet = self.injector.receive(packet)
            if packet is None:
                return []
        try:
            return [decode_frame(packet)]
        except ProtocolError as exc:
            self._on_rx_error(exc)
            return []

    def _damage_stream(self, data: bytes) -> bytes:
        """Host bytes through the injector, one delimited frame at a time."""
        out = []
        pieces = data.split(b"\x00")
        for i, piece in enumerate(pieces):
            whole = i < len(pieces) - 1
            if not piece and whole:
                out.append(b"\x00")
                continue
            got = self.injector.receive(piece + b"\x00" if whole else piece, whole=whole)  # type: ignore[union-attr]
            if got is not None:
                out.append(got)
        return b"".join(out)

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                frames = self._receive()
            except OSError as exc:
                if not self._stop.is_set():
                    log.error("%s: device end failed: %s", self.url, exc)
                return
            for frame in frames:
                response = self.firmware.handle_frame(frame)
                if response is not None:
                    self.transmit(response)
                    self.firmware.response_sent(response)

    def stop(self) -> None:
        """Stop serving and close the device end."""
        self._stop.set()
        if self.injector is not None:
            self.injector.close()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self.end.close()
