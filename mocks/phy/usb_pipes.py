"""Bulk pipes of a mock USB device controller (used by :mod:`mocks.phy.usb_backend`).

Transfer model (what a real device controller does, simplified):

* Host -> device: the device posts receive requests of ``rx_transfer_size`` bytes. A request
  completes, and its bytes become readable by the firmware, when it is full or when a short
  packet (including a zero-length packet) ends the host's transfer. So a host transfer whose
  length is a multiple of ``max_packet`` and that is *not* followed by a ZLP stays invisible
  until more data arrives - as on real hardware.
* Device -> host: each ``device_end.write`` is one transfer (ending with a short packet or
  ZLP). A host read gets at most one transfer, cut to its buffer (to a whole number of
  packets when the buffer holds at least one). ``device_end.write(b"")`` sends a bare ZLP.
* Both directions are bounded FIFOs, and neither loses bytes on the wire: a full FIFO
  NAKs, as USB bulk does. Host -> device: the host's bulk write waits for room and times
  out if the firmware does not read. Device -> host: the firmware's write waits until the
  host has read enough (backpressure: a board streaming faster than the host reads is
  slowed, or - a real-time board - overflows its own sample FIFO and says so). A write is
  dropped and counted only when no host can take it: the device is unplugged, or no host
  has the interface claimed (the host closed its link).
* Timeouts are pyusb's integer milliseconds, and ``0`` means *wait forever* as in libusb.
  Errors are ``usb.core.USBError`` / ``USBTimeoutError`` carrying libusb's error code and
  errno, exactly as pyusb's libusb1 backend raises them.
* Unplugging bumps a *generation* number: transfers of a handle opened in an older
  generation fail with ENODEV, and waiting ones are woken at once.
"""
from __future__ import annotations

import errno
import threading
from collections import deque
from typing import Callable

import usb.core
from usb.backend import libusb1 as _lu

from mocks.phy.base import DeviceByteEnd

_ERRORS = {
    _lu.LIBUSB_ERROR_INVALID_PARAM: ("Invalid parameter", errno.EINVAL),
    _lu.LIBUSB_ERROR_NO_DEVICE: ("No such device (it may have been disconnected)", errno.ENODEV),
    _lu.LIBUSB_ERROR_NOT_FOUND: ("Entity not found", errno.ENOENT),
    _lu.LIBUSB_ERROR_BUSY: ("Resource busy", errno.EBUSY),
    _lu.LIBUSB_ERROR_TIMEOUT: ("Operation timed out", errno.ETIMEDOUT),
    _lu.LIBUSB_ERROR_PIPE: ("Pipe error", errno.EPIPE),
}


def usb_error(code: int) -> usb.core.USBError:
    """The exception pyusb's libusb1 backend raises for libusb return code ``code``."""
    text, err = _ERRORS[code]
    cls = usb.core.USBTimeoutError if code == _lu.LIBUSB_ERROR_TIMEOUT else usb.core.USBError
    return cls(text, code, err)


def ms_to_seconds(timeout_ms: int) -> float | None:
    """pyusb milliseconds -> seconds for ``Condition.wait_for``; 0 is libusb's 'forever'."""
    return None if timeout_ms == 0 else timeout_ms / 1000.0


class BulkInFifo:
    """Device -> host: queued transfers, bounded; a full FIFO makes the writer wait."""

    def __init__(self, capacity: int) -> None:
        self._cond = threading.Condition()
        self._queue: deque[bytes] = deque()
        self._head = 0  # bytes of _queue[0] already served
        self._queued = 0
        self._capacity = capacity
        self._connected, self._generation = True, 0
        self._host_attached = False  # a host has the interface claimed (someone will read)
        self._closed = False
        self.dropped_bytes = 0
        self.dropped_writes = 0
        self.waits = 0  #: writes that had to wait for the host to read (backpressure)

    def reset(self, connected: bool, generation: int) -> None:
        """Discard queued data (unplug, replug, reset) and enter ``generation``."""
        with self._cond:
            self._queue.clear()
            self._head = self._queued = 0
            self._connected, self._generation = connected, generation
            self._cond.notify_all()

    def set_host_attached(self, attached: bool) -> None:
        """A host claimed (True) or released (False) the interface."""
        with self._cond:
            self._host_attached = attached
            self._cond.notify_all()

    def close(self) -> None:
        """The firmware stopped: a write waiting for room gives up."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def wait_empty(self, timeout: float) -> bool:
        """Wait until the host has read every queued byte; False on timeout."""
        with self._cond:
            return self._cond.wait_for(lambda: self._queued == 0 or not self._host_attached, timeout)

    def push(self, data: bytes) -> bool:
        """Queue one transfer from the firmware, waiting while the FIFO is full.

        The write is dropped (and counted) only if no host can take it: unplugged, no
        host attached, or the firmware closed.
        """
        n = len(data)
        with self._cond:
            def room() -> bool:
                return (not self._connected or not self._host_attached or self._closed
                        or self._queued == 0 or self._queued + n <= self._capacity)

            if not room():
                self.waits += 1
                self._cond.wait_for(room)
            if not self._connected or not self._host_attached or self._closed:
                self.dropped_bytes += n
                self.dropped_writes += 1
                return False
            self._queue.append(data)
            self._queued += n
            self._cond.notify_all()
            return True

    def pop(self, limit: int, timeout: float | None, generation: int) -> bytes:
        """Up to ``limit`` bytes of the oldest transfer; raises timeout or ENODEV errors."""
        with self._cond:
            def ready() -> bool:
                return bool(self._queue) or self._generation != generation

            got = self._cond.wait_for(ready, timeout)
            if self._generation != generation or not self._connected:
                raise usb_error(_lu.LIBUSB_ERROR_NO_DEVICE)
            if not got:
                raise usb_error(_lu.LIBUSB_ERROR_TIMEOUT)
            head = self._queue[0]
            chunk = head[self._head:self._head + limit]
            self._head += len(chunk)
            if self._head >= len(head):
                self._queue.popleft()
                self._head = 0
            self._queued -= len(chunk)
            self._cond.notify_all()  # room for a firmware write waiting on a full FIFO
            return chunk


class BulkOutFifo:
    """Host -> device: bytes of completed receive requests, readable by the firmware."""

    def __init__(self, capacity: int, max_packet: int, rx_transfer_size: int) -> None:
        self._cond = threading.Condition()
        self._ready = bytearray()    # bytes of completed device-side receive requests
        self._pending = bytearray()  # bytes of the request still being filled
        self._capacity, self._mps, self._rx_size = capacity, max_packet, rx_transfer_size
        self._connected, self._generation, self._closed = True, 0, False
        self.zlp_count = 0
        self.transfers = 0

    def reset(self, connected: bool, generation: int) -> None:
        """Discard buffered data (unplug, replug, reset) and enter ``generation``."""
        with self._cond:
            self._ready.clear()
            self._pending.clear()
            self._connected, self._generation = connected, generation
            self._cond.notify_all()

    def close(self) -> None:
        """The firmware stopped: its reads return at once from now on."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def host_write(self, data, timeout: float | None, generation: int) -> int:
        """Take one host bulk transfer whole (NAK until it fits); return its length."""
        n = len(data)
        with self._cond:
            def room() -> bool:
                used = len(self._ready) + len(self._pending)
                return self._generation != generation or used == 0 or used + n <= self._capacity

            got = self._cond.wait_for(room, timeout)
            if self._generation != generation or not self._connected:
                raise usb_error(_lu.LIBUSB_ERROR_NO_DEVICE)
            if not got:  # the device kept NAKing: nothing of this transfer was taken
                raise usb_error(_lu.LIBUSB_ERROR_TIMEOUT)
            self._pending += data
            if n % self._mps or n == 0:  # short packet or ZLP: the receive request completes
                self._ready += self._pending
                self._pending.clear()
                self.transfers += 1
                self.zlp_count += n == 0
            elif len(self._pending) >= self._rx_size:  # full receive requests complete too
                cut = len(self._pending) - len(self._pending) % self._rx_size
                self._ready += self._pending[:cut]
                del self._pending[:cut]
                self.transfers += cut // self._rx_size
            self._cond.notify_all()
            return n

    def device_read(self, timeout: float) -> bytes:
        """All completed bytes, waiting up to ``timeout`` s for some; ``b""`` if none."""
        with self._cond:
            self._cond.wait_for(lambda: self._ready or self._closed, timeout)
            data = bytes(self._ready)
            self._ready.clear()
            self._cond.notify_all()  # room for a host write waiting on a full FIFO
            return data


class BulkDeviceEnd(DeviceByteEnd):
    """The firmware's side of a bulk pipe pair.

    Parameters
    ----------
    in_fifo, out_fifo : BulkInFifo, BulkOutFifo
        The device -> host and host -> device pipes.
    on_close : callable
        Called once on :meth:`close` (the device drops off the bus).
    """

    def __init__(self, in_fifo: BulkInFifo, out_fifo: BulkOutFifo,
                 on_close: Callable[[], None]) -> None:
        self._in, self._out, self._on_close = in_fifo, out_fifo, on_close
        self._closed = False

    def write(self, data: bytes) -> bool:
        """Queue one IN transfer for the host, waiting while the FIFO is full; False if no
        host can take it."""
        return not self._closed and self._in.push(bytes(data))

    def read(self, timeout: float) -> bytes:
        """Bytes of the host's completed transfers within ``timeout`` s, ``b""`` if none."""
        return self._out.device_read(timeout)

    def close(self) -> None:
        """Stop the board: it drops off the bus (host I/O fails with ENODEV)."""
        if not self._closed:
            self._closed = True
            self._on_close()
            self._in.close()
            self._out.close()
