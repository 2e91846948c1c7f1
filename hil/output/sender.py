"""Send whole object-list cycles on a python-can bus from a dedicated thread.

The acquisition thread only puts a finished cycle (a list of ``can.Message``) into a
bounded queue and never waits: a cycle that finds the queue full is dropped whole and
counted. The sending thread hands each frame to ``bus.send`` with a timeout; an
interface error on a cycle's first frame drops the cycle whole (nothing of it went out);
an error after that abandons the rest of the cycle (counted as truncated: the receiver
sees fewer ``Obj_1_General`` than ``Obj_NofObjects`` announced, which is how ARS 408
receivers detect an incomplete list). Every frame that went out is written to the log
(python-can's BLF or ASC writer) with its send time, and its exact length on the wire is
added up for the measured bus load.

Between cycles the thread reads what others put on the bus: the vehicle's
``0x300 SpeedInformation`` becomes :attr:`CanSender.ego_speed_mps`.
"""
from __future__ import annotations

import logging
import math
import queue
import threading
import time
from dataclasses import dataclass, field
from os import PathLike

import can

from hil.output.ars408 import SPEED_ID, load_dbc
from hil.output.busload import frame_bits

log = logging.getLogger(__name__)

__all__ = ["CanSender", "SenderStats", "EGO_SPEED_MAX_AGE_S"]

EGO_SPEED_MAX_AGE_S = 1.0  #: an ego speed older than this (wall clock) is no longer used
_RX_PER_POLL = 256  # bus messages read per poll, so a busy bus cannot starve sending
#: Frames sent whose wire length is still to be added to ``bits_sent``: counted in bulk (a
#: frame's stuffing count is ~20 us right after the thread wakes, a few us in a loop).
_BITS_BATCH = 256
#: How often an idle sending thread reads the bus (0x300): each wake-up costs thread-switch
#: CPU, and an ego speed 0.1 s old is as good as a fresh one (it is used for 1 s).
_IDLE_POLL_S = 0.1


@dataclass
class SenderStats:
    """Counters of a :class:`CanSender` (read them after :meth:`CanSender.close`)."""

    cycles_submitted: int = 0
    cycles_sent: int = 0
    dropped_queue_full: int = 0
    dropped_bus_error: int = 0
    truncated_bus_error: int = 0
    frames_sent: int = 0
    bits_sent: int = 0  #: wire bits of the frames sent (counted in bulk; complete after close)
    speed_messages: int = 0
    errors: list[str] = field(default_factory=list)  #: first few interface error texts

    def note_error(self, text: str) -> None:
        if len(self.errors) < 5:
            self.errors.append(text)


_STOP = object()


class CanSender:
    """Bounded-queue sender of object-list cycles on ``bus`` (passed in, python-can ``BusABC``).

    Parameters
    ----------
    bus : can.BusABC
        The bus to send on (and to read ``0x300`` from). Closed by :meth:`close` only if
        ``owns_bus``.
    queue_cycles : int
        Capacity of the transmit queue, in cycles.
    send_timeout_s : float
        Timeout of each ``bus.send``.
    log_path : path, optional
        BLF or ASC file of the frames sent (``can.Logger`` picks the writer by suffix).
    owns_bus : bool
        Shut the bus down on :meth:`close`.
    """

    def __init__(self, bus: can.BusABC, *, queue_cycles: int = 4, send_timeout_s: float = 0.05,
                 log_path: str | PathLike[str] | None = None, owns_bus: bool = False) -> None:
        self.bus = bus
        self.owns_bus = owns_bus
        self.send_timeout_s = float(send_timeout_s)
        self.stats = SenderStats()
        self._queue: queue.Queue = queue.Queue(maxsize=int(queue_cycles))
        self._speed_msg = load_dbc().get_message_by_frame_id(SPEED_ID)
        self._ego: tuple[float, float] | None = None  # (speed m/s signed, monotonic time)
        self._writer = can.Logger(str(log_path)) if log_path is not None else None
        self._unsized: list[tuple[int, bytes]] = []  # (id, data) sent, not yet in bits_sent
        self.log_path = log_path
        self._thread = threading.Thread(target=self._run, name="can-output", daemon=True)
        self._closed = False
        self._thread.start()

    # -- caller side ------------------------------------------------------------------
    def submit(self, cycle: list[can.Message]) -> bool:
        """Queue one cycle without waiting; ``False`` (and counted) if the queue is full."""
        self.stats.cycles_submitted += 1
        try:
            self._queue.put_nowait(cycle)
        except queue.Full:
            self.stats.dropped_queue_full += 1
            return False
        return True

    @property
    def ego_speed_mps(self) -> float | None:
        """Latest ego speed from ``0x300`` (forward positive), ``None`` if none or too old."""
        ego = self._ego
        if ego is None or time.monotonic() - ego[1] > EGO_SPEED_MAX_AGE_S:
            return None
        return ego[0]

    def close(self, timeout_s: float = 5.0) -> SenderStats:
        """Send what is queued, stop the thread, close the log (and the bus if owned)."""
        if self._closed:
            return self.stats
        self._closed = True
        deadline = time.monotonic() + timeout_s
        while True:  # the stop mark waits behind the queued cycles
            try:
                self._queue.put(_STOP, timeout=0.05)
                break
            except queue.Full:
                if not self._thread.is_alive() or time.monotonic() > deadline:
                    break
        self._thread.join(max(0.0, deadline - time.monotonic()))
        if self._thread.is_alive():
            self.stats.note_error(f"sending thread still busy after {timeout_s} s at close")
        else:
            self._size_sent()
        try:
            if self._writer is not None and not self._thread.is_alive():
                self._writer.stop()
        finally:
            if self.owns_bus:
                self._drain_rx()
                self.bus.shutdown()
        return self.stats

    def _drain_rx(self, max_s: float = 0.5) -> None:
        """Read what the bus has received before it is shut down. A TCP socket closed with
        unread data resets the connection (RST, not FIN), and a socketcand server that has
        not yet read the last cycle's frames then loses them: the bus carries everyone's
        traffic to this client, which only reads it between cycles."""
        deadline = time.monotonic() + max_s
        while time.monotonic() < deadline:
            try:
                if self.bus.recv(timeout=0.0) is None:
                    return
            except can.CanError:
                return

    # -- sending thread ---------------------------------------------------------------
    def _run(self) -> None:
        while True:
            try:
                item = self._queue.get(timeout=_IDLE_POLL_S)
            except queue.Empty:
                item = None
            if item is _STOP:
                self._guarded(self._poll_rx)
                return
            self._guarded(self._poll_rx)
            if item is not None:
                self._guarded(self._send_cycle, item)

    def _guarded(self, fn, *args) -> None:
        """Run one step; an unexpected failure is counted and reported, and the thread goes on."""
        try:
            fn(*args)
        except Exception as exc:  # a bug or a backend's surprise must not silently stop the output
            if not self.stats.errors:
                log.exception("CAN output thread")
            self.stats.note_error(f"sending thread: {type(exc).__name__}: {exc}")

    def _send_cycle(self, cycle: list[can.Message]) -> None:
        for i, msg in enumerate(cycle):
            try:
                self.bus.send(msg, timeout=self.send_timeout_s)
            except can.CanError as exc:
                if i == 0:
                    self.stats.dropped_bus_error += 1
                else:
                    self.stats.truncated_bus_error += 1
                self.stats.note_error(f"frame 0x{msg.arbitration_id:03X} ({i + 1} of {len(cycle)}): {exc}")
                return
            msg.timestamp = time.time()
            self.stats.frames_sent += 1
            self._unsized.append((msg.arbitration_id, bytes(msg.data)))
            if self._writer is not None:
                self._writer.on_message_received(msg)
        self.stats.cycles_sent += 1
        if len(self._unsized) >= _BITS_BATCH:
            self._size_sent()

    def _size_sent(self) -> None:
        """Add the exact wire length of the frames sent since the last call to ``bits_sent``."""
        unsized, self._unsized = self._unsized, []
        self.stats.bits_sent += sum(frame_bits(aid, data) for aid, data in unsized)

    def _poll_rx(self) -> None:
        for _ in range(_RX_PER_POLL):
            try:
                msg = self.bus.recv(timeout=0.0)
            except can.CanError as exc:
                self.stats.note_error(f"receive: {exc}")
                return
            if msg is None:
                return
            if msg.arbitration_id == SPEED_ID and not msg.is_extended_id and len(msg.data) >= 2:
                self._take_speed(bytes(msg.data))

    def _take_speed(self, data: bytes) -> None:
        values = self._speed_msg.decode(data, decode_choices=False)
        speed = float(values["RadarDevice_Speed"])
        direction = int(values["RadarDevice_SpeedDirection"])
        signed = {0: 0.0, 1: speed, 2: -speed}.get(direction)
        if signed is None or not math.isfinite(signed):
            return
        self._ego = (signed, time.monotonic())
        self.stats.speed_messages += 1
