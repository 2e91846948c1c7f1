"""Device-side ends of the physical-layer stand-ins.

A mock board's firmware sees its link through one of these two interfaces, mirroring
``drivers.links.base``: a byte stream (the far side of a pty, the device side of a USB
bulk pipe pair) or a packet end (the board's own ISO-TP stack on the CAN bus).
"""
from __future__ import annotations

import abc


class DeviceByteEnd(abc.ABC):
    """The board's side of a byte-stream link."""

    kind = "stream"

    @abc.abstractmethod
    def write(self, data: bytes) -> bool | None:
        """Send bytes to the host; False if nobody took them (the host is gone)."""

    @abc.abstractmethod
    def read(self, timeout: float) -> bytes:
        """Bytes from the host within ``timeout`` seconds, ``b""`` if none."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the stand-in's resources."""


class DevicePacketEnd(abc.ABC):
    """The board's side of a packet link."""

    kind = "packet"
    max_packet: int = 4095

    @abc.abstractmethod
    def send(self, packet: bytes) -> bool | None:
        """Send one packet to the host; False if it did not get through."""

    @abc.abstractmethod
    def recv(self, timeout: float) -> bytes | None:
        """Next packet from the host within ``timeout`` seconds, or ``None``."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the stand-in's resources."""
