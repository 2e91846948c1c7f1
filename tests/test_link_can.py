"""CAN ISO-TP link (drivers.links.can_isotp) against the board's end (mocks.phy.can_isotp_end).

Everything runs on python-can's in-process ``virtual`` interface, one channel name per test;
conftest's autouse fixture fails any test that leaves a thread running.
"""
from __future__ import annotations

import itertools
import random
import re
import threading
import time

import can
import pytest

from drivers.errors import DeviceNotFoundError, LinkError, LinkTimeoutError
from drivers.links.can_isotp import CanIsotpLink
from mocks.phy.can_isotp_end import CanIsotpDeviceEnd

HOST_TX, HOST_RX = 0x600, 0x601
SIZES = [1, 7, 8, 62, 63, 64, 4095, 4096, 8000]
_ids = itertools.count()


@pytest.fixture
def channel(request: pytest.FixtureRequest) -> str:
    return f"test-link-can-{request.node.name}-{next(_ids)}"


def _open_pair(channel: str, *, fd: bool = False, extended_id: bool = False, tx: int = HOST_TX, rx: int = HOST_RX,
               device_max_packet: int = 8192, **link_kwargs) -> tuple[CanIsotpLink, CanIsotpDeviceEnd]:
    device = CanIsotpDeviceEnd(channel=channel, tx_id=rx, rx_id=tx, fd=fd, extended_id=extended_id,
                               max_packet=device_max_packet)
    link = CanIsotpLink(device.url, interface="virtual", channel=channel, tx_id=tx, rx_id=rx, fd=fd,
                        extended_id=extended_id, **link_kwargs)
    return link, device


class _Echo:
    """Runs the board's side: records every packet and sends it back unchanged."""

    def __init__(self, device: CanIsotpDeviceEnd) -> None:
        self.device = device
        self.seen: list[bytes] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="echo", daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            packet = self.device.recv(0.02)
            if packet is not None:
                self.seen.append(packet)
                self.device.send(packet)

    def __enter__(self) -> _Echo:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.device.close()


@pytest.mark.parametrize(("fd", "extended_id"), [(False, False), (True, False), (False, True)],
                         ids=["classic", "fd", "classic-29bit"])
def test_round_trip_is_byte_exact_for_every_frame_boundary(channel: str, fd: bool, extended_id: bool) -> None:
    # sizes around the single-frame limits (7 classic, 62/63 FD) and the 4095-byte escape
    rng = random.Random(1234)
    link, device = _open_pair(channel, fd=fd, extended_id=extended_id)
    with link, _Echo(device) as echo:
        for size in SIZES:
            packet = rng.randbytes(size)
            link.send(packet)
            assert link.recv(5.0) == packet, f"{size}-byte packet came back changed"
        assert echo.seen == _replay(SIZES, seed=1234)
        assert link.stats["isotp_errors"] == 0
        assert link.stats["packets_sent"] == link.stats["packets_received"] == len(SIZES)


def _replay(sizes: list[int], seed: int) -> list[bytes]:
    rng = random.Random(seed)
    return [rng.randbytes(n) for n in sizes]


@pytest.mark.parametrize(("size", "fd", "first_bytes"), [
    (4095, False, bytes([0x1F, 0xFF])),                         # 12-bit FF_DL
    (4096, False, bytes([0x10, 0x00, 0x00, 0x00, 0x10, 0x00])),  # escape: FF_DL on 32 bits
    (8000, True, bytes([0x10, 0x00]) + (8000).to_bytes(4, "big")),
])
def test_first_frame_length_follows_iso_15765_2(channel: str, size: int, fd: bool, first_bytes: bytes) -> None:
    spy = can.Bus(interface="virtual", channel=channel)
    link, device = _open_pair(channel, fd=fd)
    try:
        with link, _Echo(device):
            link.send(bytes(size))
            assert link.recv(5.0) == bytes(size)
        first = next(m for m in iter(lambda: spy.recv(0), None) if m.arbitration_id == HOST_TX)
    finally:
        spy.shutdown()
    assert bytes(first.data[: len(first_bytes)]) == first_bytes
    assert len(first.data) == (64 if fd else 8)


def test_links_with_different_ids_share_a_channel_without_crosstalk(channel: str) -> None:
    link_a, dev_a = _open_pair(channel, tx=0x600, rx=0x601)
    link_b, dev_b = _open_pair(channel, tx=0x610, rx=0x611)
    with link_a, link_b, _Echo(dev_a) as echo_a, _Echo(dev_b) as echo_b:
        for i in range(3):
            link_a.send(b"A" * (10 + i))
            link_b.send(b"B" * (100 + i))
        got_a = [link_a.recv(5.0) for _ in range(3)]
        got_b = [link_b.recv(5.0) for _ in range(3)]
        assert link_a.recv(0.05) is None and link_b.recv(0.05) is None
    assert got_a == [b"A" * (10 + i) for i in range(3)] and echo_a.seen == got_a
    assert got_b == [b"B" * (100 + i) for i in range(3)] and echo_b.seen == got_b


def test_recv_timeout_returns_none_within_a_bounded_wait(channel: str) -> None:
    link, device = _open_pair(channel)
    with link, _Echo(device):
        start = time.monotonic()
        assert link.recv(0.1) is None
        assert 0.09 <= time.monotonic() - start < 1.0
        assert link.recv(0.0) is None


def test_unknown_interface_is_device_not_found_naming_the_url() -> None:
    url = "can://no-such-interface/x?tx=0x600&rx=0x601"
    with pytest.raises(DeviceNotFoundError, match="no-such-interface") as info:
        CanIsotpLink(url, interface="no-such-interface", channel="x", tx_id=HOST_TX, rx_id=HOST_RX)
    assert url in str(info.value)


def test_missing_channel_is_device_not_found_naming_the_url() -> None:
    url = "can://virtual/?tx=0x600&rx=0x601"
    with pytest.raises(DeviceNotFoundError, match="no channel") as info:
        CanIsotpLink(url, interface="virtual", channel="", tx_id=HOST_TX, rx_id=HOST_RX)
    assert url in str(info.value)


def test_bad_identifiers_are_refused_with_the_limit(channel: str) -> None:
    with pytest.raises(ValueError, match="0x800 is outside 0..0x7FF"):
        CanIsotpLink("can://x", interface="virtual", channel=channel, tx_id=0x800, rx_id=HOST_RX)
    with pytest.raises(ValueError, match="must differ"):
        CanIsotpLink("can://x", interface="virtual", channel=channel, tx_id=HOST_TX, rx_id=HOST_TX)


def test_packet_over_max_packet_is_a_link_error_and_the_link_goes_on(channel: str) -> None:
    link, device = _open_pair(channel, max_packet=100)
    with link, _Echo(device) as echo:
        with pytest.raises(LinkError, match=re.escape(f"101 bytes exceeds the 100-byte limit of {link.url}")):
            link.send(bytes(101))
        link.send(bytes(100))
        assert link.recv(5.0) == bytes(100)
    assert echo.seen == [bytes(100)]


def test_receiver_overflow_fails_the_send_with_the_reason(channel: str) -> None:
    link, device = _open_pair(channel, device_max_packet=64)
    with link, _Echo(device) as echo:
        with pytest.raises(LinkError, match="OverflowError") as info:
            link.send(bytes(200))
        assert link.url in str(info.value) and not isinstance(info.value, LinkTimeoutError)
        assert link.stats["OverflowError"] == 1
        link.send(bytes(64))  # a packet the board accepts still goes through
        assert link.recv(5.0) == bytes(64)
    assert echo.seen == [bytes(64)]


def test_absent_device_is_a_timeout_naming_the_url(channel: str) -> None:
    with CanIsotpLink("can://virtual/empty", interface="virtual", channel=channel, tx_id=HOST_TX, rx_id=HOST_RX,
                      isotp_params={"rx_flowcontrol_timeout": 100}) as link:
        with pytest.raises(LinkTimeoutError, match="can://virtual/empty"):
            link.send(bytes(100))  # multi-frame: waits for a flow control nobody sends
        assert link.stats["FlowControlTimeoutError"] == 1


def test_broken_reassembly_drops_that_packet_only(channel: str) -> None:
    raw = can.Bus(interface="virtual", channel=channel)
    link, device = _open_pair(channel)
    try:
        with link, _Echo(device):
            # a First Frame of 20 bytes, then a Consecutive Frame with sequence number 2, not 1
            raw.send(can.Message(arbitration_id=HOST_RX, data=bytes([0x10, 20, 1, 2, 3, 4, 5, 6]), is_extended_id=False))
            raw.send(can.Message(arbitration_id=HOST_RX, data=bytes([0x22, 7, 8, 9, 10, 11, 12, 13]),
                                 is_extended_id=False))
            link.send(b"intact")
            assert link.recv(5.0) == b"intact"
            assert link.recv(0.05) is None
            stats = link.stats
    finally:
        raw.shutdown()
    assert stats["WrongSequenceNumberError"] == 1
    assert stats["isotp_errors"] >= 1 and stats["packets_received"] == 1


def test_close_stops_every_thread_and_closing_twice_is_harmless(channel: str) -> None:
    before = set(threading.enumerate())
    link, device = _open_pair(channel, fd=True)
    with _Echo(device):
        link.send(bytes(300))
        assert link.recv(5.0) == bytes(300)
        link.close()
        link.close()
    assert set(threading.enumerate()) == before
    with pytest.raises(LinkError, match="closed"):
        link.send(b"x")


def test_passed_in_bus_is_shared_and_not_shut_down(channel: str) -> None:
    bus = can.Bus(interface="virtual", channel=channel)
    other = can.Bus(interface="virtual", channel=channel)
    other.set_filters([{"can_id": 0x123, "can_mask": 0x7FF, "extended": False}])
    device = CanIsotpDeviceEnd(channel=channel, tx_id=HOST_RX, rx_id=HOST_TX)
    try:
        before = set(threading.enumerate())
        link = CanIsotpLink("can://shared", interface="virtual", channel=channel, tx_id=HOST_TX, rx_id=HOST_RX,
                            bus=bus)
        with _Echo(device):
            link.send(bytes(500))
            assert link.recv(5.0) == bytes(500)
            link.close()
        assert set(threading.enumerate()) <= before
        bus.send(can.Message(arbitration_id=0x123, data=b"alive", is_extended_id=False))  # still open
        assert bytes(other.recv(1.0).data) == b"alive"
    finally:
        other.shutdown()
        bus.shutdown()


def test_bus_shut_down_under_the_link_is_a_link_error_naming_the_url(channel: str) -> None:
    bus = can.Bus(interface="virtual", channel=channel)
    with CanIsotpLink("can://shared", interface="virtual", channel=channel, tx_id=HOST_TX, rx_id=HOST_RX,
                      bus=bus) as link:
        bus.shutdown()
        with pytest.raises(LinkError, match="can://shared.*python-can: Cannot operate on a closed bus"):
            link.send(b"hello")
        assert link.stats["can_errors"] >= 1


def test_passed_in_bus_with_a_notifier_keeps_it_running(channel: str) -> None:
    bus = can.Bus(interface="virtual", channel=channel)
    theirs: list[int] = []
    notifier = can.Notifier(bus, [lambda msg: theirs.append(msg.arbitration_id)], timeout=0.02)
    device = CanIsotpDeviceEnd(channel=channel, tx_id=HOST_RX, rx_id=HOST_TX)
    try:
        with CanIsotpLink("can://shared", interface="virtual", channel=channel, tx_id=HOST_TX, rx_id=HOST_RX,
                          bus=bus) as link, _Echo(device):
            link.send(b"ping")
            assert link.recv(5.0) == b"ping"
        assert not notifier.stopped and len(notifier.listeners) == 1
        assert theirs == [HOST_RX]  # the owner's listener still saw the board's reply
    finally:
        notifier.stop()
        bus.shutdown()


def test_isotp_overrides_reach_the_wire(channel: str) -> None:
    spy = can.Bus(interface="virtual", channel=channel)
    link, device = _open_pair(channel, isotp_params={"blocksize": 8, "stmin": 0xF1})
    try:
        with link, _Echo(device):
            link.send(bytes(range(200)) * 20)
            assert link.recv(5.0) == bytes(range(200)) * 20
        host_fc = [bytes(m.data[:3]) for m in iter(lambda: spy.recv(0), None)
                   if m.arbitration_id == HOST_TX and m.data[0] >> 4 == 3]
    finally:
        spy.shutdown()
    # the host received 4000 bytes in 8-frame blocks: one flow control per block, all BS=8, STmin=100 us
    assert len(host_fc) == 1 + (4000 - 6) // 7 // 8
    assert set(host_fc) == {bytes([0x30, 8, 0xF1])}
