"""The ADC's sample data rate against what its link carries (a check at config load).

A board that produces samples faster than its link carries them must overflow: paced by
its sample clock it drops what does not fit and announces it (OVERFLOW frames). Such a
config is refused when it is loaded, naming both rates, unless ``bench.allow_overflow =
true`` says the user wants exactly that (e.g. to test overflow handling).

The capacities are upper bounds, so a refused config really cannot fit:

* hardware links, nominal figures of the link kind (protocol framing, COBS and block
  headers, about 0.5 % on 8 KiB blocks, are not subtracted):

  - serial: ``baud / 10`` bytes/s (8N1: 10 bit times per byte) at the URL's ``baud``
    (default 921600). A USB-CDC device ignores the baud rate; give the rate it really
    carries as ``baud`` or opt in.
  - USB 2.0 high-speed bulk: 13 packets of 512 bytes per 125 us microframe,
    53.248 MB/s (USB 2.0 specification, table 5-10, the bulk maximum).
  - CAN via ISO-TP: consecutive frames carry 7 (classic) or 63 (CAN FD, 64-byte frames)
    payload bytes; a frame takes 111 bit times on classic CAN (47 + 8 per data byte,
    ISO 11898-1, no stuff bits), on CAN FD 29 bit times at the URL's ``bitrate`` plus
    548 at the data bit rate. The URL's ``bitrate`` (default 1 Mbit/s, the classic
    maximum) sets the arbitration rate; the data phase is taken at 8 Mbit/s, the
    highest rate CAN FD transceivers are specified for (CiA 601-4 SIC), because the
    data bit rate is set on the interface, not in the URL. 29-bit identifiers add 20
    bit times per frame.

* mock links (``bench.mode = "mock"``): what the physical-layer stand-ins carried in
  ``bench/link_capacity.py`` on the project's 2-core VM at load average 1.5
  (``docs/configuration.md`` also gives a run under more load), rounded down: a pty
  38 MB/s, the pyusb backend 300 MB/s, ISO-TP on python-can's virtual CAN FD bus
  2.0 MB/s. An unpaced mock run (``mock.realtime = false``) has no
  sample clock to fall behind: the board waits for the link, so it is not checked.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from drivers.links import parse_link_url

__all__ = [
    "MOCK_LINK_BYTES_PER_S",
    "USB2_HS_BULK_BYTES_PER_S",
    "CAN_FD_DATA_BITRATE",
    "SAMPLE_BYTES",
    "LinkBudget",
    "adc_data_rate",
    "check_adc_rate",
    "link_capacity",
]

#: Bytes per CI16 I/Q sample on the wire (int16 I + int16 Q).
SAMPLE_BYTES = 4
#: USB 2.0 high-speed bulk maximum: 13 x 512 B per 125 us microframe, bytes/s.
USB2_HS_BULK_BYTES_PER_S = 13 * 512 * 8000
#: Data-phase bit rate assumed for CAN FD (highest specified transceiver rate), bit/s.
CAN_FD_DATA_BITRATE = 8_000_000
#: Arbitration bit rate assumed when a CAN URL gives none (classic CAN maximum), bit/s.
CAN_DEFAULT_BITRATE = 1_000_000
#: Default serial baud rate (drivers.links.open_link's default).
SERIAL_DEFAULT_BAUD = 921_600
#: Measured sample throughput of the mock stand-ins, bytes/s (bench/link_capacity.py).
MOCK_LINK_BYTES_PER_S = {"serial": 38e6, "usb": 300e6, "can": 2.0e6, "tcp": 150e6}

_MOCK_NAMES = {"serial": "a pty", "usb": "the mock pyusb backend", "can": "ISO-TP on the virtual CAN FD bus",
               "tcp": "a loopback TCP socket"}

#: socket:// on hardware: a board (or the mock server of another machine) behind
#: 100BASE-TX Ethernet, 12.5 MB/s raw; nominal, the framing overhead is small.
SOCKET_BYTES_PER_S = 12.5e6


@dataclass(frozen=True)
class LinkBudget:
    """A data rate or capacity, bytes/s, and how it was worked out (for messages)."""

    bytes_per_s: float
    how: str

    def __str__(self) -> str:
        return f"{self.bytes_per_s / 1e6:.3g} MB/s ({self.how})"


def adc_data_rate(*, samples_per_frame: int, ticks_per_frame: int, sample_rate_hz: float,
                  frame_interval_s: float) -> LinkBudget:
    """Average sample data rate of the ADC board, bytes/s.

    ``4 B x samples_per_frame / period``, the period being ``frame_interval_s`` or, back
    to back (0), one frame: ``ticks_per_frame / sample_rate_hz``.
    """
    if frame_interval_s > 0.0:
        period, which = frame_interval_s, "bench.frame_interval_s"
    else:
        period, which = ticks_per_frame / sample_rate_hz, "frame duration, back to back"
    rate = SAMPLE_BYTES * samples_per_frame / period
    return LinkBudget(rate, f"{SAMPLE_BYTES} B x {samples_per_frame} samples per frame / "
                            f"{period * 1e3:.4g} ms {which}")


def _can_capacity(params: dict[str, str]) -> LinkBudget:
    fd = params.get("fd", "0") == "1"
    ext = params.get("ext", "0") == "1"
    try:
        bitrate = int(params["bitrate"], 0) if params.get("bitrate") else CAN_DEFAULT_BITRATE
    except ValueError:
        bitrate = CAN_DEFAULT_BITRATE  # the URL check reports the bad value
    extra = 20 if ext else 0
    if fd:
        seconds = (29 + extra) / bitrate + 548 / CAN_FD_DATA_BITRATE
        return LinkBudget(63 / seconds, f"CAN FD ISO-TP, 63 B per frame at {bitrate / 1e6:g} Mbit/s arbitration "
                                        f"+ {CAN_FD_DATA_BITRATE / 1e6:g} Mbit/s data phase")
    return LinkBudget(7 * bitrate / (111 + extra), f"classic CAN ISO-TP, 7 B per {111 + extra}-bit frame at "
                                                   f"{bitrate / 1e6:g} Mbit/s")


def link_capacity(link: str, *, mock: bool) -> LinkBudget:
    """What one link carries at most, bytes/s.

    Parameters
    ----------
    link : str
        A link kind (mock mode: ``"serial"``, ``"usb"``, ``"can"``) or a link URL.
    mock : bool
        Mock bench: the measured figure of the stand-in of that kind.
    """
    if mock:
        return LinkBudget(MOCK_LINK_BYTES_PER_S[link], f"{_MOCK_NAMES[link]}, measured by bench/link_capacity.py")
    scheme, _, params = parse_link_url(link)
    if scheme == "serial":
        try:
            baud = int(params.get("baud", str(SERIAL_DEFAULT_BAUD)), 0)
        except ValueError:
            baud = SERIAL_DEFAULT_BAUD
        return LinkBudget(baud / 10, f"serial 8N1 at {baud} baud")
    if scheme == "usb":
        return LinkBudget(USB2_HS_BULK_BYTES_PER_S, "USB 2.0 high-speed bulk maximum")
    if scheme == "socket":
        return LinkBudget(SOCKET_BYTES_PER_S, "TCP socket, nominal 100 Mbit/s Ethernet")
    return _can_capacity(params)


def adc_link(cfg: Any) -> str:
    """The ADC's link: its URL (hardware) or mock link kind; a mock bench in its own process
    serves every board on loopback TCP, whatever ``[links]`` says."""
    if cfg.bench.is_mock and cfg.mock.process == "separate":
        return "tcp"
    return cfg.links.adc


def check_adc_rate(cfg: Any, *, samples_per_frame: int, ticks_per_frame: int) -> tuple[LinkBudget, LinkBudget] | None:
    """The ADC's (data rate, link capacity) if the rate exceeds the capacity, else ``None``.

    ``None`` too when the check does not apply: ``bench.allow_overflow`` is set, or an
    unpaced mock run (``mock.realtime = false``) waits for its link.
    """
    mock = cfg.bench.is_mock
    if cfg.bench.allow_overflow or (mock and not cfg.mock.realtime):
        return None
    rate = adc_data_rate(samples_per_frame=samples_per_frame, ticks_per_frame=ticks_per_frame,
                         sample_rate_hz=cfg.timing.sample_rate_hz, frame_interval_s=cfg.bench.frame_interval_s)
    capacity = link_capacity(adc_link(cfg), mock=mock)
    return (rate, capacity) if rate.bytes_per_s > capacity.bytes_per_s else None
