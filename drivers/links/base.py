"""Link abstractions: how bytes reach a board.

There are two shapes of link:

* :class:`ByteLink` — a byte stream (serial tty, USB bulk pipe pair). Frames travel as
  ``COBS(frame) 0x00`` and are cut out again by ``firmware_protocol.StreamDecoder``.
* :class:`PacketLink` — a message link that keeps boundaries (CAN with ISO-TP). One
  protocol frame travels as one packet, without COBS.

Public methods hold the policy (argument checks, closed-state checks, error wrapping);
subclasses implement the protected ``_write``/``_read``/``_send``/``_recv``/``_close`` hooks.
"""
from __future__ import annotations

import abc

from drivers.errors import LinkError


class _LinkBase(abc.ABC):
    """Common state of every link: its URL and whether it is open."""

    #: ``"stream"`` or ``"packet"``
    kind: str = ""
    #: Longest a reader thread should wait in one read or receive: closing the link from
    #: another thread waits that long for the reader, unless :meth:`interrupt` ends its wait.
    max_read_wait_s: float = 0.05

    def __init__(self, url: str) -> None:
        self.url = url
        self._closed = False

    @property
    def closed(self) -> bool:
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise LinkError(f"link {self.url} is closed")

    def interrupt(self) -> None:
        """Make a read or receive waiting in another thread return now, ahead of closing
        (after it the link may be unusable). Links that cannot do it keep their waits short
        (:attr:`max_read_wait_s`); the default does nothing."""

    def close(self) -> None:
        """Close the link; closing twice is harmless."""
        if not self._closed:
            self._closed = True
            self._close()

    @abc.abstractmethod
    def _close(self) -> None: ...

    def __enter__(self):  # noqa: D105
        return self

    def __exit__(self, *exc) -> None:  # noqa: D105
        self.close()

    def __repr__(self) -> str:  # noqa: D105
        state = "closed" if self._closed else "open"
        return f"<{type(self).__name__} {self.url} {state}>"


class ByteLink(_LinkBase):
    """A bidirectional byte stream."""

    kind = "stream"

    def write(self, data: bytes) -> None:
        """Write all of ``data`` or raise :class:`LinkError`."""
        self._check_open()
        if data:
            self._write(bytes(data))

    def read(self, timeout: float) -> bytes:
        """Return the bytes available within ``timeout`` seconds (``b""`` if none came)."""
        self._check_open()
        if timeout < 0:
            raise ValueError(f"timeout must be >= 0 s, got {timeout!r}")
        return self._read(timeout)

    @abc.abstractmethod
    def _write(self, data: bytes) -> None: ...

    @abc.abstractmethod
    def _read(self, timeout: float) -> bytes: ...


class PacketLink(_LinkBase):
    """A link that carries whole packets and keeps their boundaries."""

    kind = "packet"

    #: Largest packet the link can carry, in bytes.
    max_packet: int = 4095

    def send(self, packet: bytes) -> None:
        """Send one packet or raise :class:`LinkError`."""
        self._check_open()
        if len(packet) > self.max_packet:
            raise LinkError(
                f"packet of {len(packet)} bytes exceeds the {self.max_packet}-byte limit of {self.url}"
            )
        self._send(bytes(packet))

    def recv(self, timeout: float) -> bytes | None:
        """Return the next packet received within ``timeout`` seconds, or ``None``."""
        self._check_open()
        if timeout < 0:
            raise ValueError(f"timeout must be >= 0 s, got {timeout!r}")
        return self._recv(timeout)

    @abc.abstractmethod
    def _send(self, packet: bytes) -> None: ...

    @abc.abstractmethod
    def _recv(self, timeout: float) -> bytes | None: ...
