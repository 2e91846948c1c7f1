"""Seeded frame-level faults on a mock board's link, both directions (``[mock.faults.<board>]``).

A :class:`FaultInjector` sits in the :class:`~mocks.firmware.runner.BoardRunner` between the
firmware and its device end, so it works the same on every kind of link (pty, USB bulk,
ISO-TP packets). Per frame the board sends it may flip bits, lose the frame, send it twice,
swap it with the next one, insert garbage before it, or stall the board; per frame the host
sends it may flip bits or lose the frame. Every injected fault is counted, so a test can
compare what the host detected with what was done to it.

Bit flips never create or destroy a frame boundary: in a byte stream no flipped byte
becomes the 0x00 delimiter and delimiters are not flipped (a damaged delimiter merges two
frames, which the stream decoder's own property tests cover), so each damaged frame costs
exactly one decoder error on the far side. Garbage is a run of non-zero random bytes
closed by a delimiter: exactly one decoder error too. On a packet link a garbage packet
is random bytes (one decoder error).

Unplugging is not done here (it needs the stand-in: USB unplug, a silent pty or CAN
node); :class:`~mocks.bench.MockBench` does it from the same section.
"""
from __future__ import annotations

import dataclasses
import threading
from collections import deque
from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class LinkFaults:
    """Fault rates of one board's link (all 0 = a perfect link).

    Attributes
    ----------
    bit_error_rate : float
        Probability that one bit of a frame is flipped, both directions.
    drop_prob : float
        Probability that a frame (stream block, response or request) is lost.
    duplicate_prob : float
        Probability that a frame the board sends arrives twice.
    reorder_prob : float
        Probability that a frame the board sends is held back and sent after the next one.
    garbage_prob : float
        Probability of random bytes inserted before a frame the board sends.
    garbage_bytes : int
        Length of each garbage insertion (bytes).
    stall_prob : float
        Probability per frame the board sends that it goes silent first ...
    stall_s : float
        ... for this long (it then sends what it had; nothing is lost by a stall itself).
    unplug_after_frames : int
        The board drops off its link after this many radar frames (0 = never) ...
    replug_after_s : float
        ... and comes back after this long (0 = never). The board keeps its power, tables
        and run while away (a pulled cable); the host re-uploads anyway.
    error_frame_prob : float
        CAN only: probability per frame sent that an error frame precedes it on the bus.
    bus_off_prob : float
        CAN only: probability per frame sent that the board's controller goes bus-off
        first (an error frame, then silent) ...
    bus_off_s : float
        ... for this long.
    usb_stall_prob : float
        USB only: probability per host bulk IN read that the endpoint halts (EPIPE) until
        the host clears it; no data is lost.
    clip_prob : float
        ADC only: probability per frame that a burst saturates the ADC (a quarter of the
        frame at full scale; the blocks say CLIPPING).
    seed : int
        Seed of the fault generator (mixed with the board's name).
    """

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
    seed: int = 1

    PROBABILITIES = ("bit_error_rate", "drop_prob", "duplicate_prob", "reorder_prob", "garbage_prob", "stall_prob",
                     "error_frame_prob", "bus_off_prob")

    def __post_init__(self) -> None:
        for name in self.PROBABILITIES:
            value = getattr(self, name)
            if not 0.0 <= value < 1.0:
                raise ValueError(f"{name} = {value!r} must be in [0, 1)")
        for name in ("usb_stall_prob", "clip_prob"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"{name} = {getattr(self, name)!r} must be in [0, 1)")
        if (self.garbage_bytes < 1 or self.stall_s < 0 or self.unplug_after_frames < 0 or self.replug_after_s < 0
                or self.bus_off_s < 0):
            raise ValueError(f"invalid fault settings {self!r}")

    @property
    def any_frame_faults(self) -> bool:
        """Whether any per-frame fault is enabled (the injector is needed)."""
        return any(getattr(self, name) > 0 for name in self.PROBABILITIES)


@dataclass
class FaultCounters:
    """What was done to a link, per direction (``tx`` = board -> host)."""

    tx_frames: int = 0
    tx_corrupted: int = 0  #: frames sent with at least one flipped bit
    tx_dropped: int = 0
    tx_duplicated: int = 0
    tx_reordered: int = 0
    garbage: int = 0  #: garbage insertions
    stalls: int = 0
    error_frames: int = 0  #: CAN error frames put on the bus
    bus_offs: int = 0
    rx_frames: int = 0
    rx_corrupted: int = 0
    rx_dropped: int = 0

    def as_dict(self) -> dict[str, int]:
        return dataclasses.asdict(self)


def _zero_safe_flip(buf: np.ndarray, positions: np.ndarray, bits: np.ndarray) -> None:
    """Flip ``bits`` of ``buf[positions]``, choosing another bit where the result would be 0."""
    for pos, bit in zip(positions.tolist(), bits.tolist()):
        value = int(buf[pos])
        flipped = value ^ (1 << bit)
        if flipped == 0:  # a lone set bit: flip a neighbour instead (keeps the byte non-zero)
            flipped = value ^ (1 << ((bit + 1) % 8))
        buf[pos] = flipped


class FaultInjector:
    """Applies :class:`LinkFaults` to the frames of one board link.

    Parameters
    ----------
    faults : LinkFaults
    stream : bool
        True for byte-stream links (``COBS(frame) 0x00``), False for packet links.
    name : str
        The board's name, mixed into the seed so boards draw different faults.
    """

    def __init__(self, faults: LinkFaults, *, stream: bool, name: str) -> None:
        self.faults = faults
        self.stream = stream
        self.counters = FaultCounters()
        key = tuple(name.encode())
        self._rng = np.random.default_rng(np.random.SeedSequence(faults.seed, spawn_key=(0xFA17, *key)))
        self._held: tuple[bytes, str] | None = None  # a frame held back for reordering
        #: Tags of the frames sent damaged (lost, corrupted, late), most recent 100,000.
        self.damaged: deque[object] = deque(maxlen=100_000)
        self._lock = threading.Lock()
        self._stall = threading.Event()  # set: stop waiting (the link is closing)

    # -- board -> host -------------------------------------------------------------------
    def transmit(self, wire: bytes, send: Callable[[bytes], bool | None], *, tag: object = None,
                 error_frame: Callable[[], None] | None = None) -> None:
        """Send one encoded frame (``wire``) through ``send`` with the configured damage.

        ``tag`` names the frame (the runner passes ``("stream", seq)`` for stream blocks);
        the tags of frames lost, corrupted or delivered late are kept in :attr:`damaged`.
        ``error_frame`` puts a CAN error frame on the bus (CAN links only).
        """
        f = self.faults
        with self._lock:
            c = self.counters
            c.tx_frames += 1
            rng = self._rng
            if f.stall_prob and rng.random() < f.stall_prob:
                c.stalls += 1
                self._stall.wait(f.stall_s)
            if error_frame is not None:  # a CAN node: error frames and bus-off
                if f.bus_off_prob and rng.random() < f.bus_off_prob:
                    c.bus_offs += 1
                    c.error_frames += 1
                    error_frame()
                    self._stall.wait(f.bus_off_s)
                if f.error_frame_prob and rng.random() < f.error_frame_prob:
                    c.error_frames += 1
                    error_frame()
            if f.drop_prob and rng.random() < f.drop_prob:
                c.tx_dropped += 1
                self.damaged.append(tag)
                return
            copies = [self._corrupt(wire, rng)]
            if f.duplicate_prob and rng.random() < f.duplicate_prob:
                c.tx_duplicated += 1
                copies.append(self._corrupt(wire, rng))  # a second transmission: its own noise
            # (bytes, what they are): "ok", "corrupt" or "garbage"; counted once on the wire.
            parts = [(copy, "ok" if copy is wire else "corrupt") for copy in copies]
            if f.garbage_prob and rng.random() < f.garbage_prob:
                parts.insert(0, (self._garbage(rng), "garbage"))
            if self._held is not None:  # the frame held back goes out after this one
                parts.append(self._held)
                self._held = None
            elif f.reorder_prob and rng.random() < f.reorder_prob:
                c.tx_reordered += 1
                self._held = parts.pop()  # the last copy arrives after the next frame: too late
                copies.pop()
            if not any(copy is wire for copy in copies):  # no intact copy arrives in time
                self.damaged.append(tag)
            for part, what in parts:
                self._send(part, what, send)

    def _send(self, part: bytes, what: str, send: Callable[[bytes], bool | None]) -> None:
        """Send one part, counting the damage that reached the wire (a write nobody took, as
        to a USB device with no host attached, reached no receiver)."""
        if send(part) is False:
            return
        if what == "corrupt":
            self.counters.tx_corrupted += 1
        elif what == "garbage":
            self.counters.garbage += 1

    def drop_held(self) -> None:
        """Forget a frame held back for reordering (the cable was pulled: it is lost)."""
        with self._lock:
            self._held = None

    # -- host -> board ------------------------------------------------------------------
    def receive(self, wire: bytes, *, whole: bool = True) -> bytes | None:
        """Bytes from the host as the board receives them, or None if the frame was lost.

        ``wire`` is one frame (a packet, or on a stream ``COBS(frame) 0x00``); ``whole``
        False marks the start of a stream frame whose rest comes later: it may be damaged
        but not lost (losing half a frame would merge it with the next).
        """
        f = self.faults
        with self._lock:
            if whole:
                self.counters.rx_frames += 1
            if whole and f.drop_prob and self._rng.random() < f.drop_prob:
                self.counters.rx_dropped += 1
                return None
            return self._corrupt(wire, self._rng, tx=False)

    def close(self) -> None:
        """Wake a stalled transmit (the link is going away)."""
        self._stall.set()

    # -- helpers -------------------------------------------------------------------------
    def _corrupt(self, wire: bytes, rng: np.random.Generator, *, tx: bool = True) -> bytes:
        ber = self.faults.bit_error_rate
        body = len(wire) - 1 if self.stream else len(wire)  # never the stream delimiter
        if not ber or body <= 0:
            return wire
        n = rng.binomial(body * 8, ber)
        if not n:
            return wire
        buf = np.frombuffer(wire, dtype=np.uint8).copy()
        positions = rng.integers(0, body, size=n)
        bits = rng.integers(0, 8, size=n)
        if self.stream:
            _zero_safe_flip(buf, positions, bits)
        else:
            np.bitwise_xor.at(buf, positions, (1 << bits).astype(np.uint8))
        if not tx:
            self.counters.rx_corrupted += 1
        return buf.tobytes()

    def _garbage(self, rng: np.random.Generator) -> bytes:
        n = self.faults.garbage_bytes
        if self.stream:
            return rng.integers(1, 256, size=n, dtype=np.uint8).tobytes() + b"\x00"
        return rng.integers(0, 256, size=n, dtype=np.uint8).tobytes()
