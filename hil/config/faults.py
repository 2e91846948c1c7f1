"""``[mock.faults.<board>]``: seeded link faults of the mock bench (ignored in hardware mode).

One table per board (``modulator``, ``switch``, ``adc``); every key is optional and 0
means off. The mock bench hands them to ``mocks.phy.link_faults`` (no import of ``mocks``
here). Keys and meaning: docs/configuration.md, "[mock.faults]".
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from types import MappingProxyType
from typing import Any, ClassVar

from hil.config._reader import TableReader

__all__ = ["BoardFaults", "read_faults"]

BOARDS = ("modulator", "switch", "adc")


@dataclass(frozen=True)
class BoardFaults:
    """Fault rates of one board's link (see ``mocks.phy.link_faults.LinkFaults``)."""

    PROBABILITIES: ClassVar[tuple[str, ...]] = ("bit_error_rate", "drop_prob", "duplicate_prob", "reorder_prob",
                                                 "garbage_prob", "stall_prob", "error_frame_prob", "bus_off_prob",
                                                 "usb_stall_prob", "clip_prob")

    bit_error_rate: float = 0.0
    drop_prob: float = 0.0
    duplicate_prob: float = 0.0
    reorder_prob: float = 0.0
    garbage_prob: float = 0.0
    garbage_bytes: int = 16
    stall_prob: float = 0.0
    stall_s: float = 0.5
    unplug_after_frames: int = 0
    replug_after_s: float = 0.5
    error_frame_prob: float = 0.0
    bus_off_prob: float = 0.0
    bus_off_s: float = 0.2
    usb_stall_prob: float = 0.0
    clip_prob: float = 0.0

    @classmethod
    def from_reader(cls, t: TableReader) -> BoardFaults:
        values: dict[str, Any] = {name: t.number(name, 0.0, ge=0.0, lt=1.0) for name in cls.PROBABILITIES}
        values["garbage_bytes"] = t.integer("garbage_bytes", cls.garbage_bytes, ge=1, le=4096)
        values["stall_s"] = t.number("stall_s", cls.stall_s, ge=0.0, le=60.0)
        values["unplug_after_frames"] = t.integer("unplug_after_frames", 0, ge=0)
        values["replug_after_s"] = t.number("replug_after_s", cls.replug_after_s, ge=0.0, le=600.0)
        values["bus_off_s"] = t.number("bus_off_s", cls.bus_off_s, ge=0.0, le=60.0)
        return cls(**values)

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @property
    def enabled(self) -> bool:
        return any(getattr(self, n) > 0 for n in self.PROBABILITIES) or self.unplug_after_frames > 0


def read_faults(t: TableReader) -> Mapping[str, BoardFaults]:
    """``[mock.faults]`` -> board name -> :class:`BoardFaults` (only boards that have a table)."""
    keys = tuple(f.name for f in fields(BoardFaults))
    faults = t.table("faults", BOARDS)
    out = {}
    for board in BOARDS:
        if faults.has(board):
            out[board] = BoardFaults.from_reader(faults.table(board, keys))
    return MappingProxyType(out)
