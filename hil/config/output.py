"""``[output]``: where processed target lists go besides the recording (``[output.can]``).

Keys and defaults are documented in ``docs/configuration.md`` and ``docs/can-output.md``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import PurePath
from typing import Any, ClassVar

from hil.config._reader import TableReader, plain, show, toml_type

__all__ = ["CAN_INTERFACES", "PRIORITIES", "LOG_SUFFIXES", "CanOutputSection", "OutputSection"]

# python-can's interface names (can.interfaces.VALID_INTERFACES), listed here so a config
# is checked without importing every backend.
CAN_INTERFACES = ("canalystii", "cantact", "etas", "gs_usb", "iscan", "ixxat", "kvaser", "neousys", "neovi",
                  "nican", "nixnet", "pcan", "robotell", "seeedstudio", "serial", "slcan", "socketcan",
                  "socketcand", "systec", "udp_multicast", "usb2can", "vector", "virtual")
PRIORITIES = ("nearest", "strongest")
LOG_SUFFIXES = (".blf", ".asc")


@dataclass(frozen=True)
class CanOutputSection:
    """``[output.can]``: the ARS 408 object list on a CAN bus.

    Attributes
    ----------
    enabled : bool
        Send the object list (and write its log) during sessions.
    interface : str
        python-can interface name (``virtual``, ``socketcan``, ``pcan``, ``vector``, ...).
    channel : str or int
        The interface's channel (``"can0"``, ``0``, a virtual channel name).
    bitrate : int
        Bus bit rate, bit/s (the budget below is computed from it).
    log : str
        BLF or ASC log of what was sent (python-can's writers); a relative path is taken
        next to the recording; ``""`` writes no log.
    max_bus_load : float
        Share of the bit rate the worst-case cycle (bit stuffing included) may take at the
        frame rate, in (0, 1]; objects beyond it are left out of the cycle.
    priority : {"nearest", "strongest"}
        Which objects are kept when the cycle is capped (and their order on the bus).
    quality, extended : bool
        Also send ``Obj_2_Quality`` (0x60C) / ``Obj_3_Extended`` (0x60D) per object.
    queue_cycles : int
        Cycles the transmit queue holds; a cycle that finds it full is dropped whole.
    send_timeout_s : float
        How long the sending thread waits for one frame to be accepted by the interface.
    rcs_offset_db : float
        Added to a target's level (dB full scale) for ``Obj_RCS``.
    stationary_mps : float
        Ground speed along the line of sight below which ``Obj_DynProp`` is stationary.
    host, port : str, int
        The socketcand server (``interface = "socketcand"`` only, where ``host`` is
        required; ``port`` defaults to socketcand's 29536; ``hil mock serve --socketcand``
        prints both in its ``can-bus`` line).
    min_cycle_s : float
        Shortest time between two object-list cycles on the bus: with frames shorter than
        this the tracker is still fed every frame, but a cycle goes out only once this much
        frame time has passed since the last one (the budget is computed on it).
    """

    KEYS: ClassVar[tuple[str, ...]] = ("enabled", "interface", "channel", "bitrate", "log", "max_bus_load",
                                       "priority", "quality", "extended", "queue_cycles", "send_timeout_s",
                                       "rcs_offset_db", "stationary_mps", "host", "port", "min_cycle_s")

    enabled: bool = True
    interface: str = "virtual"
    channel: str | int = "radar-out"
    bitrate: int = 500_000
    log: str = "can.blf"
    max_bus_load: float = 0.6
    priority: str = "nearest"
    quality: bool = False
    extended: bool = False
    queue_cycles: int = 8
    send_timeout_s: float = 0.05
    rcs_offset_db: float = 0.0
    stationary_mps: float = 0.5
    host: str = ""
    port: int = 29536
    min_cycle_s: float = 0.005

    @classmethod
    def from_reader(cls, t: TableReader) -> CanOutputSection:
        """Validate the ``[output.can]`` table."""
        interface = t.string("interface", cls.interface, choices=CAN_INTERFACES)
        host = t.data.get("host", cls.host)
        if not isinstance(host, str):
            raise t.fail("host", host, f"must be a string (the socketcand server's address), got {toml_type(host)}")
        port = t.integer("port", cls.port, ge=1, le=65535)
        if interface == "socketcand" and not host:
            raise t.fail("host", host, "must name the socketcand server (interface = \"socketcand\")")
        if interface != "socketcand" and host:
            raise t.fail("host", host, f"only applies to interface = \"socketcand\" (not {interface!r})")
        return cls(host=host, port=port, enabled=t.boolean("enabled", cls.enabled),
                   interface=interface,
                   channel=_channel(t),
                   bitrate=t.integer("bitrate", cls.bitrate, ge=10_000, le=1_000_000),
                   log=_log(t),
                   max_bus_load=t.number("max_bus_load", cls.max_bus_load, gt=0.0, le=1.0),
                   priority=t.string("priority", cls.priority, choices=PRIORITIES),
                   quality=t.boolean("quality", cls.quality),
                   extended=t.boolean("extended", cls.extended),
                   queue_cycles=t.integer("queue_cycles", cls.queue_cycles, ge=1, le=1000),
                   send_timeout_s=t.number("send_timeout_s", cls.send_timeout_s, gt=0.0, le=10.0),
                   rcs_offset_db=t.number("rcs_offset_db", cls.rcs_offset_db),
                   stationary_mps=t.number("stationary_mps", cls.stationary_mps, ge=0.0),
                   min_cycle_s=t.number("min_cycle_s", cls.min_cycle_s, ge=0.0, le=10.0))

    def to_dict(self) -> dict[str, Any]:
        """The resolved table."""
        return plain(self)


def _channel(t: TableReader) -> str | int:
    value = t.data.get("channel", CanOutputSection.channel)
    if isinstance(value, bool) or not isinstance(value, (str, int)):
        raise t.fail("channel", value, f"must be a string or an integer, got {toml_type(value)}")
    if isinstance(value, str) and not value:
        raise t.fail("channel", value, "must not be empty")
    return value


def _log(t: TableReader) -> str:
    value = t.data.get("log", CanOutputSection.log)
    if not isinstance(value, str):
        raise t.fail("log", value, f"must be a string (a .blf or .asc path, or \"\" for none), got {toml_type(value)}")
    if value and PurePath(value).suffix.lower() not in LOG_SUFFIXES:
        raise t.fail("log", value, f"must end in {' or '.join(LOG_SUFFIXES)} (python-can's BLF or ASC writer), "
                     f"or be \"\" for no log; got suffix {show(PurePath(value).suffix)}")
    return value


@dataclass(frozen=True)
class OutputSection:
    """``[output]``: the session's outputs besides the recording (today: ``[output.can]``)."""

    KEYS: ClassVar[tuple[str, ...]] = ("can",)

    can: CanOutputSection = field(default_factory=CanOutputSection)

    @classmethod
    def from_table(cls, data: Any) -> OutputSection:
        """Validate ``[output]`` (``None``: all defaults)."""
        t = TableReader(data, "output", cls.KEYS)
        return cls(can=CanOutputSection.from_reader(t.table("can", CanOutputSection.KEYS)))

    def to_dict(self) -> dict[str, Any]:
        """The resolved tables."""
        return {"can": self.can.to_dict()}
