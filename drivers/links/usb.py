"""USB bulk link: a byte stream over a bulk OUT / bulk IN endpoint pair (pyusb).

The device is found with ``usb.core.find`` on the backend passed in (libusb-1.0 when
``backend=None``; a mock backend in tests), configured if the OS has not done it, and its
interface is claimed (a kernel driver bound to it is detached first where the platform
supports that, and re-attached on close).

Transfer boundaries: the short-packet / ZLP rule
-----------------------------------------------
A bulk transfer is a run of packets of ``wMaxPacketSize`` bytes; the receiver knows the
transfer is over when a packet is *short* (fewer than ``wMaxPacketSize`` bytes). A transfer
whose length is an exact multiple of ``wMaxPacketSize`` therefore has no short packet at its
end, and a device waiting for the end of a transfer would sit on the data until more
arrives. So :meth:`UsbLink.write` ends every write whose length is a multiple of
``wMaxPacketSize`` with a zero-length packet (ZLP). Large writes go out as several bulk
transfers whose lengths are whole packets, so the device sees one transfer per
``write`` call.

Reads are one bulk IN transfer into a 16 KiB buffer (a whole number of packets, so a full
packet never overflows it). A read returns what the device sent up to its next short
packet or the buffer's end; a ZLP or a timeout returns ``b""``.

Timeouts are float seconds here and pyusb's integer milliseconds below; they are rounded up
to at least 1 ms because 0 ms means "wait forever" to libusb. Reads are meant for one reader
thread at a time (the receive buffer is reused); writes may come from another thread.
"""
from __future__ import annotations

import errno
import math
from typing import Any

import usb.core
import usb.util

from drivers.errors import DeviceNotFoundError, LinkError, LinkTimeoutError
from drivers.links.base import ByteLink

__all__ = ["UsbLink", "list_usb_devices"]

_READ_BYTES = 65536  # one bulk IN read: large enough for several 16 KiB stream blocks
_WRITE_CHUNK = 64 * 1024
_MAX_TIMEOUT_MS = 2**31 - 1  # libusb takes a C unsigned int; stay within int range too
_LISTED_MAX = 16             # devices named in a "not found" message
_NO_LIBUSB = ("no pyusb backend available: libusb-1.0 is not installed; install the system "
              "package libusb-1.0-0 (Debian/Ubuntu: sudo apt install libusb-1.0-0)")
_HINTS = {
    errno.EACCES: "; permission denied - add a udev rule giving your user access to the device",
    errno.EBUSY: "; the interface is claimed by another program or a kernel driver",
}


def _timeout_ms(seconds: float) -> int:
    """Float seconds -> pyusb milliseconds, rounded up, never 0 (libusb's 'forever')."""
    if seconds * 1000.0 >= _MAX_TIMEOUT_MS:
        return _MAX_TIMEOUT_MS
    return max(1, math.ceil(seconds * 1000.0))


def _vid_pid(vid: int, pid: int) -> str:
    return f"{vid:04x}:{pid:04x}"


def _read_string(dev: usb.core.Device, index: int) -> str | None:
    """String descriptor ``index``, or ``None`` if absent or unreadable (permissions)."""
    try:
        return usb.util.get_string(dev, index)
    except (usb.core.USBError, ValueError):  # ValueError: the device offers no language id
        return None


def _describe(dev: usb.core.Device) -> dict[str, Any]:
    """The identity of ``dev``; reading its strings opens it, so release it afterwards."""
    try:
        return {"vid": dev.idVendor, "pid": dev.idProduct,
                "serial": _read_string(dev, dev.iSerialNumber),
                "manufacturer": _read_string(dev, dev.iManufacturer),
                "product": _read_string(dev, dev.iProduct),
                "bus": dev.bus, "address": dev.address}
    finally:
        usb.util.dispose_resources(dev)


def list_usb_devices(backend: Any = None) -> list[dict[str, Any]]:
    """Describe every USB device on ``backend`` (for ``hil devices``).

    Parameters
    ----------
    backend : usb.backend.IBackend, optional
        The pyusb backend; ``None`` picks libusb-1.0 as ``usb.core.find`` does.

    Returns
    -------
    list of dict
        One dict per device with keys ``vid``, ``pid`` (int), ``serial``, ``manufacturer``,
        ``product`` (str, or ``None`` when unreadable), ``bus`` and ``address`` (int).

    Raises
    ------
    DeviceNotFoundError
        If no pyusb backend is available (libusb-1.0 not installed).
    """
    try:
        devices = list(usb.core.find(find_all=True, backend=backend))
    except usb.core.NoBackendError as exc:
        raise DeviceNotFoundError(_NO_LIBUSB) from exc
    return [_describe(dev) for dev in devices]


def _bulk_endpoint(intf: usb.core.Interface, direction: int) -> usb.core.Endpoint | None:
    def match(ep: usb.core.Endpoint) -> bool:
        return (usb.util.endpoint_direction(ep.bEndpointAddress) == direction
                and usb.util.endpoint_type(ep.bmAttributes) == usb.util.ENDPOINT_TYPE_BULK)

    return usb.util.find_descriptor(intf, custom_match=match)


class UsbLink(ByteLink):
    """A byte stream over a USB device's bulk endpoint pair.

    Parameters
    ----------
    url : str
        The link URL, used in messages (e.g. ``"usb://1209:0001?serial=ADC-7"``).
    vid, pid : int
        Vendor and product ID of the device.
    serial_number : str, optional
        Pick the device whose serial number string is this (several boards of one kind).
    interface : int
        bInterfaceNumber of the interface holding the bulk endpoints.
    backend : usb.backend.IBackend, optional
        The pyusb backend; ``None`` uses libusb-1.0.
    write_timeout : float
        Time limit of each bulk OUT transfer, in seconds.

    Raises
    ------
    DeviceNotFoundError
        No matching device (the message lists what was found), or libusb is missing.
    LinkError
        The device could not be configured or claimed, or lacks bulk endpoints.
    """

    def __init__(self, url: str, *, vid: int, pid: int, serial_number: str | None = None,
                 interface: int = 0, backend: Any = None, write_timeout: float = 1.0) -> None:
        super().__init__(url)
        if not write_timeout > 0:
            raise ValueError(f"write_timeout must be > 0 s, got {write_timeout!r} for {url}")
        self.vid, self.pid, self.serial_number = vid, pid, serial_number
        self.interface = interface
        self.write_timeout = float(write_timeout)
        self._write_ms = _timeout_ms(write_timeout)
        self._reattach = False
        self.stalls_cleared = 0  #: halted IN endpoints cleared (EPIPE on a read)
        self._dev = self._find(backend)
        try:
            self._open()
        except BaseException:
            usb.util.dispose_resources(self._dev)
            raise

    @property
    def max_packet_size(self) -> int:
        """wMaxPacketSize of the bulk OUT endpoint, in bytes."""
        return self._mps_out

    # -- opening -----------------------------------------------------------------------
    def _find(self, backend: Any) -> usb.core.Device:
        want = _vid_pid(self.vid, self.pid)
        serial = self.serial_number

        def match(dev: usb.core.Device) -> bool:
            try:
                return _read_string(dev, dev.iSerialNumber) == serial
            finally:
                usb.util.dispose_resources(dev)  # do not keep non-matching devices open

        try:
            dev = usb.core.find(idVendor=self.vid, idProduct=self.pid, backend=backend,
                                custom_match=None if serial is None else match)
        except usb.core.NoBackendError as exc:
            raise DeviceNotFoundError(f"cannot open {self.url}: {_NO_LIBUSB}") from exc
        if dev is not None:
            return dev
        found = [f"{_vid_pid(d['vid'], d['pid'])} serial {d['serial']!r}"
                 for d in list_usb_devices(backend)]
        listing = ", ".join(found[:_LISTED_MAX]) or "none"
        if len(found) > _LISTED_MAX:
            listing += f" and {len(found) - _LISTED_MAX} more"
        wanted = want if serial is None else f"{want} with serial {serial!r}"
        raise DeviceNotFoundError(f"no USB device {wanted} for {self.url}; found: {listing}")

    def _open(self) -> None:
        dev = self._dev
        cfg = self._configuration()
        intf = usb.util.find_descriptor(cfg, bInterfaceNumber=self.interface)
        if intf is None:
            have = sorted({i.bInterfaceNumber for i in cfg})
            raise LinkError(f"USB device {self.url} has no interface {self.interface} "
                            f"(it has {have})")
        self._detach_kernel_driver()
        try:
            usb.util.claim_interface(dev, self.interface)
        except usb.core.USBError as exc:
            raise self._error(exc, f"claiming interface {self.interface}") from exc
        ep_out = _bulk_endpoint(intf, usb.util.ENDPOINT_OUT)
        ep_in = _bulk_endpoint(intf, usb.util.ENDPOINT_IN)
        if ep_out is None or ep_in is None:
            raise LinkError(f"interface {self.interface} of USB device {self.url} lacks a bulk "
                            f"{'OUT' if ep_out is None else 'IN'} endpoint")
        self._ep_out, self._ep_in = ep_out.bEndpointAddress, ep_in.bEndpointAddress
        self._mps_out = ep_out.wMaxPacketSize & 0x7FF  # bits 11-12 are not the size
        mps_in = ep_in.wMaxPacketSize & 0x7FF
        self._write_chunk = max(1, _WRITE_CHUNK // self._mps_out) * self._mps_out
        self._rx = usb.util.create_buffer(max(1, _READ_BYTES // mps_in) * mps_in)

    def _configuration(self) -> usb.core.Configuration:
        """The active configuration, selecting the first one if the OS has not."""
        try:
            return self._dev.get_active_configuration()
        except usb.core.USBError as exc:
            if exc.errno == errno.ENODEV:
                raise self._error(exc, "reading the configuration") from exc
        try:  # unconfigured (pyusb: 'Configuration not set')
            self._dev.set_configuration()
            return self._dev.get_active_configuration()
        except usb.core.USBError as exc:
            raise self._error(exc, "setting the configuration") from exc

    def _detach_kernel_driver(self) -> None:
        try:
            active = self._dev.is_kernel_driver_active(self.interface)
        except (NotImplementedError, usb.core.USBError):
            return  # not supported here (Windows, macOS): claiming tells if it is busy
        if active:
            try:
                self._dev.detach_kernel_driver(self.interface)
            except usb.core.USBError as exc:
                raise self._error(exc, "detaching the kernel driver") from exc
            self._reattach = True

    # -- errors --------------------------------------------------------------------------
    def _error(self, exc: usb.core.USBError, action: str) -> LinkError:
        code = exc.errno
        ident = _vid_pid(self.vid, self.pid)
        if code == errno.ENODEV:
            msg = f"USB device {self.url} ({ident}) was disconnected (ENODEV) while {action}"
        else:
            name = errno.errorcode.get(code, "?") if code is not None else "none"
            msg = (f"USB {action} on {self.url} ({ident}) failed: {exc.strerror or exc} "
                   f"(errno {code} {name}){_HINTS.get(code, '')}")
        err = LinkError(msg)
        err.errno = code
        return err

    # -- I/O -----------------------------------------------------------------------------
    def _write(self, data: bytes) -> None:
        pos, n = 0, len(data)
        while pos < n:
            pos += self._bulk_write(data[pos:pos + self._write_chunk])
        if n % self._mps_out == 0:  # no short packet ended it: say so with a ZLP
            self._bulk_write(b"")

    def _bulk_write(self, part: bytes) -> int:
        try:
            written = self._dev.write(self._ep_out, part, self._write_ms)
        except usb.core.USBError as exc:
            if isinstance(exc, usb.core.USBTimeoutError) or exc.errno == errno.ETIMEDOUT:
                raise LinkTimeoutError(
                    f"USB bulk write of {len(part)} bytes to {self.url} timed out after "
                    f"{self.write_timeout} s (the device is not reading)") from exc
            raise self._error(exc, "writing") from exc
        if part and written <= 0:  # no progress and no error: do not spin
            raise LinkTimeoutError(f"USB bulk write to {self.url} accepted no bytes "
                                   f"within {self.write_timeout} s")
        return written

    def _read(self, timeout: float) -> bytes:
        try:
            n = self._dev.read(self._ep_in, self._rx, _timeout_ms(timeout))
        except usb.core.USBError as exc:
            if isinstance(exc, usb.core.USBTimeoutError) or exc.errno == errno.ETIMEDOUT:
                return b""
            if exc.errno == errno.EPIPE:  # the device halted the endpoint: clear it, read on
                self.stalls_cleared += 1
                try:
                    self._dev.clear_halt(self._ep_in)
                except usb.core.USBError as again:
                    raise self._error(again, "clearing a halted IN endpoint") from again
                return b""
            raise self._error(exc, "reading") from exc
        return bytes(memoryview(self._rx)[:n])

    def _close(self) -> None:
        dev = self._dev
        try:
            try:
                usb.util.release_interface(dev, self.interface)
            except usb.core.USBError:
                pass  # device gone: the OS drops the claim when the handle closes
            if self._reattach:
                try:
                    dev.attach_kernel_driver(self.interface)
                except (NotImplementedError, usb.core.USBError):
                    pass  # best effort; the driver rebinds on replug anyway
        finally:
            usb.util.dispose_resources(dev)
