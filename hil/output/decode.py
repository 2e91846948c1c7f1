"""Read object-list cycles back: CAN messages or a BLF/ASC log -> decoded cycles (cantools + our DBC).

Used by ``hil can-decode LOG`` and by the tests; a vehicle-side tool reads the same
frames with the same DBC.
"""
from __future__ import annotations

import math
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import can

from hil.output.ars408 import EXTENDED_ID, GENERAL_ID, QUALITY_ID, STATUS_ID, load_dbc

__all__ = ["Cycle", "decode_messages", "decode_log", "format_cycles"]

_DYN_NAMES = {0: "moving", 1: "stationary", 2: "oncoming", 3: "stat.cand", 4: "unknown", 5: "cross.stat",
              6: "cross.mov", 7: "stopped"}


@dataclass
class Cycle:
    """One decoded object-list cycle.

    Attributes
    ----------
    meas_counter : int
        ``Obj_MeasCounter`` (the radar frame index modulo 65536).
    n_objects : int
        ``Obj_NofObjects`` as announced by the status message.
    objects : list of dict
        Decoded ``Obj_1_General`` signals per object (physical values), with the object's
        ``Obj_2_Quality`` / ``Obj_3_Extended`` signals merged in when they were sent.
    timestamp : float
        Time of the status message.
    """

    meas_counter: int
    n_objects: int
    timestamp: float
    objects: list[dict[str, Any]] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        """As many objects as announced."""
        return len(self.objects) == self.n_objects


def decode_messages(messages: Iterable[can.Message]) -> list[Cycle]:
    """Group messages into cycles (each starts at an ``Obj_0_Status``) and decode them.

    Messages before the first status message and other identifiers are ignored.
    """
    db = load_dbc()
    status, general = db.get_message_by_frame_id(STATUS_ID), db.get_message_by_frame_id(GENERAL_ID)
    extra = {QUALITY_ID: db.get_message_by_frame_id(QUALITY_ID), EXTENDED_ID: db.get_message_by_frame_id(EXTENDED_ID)}
    cycles: list[Cycle] = []
    for msg in messages:
        if msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
            continue
        fid = msg.arbitration_id
        if fid == STATUS_ID:
            v = status.decode(bytes(msg.data), decode_choices=False)
            cycles.append(Cycle(int(v["Obj_MeasCounter"]), int(v["Obj_NofObjects"]), float(msg.timestamp)))
        elif not cycles:
            continue
        elif fid == GENERAL_ID:
            cycles[-1].objects.append(dict(general.decode(bytes(msg.data), decode_choices=False)))
        elif fid in extra:
            v = extra[fid].decode(bytes(msg.data), decode_choices=False)
            for obj in reversed(cycles[-1].objects):  # belongs to the object of the same ID
                if obj["Obj_ID"] == v["Obj_ID"]:
                    obj.update({k: val for k, val in v.items() if k != "Obj_ID"})
                    break
    return cycles


def decode_log(path: str | os.PathLike[str]) -> list[Cycle]:
    """Decode the cycles of a BLF or ASC log written by the output."""
    reader = can.LogReader(os.fspath(path))
    try:
        return decode_messages(reader)
    finally:
        stop = getattr(reader, "stop", None)
        if stop is not None:
            stop()


def format_cycles(cycles: list[Cycle]) -> str:
    """Text of the target list of each cycle (range and azimuth recomputed from DistLong/DistLat)."""
    lines: list[str] = []
    for c in cycles:
        note = "" if c.complete else f"  INCOMPLETE: {len(c.objects)} of {c.n_objects} objects"
        lines.append(f"cycle {c.meas_counter}: {c.n_objects} objects{note}")
        if c.objects:
            lines.append(f"  {'id':>3} {'long m':>8} {'lat m':>7} {'vlong':>7} {'vlat':>6} {'dynprop':>10} "
                         f"{'rcs':>6} {'range m':>8} {'az deg':>7}")
        for o in c.objects:
            x, y = float(o["Obj_DistLong"]), float(o["Obj_DistLat"])
            lines.append(f"  {int(o['Obj_ID']):>3} {x:8.1f} {y:7.1f} {float(o['Obj_VrelLong']):7.2f} "
                         f"{float(o['Obj_VrelLat']):6.2f} {_DYN_NAMES.get(int(o['Obj_DynProp']), '?'):>10} "
                         f"{float(o['Obj_RCS']):6.1f} {math.hypot(x, y):8.2f} {math.degrees(math.atan2(y, x)):7.1f}")
    if not cycles:
        lines.append("(no object-list cycles)")
    return "\n".join(lines)
