"""``hil devices``: what is attached to this machine that a bench could use."""
from __future__ import annotations

from typing import Any

from serial.tools import list_ports

#: VID:PID of the bench boards (pid.codes test VID; the mock boards use the same ids).
BOARD_IDS = {(0x1209, 0x4D01): "modulator", (0x1209, 0x4D02): "RF switch", (0x1209, 0x4D03): "ADC board"}


def serial_ports() -> list[dict[str, Any]]:
    return [
        {"device": p.device, "description": p.description, "hwid": p.hwid,
         "board": BOARD_IDS.get((p.vid, p.pid), "") if p.vid is not None else ""}
        for p in sorted(list_ports.comports(), key=lambda p: p.device)
    ]


def usb_devices(backend: Any = None) -> tuple[list[dict[str, Any]], str]:
    """USB devices, or an empty list and the reason (e.g. libusb missing)."""
    from drivers.errors import DeviceError
    from drivers.links.usb import list_usb_devices

    try:
        devices = list_usb_devices(backend=backend)
    except DeviceError as exc:
        return [], str(exc)
    for d in devices:
        d["board"] = BOARD_IDS.get((d.get("vid"), d.get("pid")), "")
    return devices, ""


def can_configs() -> tuple[list[dict[str, Any]], str]:
    """python-can's detected interface configurations."""
    import logging

    import can

    # Probing loads every interface plug-in; each missing vendor library logs a warning.
    can_log = logging.getLogger("can")
    level = can_log.level
    can_log.setLevel(logging.ERROR)
    try:
        return [dict(c) for c in can.detect_available_configs()], ""
    except Exception as exc:  # interface plug-ins may fail in many ways; report, do not crash
        return [], f"python-can could not probe interfaces: {exc}"
    finally:
        can_log.setLevel(level)


def format_devices() -> str:
    out = ["Serial ports (pyserial):"]
    ports = serial_ports()
    out += [f"  {p['device']:20s} {p['description']}  {p['hwid']}" + (f"  <- {p['board']}" if p["board"] else "")
            for p in ports] or ["  (none)"]
    out.append("USB devices (pyusb):")
    devices, why = usb_devices()
    if why:
        out.append(f"  unavailable: {why}")
    else:
        out += [f"  {d['vid']:04x}:{d['pid']:04x} bus {d.get('bus')} addr {d.get('address')} "
                f"{d.get('manufacturer') or ''} {d.get('product') or ''} serial {d.get('serial') or '-'}"
                + (f"  <- {d['board']}" if d["board"] else "") for d in devices] or ["  (none)"]
    out.append("CAN interfaces (python-can):")
    configs, why = can_configs()
    if why:
        out.append(f"  {why}")
    # The virtual interface is always listed by python-can; udp_multicast is never used here.
    out += [f"  interface={c.get('interface')} channel={c.get('channel')}" for c in configs
            if c.get("interface") != "udp_multicast"] or ["  (none detected)"]
    return "\n".join(out)
