"""The recording's crash-loss bound holds on the paths where no frame completes for a
while: blocks trickling in for a long frame, a reconnect, the session's tear-down."""
from __future__ import annotations

import threading
import time
import types

import numpy as np

from benchutil import config_with
from drivers.boards.adc import ADCBoard
from drivers.stream_queue import StreamQueue
from firmware_protocol.messages import SampleFormat, StreamBlock, StreamStatus
from hil import acquisition
from hil.bench import Bench
from mocks.firmware.core import make_frame

TARGET = {"range_m": 12.0, "velocity_mps": 0.0, "azimuth_deg": 0.0, "amplitude": 0.2}


def _board_on(queue: StreamQueue, frame_interval_s: float) -> ADCBoard:
    """The real ADC driver reading a stream queue that a test thread fills (the board side)."""
    board = ADCBoard.__new__(ADCBoard)
    board.client = types.SimpleNamespace(streams=queue, failure=None,
                                         channel=types.SimpleNamespace(stats=types.SimpleNamespace(error_count=0)))
    board.config = types.SimpleNamespace(frame_interval_s=frame_interval_s)
    board.decode_s = 0.0
    board._board_state = lambda timeout: None
    return board


def test_blocks_that_complete_no_frame_still_give_the_session_its_turn():
    # A 10-block frame streamed as it is sampled, a block at least every 10 ms: the blocks
    # come faster than idle_s (25 ms), so the stream is never silent, yet the session must
    # get an empty batch (its chance to commit) at least once per idle_s while frame 1
    # arrives. Sleeps only grow on a busy machine, which adds turns, never removes them.
    queue = StreamQueue(10_000, lambda: False)
    board = _board_on(queue, frame_interval_s=0.1)
    n_blocks, block = 10, 64

    def stream():
        counter = 0
        for frame in range(2):
            for k in range(n_blocks):
                status = (StreamStatus.FRAME_START if k == 0 else 0) | (StreamStatus.FRAME_END if k == n_blocks - 1 else 0)
                body = StreamBlock(stream_id=0, sample_format=int(SampleFormat.CI16), status=int(status),
                                   sample_count=block, block_counter=counter, first_sample_index=counter * block,
                                   dropped=0, frame_index=frame, samples=np.zeros((block, 2), "<i2").tobytes())
                time.sleep(0.01)
                queue.put(make_frame(body, seq=counter), give_up=lambda: False)
                counter += 1

    feeder = threading.Thread(target=stream, daemon=True)
    feeder.start()
    yields = []
    for batch in board.frame_batches(2, n_blocks * block, timeout=5.0, max_batch=64, idle_s=0.025):
        yields.append([f.index for f in batch])
    feeder.join(5.0)
    first, second = yields.index([0]), yields.index([1])
    assert second - first >= 2, yields  # at least one empty turn while frame 1's blocks came in (>= 100 ms)


def test_frames_before_an_outage_are_committed_before_the_reconnect_waits(tmp_path, monkeypatch):
    cfg = config_with(
        links={"adc": "tcp"}, waveform={"chirps": 8}, bench={"stall_timeout_s": 0.3, "reconnect_s": 10.0},
        recording={"flush_interval_s": 10.0},  # no commit from the deadline within this run
        mock={"targets": [TARGET], "faults": {"adc": {"unplug_after_frames": 4, "replug_after_s": 0.4}}},
    )
    seen = []
    real_reconnect = Bench.reconnect

    def reconnect(self, name, **kw):  # the real reconnect, noting what is committed when it starts
        writer = session_writer[0]
        seen.append((writer.frames_written, writer.frames_committed))
        return real_reconnect(self, name, **kw)

    session_writer = []
    real_init = acquisition._Session.__init__

    def init(self, bench, writer, *args, **kw):
        session_writer.append(writer)
        real_init(self, bench, writer, *args, **kw)

    monkeypatch.setattr(Bench, "reconnect", reconnect)
    monkeypatch.setattr(acquisition._Session, "__init__", init)
    with Bench.open(cfg) as bench:
        result = bench.acquire(8, out_path=tmp_path / "r.h5")
    assert result.ok and result.reconnects == 1, result.error
    (written, committed), = seen
    assert written >= 1 and committed == written  # nothing written waits through the outage


def _block(frame: int, counter: int, n: int, last: bool) -> object:
    status = StreamStatus.FRAME_END if last else StreamStatus.NONE
    body = StreamBlock(stream_id=0, sample_format=int(SampleFormat.CI16), status=int(status), sample_count=n,
                       block_counter=counter, first_sample_index=counter * n, dropped=0, frame_index=frame,
                       samples=np.zeros((n, 2), "<i2").tobytes())
    return make_frame(body, seq=counter)


def test_a_consumer_deadline_gives_one_turn_when_it_comes_and_none_while_frames_come_first():
    # The session's commit deadline (RecordingWriter.commit_wait_s) as the driver's idle_s:
    # frames that arrive before it cost no empty turn; a deadline that has come gives one
    # turn, and none more once the consumer has acted on it. No wall-clock bound is assumed.
    queue = StreamQueue(10_000, lambda: False)
    board = _board_on(queue, frame_interval_s=0.05)
    for frame in range(2):
        queue.put(_block(frame, frame, 64, True), give_up=lambda: False)
    due = [None]  # seconds until the consumer's deadline, as commit_wait_s gives it
    batches = board.frame_batches(3, 64, timeout=60.0, max_batch=1, idle_s=lambda: due[0])
    assert [f.index for f in next(batches)] == [0]
    due[0] = 30.0  # a deadline far off: the frame queued comes first, no empty turn
    assert [f.index for f in next(batches)] == [1]
    due[0] = 0.0  # the deadline is here and no frame: an empty turn at once
    assert next(batches) == []
    due[0] = None  # the consumer committed: nothing to wake it for but the next frame
    feeder = threading.Timer(0.2, lambda: queue.put(_block(2, 2, 64, True), give_up=lambda: False))
    feeder.start()
    assert [f.index for f in next(batches)] == [2]
    feeder.join()
    assert next(batches, "end") == "end"
