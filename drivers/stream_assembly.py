"""Assemble STREAM_BLOCKs into frames, checking block counters and sample indices.

A frame with a gap is marked invalid and its missing samples are left at zero, never
patched from neighbours. The assembler tells the two kinds of loss apart:

* a **link loss** (a block lost or corrupted on the way) shows as a jump of
  ``block_counter`` or as samples of the frame that never arrived -> ``GAP``;
* a **device overflow** is announced by the board itself (``dropped > 0`` or the
  ``OVERFLOW`` status bit) -> ``OVERFLOW``.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from firmware_protocol.messages import SampleFormat, StreamBlock, StreamStatus

_FULL_SCALE = 32768.0
_CLIP = int(StreamStatus.CLIPPING)
_OVERFLOW = int(StreamStatus.OVERFLOW)


class FrameStatus(enum.IntFlag):
    """Per-frame status bits (the recording's ``frames/status``)."""

    NONE = 0
    GAP = 1 << 0  #: samples missing: blocks lost on the link
    OVERFLOW = 1 << 1  #: the device dropped samples (FIFO overflow)
    CLIPPING = 1 << 2  #: at least one sample at ADC full scale
    LINK_ERROR = 1 << 3  #: the link reported errors (CRC, framing) while the frame arrived


@dataclass
class AcquiredFrame:
    """One frame of samples as received.

    Attributes
    ----------
    index : int
        Frame number since ARM.
    iq : ndarray of complex64
        ``n_samples`` samples, full scale = 1; zero where samples are missing.
    valid : bool
        Every sample arrived and the device dropped none.
    status : FrameStatus
    dropped_samples : int
        Samples the device reported dropped plus samples that never arrived.
    problems : list of str
        What went wrong, for logs and reports.
    arrived_s : float
        ``time.monotonic()`` when the block that completed the frame reached the host (set
        by :meth:`drivers.boards.ADCBoard.frame_batches`; NaN if unknown): where the
        session's latency is measured from.
    table : int
        Table the boards played this frame from (``STREAM_BLOCK.table_id``); -1 when no
        block of the frame arrived.
    """

    index: int
    iq: np.ndarray
    valid: bool
    status: FrameStatus
    dropped_samples: int = 0
    problems: list[str] = field(default_factory=list)
    arrived_s: float = float("nan")
    table: int = -1


class _Partial:
    """A frame being assembled: its samples, which of them arrived, what went wrong."""

    __slots__ = ("iq", "_floats", "spans", "_in_order", "_end", "status", "dropped", "problems", "table")

    def __init__(self, n: int) -> None:
        self.iq = np.empty(n, dtype=np.complex64)  # what never arrives is zeroed by zero_gaps()
        self._floats = self.iq.view(np.float32)  # (I, Q) interleaved, as the ci16 codes come
        self.spans: list[tuple[int, int]] = []  # [start, stop) of the samples that arrived
        self._in_order = True  # every span began at or after the previous one's stop
        self._end = 0  # stop of the last span
        self.status = FrameStatus.NONE
        self.dropped = 0
        self.problems: list[str] = []
        self.table = -1

    def flag(self, status: FrameStatus, text: str) -> None:
        self.status |= status
        self.problems.append(text)

    def overlaps(self, start: int, stop: int) -> bool:
        """Whether any of samples ``start .. stop - 1`` arrived already."""
        if self._in_order and start >= self._end:
            return False  # blocks in order (the normal case): nothing to search
        return any(a < stop and start < b for a, b in self.spans)

    def put(self, start: int, codes: bytes) -> None:
        """Samples ``start ..`` from interleaved little-endian ci16 codes, scaled to full scale 1."""
        n = len(codes) // 4
        # complex64 is (float32 I, float32 Q): scale the interleaved codes straight into it
        np.multiply(np.frombuffer(codes, dtype="<i2"), np.float32(1.0 / _FULL_SCALE),
                    out=self._floats[2 * start : 2 * (start + n)], casting="unsafe")
        self._in_order = self._in_order and start >= self._end
        self._end = start + n
        self.spans.append((start, start + n))

    def arrived(self) -> int:
        """Samples that arrived (spans never overlap)."""
        return sum(b - a for a, b in self.spans)

    def zero_gaps(self) -> None:
        """Zero the samples that never arrived."""
        at = 0
        for a, b in sorted(self.spans):
            self.iq[at:a] = 0
            at = b
        self.iq[at:] = 0


def _counter_delta(counter: int, expected: int) -> int:
    """Signed distance of a 32-bit block counter from the expected one (wraps at 2**32)."""
    return ((counter - expected + 0x80000000) & 0xFFFFFFFF) - 0x80000000


class FrameAssembler:
    """Turns the ADC's block stream into :class:`AcquiredFrame` objects, in frame order.

    Checks, per block: the block counter follows the previous one (a jump means blocks
    were lost on the link; a step back means a late or repeated block, which is ignored);
    ``first_sample_index`` follows the previous block's last sample plus ``dropped``; the
    samples fall inside their frame; no sample arrives twice.

    Parameters
    ----------
    n_samples : int
        Samples per frame (gate openings in the frame's tick table).
    n_frames : int, optional
        Frames in the run, when known. A block naming a frame past the run (other than
        the end-of-run block, ``frame_index == n_frames``) is impossible: it is ignored
        and counted in :attr:`bad_blocks` instead of making the assembler report every
        frame up to it as lost (a 32-bit ``frame_index`` would take hours and all memory).
    """

    def __init__(self, n_samples: int, n_frames: int | None = None) -> None:
        if n_samples < 1:
            raise ValueError(f"n_samples must be >= 1, got {n_samples}")
        if n_frames is not None and n_frames < 0:
            raise ValueError(f"n_frames must be >= 0, got {n_frames}")
        self.n_samples = n_samples
        self.n_frames = n_frames
        self.bad_blocks = 0  #: blocks refused because they name a frame past the run
        self.next_block: int | None = None
        self.next_sample: int | None = None  # first_sample_index the next block should carry
        self.next_frame = 0  # first frame not yet emitted
        self.lost_blocks = 0
        self.late_blocks = 0
        self._current: _Partial | None = None
        self._current_index = -1

    def add(self, block: StreamBlock) -> list[AcquiredFrame]:
        """Take one block; return the frames it completed (including skipped, invalid ones)."""
        out: list[AcquiredFrame] = []
        if self.n_frames is not None and block.frame_index >= self.n_frames + (block.sample_count == 0):
            self.bad_blocks += 1  # its counter is not taken: the next block shows it as lost
            self.mark_link_error(f"block {block.block_counter} names frame {block.frame_index},"
                                 f" past the run's {self.n_frames} frames: ignored")
            return out
        lost = 0
        if self.next_block is not None:
            delta = _counter_delta(block.block_counter, self.next_block)
            if delta < 0:
                self.late_blocks += 1  # late or repeated: its samples were already counted missing
                return out
            lost = delta
            self.lost_blocks += lost
        self.next_block = (block.block_counter + 1) & 0xFFFFFFFF
        k = block.frame_index
        if k < self.next_frame:
            self.late_blocks += 1
            return out
        # Samples the device dropped just before this block keep their indices: they may
        # belong to the frame in progress, to whole frames in between, and to this one.
        drop = (block.first_sample_index - block.dropped, block.first_sample_index)
        if block.sample_count == 0:
            return out + self._announcement(block, drop)
        if k != self._current_index:
            if self._current is not None:
                self._add_dropped(self._current, self._current_index, drop, block.block_counter)
                out.append(self._finish())
            while self.next_frame < k:  # frames of which no block arrived at all
                out.append(self._missing(self.next_frame, self._overlap(self.next_frame, drop)))
                self.next_frame += 1
            self._current = _Partial(self.n_samples)
            self._current_index = k
        part = self._current
        assert part is not None
        part.table = block.table_id
        self._add_dropped(part, k, drop, block.block_counter)
        offset = block.first_sample_index - k * self.n_samples
        n = block.sample_count
        if lost and offset > 0:
            # Lost blocks before a frame's first block belong to earlier frames, whose
            # missing samples flag them; here they are a hole in this frame.
            part.flag(FrameStatus.GAP, f"{lost} block(s) lost before block {block.block_counter}")
        if block.status & _OVERFLOW and not block.dropped:
            part.flag(FrameStatus.OVERFLOW, f"block {block.block_counter}: device reports an overflow")
        if block.status & _CLIP:
            part.status |= FrameStatus.CLIPPING
        if not lost and self.next_sample is not None:
            expected = self.next_sample + block.dropped
            if block.first_sample_index != expected:
                part.flag(FrameStatus.GAP, f"block {block.block_counter} starts at sample {block.first_sample_index},"
                                           f" expected {expected}")
        self.next_sample = block.first_sample_index + n
        if block.sample_format != SampleFormat.CI16:
            part.flag(FrameStatus.GAP, f"block {block.block_counter}: sample format {block.sample_format} is not"
                                       f" CI16 ({int(SampleFormat.CI16)}); its samples are not used")
        elif offset < 0 or offset + n > self.n_samples or len(block.samples) != 4 * n:
            part.flag(FrameStatus.GAP, f"block {block.block_counter}: samples {offset}..{offset + n}"
                                       f" ({len(block.samples)} bytes) do not fit frame {k} of {self.n_samples}")
        elif part.overlaps(offset, offset + n):
            part.flag(FrameStatus.GAP, f"block {block.block_counter}: samples {offset}..{offset + n} arrived twice")
        elif n:
            part.put(offset, block.samples)
        if block.status & StreamStatus.FRAME_END:
            out.append(self._finish())
        return out

    def _announcement(self, block: StreamBlock, drop: tuple[int, int]) -> list[AcquiredFrame]:
        """A block without samples only announces a drop (the end-of-run block,
        docs/protocol.md 9.1): charge it to the frames it covers, up to ``frame_index``."""
        out: list[AcquiredFrame] = []
        if self.next_sample is not None and block.first_sample_index != self.next_sample + block.dropped:
            self.mark_link_error(f"announcement block {block.block_counter} starts at sample"
                                 f" {block.first_sample_index}, expected {self.next_sample + block.dropped}")
        if self._current is not None:
            self._add_dropped(self._current, self._current_index, drop, block.block_counter)
            out.append(self._finish())
        while self.next_frame < block.frame_index:
            out.append(self._missing(self.next_frame, self._overlap(self.next_frame, drop)))
            self.next_frame += 1
        self.next_sample = block.first_sample_index
        return out

    def _overlap(self, frame: int, drop: tuple[int, int]) -> int:
        lo = max(drop[0], frame * self.n_samples)
        hi = min(drop[1], (frame + 1) * self.n_samples)
        return max(0, hi - lo)

    def _add_dropped(self, part: _Partial, frame: int, drop: tuple[int, int], counter: int) -> None:
        n = self._overlap(frame, drop)
        if n:
            part.dropped += n
            part.flag(FrameStatus.OVERFLOW, f"device dropped {n} sample(s) of this frame (announced in block {counter})")

    def flush(self) -> list[AcquiredFrame]:
        """Emit the frame in progress (incomplete, so invalid) at the end of a run."""
        return [self._finish()] if self._current is not None else []

    def missing_until(self, stop: int) -> list[AcquiredFrame]:
        """Frames ``next_frame .. stop - 1`` as lost (no block of theirs arrived)."""
        out = [self._missing(k) for k in range(self.next_frame, stop)]
        self.next_frame = max(self.next_frame, stop)
        return out

    def mark_link_error(self, text: str) -> None:
        """Flag the frame in progress: the link reported errors while it arrived."""
        if self._current is not None:
            self._current.status |= FrameStatus.LINK_ERROR
            self._current.problems.append(text)

    def _finish(self) -> AcquiredFrame:
        part = self._current
        assert part is not None
        missing = self.n_samples - part.arrived()
        if missing:
            part.zero_gaps()
        unexplained = missing - part.dropped  # what the device did not announce was lost on the link
        if unexplained > 0:
            part.flag(FrameStatus.GAP, f"{missing} of {self.n_samples} samples missing"
                                       f" ({part.dropped} dropped by the device)")
        valid = not (part.status & (FrameStatus.GAP | FrameStatus.OVERFLOW))
        frame = AcquiredFrame(self._current_index, part.iq, valid, part.status, max(missing, part.dropped), part.problems,
                              table=part.table)
        self._current = None
        self.next_frame = self._current_index + 1
        return frame

    def _missing(self, index: int, dropped: int = 0) -> AcquiredFrame:
        if dropped >= self.n_samples:
            return AcquiredFrame(index, np.zeros(self.n_samples, dtype=np.complex64), False, FrameStatus.OVERFLOW,
                                 self.n_samples, ["the device dropped the whole frame (FIFO overflow)"])
        status = FrameStatus.GAP | (FrameStatus.OVERFLOW if dropped else FrameStatus.NONE)
        return AcquiredFrame(index, np.zeros(self.n_samples, dtype=np.complex64), False, status,
                             self.n_samples, ["no block of this frame arrived"])
