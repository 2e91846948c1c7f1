"""A pyusb backend that presents mock USB boards: the stand-in for libusb.

The driver opens a USB link exactly as on hardware (``usb.core.find(backend=...)``, set the
configuration, claim the interface, bulk transfers); only the backend object differs. Each
:class:`MockUsbDevice` is a vendor-class device with one configuration, one interface and a
bulk endpoint pair (``0x01`` OUT, ``0x81`` IN). The board's firmware sees the pipe pair
through :attr:`MockUsbDevice.device_end`.

The transfer model (ZLPs, FIFO bounds, timeouts, errors) is described in
:mod:`mocks.phy.usb_pipes`.
"""
from __future__ import annotations

import itertools
import struct
import threading
from dataclasses import dataclass
from typing import Iterable

import usb.backend
import usb.util
from usb.backend import libusb1 as _lu

from mocks.phy.base import DeviceByteEnd
from mocks.phy.usb_pipes import (BulkDeviceEnd, BulkInFifo, BulkOutFifo, ms_to_seconds,
                                 usb_error)

EP_OUT = 0x01
EP_IN = 0x81
_LANGID_EN_US = 0x0409
_CONFIG_VALUE = 1
#: Legal bulk wMaxPacketSize -> the bus speed that implies it (USB 2.0 5.8.3, USB 3.x 9.6.6).
_BULK_SPEED = {8: usb.util.SPEED_FULL, 16: usb.util.SPEED_FULL, 32: usb.util.SPEED_FULL,
               64: usb.util.SPEED_FULL, 512: usb.util.SPEED_HIGH, 1024: usb.util.SPEED_SUPER}
_addresses = itertools.count()


def _next_address() -> int:
    return 2 + next(_addresses) % 126  # 1 is the root hub; addresses are 7 bits


# Descriptor layouts in wire order (USB 2.0 tables 9-8, 9-10, 9-12, 9-13): struct format
# and field names, which are also the attribute names pyusb reads.
_DEVICE = ("<BBHBBBBHHHBBBB", "bLength bDescriptorType bcdUSB bDeviceClass bDeviceSubClass "
           "bDeviceProtocol bMaxPacketSize0 idVendor idProduct bcdDevice iManufacturer iProduct "
           "iSerialNumber bNumConfigurations")
_CONFIG = ("<BBHBBBBB", "bLength bDescriptorType wTotalLength bNumInterfaces "
           "bConfigurationValue iConfiguration bmAttributes bMaxPower")
_INTERFACE = ("<9B", "bLength bDescriptorType bInterfaceNumber bAlternateSetting bNumEndpoints "
              "bInterfaceClass bInterfaceSubClass bInterfaceProtocol iInterface")
_ENDPOINT = ("<BBBBHB", "bLength bDescriptorType bEndpointAddress bmAttributes wMaxPacketSize "
             "bInterval")


class _Descriptor:
    """A descriptor as a backend hands it to pyusb: wire fields and extras as attributes."""

    def __init__(self, layout: tuple[str, str], *values: int, **extra: object) -> None:
        self._layout = layout
        for name, value in zip(layout[1].split(), values, strict=True):
            setattr(self, name, value)
        for name, value in extra.items():
            setattr(self, name, value)

    def pack(self) -> bytes:
        fmt, names = self._layout
        return struct.pack(fmt, *(getattr(self, name) for name in names.split()))


@dataclass(eq=False)
class _Handle:
    device: MockUsbDevice
    generation: int
    closed: bool = False


class MockUsbDevice:
    """One mock USB board: descriptors, host-side state and the firmware's byte end.

    Parameters
    ----------
    vid, pid : int
        Vendor and product IDs (0..0xFFFF).
    serial_number, manufacturer, product : str
        String descriptors 3, 1 and 2 (US English).
    max_packet : int
        Bulk wMaxPacketSize: 8..64 (full speed), 512 (high speed) or 1024 (super speed).
    bus, address : int
        Bus number and device address; ``address=None`` picks a fresh one.
    configured : bool
        Whether the OS already selected configuration 1 at enumeration (Linux does).
    rx_transfer_size : int
        Size of the device's OUT receive requests, a multiple of ``max_packet``.
    buffer_bytes : int
        Capacity of each direction's FIFO.

    Attributes
    ----------
    device_end : DeviceByteEnd
        What the mock firmware reads (bytes from the host) and writes (bytes to the host).
    claim_log : list of (str, int)
        ``("claim" | "release", interface)`` in the order the host asked for them.
    configuration : int
        The active bConfigurationValue (0 = unconfigured); read it, do not set it.
    connected : bool
        False between :meth:`unplug` and :meth:`replug`; read it, do not set it.
    """

    def __init__(self, *, vid: int, pid: int, serial_number: str, manufacturer: str = "radar-hil",
                 product: str = "mock board", max_packet: int = 512, bus: int = 1,
                 address: int | None = None, configured: bool = True,
                 rx_transfer_size: int = 4096, buffer_bytes: int = 4 * 2**20) -> None:
        for name, value in (("vid", vid), ("pid", pid)):
            if not 0 <= value <= 0xFFFF:
                raise ValueError(f"{name} must be in 0..0xFFFF, got {value!r}")
        if max_packet not in _BULK_SPEED:
            raise ValueError(f"max_packet must be one of {sorted(_BULK_SPEED)}, got {max_packet!r}")
        if rx_transfer_size <= 0 or rx_transfer_size % max_packet:
            raise ValueError(f"rx_transfer_size must be a positive multiple of max_packet "
                             f"{max_packet}, got {rx_transfer_size!r}")
        self._strings = {1: manufacturer, 2: product, 3: serial_number}
        for index, text in self._strings.items():
            if len(text.encode("utf-16-le")) > 253:
                raise ValueError(f"string descriptor {index} {text!r} exceeds 126 UTF-16 units")
        self.vid, self.pid, self.serial_number = vid, pid, serial_number
        self.manufacturer, self.product = manufacturer, product
        self.max_packet, self.bus = max_packet, bus
        self.address = _next_address() if address is None else address
        self._initial_configuration = _CONFIG_VALUE if configured else 0
        self.configuration = self._initial_configuration
        self._lock = threading.Lock()  # connection, handles, claims, configuration
        self.connected, self._generation = True, 0
        self._handles: set[_Handle] = set()
        self._claims: dict[int, _Handle] = {}  # interface number -> the claiming handle
        self.claim_log: list[tuple[str, int]] = []
        self._in = BulkInFifo(buffer_bytes)
        self._halted = False  # the IN endpoint is halted until the host clears it
        self._stall_prob, self._stall_rng = 0.0, None
        self.stalls = 0  #: IN endpoint halts injected
        self._out = BulkOutFifo(buffer_bytes, max_packet, rx_transfer_size)
        self.device_end: DeviceByteEnd = BulkDeviceEnd(self._in, self._out, self.unplug)
        bulk = usb.util.ENDPOINT_TYPE_BULK
        self.config_desc = _Descriptor(_CONFIG, 9, usb.util.DESC_TYPE_CONFIG, 9 + 9 + 2 * 7, 1,
                                       _CONFIG_VALUE, 0, 0x80, 50, extra_descriptors=())
        self.interface_desc = _Descriptor(_INTERFACE, 9, usb.util.DESC_TYPE_INTERFACE, 0, 0, 2,
                                          0xFF, 0, 0, 0, extra_descriptors=())
        self.endpoint_descs = tuple(
            _Descriptor(_ENDPOINT, 7, usb.util.DESC_TYPE_ENDPOINT, ep, bulk, max_packet, 0,
                        bRefresh=0, bSynchAddress=0, extra_descriptors=())
            for ep in (EP_OUT, EP_IN))

    def __repr__(self) -> str:  # noqa: D105
        state = "" if self.connected else " unplugged"
        return (f"<MockUsbDevice {self.vid:04x}:{self.pid:04x} serial {self.serial_number!r} "
                f"bus {self.bus} address {self.address}{state}>")

    def unplug(self) -> None:
        """Pull the cable: the device leaves enumeration, open handles fail with ENODEV."""
        with self._lock:
            self.connected = False
            self._generation += 1
            self._handles.clear()
            self._claims.clear()
            generation = self._generation
        self._in.set_host_attached(False)
        self._in.reset(False, generation)
        self._out.reset(False, generation)

    def replug(self) -> None:
        """Plug back in: enumerates again at a fresh address; old handles stay dead."""
        with self._lock:
            if self.connected:
                return
            self.connected = True
            self.address = _next_address()
            self.configuration = self._initial_configuration
            generation = self._generation
        self._in.reset(True, generation)
        self._out.reset(True, generation)

    @property
    def claimed_interfaces(self) -> frozenset[int]:
        with self._lock:
            return frozenset(self._claims)

    @property
    def open_handles(self) -> int:
        with self._lock:
            return len(self._handles)

    @property
    def zlp_count(self) -> int:
        """Zero-length packets the host sent on the OUT endpoint."""
        return self._out.zlp_count

    @property
    def dropped_bytes(self) -> int:
        """Bytes the firmware wrote while no host could take them (unplugged, not claimed)."""
        return self._in.dropped_bytes

    @property
    def in_waits(self) -> int:
        """Firmware writes that waited for the host to read (the IN FIFO was full)."""
        return self._in.waits

    def inject_stalls(self, probability: float, *, seed: int) -> None:
        """Halt the bulk IN endpoint on a host read with ``probability`` (EPIPE until cleared)."""
        import numpy as np

        self._stall_prob = float(probability)
        self._stall_rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0x57A1,)))

    def _maybe_halt(self) -> None:
        """Raise EPIPE if the IN endpoint is (or now becomes) halted."""
        if not self._halted and self._stall_prob and self._stall_rng.random() < self._stall_prob:
            self._halted = True
            self.stalls += 1
        if self._halted:
            raise usb_error(_lu.LIBUSB_ERROR_PIPE)

    def wait_in_drained(self, timeout_s: float) -> bool:
        """Wait until the host has read everything the firmware queued (or ``timeout_s``)."""
        return self._in.wait_empty(timeout_s)

    def _claims_changed(self) -> None:
        """Called with ``_lock`` held whenever the set of claims changes."""
        self._in.set_host_attached(bool(self._claims))

    def device_descriptor(self) -> _Descriptor:
        speed = _BULK_SPEED[self.max_packet]
        superspeed = speed == usb.util.SPEED_SUPER
        return _Descriptor(_DEVICE, 18, usb.util.DESC_TYPE_DEVICE, 0x0300 if superspeed else 0x0200,
                           0, 0, 0, 9 if superspeed else 64, self.vid, self.pid, 0x0100, 1, 2, 3, 1,
                           bus=self.bus, address=self.address, port_number=1, port_numbers=(1,),
                           speed=speed)

    def _descriptor_bytes(self, kind: int, index: int, langid: int) -> bytes:
        """The bytes a GET_DESCRIPTOR request returns, or a stall."""
        if kind == usb.util.DESC_TYPE_DEVICE:
            return self.device_descriptor().pack()
        if kind == usb.util.DESC_TYPE_CONFIG:
            parts = (self.config_desc, self.interface_desc, *self.endpoint_descs)
            return b"".join(d.pack() for d in parts)
        if kind == usb.util.DESC_TYPE_STRING and index == 0:
            return struct.pack("<BBH", 4, usb.util.DESC_TYPE_STRING, _LANGID_EN_US)
        if kind == usb.util.DESC_TYPE_STRING and index in self._strings and langid == _LANGID_EN_US:
            text = self._strings[index].encode("utf-16-le")
            return bytes((2 + len(text), usb.util.DESC_TYPE_STRING)) + text
        raise usb_error(_lu.LIBUSB_ERROR_PIPE)  # the device stalls unknown requests

    def _check(self, handle: _Handle) -> int:
        """The handle's generation, if it still reaches the device (else the libusb error)."""
        with self._lock:
            if handle.closed:
                raise usb_error(_lu.LIBUSB_ERROR_INVALID_PARAM)
            if not self.connected or handle.generation != self._generation:
                raise usb_error(_lu.LIBUSB_ERROR_NO_DEVICE)
            return handle.generation


class MockUsbBackend(usb.backend.IBackend):
    """A pyusb backend whose bus holds :class:`MockUsbDevice` objects.

    Pass it as ``usb.core.find(backend=...)`` or to ``drivers.links.usb.UsbLink``. Only
    connected devices are enumerated. Interrupt and isochronous transfers are not offered.
    Method signatures and semantics are those of ``usb.backend.IBackend``.

    Parameters
    ----------
    devices : iterable of MockUsbDevice
        The devices on the bus at start.
    """

    def __init__(self, devices: Iterable[MockUsbDevice] = ()) -> None:
        super().__init__()
        self._lock = threading.Lock()
        self._devices: list[MockUsbDevice] = []
        for device in devices:
            self.add(device)

    def add(self, device: MockUsbDevice) -> None:
        """Put ``device`` on this bus (adding it twice is harmless)."""
        with self._lock:
            if device not in self._devices:
                self._devices.append(device)

    def remove(self, device: MockUsbDevice) -> None:
        """Take ``device`` off this bus; it is no longer enumerated (handles stay usable)."""
        with self._lock:
            if device not in self._devices:
                raise ValueError(f"{device!r} is not on this backend")
            self._devices.remove(device)

    @property
    def devices(self) -> tuple[MockUsbDevice, ...]:
        with self._lock:
            return tuple(self._devices)

    # -- enumeration and descriptors ------------------------------------------------------
    def enumerate_devices(self):
        return [d for d in self.devices if d.connected]

    def get_parent(self, dev):
        return None

    def get_device_descriptor(self, dev):
        return dev.device_descriptor()

    def get_configuration_descriptor(self, dev, config):
        if config != 0:
            raise usb_error(_lu.LIBUSB_ERROR_NOT_FOUND)
        return dev.config_desc

    def get_interface_descriptor(self, dev, intf, alt, config):
        self.get_configuration_descriptor(dev, config)
        if intf != 0 or alt != 0:  # IndexError, as pyusb's libusb1 backend raises
            raise IndexError(f"Invalid interface index {intf} / alternate setting {alt}")
        return dev.interface_desc

    def get_endpoint_descriptor(self, dev, ep, intf, alt, config):
        self.get_interface_descriptor(dev, intf, alt, config)
        if ep not in (0, 1):
            raise IndexError(f"Invalid endpoint index {ep}")
        return dev.endpoint_descs[ep]

    # -- handles, configuration, interfaces ---------------------------------------------
    def open_device(self, dev):
        with dev._lock:
            if not dev.connected:
                raise usb_error(_lu.LIBUSB_ERROR_NO_DEVICE)
            handle = _Handle(dev, dev._generation)
            dev._handles.add(handle)
            return handle

    def close_device(self, dev_handle):
        dev = dev_handle.device
        with dev._lock:  # like libusb_close: never fails; the OS drops the handle's claims
            dev_handle.closed = True
            dev._handles.discard(dev_handle)
            for intf in [i for i, owner in dev._claims.items() if owner is dev_handle]:
                del dev._claims[intf]
            dev._claims_changed()

    def set_configuration(self, dev_handle, config_value):
        dev = dev_handle.device
        dev._check(dev_handle)
        if config_value not in (0, _CONFIG_VALUE):
            raise usb_error(_lu.LIBUSB_ERROR_NOT_FOUND)
        with dev._lock:
            if dev._claims and config_value != dev.configuration:
                raise usb_error(_lu.LIBUSB_ERROR_BUSY)
            dev.configuration = config_value

    def get_configuration(self, dev_handle):
        dev_handle.device._check(dev_handle)
        return dev_handle.device.configuration

    def set_interface_altsetting(self, dev_handle, intf, altsetting):
        dev_handle.device._check(dev_handle)
        if intf != 0 or altsetting != 0:
            raise usb_error(_lu.LIBUSB_ERROR_NOT_FOUND)

    def claim_interface(self, dev_handle, intf):
        dev = dev_handle.device
        dev._check(dev_handle)
        with dev._lock:
            if intf != 0 or dev.configuration == 0:
                raise usb_error(_lu.LIBUSB_ERROR_NOT_FOUND)
            if dev._claims.get(intf, dev_handle) is not dev_handle:
                raise usb_error(_lu.LIBUSB_ERROR_BUSY)
            dev._claims[intf] = dev_handle
            dev.claim_log.append(("claim", intf))
            dev._claims_changed()

    def release_interface(self, dev_handle, intf):
        dev = dev_handle.device
        dev._check(dev_handle)
        with dev._lock:
            if dev._claims.get(intf) is not dev_handle:
                raise usb_error(_lu.LIBUSB_ERROR_NOT_FOUND)
            del dev._claims[intf]
            dev.claim_log.append(("release", intf))
            dev._claims_changed()

    # -- transfers -------------------------------------------------------------------------
    def bulk_write(self, dev_handle, ep, intf, data, timeout):
        generation = dev_handle.device._check(dev_handle)
        if ep != EP_OUT:
            raise usb_error(_lu.LIBUSB_ERROR_INVALID_PARAM)
        return dev_handle.device._out.host_write(data, ms_to_seconds(timeout), generation)

    def bulk_read(self, dev_handle, ep, intf, buff, timeout):
        dev = dev_handle.device
        generation = dev._check(dev_handle)
        if ep != EP_IN:
            raise usb_error(_lu.LIBUSB_ERROR_INVALID_PARAM)
        dev._maybe_halt()
        view = memoryview(buff).cast("B")
        size, mps = len(view), dev.max_packet
        limit = size if size < mps else size - size % mps  # whole packets when one fits
        chunk = dev._in.pop(limit, ms_to_seconds(timeout), generation)
        view[:len(chunk)] = chunk
        return len(chunk)

    def ctrl_transfer(self, dev_handle, bmRequestType, bRequest, wValue, wIndex, data, timeout):
        dev = dev_handle.device
        dev._check(dev_handle)
        view = memoryview(data).cast("B")
        if bmRequestType == 0x80 and bRequest == 0x06:  # GET_DESCRIPTOR
            desc = dev._descriptor_bytes(wValue >> 8, wValue & 0xFF, wIndex)
            n = min(len(view), len(desc))
            view[:n] = desc[:n]
            return n
        if bmRequestType == 0x80 and bRequest == 0x08 and len(view) >= 1:  # GET_CONFIGURATION
            view[0] = dev.configuration
            return 1
        if bmRequestType == 0x00 and bRequest == 0x09:  # SET_CONFIGURATION
            self.set_configuration(dev_handle, wValue)
            return 0
        raise usb_error(_lu.LIBUSB_ERROR_PIPE)

    def clear_halt(self, dev_handle, ep):
        dev_handle.device._check(dev_handle)
        if ep not in (EP_OUT, EP_IN):
            raise usb_error(_lu.LIBUSB_ERROR_INVALID_PARAM)
        if ep == EP_IN:
            dev_handle.device._halted = False

    def reset_device(self, dev_handle):
        generation = dev_handle.device._check(dev_handle)
        dev_handle.device._in.reset(True, generation)  # in-flight data is lost on a reset
        dev_handle.device._out.reset(True, generation)

    def is_kernel_driver_active(self, dev_handle, intf):
        dev_handle.device._check(dev_handle)
        return False

    def detach_kernel_driver(self, dev_handle, intf):
        dev_handle.device._check(dev_handle)

    def attach_kernel_driver(self, dev_handle, intf):
        dev_handle.device._check(dev_handle)
