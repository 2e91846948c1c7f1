"""Fuzzing of the host's frame assembly (hypothesis, derandomised).

A board model cuts seeded samples into STREAM_BLOCKs by the rules of ``docs/protocol.md``
9.1 (frame-aligned blocks, device FIFO drops announced in the next block's ``dropped``,
the end-of-run announcement block); then the link loses, duplicates and reorders blocks
and a faulty board or an undetected corruption changes header fields. The assembler must
never raise, must report each frame at most once and in order, and may call a frame valid
only when every one of its samples arrived intact: checked against the model's samples,
not against anything the assembler computes.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.stream_assembly import FrameAssembler, FrameStatus
from firmware_protocol.messages import SampleFormat, StreamBlock, StreamStatus

SETTINGS = settings(max_examples=150, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])


class Board:
    """The reference board: which samples exist, which it dropped, which blocks it sent."""

    def __init__(self, data, *, drops: bool) -> None:
        self.n = data.draw(st.integers(1, 9), label="samples per frame")
        self.block = data.draw(st.integers(1, self.n + 1), label="block samples")
        self.n_frames = data.draw(st.integers(1, 5), label="frames")
        seed = data.draw(st.integers(0, 2**32 - 1), label="seed")
        self.codes = np.random.default_rng(seed).integers(-32768, 32768, size=(self.n_frames * self.n, 2), dtype=np.int16)
        self.dropped = np.zeros(self.n_frames * self.n, dtype=bool)  # samples lost in the board's FIFO
        self.sent: list[StreamBlock] = []
        self.frame_of: list[int | None] = []  # frame of each sent block's samples (None: announcement)
        pending = 0
        for k in range(self.n_frames):
            for start in range(0, self.n, self.block):
                count = min(self.block, self.n - start)
                lost = data.draw(st.sampled_from([0, 0, 0, 1, count]), label="dropped in FIFO") if drops else 0
                lost = min(lost, count)
                first = k * self.n + start + lost
                self.dropped[first - lost : first] = True
                pending += lost
                if lost == count:
                    continue  # the whole block died in the FIFO: the next block says so
                status = (StreamStatus.FRAME_START if start == 0 else 0) | (
                    StreamStatus.FRAME_END if start + count >= self.n else 0) | (StreamStatus.OVERFLOW if pending else 0)
                self._send(StreamBlock(
                    sample_format=int(SampleFormat.CI16), status=int(status), sample_count=count - lost,
                    block_counter=len(self.sent), first_sample_index=first, dropped=pending, frame_index=k,
                    samples=self.codes[first : k * self.n + start + count].astype("<i2").tobytes()), k)
                pending = 0
        if pending:  # the end-of-run block (docs/protocol.md 9.1)
            self._send(StreamBlock(
                sample_format=int(SampleFormat.CI16), status=int(StreamStatus.OVERFLOW | StreamStatus.FRAME_END),
                sample_count=0, block_counter=len(self.sent), first_sample_index=self.n_frames * self.n,
                dropped=pending, frame_index=self.n_frames), None)

    def _send(self, block: StreamBlock, frame: int | None) -> None:
        self.sent.append(block)
        self.frame_of.append(frame)

    def iq(self, k: int) -> np.ndarray:
        c = self.codes[k * self.n : (k + 1) * self.n].astype(np.float32) / 32768
        return (c[:, 0] + 1j * c[:, 1]).astype(np.complex64)

    def device_dropped(self, k: int) -> int:
        return int(self.dropped[k * self.n : (k + 1) * self.n].sum())


def _link(data, sent: list[StreamBlock]) -> tuple[list[int], int]:
    """Indices into ``sent`` in arrival order after losses, duplicates and reordering."""
    order = list(range(len(sent)))
    n_ops = data.draw(st.integers(0, 6), label="link faults")
    for _ in range(n_ops):
        if not order:
            break
        op = data.draw(st.sampled_from(["lose", "duplicate", "swap", "late"]), label="op")
        i = data.draw(st.integers(0, len(order) - 1), label="at")
        if op == "lose":
            del order[i]
        elif op == "duplicate":
            order.insert(data.draw(st.integers(0, len(order)), label="to"), order[i])
        elif op == "swap" and i + 1 < len(order):
            order[i], order[i + 1] = order[i + 1], order[i]
        elif op == "late":  # held back in a queue, delivered much later
            order.insert(data.draw(st.integers(i, len(order)), label="to"), order.pop(i))
    return order, n_ops


def _corrupt(data, block: StreamBlock, board: Board) -> StreamBlock:
    """One header field changed (a board bug, or damage the CRC missed)."""
    field = data.draw(st.sampled_from(["block_counter", "first_sample_index", "frame_index", "sample_count", "dropped",
                                       "status", "sample_format", "samples", "empty"]), label="field")
    delta = data.draw(st.integers(1, 2 * board.n + 2) | st.integers(-2 * board.n - 2, -1), label="delta")
    if field == "block_counter":
        return replace(block, block_counter=(block.block_counter + delta) & 0xFFFFFFFF)
    if field == "first_sample_index":
        return replace(block, first_sample_index=max(0, block.first_sample_index + delta))
    if field == "frame_index":
        step = (1 + abs(delta) % 3) * (1 if delta > 0 else -1)
        far = data.draw(st.sampled_from([None, board.n_frames, 2**32 - 1]), label="far")
        return replace(block, frame_index=max(0, block.frame_index + step) if far is None else far)
    if field == "sample_count":
        return replace(block, sample_count=max(0, block.sample_count + delta))
    if field == "dropped":
        return replace(block, dropped=max(0, block.dropped + delta))
    if field == "status":
        return replace(block, status=block.status ^ data.draw(st.sampled_from([1, 2, 4, 8]), label="bit"))
    if field == "sample_format":  # another format: the same bytes mean other samples
        return replace(block, sample_format=data.draw(st.sampled_from([0, 2, 255]), label="format"),
                       samples=bytes(b ^ 0x5A for b in block.samples))
    if field == "samples":
        return replace(block, samples=block.samples[:-4] if delta < 0 else block.samples + b"\x01\x00\x02\x00")
    return replace(block, sample_count=0, samples=b"")  # turned into an announcement block


def _assemble(board: Board, blocks: list[StreamBlock]):
    asm = FrameAssembler(board.n, board.n_frames)  # as drivers/boards/adc.py makes it
    out = []
    for b in blocks:
        out += asm.add(b)
    out += asm.flush()
    out += asm.missing_until(board.n_frames)  # what the driver does once the board says IDLE
    return out, asm


def _check_common(board: Board, frames) -> None:
    indices = [f.index for f in frames]
    assert indices == sorted(set(indices)), f"frames emitted twice or out of order: {indices}"
    for f in frames:
        assert f.iq.shape == (board.n,) and f.iq.dtype == np.complex64
        if f.valid:
            assert f.index < board.n_frames, f"frame {f.index} never existed but is valid"
            assert board.device_dropped(f.index) == 0, f"frame {f.index} valid though the board dropped samples"
            np.testing.assert_array_equal(f.iq, board.iq(f.index), err_msg=f"frame {f.index} valid with wrong samples")
            assert not f.status & (FrameStatus.GAP | FrameStatus.OVERFLOW) and f.dropped_samples == 0
        else:
            assert f.status & (FrameStatus.GAP | FrameStatus.OVERFLOW) and f.problems


def _check_true_or_zero(board: Board, frames) -> None:
    """Without corrupted fields, every sample of a frame is the board's own or, where it never
    arrived, zero (never patched, never left over from other memory)."""
    for f in frames:
        if f.index < board.n_frames:
            true = board.iq(f.index)
            assert np.all((f.iq == true) | (f.iq == 0)), f"frame {f.index}: samples neither sent nor zero"
        else:
            assert not np.any(f.iq), f"frame {f.index} never existed but holds samples"


@SETTINGS
@given(st.data())
def test_device_drops_alone_show_as_overflow_never_gap(data):
    board = Board(data, drops=True)
    frames, asm = _assemble(board, board.sent)
    _check_common(board, frames)
    _check_true_or_zero(board, frames)
    assert [f.index for f in frames] == list(range(board.n_frames))
    for f in frames:
        lost = board.device_dropped(f.index)
        assert f.valid == (lost == 0)
        assert not f.status & FrameStatus.GAP, f"frame {f.index}: {f.problems}"
        assert bool(f.status & FrameStatus.OVERFLOW) == (lost > 0)
        assert f.dropped_samples == lost
    assert asm.lost_blocks == 0 and asm.late_blocks == 0


@SETTINGS
@given(st.data())
def test_link_losses_duplicates_and_reordering_invalidate_exactly_the_frames_hit(data):
    board = Board(data, drops=data.draw(st.booleans(), label="device drops"))
    order, _ = _link(data, board.sent)
    frames, _ = _assemble(board, [board.sent[i] for i in order])
    _check_common(board, frames)
    _check_true_or_zero(board, frames)
    assert [f.index for f in frames] == list(range(board.n_frames)), "a frame was skipped or invented"
    # Reference: a block counts only if it arrives after every block sent before it
    # (a late or repeated block is ignored); a frame is intact when all its blocks count
    # and the board dropped none of its samples.
    accepted, last = set(), -1
    for i in order:
        if i > last:
            accepted.add(i)
            last = i
    for f in frames:
        own = [i for i, k in enumerate(board.frame_of) if k == f.index]
        intact = board.device_dropped(f.index) == 0 and all(i in accepted for i in own)
        assert f.valid == intact, f"frame {f.index}: valid={f.valid}, intact={intact}, arrival {order}: {f.problems}"


@SETTINGS
@given(st.data())
def test_corrupted_block_fields_never_make_a_damaged_frame_valid(data):
    board = Board(data, drops=data.draw(st.booleans(), label="device drops"))
    order, _ = _link(data, board.sent)
    blocks = [board.sent[i] for i in order]
    # One field per block: several fields changed together can forge a consistent block
    # (e.g. frame_index and first_sample_index moved to another frame), which no check
    # of the stream's own structure can tell from a real one.
    if blocks:
        hit = data.draw(st.sets(st.integers(0, len(blocks) - 1), min_size=1, max_size=3), label="blocks")
        for i in hit:
            blocks[i] = _corrupt(data, blocks[i], board)
    frames, _ = _assemble(board, blocks)
    _check_common(board, frames)
    assert [f.index for f in frames] == list(range(board.n_frames)), "a frame was skipped or invented"


def test_a_block_naming_a_frame_past_the_run_is_ignored_not_followed():
    # Found by the fuzzer: frame_index 0xFFFFFFFF in one block (a board bug, or damage the
    # CRC missed) made the assembler report 4 billion frames as lost, one array each.
    codes = np.arange(8, dtype="<i2").tobytes()
    good = [StreamBlock(sample_format=1, status=int(StreamStatus.FRAME_START | StreamStatus.FRAME_END), sample_count=2,
                        block_counter=k, first_sample_index=2 * k, frame_index=k, samples=codes[8 * k : 8 * k + 8])
            for k in range(2)]
    bad = replace(good[1], frame_index=2**32 - 1)
    asm = FrameAssembler(2, n_frames=2)
    frames = asm.add(good[0]) + asm.add(bad) + asm.add(good[1]) + asm.flush() + asm.missing_until(2)
    assert [(f.index, f.valid) for f in frames] == [(0, True), (1, True)]
    assert asm.bad_blocks == 1
    # The end-of-run block names frame n_frames and is taken; a sample block there is not.
    asm = FrameAssembler(2, n_frames=1)
    end = StreamBlock(sample_format=1, status=int(StreamStatus.OVERFLOW | StreamStatus.FRAME_END), sample_count=0,
                      block_counter=0, first_sample_index=2, dropped=2, frame_index=1)
    (frame,) = asm.add(end)
    assert frame.index == 0 and frame.status == FrameStatus.OVERFLOW and asm.bad_blocks == 0
    assert FrameAssembler(2, n_frames=1).add(replace(good[1], frame_index=1)) == []
