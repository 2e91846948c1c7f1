"""Links to boards, opened from a URL.

=========================================================  ==========================
URL                                                        link
=========================================================  ==========================
``serial:///dev/ttyACM0?baud=921600``                      :class:`SerialLink` (pyserial)
``usb://1209:0001?serial=SN123&interface=0``               :class:`UsbLink` (pyusb)
``can://socketcan/can0?tx=0x600&rx=0x601&fd=1``            :class:`CanIsotpLink` (python-can + ISO-TP)
``socket://127.0.0.1:40123``                               :class:`SerialLink` on pyserial's TCP handler
=========================================================  ==========================

``socket://HOST:PORT`` is pyserial's own URL (a serial-over-TCP adapter, or
``hil mock serve``), passed to pyserial unchanged; ``serial://socket://HOST:PORT`` is the
same link.

Backends and buses are passed in, never reached for globally: ``open_link(url,
usb_backend=...)`` selects a pyusb backend object (the mock bench passes its own), and
``can_bus=`` hands over an already open python-can bus.
"""
from __future__ import annotations

from typing import Any
from urllib.parse import parse_qs, urlsplit

from drivers.errors import LinkError
from drivers.links.base import ByteLink, PacketLink

__all__ = ["ByteLink", "PacketLink", "open_link", "parse_link_url"]


class LinkUrlError(LinkError, ValueError):
    """A link URL that cannot be understood."""


def _int(value: str, what: str, url: str) -> int:
    try:
        return int(value, 0)
    except ValueError:
        raise LinkUrlError(f"{what}={value!r} in link URL {url!r} is not an integer") from None


def parse_link_url(url: str) -> tuple[str, str, dict[str, str]]:
    """Split a link URL into ``(scheme, target, params)``; params are the query, last wins."""
    if "://" not in url:
        raise LinkUrlError(f"link URL {url!r} has no scheme (expected serial://, usb://, can:// or socket://)")
    scheme, rest = url.split("://", 1)
    target, _, query = rest.partition("?")
    params = {k: v[-1] for k, v in parse_qs(query, keep_blank_values=True).items()}
    return scheme.lower(), target, params


def _check_params(url: str, params: dict[str, str], allowed: set[str]) -> None:
    unknown = sorted(set(params) - allowed)
    if unknown:
        raise LinkUrlError(
            f"unknown parameter(s) {', '.join(unknown)} in link URL {url!r}; allowed: {', '.join(sorted(allowed))}"
        )


def open_link(url: str, *, usb_backend: Any = None, can_bus: Any = None) -> ByteLink | PacketLink:
    """Open the link a URL names.

    Parameters
    ----------
    url : str
        ``serial://``, ``usb://``, ``can://`` or ``socket://`` URL (see the module docstring).
    usb_backend : usb.backend.IBackend, optional
        pyusb backend used to find USB devices (default: pyusb's own choice, i.e. libusb).
    can_bus : can.BusABC, optional
        An open python-can bus to use instead of opening one from the URL.

    Raises
    ------
    LinkError
        Malformed URL (``LinkUrlError``) or a link that cannot be opened
        (``DeviceNotFoundError``).
    """
    scheme, target, params = parse_link_url(url)
    if scheme == "serial":
        from drivers.links.serial_link import SerialLink

        _check_params(url, params, {"baud", "rtscts"})
        if not target:
            raise LinkUrlError(f"link URL {url!r} names no serial port")
        return SerialLink(
            url,
            port=target,
            baudrate=_int(params.get("baud", "921600"), "baud", url),
            rtscts=params.get("rtscts", "0") == "1",
        )
    if scheme == "socket":
        from drivers.links.serial_link import SerialLink

        # pyserial parses its own URL (host, port, ?logging=) and names what is wrong
        return SerialLink(url, port=url)
    if scheme == "usb":
        from drivers.links.usb import UsbLink

        _check_params(url, params, {"serial", "interface"})
        vid_s, sep, pid_s = target.partition(":")
        if not sep:
            raise LinkUrlError(f"link URL {url!r}: expected usb://VID:PID (hex), got {target!r}")
        try:
            vid, pid = int(vid_s, 16), int(pid_s, 16)
        except ValueError:
            raise LinkUrlError(f"link URL {url!r}: VID:PID {target!r} is not hexadecimal") from None
        return UsbLink(
            url,
            vid=vid,
            pid=pid,
            serial_number=params.get("serial") or None,
            interface=_int(params.get("interface", "0"), "interface", url),
            backend=usb_backend,
        )
    if scheme == "can":
        from drivers.links.can_isotp import CanIsotpLink

        _check_params(url, params, {"tx", "rx", "fd", "ext", "bitrate", "max_packet"})
        interface, _, channel = target.partition("/")
        if not interface or not channel:
            raise LinkUrlError(f"link URL {url!r}: expected can://INTERFACE/CHANNEL?tx=..&rx=..")
        for key in ("tx", "rx"):
            if key not in params:
                raise LinkUrlError(f"link URL {url!r} lacks the ISO-TP id parameter {key}=")
        bitrate = params.get("bitrate")
        return CanIsotpLink(
            url,
            interface=interface,
            channel=channel,
            tx_id=_int(params["tx"], "tx", url),
            rx_id=_int(params["rx"], "rx", url),
            fd=params.get("fd", "0") == "1",
            extended_id=params.get("ext", "0") == "1",
            bitrate=_int(bitrate, "bitrate", url) if bitrate else None,
            max_packet=_int(params.get("max_packet", "8192"), "max_packet", url),
            bus=can_bus,
        )
    raise LinkUrlError(f"unknown link scheme {scheme!r} in {url!r} (expected serial, usb, can or socket)")
