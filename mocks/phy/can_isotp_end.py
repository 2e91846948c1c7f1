"""CAN stand-in: the board's own python-can bus and can-isotp stack.

The mock board joins the same python-can channel as the host (``virtual`` in tests and on
the mock bench) with the identifiers swapped: the board's ``tx_id`` is the host's ``rx_id``.
It uses can-isotp's own :class:`isotp.CanStack` glue; the host's link
(``drivers.links.can_isotp``) has its own, stricter glue, and mocks may not import drivers,
so the few ISO-TP parameters below deliberately repeat the host's defaults.

CAN FD is the mock bench's setting (``mocks.serve``): on the virtual bus it moves a table
about 8 times faster than classic CAN (64 instead of 8 bytes per frame, same cost per frame).
"""
from __future__ import annotations

import logging
import threading

import can
import isotp

from mocks.phy.base import DevicePacketEnd

log = logging.getLogger(__name__)

_READ_TIMEOUT = 0.02  # s: poll period of the stack's threads; bounds close()
_SEND_TIMEOUT = 5.0  # s: longest send before the board gives the packet up


class CanIsotpDeviceEnd(DevicePacketEnd):
    """The board's side of an ISO-TP link on a python-can bus.

    Parameters
    ----------
    interface, channel : str
        python-can interface and channel shared with the host.
    tx_id, rx_id : int
        Identifiers the board sends on and listens to (the host's rx and tx).
    fd : bool
        CAN FD with 64-byte frames instead of classic CAN with 8-byte frames.
    extended_id : bool
        29-bit identifiers instead of 11-bit.
    max_packet : int
        Largest packet the board sends or accepts, in bytes.

    Attributes
    ----------
    stats : dict of str to int
        ``send_failures`` and one counter per ISO-TP error class seen.
    """

    def __init__(self, *, interface: str = "virtual", channel: str, tx_id: int, rx_id: int,
                 fd: bool = False, extended_id: bool = False, max_packet: int = 8192) -> None:
        self.interface, self.channel = interface, channel
        self.tx_id, self.rx_id, self.fd, self.extended_id = tx_id, rx_id, fd, extended_id
        self.max_packet = max_packet
        self.stats: dict[str, int] = {"send_failures": 0}
        self._lock = threading.Lock()
        self._closed = False
        self._bus = can.Bus(interface=interface, channel=channel, fd=fd)
        mask = 0x1FFFFFFF if extended_id else 0x7FF
        self._bus.set_filters([{"can_id": rx_id, "can_mask": mask, "extended": extended_id}])
        mode = isotp.AddressingMode.Normal_29bits if extended_id else isotp.AddressingMode.Normal_11bits
        params = {  # same as the host's defaults: bench link, no pacing, one burst per message
            "stmin": 0, "blocksize": 0, "can_fd": fd, "tx_data_length": 64 if fd else 8,
            "tx_data_min_length": None if fd else 8, "max_frame_size": max_packet, "blocking_send": True,
        }
        try:
            self._stack = isotp.CanStack(self._bus, address=isotp.Address(mode, txid=tx_id, rxid=rx_id),
                                         error_handler=self._on_error, params=params, read_timeout=_READ_TIMEOUT)
            self._stack.start()
        except BaseException:
            self._bus.shutdown()
            raise

    @property
    def url(self) -> str:
        """The host's link URL for this end (host tx = board rx)."""
        query = f"tx=0x{self.rx_id:X}&rx=0x{self.tx_id:X}"
        if self.fd:
            query += "&fd=1"
        if self.extended_id:
            query += "&ext=1"
        return f"can://{self.interface}/{self.channel}?{query}"

    def send(self, packet: bytes) -> bool:
        """Send one packet to the host; a failed send is logged and counted, not raised
        (returns False then).

        Like a real board's transmit path, a host that is gone or stops answering flow
        control only loses the packet.

        Raises
        ------
        ValueError
            The packet is longer than ``max_packet`` (a mock firmware bug).
        """
        if len(packet) > self.max_packet:
            raise ValueError(f"{self.url}: board packet of {len(packet)} bytes exceeds max_packet {self.max_packet}")
        if self._closed:
            return False
        try:
            self._stack.send(bytes(packet), send_timeout=_SEND_TIMEOUT)
        except isotp.BlockingSendFailure as exc:
            self._count("send_failures")
            log.warning("%s: board could not send %d bytes: %s", self.url, len(packet), exc)
            return False
        return True

    def send_error_frame(self) -> None:
        """Put a CAN error frame on the bus (as a node does that saw a bus error).

        It carries the board's identifier so that identifier filters pass it, as
        SocketCAN's error mask would deliver it to a listening host."""
        if not self._closed:
            self._bus.send(can.Message(arbitration_id=self.tx_id, is_error_frame=True, is_extended_id=self.extended_id,
                                       is_fd=self.fd, data=b""))

    def recv(self, timeout: float) -> bytes | None:
        if self._closed:
            return None
        packet = self._stack.recv(block=True, timeout=timeout)
        return None if packet is None else bytes(packet)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._stack.stop()
            self._bus.shutdown()

    def _on_error(self, exc: Exception) -> None:
        self._count(type(exc).__name__)
        log.warning("%s: board ISO-TP %s: %s", self.url, type(exc).__name__, exc)

    def _count(self, key: str) -> None:
        with self._lock:
            self.stats[key] = self.stats.get(key, 0) + 1
