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
    """

    index: int
    iq: np.ndarray
    valid: bool
    status: FrameStatus
    dropped_samples: int = 0
    problems: list[str] = field(default_factory=list)


class _Partial:
    __slots__ = ("iq", "filled", "status", "dropped", "problems")

    def __init__(self, n: int) -> None:
        self.iq = np.zeros(n, dtype=np.complex64)
        self.filled = 0
        self.status = FrameStatus.NONE
        self.dropped = 0
        self.problems: list[str] = []


class FrameAssembler:
    """Turns the ADC's block stream into :class:`AcquiredFrame` objects, in frame order.

    Parameters
    ----------
    n_samples : int
        Samples per frame (gate openings in the frame's tick table).
    """

    def __init__(self, n_samples: int) -> None:
        if n_samples < 1:
            raise ValueError(f"n_samples must be >= 1, got {n_samples}")
        self.n_samples = n_samples
        self.next_block: int | None = None
        self.next_frame = 0  # first frame not yet emitted
        self.lost_blocks = 0
        self._current: _Partial | None = None
        self._current_index = -1

    def add(self, block: StreamBlock) -> list[AcquiredFrame]:
        """Take one block; return the frames it completed (including skipped, invalid ones)."""
        out: list[AcquiredFrame] = []
        if block.sample_format != SampleFormat.CI16:
            raise ValueError(f"sample format {block.sample_format} not supported (expected CI16)")
        lost = 0
        if self.next_block is not None and block.block_counter != self.next_block:
            lost = (block.block_counter - self.next_block) & 0xFFFFFFFF
            self.lost_blocks += lost
        self.next_block = (block.block_counter + 1) & 0xFFFFFFFF
        k = block.frame_index
        if k < self.next_frame:
            return out  # a late block of a frame already emitted: counted as its gap
        if k != self._current_index:
            if self._current is not None:
                out.append(self._finish())
            while self.next_frame < k:  # frames of which no block arrived at all
                out.append(self._missing(self.next_frame))
                self.next_frame += 1
            self._current = _Partial(self.n_samples)
            self._current_index = k
        part = self._current
        assert part is not None
        offset = block.first_sample_index - k * self.n_samples
        if lost and offset > 0:
            # Lost blocks before a frame's first block belong to earlier frames, whose
            # missing samples flag them; here they are a hole in this frame.
            part.status |= FrameStatus.GAP
            part.problems.append(f"{lost} block(s) lost before block {block.block_counter}")
        if block.dropped or block.status & _OVERFLOW:
            part.status |= FrameStatus.OVERFLOW
            part.dropped += block.dropped
            part.problems.append(f"device dropped {block.dropped} sample(s) before block {block.block_counter}")
        if block.status & _CLIP:
            part.status |= FrameStatus.CLIPPING
        n = block.sample_count
        if offset < 0 or offset + n > self.n_samples or len(block.samples) != 4 * n:
            part.status |= FrameStatus.GAP
            part.problems.append(
                f"block {block.block_counter}: samples {offset}..{offset + n} do not fit frame {k} of {self.n_samples}"
            )
        else:
            # complex64 is (float32 I, float32 Q): scale the interleaved codes straight into it.
            np.multiply(np.frombuffer(block.samples, dtype="<i2"), np.float32(1.0 / _FULL_SCALE),
                        out=part.iq.view(np.float32)[2 * offset : 2 * (offset + n)], casting="unsafe")
            part.filled += n
        if block.status & StreamStatus.FRAME_END:
            out.append(self._finish())
        return out

    def flush(self) -> list[AcquiredFrame]:
        """Emit the frame in progress (incomplete, so invalid) at the end of a run."""
        return [self._finish()] if self._current is not None else []

    def mark_link_error(self, text: str) -> None:
        """Flag the frame in progress: the link reported errors while it arrived."""
        if self._current is not None:
            self._current.status |= FrameStatus.LINK_ERROR
            self._current.problems.append(text)

    def _finish(self) -> AcquiredFrame:
        part = self._current
        assert part is not None
        missing = self.n_samples - part.filled
        if missing:
            part.status |= FrameStatus.GAP
            part.problems.append(f"{missing} of {self.n_samples} samples missing")
        valid = not (part.status & (FrameStatus.GAP | FrameStatus.OVERFLOW))
        frame = AcquiredFrame(self._current_index, part.iq, valid, part.status, part.dropped + missing, part.problems)
        self._current = None
        self.next_frame = self._current_index + 1
        return frame

    def _missing(self, index: int) -> AcquiredFrame:
        return AcquiredFrame(
            index, np.zeros(self.n_samples, dtype=np.complex64), False, FrameStatus.GAP,
            self.n_samples, ["no block of this frame arrived"],
        )
