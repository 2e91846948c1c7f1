"""The session's CAN object-list output: tracker -> priority cap -> ARS 408 encoding -> sender.

:class:`CanObjectOutput` is called once per processed valid frame with that frame's target
rows. It gives each row the stable ID of its track (:class:`hil.tracking.Tracker`), keeps
the highest-priority objects that fit the bus-load budget, encodes the cycle with cantools
from the project's DBC and hands it to the sending thread. Nothing here blocks on the bus.

Cycle: every frame updates the tracker, but a cycle is encoded and sent only when
``min_cycle_s`` of frame time has passed since the last one (with 1 ms frames a 500 kbit/s
bus could not carry one per frame; encoding them would only cost host time).

Budget: the worst-case cycle (``Obj_0_Status`` plus ``k`` times the per-object messages,
each at its worst-case stuffed length, :func:`hil.output.busload.worst_case_bits`) must
fit ``max_bus_load * bitrate * max(frame_period_s, min_cycle_s)``; ``k`` is capped at the
largest count that fits (and at 255, the range of ``Obj_NofObjects``).
"""
from __future__ import annotations

import logging
from collections import Counter
from pathlib import Path
from typing import Any

import can
import numpy as np

from hil.config.output import CanOutputSection
from hil.errors import HilError
from hil.output.ars408 import ObjectListEncoder
from hil.output.busload import worst_case_bits, worst_case_cycle_bits
from hil.output.sender import CanSender
from hil.tracking import Tracker

log = logging.getLogger(__name__)

__all__ = ["OutputError", "CanObjectOutput", "object_cap", "open_can_bus", "planned_bus_load"]

_MAX_OBJECTS = 255  # Obj_NofObjects is 8 bits


class OutputError(HilError, OSError):
    """An output (CAN bus, log file) cannot be opened or does not fit its budget."""


def object_cap(*, bitrate: int, frame_period_s: float, max_bus_load: float, status_bytes: int,
               object_bytes: list[int]) -> int:
    """Largest object count whose worst-case cycle fits the bus-load budget.

    Raises
    ------
    OutputError
        If not even the status message fits.
    """
    budget = max_bus_load * bitrate * frame_period_s
    fixed = worst_case_bits(status_bytes)
    per_object = sum(worst_case_bits(n) for n in object_bytes)
    if fixed > budget:
        raise OutputError(f"output.can: the {fixed}-bit Obj_0_Status alone exceeds the budget of "
                          f"output.can.max_bus_load = {max_bus_load} x bitrate {bitrate} bit/s x frame period "
                          f"{frame_period_s * 1e3:.3f} ms = {budget:.0f} bits per cycle")
    return int(min(_MAX_OBJECTS, (budget - fixed) // per_object))


def planned_bus_load(section: CanOutputSection, *, frame_period_s: float) -> tuple[float, int]:
    """Worst-case bus load of one cycle and the object cap of ``[output.can]`` at this frame period.

    The load is :func:`~hil.output.busload.worst_case_cycle_bits` of a cycle with the capped
    number of objects over ``bitrate x max(frame_period_s, min_cycle_s)`` (at most ``max_bus_load``), as in
    the session summary's ``worst_case_bus_load``.

    Raises
    ------
    OutputError
        If not even the status message fits the budget.
    """
    encoder = ObjectListEncoder(quality=section.quality, extended=section.extended)
    cycle_s = max(frame_period_s, section.min_cycle_s)  # one cycle per min_cycle_s at most, as the output sends
    cap = object_cap(bitrate=section.bitrate, frame_period_s=cycle_s, max_bus_load=section.max_bus_load,
                     status_bytes=encoder.status_length, object_bytes=encoder.messages_per_object)
    worst = worst_case_cycle_bits(encoder.status_length, encoder.messages_per_object, cap)
    return worst / (section.bitrate * cycle_s), cap


def open_can_bus(section: CanOutputSection) -> can.BusABC:
    """Open the bus ``[output.can]`` names (``OutputError`` naming the keys on failure)."""
    extra = {"host": section.host, "port": section.port} if section.interface == "socketcand" else {}
    try:
        return can.Bus(interface=section.interface, channel=section.channel, bitrate=section.bitrate, **extra)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        where = f" on {section.host}:{section.port}" if extra else ""
        raise OutputError(f"output.can: cannot open interface {section.interface!r} channel {section.channel!r}{where} "
                          f"at {section.bitrate} bit/s: {exc}") from exc


def priority_order(key: list[float], keep: list[int]) -> list[int]:
    """The indices ``keep`` ordered by ``key`` ascending, stable, NaN last: what
    ``keep[numpy.argsort(key[keep], kind="stable")]`` gives, on Python floats (a cycle
    holds a few rows, where numpy's call overhead is most of the cost)."""
    return sorted(keep, key=lambda k: (key[k] != key[k], key[k]))  # key != key: NaN


class CanObjectOutput:
    """One session's object-list output on CAN.

    Parameters
    ----------
    section : CanOutputSection
        ``[output.can]``.
    frame_period_s : float
        Start-to-start time of the radar frames (the cycle period of the budget).
    log_path : path, optional
        Where to write the BLF/ASC log (already resolved; ``None``: no log).
    bus : can.BusABC, optional
        The bus to use (not closed here); default: open the one the section names.
    tracker : Tracker, optional
        Default: a :class:`~hil.tracking.Tracker` with its default settings.
    """

    def __init__(self, section: CanOutputSection, *, frame_period_s: float, log_path: str | Path | None = None,
                 bus: can.BusABC | None = None, tracker: Tracker | None = None) -> None:
        if not frame_period_s > 0:
            raise OutputError(f"output.can: frame period must be > 0 s, got {frame_period_s!r}")
        self.section = section
        self.frame_period_s = float(frame_period_s)
        #: Time budgeted per cycle: the frame period, or ``min_cycle_s`` when frames are shorter.
        self.cycle_period_s = max(self.frame_period_s, float(section.min_cycle_s))
        self.encoder = ObjectListEncoder(quality=section.quality, extended=section.extended,
                                         rcs_offset_db=section.rcs_offset_db, stationary_mps=section.stationary_mps)
        self.max_objects = object_cap(bitrate=section.bitrate, frame_period_s=self.cycle_period_s,
                                      max_bus_load=section.max_bus_load, status_bytes=self.encoder.status_length,
                                      object_bytes=self.encoder.messages_per_object)
        self.tracker = tracker or Tracker()
        if self.tracker.max_tracks > _MAX_OBJECTS + 1:
            raise OutputError(f"output.can: tracker IDs go up to {self.tracker.max_tracks - 1}, "
                              f"Obj_ID carries 0..{_MAX_OBJECTS}")
        self.frames = 0            #: frames offered (each one updates the tracker)
        self.cycles = 0            #: cycles encoded and submitted (one per frame unless min_cycle_s skips some)
        self._last_slot = -np.inf  # min_cycle_s slot of the frame time of the last cycle
        self.objects_queued = 0    #: objects in cycles the transmit queue accepted
        self.objects_capped = 0    #: objects left out by the bus-load cap
        self.untracked = 0         #: rows without a track ID (ID pool full)
        self.errors: Counter[str] = Counter()
        owns = bus is None
        bus = open_can_bus(section) if bus is None else bus
        try:
            self.sender = CanSender(bus, queue_cycles=section.queue_cycles, send_timeout_s=section.send_timeout_s,
                                    log_path=log_path, owns_bus=owns)
        except Exception as exc:
            if owns:
                bus.shutdown()
            raise OutputError(f"output.can.log: cannot open {str(log_path)!r}: {exc}") from exc

    def frame(self, frame_index: int, t_s: float, rows: np.ndarray) -> None:
        """Track, cap, encode and queue one valid frame's targets (never raises on values)."""
        try:
            self._frame(int(frame_index), float(t_s), rows)
        except Exception as exc:  # the acquisition loop must go on; the summary says what went wrong
            self.errors[type(exc).__name__] += 1
            if sum(self.errors.values()) == 1:
                log.exception("CAN output of frame %s failed", frame_index)

    def _frame(self, frame_index: int, t_s: float, rows: np.ndarray) -> None:
        self.frames += 1
        ids = self.tracker.update(rows, t_s)
        # At most one cycle per min_cycle_s slot of frame time (the bus could not carry more):
        # a fixed grid, so a frame left out (invalid, clipped) does not shift later cycles;
        # the tolerance keeps a frame time on a slot boundary in its slot.
        step = self.section.min_cycle_s
        slot = np.floor(t_s / step + 1e-9) if step > 0 else np.inf
        if step > 0 and slot <= self._last_slot:
            return
        self._last_slot = slot
        self.cycles += 1
        # priority order on Python floats (a frame holds a few rows): ascending, stable, NaN
        # last, as numpy's stable argsort orders them
        id_list = ids.tolist()
        keep = [k for k, i in enumerate(id_list) if i >= 0]
        self.untracked += rows.size - len(keep)
        if self.section.priority == "nearest":
            key = rows["range_m"].tolist()
        else:
            key = [-x for x in rows["power_db"].tolist()]
        chosen_list = priority_order(key, keep)
        if len(chosen_list) > self.max_objects:
            self.objects_capped += len(chosen_list) - self.max_objects
            chosen_list = chosen_list[: self.max_objects]
        chosen = np.array(chosen_list, dtype=np.intp)
        sel_ids = ids[chosen]
        confirmed = new = None
        if self.section.quality:
            tracks = {t.id: t for t in self.tracker.tracks}
            confirmed = np.array([tracks[i].confirmed for i in sel_ids], dtype=bool)
            new = np.array([tracks[i].age == 1 for i in sel_ids], dtype=bool)
        cycle = self.encoder.cycle(rows[chosen], sel_ids, frame_index, ego_speed_mps=self.sender.ego_speed_mps,
                                   confirmed=confirmed, new=new)
        if self.sender.submit(cycle):
            self.objects_queued += len(chosen_list)

    def close(self) -> dict[str, Any]:
        """Flush and stop sending; the summary of the session's output (plain data)."""
        st = self.sender.close()
        s = self.section
        worst = worst_case_cycle_bits(self.encoder.status_length, self.encoder.messages_per_object, self.max_objects)
        budget_bits = s.bitrate * self.cycle_period_s
        return {
            "interface": s.interface, "channel": s.channel, "bitrate": s.bitrate,
            "log": str(self.sender.log_path) if self.sender.log_path is not None else "",
            "frames": self.frames, "min_cycle_s": s.min_cycle_s,
            "cycles": self.cycles, "cycles_sent": st.cycles_sent,
            "dropped_queue_full": st.dropped_queue_full, "dropped_bus_error": st.dropped_bus_error,
            "truncated_bus_error": st.truncated_bus_error,
            "frames_sent": st.frames_sent, "objects_queued": self.objects_queued,
            "objects_capped": self.objects_capped, "max_objects": self.max_objects,
            "untracked": self.untracked, "clipped": dict(self.encoder.clipped),
            # the bus's share over the frames' time (cycles skipped by min_cycle_s carry nothing)
            "bus_load": st.bits_sent / (s.bitrate * self.frame_period_s * self.frames) if self.frames else 0.0,
            "worst_case_bus_load": worst / budget_bits,
            "speed_messages": st.speed_messages,
            "errors": st.errors + [f"{name} x{n}" for name, n in self.errors.items()],
        }
