"""USB bulk link (drivers.links.usb) over the mock pyusb backend (mocks.phy.usb_backend).

Everything goes through pyusb's real core (``usb.core.find``, ``Device.read/write``,
``usb.util.get_string``); only the backend object stands in for libusb. The autouse
``no_leaked_threads`` fixture of ``conftest.py`` checks that every echo thread was stopped.
"""
from __future__ import annotations

import errno
import random
import struct
import threading
import time

import pytest
import usb.backend.libusb0
import usb.backend.libusb1
import usb.backend.openusb
import usb.control
import usb.core
import usb.util

from drivers.errors import DeviceNotFoundError, LinkError, LinkTimeoutError
from drivers.links.usb import UsbLink, list_usb_devices
from mocks.phy.usb_backend import EP_IN, EP_OUT, MockUsbBackend, MockUsbDevice

VID, PID = 0x1209, 0x0001
URL = "usb://1209:0001"


@pytest.fixture
def board():
    device = MockUsbDevice(vid=VID, pid=PID, serial_number="ADC-1")
    return device, MockUsbBackend([device])


@pytest.fixture
def link(board):
    device, backend = board
    lk = UsbLink(URL, vid=VID, pid=PID, backend=backend)
    yield lk
    lk.close()


class Echo:
    """Mock firmware that sends back every byte it receives, on its own thread."""

    def __init__(self, end) -> None:
        self._end = end
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="usb-echo", daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            data = self._end.read(0.01)
            if data:
                self._end.write(data)

    def __enter__(self) -> Echo:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)


def read_exactly(lk: UsbLink, n: int, deadline_s: float = 10.0) -> bytes:
    got = bytearray()
    end = time.monotonic() + deadline_s
    while len(got) < n and time.monotonic() < end:
        got += lk.read(0.05)
    return bytes(got)


# -- enumeration and descriptors through pyusb's core ---------------------------------
def test_find_by_vid_pid_and_read_strings(board):
    device, backend = board
    dev = usb.core.find(idVendor=VID, idProduct=PID, backend=backend)
    assert dev is not None
    assert usb.util.get_string(dev, dev.iSerialNumber) == "ADC-1"
    assert (dev.manufacturer, dev.product) == ("radar-hil", "mock board")
    assert (dev.bus, dev.address) == (device.bus, device.address)
    usb.util.dispose_resources(dev)
    assert usb.core.find(idVendor=VID, idProduct=PID + 1, backend=backend) is None


def test_same_vid_pid_told_apart_by_serial():
    a = MockUsbDevice(vid=VID, pid=PID, serial_number="A")
    b = MockUsbDevice(vid=VID, pid=PID, serial_number="B")
    backend = MockUsbBackend([a, b])
    found = list(usb.core.find(find_all=True, idVendor=VID, idProduct=PID, backend=backend))
    assert sorted(d.serial_number for d in found) == ["A", "B"]
    for d in found:
        usb.util.dispose_resources(d)
    with UsbLink(URL + "?serial=B", vid=VID, pid=PID, serial_number="B", backend=backend) as lk:
        lk.write(b"for B")
        assert b.device_end.read(1.0) == b"for B"
        assert a.device_end.read(0.01) == b""
        assert (a.claimed_interfaces, b.claimed_interfaces) == (frozenset(), {0})
    assert a.open_handles == 0  # matching by serial opened A; it must not stay open


def test_descriptor_bytes_agree_with_descriptor_objects(board):
    _, backend = board
    dev = usb.core.find(idVendor=VID, idProduct=PID, backend=backend)
    raw = usb.control.get_descriptor(dev, 18, usb.util.DESC_TYPE_DEVICE, 0)
    fields = struct.unpack("<BBHBBBBHHHBBBB", bytes(raw))
    assert fields[7:9] == (dev.idVendor, dev.idProduct)
    assert fields[10:14] == (dev.iManufacturer, dev.iProduct, dev.iSerialNumber, 1)
    cfg = dev[0]
    raw_cfg = bytes(usb.control.get_descriptor(dev, 255, usb.util.DESC_TYPE_CONFIG, 0))
    assert len(raw_cfg) == cfg.wTotalLength == 9 + 9 + 7 + 7
    eps = [e for e in cfg[(0, 0)]]
    assert [e.bEndpointAddress for e in eps] == [EP_OUT, EP_IN] == [raw_cfg[20], raw_cfg[27]]
    assert all(usb.util.endpoint_type(e.bmAttributes) == usb.util.ENDPOINT_TYPE_BULK for e in eps)
    assert "Bulk IN" in str(dev)  # pyusb's full dump reads every descriptor field
    usb.util.dispose_resources(dev)


def test_list_usb_devices(board):
    device, backend = board
    assert list_usb_devices(backend) == [{
        "vid": VID, "pid": PID, "serial": "ADC-1", "manufacturer": "radar-hil",
        "product": "mock board", "bus": device.bus, "address": device.address}]
    assert device.open_handles == 0


# -- data path -------------------------------------------------------------------------
@pytest.mark.parametrize("max_packet", [64, 512])
def test_echo_round_trip_is_byte_exact(max_packet):
    device = MockUsbDevice(vid=VID, pid=PID, serial_number="E", max_packet=max_packet)
    rng = random.Random(1234)
    sizes = [1, max_packet - 1, max_packet, 2 * max_packet, 8 * max_packet, 65536,
             200 * 1024] + [rng.randrange(1, 20000) for _ in range(5)]
    with UsbLink(URL, vid=VID, pid=PID, backend=MockUsbBackend([device])) as lk, \
            Echo(device.device_end):
        for n in sizes:
            payload = rng.randbytes(n)
            lk.write(payload)
            assert read_exactly(lk, n) == payload, f"{n}-byte payload"
        assert lk.read(0.02) == b""  # nothing extra came back


def test_zlp_ends_writes_of_whole_packets(board, link):
    device, _ = board
    link.write(bytes(512))  # exactly one packet: a ZLP must follow
    assert device.device_end.read(1.0) == bytes(512)
    assert device.zlp_count == 1
    link.write(bytes(513))  # ends with a short packet: no ZLP needed
    assert device.device_end.read(1.0) == bytes(513)
    assert device.zlp_count == 1


def test_device_holds_whole_packet_transfer_until_zlp(board):
    device, backend = board
    dev = usb.core.find(idVendor=VID, idProduct=PID, backend=backend)
    dev.write(EP_OUT, bytes(512), 100)  # raw pyusb, no ZLP: the transfer has not ended
    assert device.device_end.read(0.02) == b""
    dev.write(EP_OUT, b"", 100)
    assert device.device_end.read(1.0) == bytes(512)
    usb.util.dispose_resources(dev)


def test_zero_length_packet_from_device_reads_empty(board, link):
    device, _ = board
    device.device_end.write(b"")
    device.device_end.write(b"after")
    assert link.read(1.0) == b""
    assert link.read(1.0) == b"after"


@pytest.mark.timeout(10)
def test_read_timeout_returns_empty_within_bounded_wait(link):
    t0 = time.monotonic()
    assert link.read(0.05) == b""
    assert 0.05 <= time.monotonic() - t0 < 2.0
    assert link.read(0.0) == b""  # 0 s must not become pyusb's 0 ms = wait forever


def test_a_full_in_fifo_makes_the_device_wait_and_loses_nothing():
    # USB bulk never loses bytes on the wire: the device NAKs until the host reads.
    device = MockUsbDevice(vid=VID, pid=PID, serial_number="F", buffer_bytes=4096)
    with UsbLink(URL, vid=VID, pid=PID, backend=MockUsbBackend([device])) as lk:
        done = threading.Event()

        def firmware():
            for tag in b"abc":  # the third write does not fit until the host reads
                device.device_end.write(bytes([tag]) * 2000)
            done.set()

        writer = threading.Thread(target=firmware, name="usb-writer")
        writer.start()
        try:
            deadline = time.monotonic() + 5.0
            while device.in_waits == 0 and time.monotonic() < deadline:
                time.sleep(0.005)
            assert device.in_waits == 1 and not done.is_set()  # waiting, not dropped
            assert read_exactly(lk, 6000) == b"a" * 2000 + b"b" * 2000 + b"c" * 2000
            assert done.wait(5.0) and device.dropped_bytes == 0
        finally:
            writer.join(5.0)
        assert lk.read(0.02) == b""


def test_device_writes_with_no_host_attached_are_dropped_and_counted():
    device = MockUsbDevice(vid=VID, pid=PID, serial_number="G", buffer_bytes=4096)
    with UsbLink(URL, vid=VID, pid=PID, backend=MockUsbBackend([device])):
        device.device_end.write(b"x" * 3000)
    device.device_end.write(b"y" * 3000)  # the host closed its link: nobody will read
    device.device_end.write(b"z" * 3000)  # must not wait for room that never comes
    assert device.dropped_bytes == 6000


def test_write_times_out_when_device_does_not_read():
    device = MockUsbDevice(vid=VID, pid=PID, serial_number="W", buffer_bytes=4096)
    with UsbLink(URL, vid=VID, pid=PID, backend=MockUsbBackend([device]),
                 write_timeout=0.05) as lk:
        lk.write(bytes(4096))
        with pytest.raises(LinkTimeoutError, match="timed out"):
            lk.write(b"more")


# -- errors ----------------------------------------------------------------------------
def test_missing_device_names_vid_pid_and_lists_found(board):
    _, backend = board
    with pytest.raises(DeviceNotFoundError, match=r"1209:0002.*found: 1209:0001 serial 'ADC-1'"):
        UsbLink("usb://1209:0002", vid=VID, pid=0x0002, backend=backend)
    with pytest.raises(DeviceNotFoundError, match=r"serial 'ADC-9'.*serial 'ADC-1'"):
        UsbLink(URL, vid=VID, pid=PID, serial_number="ADC-9", backend=backend)
    with pytest.raises(DeviceNotFoundError, match="found: none"):
        UsbLink(URL, vid=VID, pid=PID, backend=MockUsbBackend())


def test_missing_libusb_is_reported_as_such(monkeypatch):
    for module in (usb.backend.libusb1, usb.backend.openusb, usb.backend.libusb0):
        monkeypatch.setattr(module, "get_backend", lambda *a, **k: None)
    with pytest.raises(DeviceNotFoundError, match="libusb-1.0 is not installed.*libusb-1.0-0"):
        list_usb_devices()
    with pytest.raises(DeviceNotFoundError, match=r"usb://1209:0001.*libusb-1.0-0"):
        UsbLink(URL, vid=VID, pid=PID)


def test_unplug_fails_io_with_disconnection(board, link):
    device, _ = board
    device.unplug()
    with pytest.raises(LinkError, match="disconnected") as info:
        link.read(0.1)
    assert info.value.errno == errno.ENODEV
    with pytest.raises(LinkError, match="disconnected"):
        link.write(b"x")
    link.close()  # releasing a vanished device is harmless
    assert usb.core.find(idVendor=VID, backend=board[1]) is None


def test_unplug_wakes_a_blocked_reader(board, link):
    device, _ = board
    errors: list[BaseException] = []

    def reader() -> None:
        try:
            link.read(30.0)
        except LinkError as exc:
            errors.append(exc)

    t = threading.Thread(target=reader)
    t.start()
    time.sleep(0.05)  # let the read block in the pipe (if not, it still fails the same way)
    device.unplug()
    t.join(timeout=5.0)
    assert not t.is_alive() and "disconnected" in str(errors[0])


def test_replug_needs_a_new_link(board, link):
    device, backend = board
    old_address = device.address
    device.unplug()
    device.replug()
    assert device.address != old_address
    with pytest.raises(LinkError, match="disconnected"):
        link.read(0.01)
    link.close()
    with UsbLink(URL, vid=VID, pid=PID, backend=backend) as fresh:
        device.device_end.write(b"back")
        assert fresh.read(1.0) == b"back"


def test_close_releases_interface_and_twice_is_harmless(board):
    device, backend = board
    lk = UsbLink(URL, vid=VID, pid=PID, backend=backend)
    assert device.claimed_interfaces == {0}
    lk.close()
    lk.close()
    assert device.claim_log == [("claim", 0), ("release", 0)]
    assert device.open_handles == 0 and device.claimed_interfaces == frozenset()
    with pytest.raises(LinkError, match="closed"):
        lk.read(0.01)


def test_second_link_to_claimed_interface_is_busy(board, link):
    _, backend = board
    with pytest.raises(LinkError, match=r"claiming interface 0.*EBUSY"):
        UsbLink(URL, vid=VID, pid=PID, backend=backend)
    assert board[0].open_handles == 1  # the failed open released its handle


def test_unconfigured_device_is_configured():
    device = MockUsbDevice(vid=VID, pid=PID, serial_number="U", configured=False)
    assert device.configuration == 0
    with UsbLink(URL, vid=VID, pid=PID, backend=MockUsbBackend([device])):
        assert device.configuration == 1


def test_missing_interface_is_named(board):
    device, backend = board
    with pytest.raises(LinkError, match=r"has no interface 1 \(it has \[0\]\)"):
        UsbLink(URL, vid=VID, pid=PID, interface=1, backend=backend)
    assert device.open_handles == 0
