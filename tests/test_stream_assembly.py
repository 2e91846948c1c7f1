"""Frame assembly from stream blocks: gaps are flagged, never patched."""
from __future__ import annotations

import numpy as np

from drivers.stream_assembly import FrameAssembler, FrameStatus
from firmware_protocol.messages import SampleFormat, StreamBlock, StreamStatus

N = 10  # samples per frame
BLOCK = 4


def _blocks(n_frames, rng):
    """Blocks as the ADC board cuts them: frame-aligned, last block of a frame shorter."""
    codes = rng.integers(-2000, 2000, size=(n_frames * N, 2), dtype=np.int16)
    blocks, counter = [], 0
    for k in range(n_frames):
        for start in range(0, N, BLOCK):
            part = codes[k * N + start : k * N + min(start + BLOCK, N)]
            status = (StreamStatus.FRAME_START if start == 0 else 0) | (StreamStatus.FRAME_END if start + BLOCK >= N else 0)
            blocks.append(StreamBlock(
                sample_format=int(SampleFormat.CI16), status=int(status), sample_count=len(part), block_counter=counter,
                first_sample_index=k * N + start, frame_index=k, samples=part.astype("<i2").tobytes()))
            counter += 1
    iq = (codes[:, 0] + 1j * codes[:, 1]).astype(np.complex64) / 32768
    return blocks, iq.reshape(n_frames, N)


def _run(blocks):
    asm = FrameAssembler(N)
    out = []
    for b in blocks:
        out += asm.add(b)
    return out + asm.flush(), asm


def test_complete_stream_gives_exact_frames():
    blocks, iq = _blocks(4, np.random.default_rng(1))
    frames, asm = _run(blocks)
    assert [f.index for f in frames] == [0, 1, 2, 3]
    assert all(f.valid and f.status == FrameStatus.NONE for f in frames)
    np.testing.assert_array_equal(np.stack([f.iq for f in frames]), iq)
    assert asm.lost_blocks == 0


def test_lost_block_marks_only_its_frame_invalid_and_leaves_zeros():
    blocks, iq = _blocks(3, np.random.default_rng(2))
    del blocks[4]  # frame 1, samples 4..7
    frames, asm = _run(blocks)
    assert [f.valid for f in frames] == [True, False, True]
    bad = frames[1]
    assert bad.status & FrameStatus.GAP and bad.dropped_samples == 4
    np.testing.assert_array_equal(bad.iq[4:8], 0)  # not patched from neighbours
    np.testing.assert_array_equal(bad.iq[:4], iq[1, :4])
    assert asm.lost_blocks == 1


def test_a_wholly_lost_frame_is_reported_not_skipped():
    blocks, _ = _blocks(3, np.random.default_rng(3))
    blocks = [b for b in blocks if b.frame_index != 1]
    frames, _ = _run(blocks)
    assert [(f.index, f.valid) for f in frames] == [(0, True), (1, False), (2, True)]
    assert frames[1].dropped_samples == N


def test_device_overflow_is_told_apart_from_link_loss():
    blocks, _ = _blocks(2, np.random.default_rng(4))
    # The device's FIFO lost samples 4..6 of frame 0: they keep their indices, the block
    # after them says so (dropped=3) and carries sample 7 only.
    b = blocks[1]
    blocks[1] = StreamBlock(**{**b.__dict__, "dropped": 3, "first_sample_index": b.first_sample_index + 3,
                               "sample_count": 1, "samples": b.samples[12:16],
                               "status": b.status | StreamStatus.OVERFLOW})
    frames, asm = _run(blocks)
    assert frames[0].status & FrameStatus.OVERFLOW and not frames[0].status & FrameStatus.GAP
    assert frames[0].dropped_samples == 3
    assert not frames[0].valid and frames[1].valid and asm.lost_blocks == 0


def test_truncated_last_frame_is_flushed_invalid():
    blocks, _ = _blocks(2, np.random.default_rng(5))
    frames, _ = _run(blocks[:-1])
    assert [f.valid for f in frames] == [True, False]


def _replace(block, **changes):
    return StreamBlock(**{**block.__dict__, **changes})


def test_block_counter_wraps_around_without_loss():
    blocks, iq = _blocks(3, np.random.default_rng(6))
    start = 2**32 - 4  # the counter passes 0xFFFFFFFF inside frame 1
    blocks = [_replace(b, block_counter=(start + i) & 0xFFFFFFFF) for i, b in enumerate(blocks)]
    frames, asm = _run(blocks)
    assert [f.valid for f in frames] == [True, True, True] and asm.lost_blocks == 0
    np.testing.assert_array_equal(frames[1].iq, iq[1])


def test_repeated_and_late_blocks_are_ignored_not_counted_as_loss():
    blocks, iq = _blocks(2, np.random.default_rng(7))
    stream = blocks[:2] + [blocks[1]] + blocks[2:4] + [blocks[0]] + blocks[4:]
    frames, asm = _run(stream)
    assert [f.valid for f in frames] == [True, True]
    assert asm.lost_blocks == 0 and asm.late_blocks == 2
    np.testing.assert_array_equal(np.stack([f.iq for f in frames]), iq)


def test_sample_index_jump_without_a_counter_jump_is_a_gap():
    blocks, _ = _blocks(2, np.random.default_rng(8))
    b = blocks[1]
    blocks[1] = _replace(b, first_sample_index=b.first_sample_index - 4)  # repeats samples 0..3
    frames, _ = _run(blocks)
    assert not frames[0].valid and frames[0].status & FrameStatus.GAP
    assert any("expected 4" in p for p in frames[0].problems)
    assert frames[1].valid


def test_unknown_sample_format_invalidates_its_frame_only():
    blocks, _ = _blocks(2, np.random.default_rng(9))
    blocks[1] = _replace(blocks[1], sample_format=7)
    frames, _ = _run(blocks)
    assert [f.valid for f in frames] == [False, True]
    assert any("sample format 7" in p for p in frames[0].problems)


def test_frames_owed_at_the_end_of_a_run_are_reported_lost():
    blocks, _ = _blocks(2, np.random.default_rng(10))
    asm = FrameAssembler(N)
    out = []
    for b in blocks[:-1]:  # the last block of frame 1 never arrives
        out += asm.add(b)
    tail = asm.flush()
    tail += asm.missing_until(asm.next_frame + 2)
    assert [(f.index, f.valid) for f in out + tail] == [(0, True), (1, False), (2, False), (3, False)]


def test_a_device_drop_is_charged_to_the_frames_whose_samples_it_covers():
    # Samples 8..21 lost in the FIFO: the tail of frame 0 (8, 9), all of frame 1 (10..19)
    # and the head of frame 2 (20, 21). The next block (frame 2, from sample 22) says dropped=14.
    blocks, iq = _blocks(4, np.random.default_rng(11))
    kept = [b for b in blocks if b.first_sample_index + b.sample_count <= 8 or b.first_sample_index >= 24]
    b = next(b for b in blocks if b.first_sample_index == 20)  # frame 2, samples 20..23
    tail = _replace(b, first_sample_index=22, sample_count=2, samples=b.samples[8:], dropped=14,
                    status=int(b.status) | StreamStatus.OVERFLOW)
    stream = sorted(kept + [tail], key=lambda x: x.first_sample_index)
    stream = [_replace(x, block_counter=i) for i, x in enumerate(stream)]
    frames, asm = _run(stream)
    assert [f.index for f in frames] == [0, 1, 2, 3]
    status = [f.status for f in frames]
    assert all(s & FrameStatus.OVERFLOW for s in status[:3]) and not any(s & FrameStatus.GAP for s in status[:3])
    assert [f.dropped_samples for f in frames[:3]] == [2, 10, 2]
    assert [f.valid for f in frames] == [False, False, False, True]
    np.testing.assert_array_equal(frames[2].iq[2:], iq[2, 2:])
    assert asm.lost_blocks == 0


def test_the_end_of_run_block_charges_drops_after_the_last_block_to_their_frames():
    # Frames 0 and 1 arrive; the board drops frames 2 and 3 in its FIFO and, having no
    # later block to announce them in, sends the end-of-run block (docs/protocol.md 9.1).
    blocks, iq = _blocks(2, np.random.default_rng(12))
    end = StreamBlock(sample_format=int(SampleFormat.CI16), status=int(StreamStatus.OVERFLOW | StreamStatus.FRAME_END),
                      sample_count=0, block_counter=len(blocks), first_sample_index=4 * N, dropped=2 * N,
                      frame_index=4, samples=b"")
    frames, asm = _run(blocks + [end])
    assert [(f.index, f.valid) for f in frames] == [(0, True), (1, True), (2, False), (3, False)]
    assert all(f.status == FrameStatus.OVERFLOW and f.dropped_samples == N for f in frames[2:])
    np.testing.assert_array_equal(frames[1].iq, iq[1])
    assert asm.lost_blocks == 0


# ---------------------------------------------------------------- cases found by mutation testing
def test_status_bits_are_the_recorded_contract():
    # docs/recording-format.md, frames/status: readers of old recordings rely on these values.
    assert [int(FrameStatus[n]) for n in ("NONE", "GAP", "OVERFLOW", "CLIPPING", "LINK_ERROR")] == [0, 1, 2, 4, 8]


def test_a_stream_whose_first_blocks_are_lost_starts_with_the_frame_that_arrives():
    blocks, iq = _blocks(3, np.random.default_rng(12))
    frames, asm = _run([b for b in blocks if b.frame_index >= 1])
    assert [f.index for f in frames] == [0, 1, 2] and [f.valid for f in frames] == [False, True, True]
    assert frames[0].status == FrameStatus.GAP
    np.testing.assert_array_equal(frames[1].iq, iq[1])


def test_a_block_running_past_the_frame_end_is_a_gap_not_a_crash():
    blocks, _ = _blocks(2, np.random.default_rng(13))
    last = blocks[2]  # frame 0, samples 8..9
    longer = _replace(last, sample_count=4, samples=last.samples * 2)  # samples 8..11 claimed for frame 0
    frames, _ = _run(blocks[:2] + [longer] + blocks[3:])
    assert not frames[0].valid and frames[0].status & FrameStatus.GAP
    assert any("samples 8..12 (16 bytes) do not fit frame 0 of 10" in p for p in frames[0].problems), frames[0].problems
    assert [f.index for f in frames] == [0, 1]  # and assembly goes on


def test_link_loss_across_a_frame_boundary_is_never_reported_as_device_overflow():
    # The last block of frame 0 and the first of frame 1 are lost on the link: both frames
    # are GAP only, and no sample is said to be dropped by the device.
    blocks, _ = _blocks(3, np.random.default_rng(14))
    frames, asm = _run([b for b in blocks if b.block_counter not in (2, 3)])
    assert [f.status for f in frames] == [FrameStatus.GAP, FrameStatus.GAP, FrameStatus.NONE]
    assert [f.dropped_samples for f in frames[:2]] == [2, 4]  # missing samples, none announced as dropped
    assert asm.lost_blocks == 2


def test_a_wholly_lost_frame_the_device_partly_dropped_is_gap_and_overflow():
    # Frame 1's blocks are lost on the link; the next block announces 3 dropped samples
    # (17..19, the tail of frame 1): frame 1 is both GAP (link) and OVERFLOW (device).
    blocks, _ = _blocks(3, np.random.default_rng(15))
    after = blocks[6]  # frame 2, samples 20..23
    kept = blocks[:3] + [_replace(after, dropped=3, status=int(after.status) | StreamStatus.OVERFLOW)] + blocks[7:]
    frames, _ = _run([_replace(b, block_counter=i) for i, b in enumerate(kept)])
    assert frames[1].index == 1 and frames[1].status == FrameStatus.GAP | FrameStatus.OVERFLOW


def test_a_link_error_flags_the_frame_in_progress_only():
    blocks, _ = _blocks(2, np.random.default_rng(16))
    asm = FrameAssembler(N)
    asm.mark_link_error("before any block")  # nothing in progress: nothing to flag
    out = asm.add(blocks[0])
    asm.mark_link_error("CRC error while frame 0 arrived")
    for b in blocks[1:]:
        out += asm.add(b)
    assert out[0].status == FrameStatus.LINK_ERROR and out[0].valid  # every sample still arrived
    assert out[0].problems == ["CRC error while frame 0 arrived"] and out[1].status == FrameStatus.NONE


def test_a_block_claiming_a_frame_it_starts_before_is_a_gap():
    # A (firmware-bug) block says frame 1 but starts at sample 9, one before frame 1 begins.
    blocks, _ = _blocks(2, np.random.default_rng(17))
    first = blocks[3]  # frame 1, samples 10..13
    early = _replace(first, first_sample_index=9)
    frames, _ = _run(blocks[:3] + [early] + blocks[4:])
    assert frames[0].valid and not frames[1].valid
    assert any("samples -1..3 (16 bytes) do not fit frame 1 of 10" in p for p in frames[1].problems), frames[1].problems
