"""The paced mock ADC board on a clock the test controls: frames synthesised ahead in runs,
each streamed no earlier than its last tick has passed, and a link that falls behind by
more than the FIFO loses whole frames in the board, announced as OVERFLOW (never silently).

No wall clock is involved: the board's clock and waits are the test's, so a busy machine
cannot change the outcome."""
from __future__ import annotations

import threading
import time
import zlib

import numpy as np

from firmware_protocol import decode_body
from firmware_protocol.boards import AdcConfigRequest, TableKind
from firmware_protocol.messages import ArmRequest, StreamStatus, TriggerRequest
from mocks.boards.adc import MockAdcBoard
from mocks.rf.synth import FrameSamples

TICKS = 1000  # 1 ms frames at 1 MHz
RATE_HZ = 1e6
MASK = np.arange(TICKS) % 4 != 0  # 750 samples per frame
N_SAMPLES = int(MASK.sum())


class FakeClock:
    """Wall clock of the board: advances only when the board waits or the 'link' takes time."""

    def __init__(self) -> None:
        self.now = 100.0
        self.lock = threading.Lock()

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> bool:
        with self.lock:
            self.now += seconds
        return False  # never aborted


class Recorder:
    """The board's transmit path: decodes stream blocks, stamps them with the fake clock and
    charges each block ``link_s`` of clock time (a link that takes that long to carry it)."""

    def __init__(self, clock: FakeClock, link_s: float) -> None:
        self.clock, self.link_s = clock, link_s
        self.blocks: list[tuple[float, object]] = []

    def __call__(self, frame) -> None:
        body = decode_body(frame)
        self.blocks.append((self.clock.now, body))
        self.clock.sleep(self.link_s(body) if callable(self.link_s) else self.link_s)


def _player(calls, clock=None, cost_s=0.0):
    def play(mask, tick_s, gate_delay_s, t0s_s):
        calls.append(list(t0s_s))
        if clock is not None:  # synthesis takes this much wall time per frame (or per call)
            clock.sleep(cost_s(len(calls)) if callable(cost_s) else cost_s * len(t0s_s))
        out = []
        for t0 in t0s_s:
            codes = np.zeros((int(mask.sum()), 2), np.int16)
            codes[:, 1] = int(round(t0 * 1e6)) % 32768  # names its frame
            out.append(FrameSamples(iq=codes[:, 0].astype(np.complex64), codes=codes, clipped=False))
        return out
    return play


def _run(n_frames: int, *, link_s, interval_s: float = 0.0, block_samples: int = 1000, synth_s=0.0,
         sim_slack_s: float | None = None):
    clock = FakeClock()
    calls: list[list[float]] = []
    fw = MockAdcBoard(_player(calls, clock, synth_s), realtime=True, clock=clock, sleep=clock.sleep)
    if sim_slack_s is not None:
        fw.SIM_SLACK_S = sim_slack_s
    rec = Recorder(clock, link_s)
    fw.transmit = rec
    fw.on_config(AdcConfigRequest(sample_rate_hz=RATE_HZ, gate_delay_s=0.5e-6, ticks_per_frame=TICKS,
                                  frame_interval_s=interval_s, block_samples=block_samples, sample_format=1))
    table = MASK.astype(np.uint8).tobytes()
    fw.tables.begin(0, TableKind.SAMPLE_MASK, 1, TICKS)
    fw.tables.chunk(0, 0, table)
    fw.tables.commit(0, zlib.crc32(table), check=fw.on_table_committed)
    fw.on_arm(ArmRequest(n_frames=n_frames))
    start = clock.now
    fw.on_trigger(TriggerRequest(n_frames=n_frames))
    fw._answered.set()
    fw._run.join(10.0)
    assert not fw._run.is_alive()
    return fw, rec, calls, start


def test_frames_are_synthesised_in_runs_and_each_streamed_only_after_its_last_tick():
    fw, rec, calls, start = _run(100, link_s=1e-5)
    # 1 ms frames: BATCH_S = 20 ms -> runs of 20 frames, consecutive start times
    assert [len(c) for c in calls] == [20] * 5
    t0s = [t for c in calls for t in c]
    np.testing.assert_allclose(t0s, np.arange(100) * 1e-3, atol=1e-12)
    firsts = [(t, b) for t, b in rec.blocks if b.status & StreamStatus.FRAME_START]
    assert [b.frame_index for _, b in firsts] == list(range(100))
    for t, b in firsts:  # the hardware rule: never before the frame's last tick (t = 0 at trigger)
        assert t >= start + (b.frame_index + 1) * 1e-3 - 1e-9, b.frame_index
        assert b.samples[2:4] == np.int16(b.frame_index * 1000 % 32768).tobytes()  # the frame's own content
    assert not any(b.dropped for _, b in rec.blocks)
    assert fw.counters["frames_done"] == 100 and fw.state.name == "IDLE"


def test_a_frame_interval_paces_the_stream_at_that_interval():
    fw, rec, calls, start = _run(30, link_s=1e-5, interval_s=5e-3)
    assert [len(c) for c in calls] == [4] * 7 + [2]  # 20 ms / 5 ms per run, the rest last
    times = [t - start for t, b in rec.blocks if b.status & StreamStatus.FRAME_START]
    # frame k ends at k * 5 ms + 1 ms; with a fast link it goes out then, or at most one
    # shortest pacing sleep (WAKE_S) later, never earlier
    late = np.asarray(times) - (np.arange(30) * 5e-3 + 1e-3)
    assert late.min() >= -1e-9 and late.max() <= fw.WAKE_S + 1e-4


def test_a_link_slower_than_the_clock_overflows_the_fifo_and_every_lost_sample_is_announced():
    # each 1 ms frame takes 1.5 ms to send: the board falls behind 0.5 ms per frame; the
    # FIFO holds 0.1 s, so from about frame 200 on frames are lost in the board
    n = 600
    fw, rec, calls, start = _run(n, link_s=1.5e-3)
    blocks = [b for _, b in rec.blocks]
    streamed = {b.frame_index for b in blocks if b.sample_count}
    lost = sorted(set(range(n)) - streamed)
    assert lost and min(lost) >= 190, lost[:5]
    assert len(streamed) + len(lost) == n
    # dropped samples are announced, keep their indices, and add up to the lost frames
    assert sum(b.dropped for b in blocks) == len(lost) * N_SAMPLES
    index = 0
    for b in blocks:
        index += b.dropped
        assert b.first_sample_index == index
        index += b.sample_count
        assert bool(b.dropped) == bool(b.status & StreamStatus.OVERFLOW)
    # every frame that did go out was within the FIFO's reach of its last tick (plus at
    # most one shortest pacing sleep)
    for t, b in rec.blocks:
        if b.sample_count:
            assert t - (start + (b.frame_index + 1) * 1e-3) <= fw.FIFO_S + fw.WAKE_S + 1e-9
    assert fw.max_lag_s <= fw.FIFO_S + fw.WAKE_S and fw.max_backlog_s <= fw.FIFO_S


def test_frames_lost_at_the_end_of_a_run_are_announced_by_an_end_of_run_block():
    # the link stalls for 0.3 s while frame 390 goes out: frames 391..399 overflow the FIFO
    fw, rec, calls, start = _run(400, link_s=lambda b: 0.3 if b.frame_index == 390 else 1e-5)
    streamed = {b.frame_index for _, b in rec.blocks if b.sample_count}
    assert streamed == set(range(391))
    last = rec.blocks[-1][1]
    assert last.sample_count == 0 and last.dropped == 9 * N_SAMPLES
    assert last.status & StreamStatus.OVERFLOW and last.status & StreamStatus.FRAME_END
    assert fw.frames_overflowed == 9 and fw.state.name == "IDLE"
    assert fw.frames_skipped == 0  # frames 380..399 were one run, synthesised before the stall: lost when sent


def test_a_simulation_late_for_a_while_loses_nothing_when_the_link_keeps_up():
    # the machine is busy: the 10th run of frames takes 0.6 s to synthesise. A board
    # sampling on time would have sent those frames over the idle link long ago, so the
    # FIFO is not charged: every frame arrives, late, and the board catches up.
    fw, rec, calls, start = _run(1000, link_s=1e-5, synth_s=lambda k: 0.6 if k == 10 else 1e-4)
    streamed = [b.frame_index for _, b in rec.blocks if b.sample_count]
    assert streamed == list(range(1000)) and fw.frames_overflowed == 0
    assert 0.5 < fw.max_lag_s < fw.SIM_SLACK_S and fw.max_backlog_s < 1e-3
    last_t, last = rec.blocks[-1]
    assert last_t - (start + 1000 * 1e-3) < 1e-3  # back on the clock by the end


def test_a_board_whose_synthesis_is_slower_than_its_clock_skips_frames_and_keeps_streaming():
    # 1.5 ms of synthesis per 1 ms frame: the board cannot keep up. More than SIM_SLACK_S
    # behind, it gives up (unsynthesised) the frames complete by then and resumes with the
    # one being sampled: it streams part of every stretch of the run instead of falling
    # ever further behind (a host would see a stream slower than its clock).
    n = 2000
    fw, rec, calls, start = _run(n, link_s=1e-5, synth_s=1.5e-3, sim_slack_s=0.1)
    blocks = [b for _, b in rec.blocks]
    streamed = sorted({b.frame_index for b in blocks if b.sample_count})
    synthesised = sum(len(c) for c in calls)
    assert synthesised < n and len(streamed) > n // 4
    assert fw.frames_skipped == n - synthesised > 0  # frames given up were never synthesised
    assert fw.frames_skipped == fw.frames_overflowed  # the link kept up: nothing lost in the FIFO
    # never silent for long: at most the slack's and two runs' worth of frames in a row lost
    assert max(np.diff(streamed)) <= (fw.SIM_SLACK_S + 2 * fw.BATCH_S * 1.5) / 1e-3 + 2
    assert max(streamed) >= n - fw.BATCH_S / 1e-3 - 1  # streams to the end
    assert sum(b.dropped for b in blocks) == (n - len(streamed)) * N_SAMPLES == fw.frames_overflowed * N_SAMPLES


def test_on_a_link_that_measures_its_waits_only_the_waits_charge_the_fifo():
    # every send takes 1.5 ms of the board's clock (the mock descheduled mid-send), but
    # the link says it made the writes wait only 0.2 ms: nothing is charged to the FIFO
    waits = {"s": 0.0}

    def link(body):
        waits["s"] += 2e-4
        return 1.5e-3

    clock = FakeClock()
    fw = MockAdcBoard(_player([]), realtime=True, clock=clock, sleep=clock.sleep)
    fw.link_wait_s = lambda: waits["s"]
    rec = Recorder(clock, link)
    fw.transmit = rec
    fw.on_config(AdcConfigRequest(sample_rate_hz=RATE_HZ, gate_delay_s=0.5e-6, ticks_per_frame=TICKS,
                                  frame_interval_s=0.0, block_samples=1000, sample_format=1))
    table = MASK.astype(np.uint8).tobytes()
    fw.tables.begin(0, TableKind.SAMPLE_MASK, 1, TICKS)
    fw.tables.chunk(0, 0, table)
    fw.tables.commit(0, zlib.crc32(table), check=fw.on_table_committed)
    fw.on_arm(ArmRequest(n_frames=600))
    fw.on_trigger(TriggerRequest(n_frames=600))
    fw._answered.set()
    fw._run.join(10.0)
    streamed = [b.frame_index for _, b in rec.blocks if b.sample_count]
    assert streamed == list(range(600)) and fw.frames_overflowed == 0 and fw.max_backlog_s == 0.0
    # the same board on a link whose waits are 1.5 ms per frame overflows (as test 3)
    waits["s"] = 0.0
    rec.blocks.clear()

    def slow(body):
        waits["s"] += 1.5e-3
        return 1.5e-3

    rec.link_s = slow
    fw.on_arm(ArmRequest(n_frames=600))
    fw.on_trigger(TriggerRequest(n_frames=600))
    fw._answered.set()
    fw._run.join(10.0)
    assert fw.frames_overflowed > 0


def test_the_tcp_end_counts_the_time_its_writes_wait_for_a_host_that_does_not_read():
    import socket

    from mocks.phy.tcp_end import TcpDeviceEnd

    end = TcpDeviceEnd()
    host = socket.create_connection(("127.0.0.1", end.port))
    try:
        for _ in range(100):
            end.read(0.05)  # accepts the host
            if end.connected:
                break
        done = threading.Event()
        payload = b"\x01" * (16 << 20)  # far more than the socket buffers hold
        writer = threading.Thread(target=lambda: (end.write(payload), done.set()), daemon=True)
        writer.start()
        time.sleep(0.5)  # the host reads nothing for 0.5 s: the board's write waits
        got = 0
        while got < len(payload):
            got += len(host.recv(1 << 20))
        assert done.wait(10.0)
        assert end.write_wait_s >= 0.2  # it waited at least most of the host's 0.5 s pause
    finally:
        host.close()
        end.close()
