"""Put a mock firmware on a link of a given kind and hand out what a host needs to open it.

This is the only place that knows how each physical-layer stand-in is made: a pty for
serial, a pyusb backend object for USB, a python-can virtual bus channel for CAN, a
loopback TCP port for "tcp" (pyserial's ``socket://`` URL: reachable from other processes).
"""
from __future__ import annotations

import itertools
import os
from dataclasses import dataclass, field
from typing import Any

from mocks.firmware.core import MockFirmware
from mocks.firmware.runner import BoardRunner

LINK_KINDS = ("serial", "usb", "can", "tcp")

#: pid.codes test VID and the PIDs of the three mock boards (docs/protocol.md, "USB").
MOCK_VID = 0x1209
MOCK_PIDS = {"modulator": 0x4D01, "switch": 0x4D02, "adc": 0x4D03, "generic": 0x4D00}
#: ISO-TP ids (host tx, host rx) per board on a CAN link.
MOCK_CAN_IDS = {"modulator": (0x600, 0x601), "switch": (0x610, 0x611), "adc": (0x620, 0x621), "generic": (0x630, 0x631)}

_channel_counter = itertools.count()


@dataclass
class ServedBoard:
    """A mock board being served, and how a host connects to it.

    ``open_kwargs`` are the keyword arguments :func:`drivers.links.open_link` needs beside
    the URL (the pyusb backend object for USB).
    """

    url: str
    kind: str
    firmware: MockFirmware
    runner: BoardRunner
    open_kwargs: dict[str, Any] = field(default_factory=dict)
    extra: Any = None  # the stand-in object (pty end, MockUsbDevice, ...)

    def stop(self) -> None:
        self.runner.stop()


def unique_can_channel(prefix: str = "radar-hil") -> str:
    """A python-can virtual channel name no other bench in this process uses."""
    return f"{prefix}-{os.getpid()}-{next(_channel_counter)}"


def serve(
    firmware: MockFirmware,
    kind: str,
    *,
    role: str = "generic",
    usb_backend: Any = None,
    can_channel: str | None = None,
    can_fd: bool = True,
    port: int = 0,
) -> ServedBoard:
    """Start serving ``firmware`` on a fresh ``kind`` link ("serial", "usb", "can" or "tcp").

    For USB a :class:`~mocks.phy.usb_backend.MockUsbBackend` may be shared by several
    boards (pass it in); for CAN several boards may share one virtual channel; for TCP
    ``port`` is the port on 127.0.0.1 (0: a free one).
    """
    if kind == "serial":
        from mocks.phy.pty_end import PtyDeviceEnd

        end = PtyDeviceEnd()
        runner = BoardRunner(firmware, end, url=end.url).start()
        return ServedBoard(end.url, kind, firmware, runner, extra=end)
    if kind == "usb":
        from mocks.phy.usb_backend import MockUsbBackend, MockUsbDevice

        backend = usb_backend if usb_backend is not None else MockUsbBackend()
        pid = MOCK_PIDS.get(role, MOCK_PIDS["generic"])
        device = MockUsbDevice(vid=MOCK_VID, pid=pid, serial_number=firmware.serial, product=firmware.board_name)
        backend.add(device)
        url = f"usb://{MOCK_VID:04x}:{pid:04x}?serial={firmware.serial}"
        runner = BoardRunner(firmware, device.device_end, url=url).start()
        return ServedBoard(url, kind, firmware, runner, {"usb_backend": backend}, extra=device)
    if kind == "can":
        from mocks.phy.can_isotp_end import CanIsotpDeviceEnd

        channel = can_channel or unique_can_channel()
        host_tx, host_rx = MOCK_CAN_IDS.get(role, MOCK_CAN_IDS["generic"])
        end = CanIsotpDeviceEnd(interface="virtual", channel=channel, tx_id=host_rx, rx_id=host_tx, fd=can_fd)
        url = f"can://virtual/{channel}?tx=0x{host_tx:x}&rx=0x{host_rx:x}&fd={int(can_fd)}"
        runner = BoardRunner(firmware, end, url=url).start()
        return ServedBoard(url, kind, firmware, runner, extra=end)
    if kind == "tcp":
        from mocks.phy.tcp_end import TcpDeviceEnd

        end = TcpDeviceEnd(port)
        runner = BoardRunner(firmware, end, url=end.url).start()
        return ServedBoard(end.url, kind, firmware, runner, extra=end)
    raise ValueError(f"unknown link kind {kind!r}; expected one of {', '.join(LINK_KINDS)}")
