"""Links to boards, opened from a URL.

=========================================================  ==========================
URL                                                        link
=========================================================  ==========================
``serial:///dev/ttyACM0?baud=921600``                      :class:`SerialLink` (pyserial)
``usb://1209:0001?serial=SN123&interface=0``               :class:`UsbLink` (pyusb)
``can://socketcan/can0?tx=0x600&rx=0x601&fd=1``            :class:`CanIsotpLink` (python-can + ISO-TP)
``can://socketcand/can0?host=10.0.0.2&port=29536&tx=..``   :class:`CanIsotpLink` on a socketcand server's bus
``socket://127.0.0.1:40123``                               :class:`SerialLink` on pyserial's TCP handler
=========================================================  ==========================

``socket://HOST:PORT`` is pyserial's own URL (a serial-over-TCP adapter, or
``hil mock serve``), passed to pyserial unchanged; ``serial://socket://HOST:PORT`` is the
same link.

``can://socketcand/CHANNEL?host=HOST&port=PORT&tx=..&rx=..`` reaches a CAN bus served by a
socketcand daemon (python-can's ``socketcand`` interface; ``port`` defaults to 29536, the
daemon's own default; ``hil mock serve --socketcand`` serves the mock bench's bus this
way). ``host=`` and ``port=`` belong to that interface only. socketcand carries classic
CAN frames, so such a link cannot set ``fd=1``.

Backends and buses are passed in, never reached for globally: ``open_link(url,
usb_backend=...)`` selects a pyusb backend object (the mock bench passes its own), and
``can_bus=`` hands over an already open python-can bus.
"""
from __future__ import annotations

from typing import Any
from urllib.parse import parse_qs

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


#: socketcand's default TCP port (the daemon's and python-can's documentation).
SOCKETCAND_DEFAULT_PORT = 29536


def _socketcand_kwargs(url: str, interface: str, params: dict[str, str]) -> dict[str, object]:
    """python-can's socketcand arguments (host, port) from a can:// URL; {} for other interfaces."""
    if interface != "socketcand":
        given = sorted({"host", "port"} & params.keys())
        if given:
            raise LinkUrlError(f"link URL {url!r}: {', '.join(given)}= only apply to can://socketcand/ URLs")
        return {}
    if not params.get("host"):
        raise LinkUrlError(f"link URL {url!r}: can://socketcand/ needs the server's address as host=")
    if params.get("fd", "0") == "1":
        raise LinkUrlError(f"link URL {url!r}: socketcand carries classic CAN frames; fd=1 is not possible")
    port = _int(params.get("port", str(SOCKETCAND_DEFAULT_PORT)), "port", url)
    if not 1 <= port <= 65535:
        raise LinkUrlError(f"port={port} in link URL {url!r} is outside 1..65535")
    return {"host": params["host"], "port": port}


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

        _check_params(url, params, {"tx", "rx", "fd", "ext", "bitrate", "max_packet", "host", "port"})
        interface, _, channel = target.partition("/")
        if not interface or not channel:
            raise LinkUrlError(f"link URL {url!r}: expected can://INTERFACE/CHANNEL?tx=..&rx=..")
        bus_kwargs = _socketcand_kwargs(url, interface, params)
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
            bus_kwargs=bus_kwargs,
            bus=can_bus,
        )
    raise LinkUrlError(f"unknown link scheme {scheme!r} in {url!r} (expected serial, usb, can or socket)")
