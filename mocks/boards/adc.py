"""Mock ADC board: the bench's clock master. It plays its reception-gate table on the
sample clock, asks the shared tick line what the other boards play on the same ticks,
and streams the digitised I/Q as STREAM_BLOCKs."""
from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any, Callable, Sequence

import numpy as np

from firmware_protocol.boards import AdcConfigResponse, AdcInfoResponse, AdcTableNextResponse, BoardMsgId, TableKind
from firmware_protocol.messages import (
    STREAM_BLOCK_OVERHEAD,
    ArmResponse,
    BoardKind,
    DeviceState,
    MsgId,
    NakCode,
    SampleFormat,
    StreamBlock,
    StreamStatus,
    TriggerResponse,
)
from mocks.firmware.core import MockFirmware
from mocks.firmware.nak import NakReply
from mocks.firmware.tables import CommittedTable
from mocks.rf.synth import FrameSamples, TickTables

log = logging.getLogger(__name__)

#: Called by the ADC for a run of consecutive frames: (sample mask, tick period, gate delay,
#: first-tick times of the frames) -> their samples, in order.
FramePlayer = Callable[[np.ndarray, float, float, Sequence[float]], Sequence[FrameSamples]]


class MockAdcBoard(MockFirmware):
    """Complex I/Q ADC with a per-tick reception gate, streaming blocks to the host."""

    MIN_RATE_HZ = 1e3
    MAX_RATE_HZ = 20e6
    #: How far (s) the link may fall behind the sample clock before the FIFO overflows.
    FIFO_S = 0.1
    #: How far (s) the simulation itself may fall behind its clock (a busy machine) before
    #: the board gives up frames to catch up. Hardware samples on time whatever else its
    #: CPU does, so the FIFO is charged only with what the link could not carry.
    SIM_SLACK_S = 1.0
    MAX_BLOCK_SAMPLES = 16375  # (65535 - 33) / 4: one block per frame on a stream link
    #: Frames are synthesised ahead in runs spanning at most this much sample-clock time
    #: (and at most MAX_BATCH frames): the per-call cost of the simulation is paid per run,
    #: and a run's first frame is late by at most its synthesis time, far inside FIFO_S.
    BATCH_S = 0.02
    MAX_BATCH = 64
    #: Shortest pacing sleep (s): a frame goes out at most this late after its last tick.
    WAKE_S = 0.002

    def __init__(self, player: FramePlayer, *, bits: int = 12, serial: str = "ADC-0001", realtime: bool = True,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], bool] | None = None) -> None:
        super().__init__(board_kind=BoardKind.ADC, serial=serial, board_name="mock ADC board")
        self.player = player
        #: Called at ARM with the simulated time of the first frame (the bench restarts the scene).
        self.on_armed: Callable[[float], None] = lambda t_s: None
        #: Called just before each frame leaves the board (streamed or lost in the FIFO):
        #: per-frame faults of the bench (unplug after N frames) act here.
        self.on_frame_out: Callable[[], None] = lambda: None
        #: Wall clock (s) and wait (s -> True if the run was aborted meanwhile) of the
        #: pacing; tests of real-time behaviour pass their own.
        self.clock = clock
        self._sleep = sleep if sleep is not None else self._abort_wait
        self.bits = bits
        self.realtime = realtime
        self.config: Any = None
        self.sample_index = 0
        self.block_counter = 0
        self.frame_index = 0
        self.next_frame_s = 0.0  # simulated time of the next frame's first tick (never goes back)
        self._dropped_pending = 0  # samples lost in the FIFO, announced by the next block
        self._run: threading.Thread | None = None
        self._abort = threading.Event()
        self._answered = threading.Event()  # the TRIGGER response has gone out
        self.max_lag_s = 0.0  #: largest lag of a sent frame behind its last tick in the last run (realtime)
        self.max_backlog_s = 0.0  #: largest time a sent frame would have waited in the FIFO (the link's part)
        self.frames_overflowed = 0  #: frames lost in the last run (FIFO overflow or skipped) ...
        self.frames_skipped = 0  #: ... of which skipped: the simulation more than SIM_SLACK_S behind
        self.handlers.update({
            BoardMsgId.ADC_INFO: self.on_info,
            BoardMsgId.ADC_CONFIG: self.on_config,
            MsgId.ARM: self.on_arm,
            MsgId.TRIGGER: self.on_trigger,
            BoardMsgId.ADC_TABLE_NEXT: self.on_table_next,
        })
        self._reset_tick_line()

    # ------------------------------------------------------------------ requests
    def on_info(self, req: Any) -> AdcInfoResponse:
        return AdcInfoResponse(
            channels=2, bits=self.bits, min_sample_rate_hz=self.MIN_RATE_HZ, max_sample_rate_hz=self.MAX_RATE_HZ,
            max_block_samples=self.MAX_BLOCK_SAMPLES, sample_formats=1 << SampleFormat.CI16,
            max_ticks_per_frame=self.tables.capacity,
        )

    def on_config(self, req: Any) -> AdcConfigResponse:
        self._require_idle("ADC_CONFIG")
        if not self.MIN_RATE_HZ <= req.sample_rate_hz <= self.MAX_RATE_HZ:
            raise NakReply(NakCode.OUT_OF_RANGE, int(self.MAX_RATE_HZ),
                           f"sample rate {req.sample_rate_hz:g} Hz outside {self.MIN_RATE_HZ:g}..{self.MAX_RATE_HZ:g} Hz")
        tick = 1.0 / req.sample_rate_hz
        if not 0.0 <= req.gate_delay_s < tick:
            raise NakReply(NakCode.OUT_OF_RANGE, 0, f"gate delay {req.gate_delay_s:g} s outside 0..{tick:g} s (one tick)")
        if not 1 <= req.block_samples <= self.MAX_BLOCK_SAMPLES:
            raise NakReply(NakCode.OUT_OF_RANGE, self.MAX_BLOCK_SAMPLES, f"block of {req.block_samples} samples outside 1..{self.MAX_BLOCK_SAMPLES}")
        if STREAM_BLOCK_OVERHEAD + 4 * req.block_samples > self.max_payload:
            fit = (self.max_payload - STREAM_BLOCK_OVERHEAD) // 4
            raise NakReply(NakCode.OUT_OF_RANGE, fit,
                           f"block of {req.block_samples} samples does not fit the {self.max_payload}-byte payload (max {fit})")
        if req.sample_format != SampleFormat.CI16:
            raise NakReply(NakCode.OUT_OF_RANGE, int(SampleFormat.CI16), f"sample format {req.sample_format} not supported (supported: {int(SampleFormat.CI16)} = CI16)")
        if not 1 <= req.ticks_per_frame <= self.tables.capacity:
            raise NakReply(NakCode.OUT_OF_RANGE, self.tables.capacity, f"{req.ticks_per_frame} ticks per frame outside 1..{self.tables.capacity}")
        duration = req.ticks_per_frame * tick
        interval = req.frame_interval_s or duration
        if interval < duration * (1 - 1e-12):
            raise NakReply(NakCode.OUT_OF_RANGE, 0, f"frame interval {interval:g} s shorter than the frame ({duration:g} s)")
        self.config = req
        return AdcConfigResponse(
            sample_rate_hz=req.sample_rate_hz, gate_delay_s=req.gate_delay_s, ticks_per_frame=req.ticks_per_frame,
            frame_interval_s=interval, block_samples=req.block_samples, sample_format=req.sample_format,
        )

    def on_table_committed(self, table_id: int, table: CommittedTable) -> None:
        if table.table_kind != TableKind.SAMPLE_MASK or table.entry_size != 1:
            raise NakReply(NakCode.BAD_PAYLOAD, table.table_kind, "ADC tables are SAMPLE_MASK (u8 per tick)")

    def _mask(self) -> np.ndarray:
        return self.tables.get(self.selected_table).as_array("u1") != 0

    def on_arm(self, req: Any) -> ArmResponse:
        self._require_idle("ARM")
        if self.config is None:
            raise NakReply(NakCode.BAD_STATE, 0, "ARM before ADC_CONFIG")
        mask = self._mask()
        if mask.size != self.config.ticks_per_frame:
            raise NakReply(NakCode.BAD_STATE, mask.size,
                           f"gate table has {mask.size} ticks, ADC_CONFIG says {self.config.ticks_per_frame} per frame")
        if not mask.any():
            raise NakReply(NakCode.BAD_STATE, 0, "gate table opens the gate on no tick")
        if self._run is not None and self._run.is_alive():
            raise NakReply(NakCode.BUSY, 0, "the previous run is still stopping")
        self.sample_index = self.block_counter = self.frame_index = self._dropped_pending = 0
        self._reset_tick_line()
        self.on_armed(self.next_frame_s)
        self.state = DeviceState.ARMED
        return ArmResponse(state=int(self.state))

    def on_trigger(self, req: Any) -> TriggerResponse:
        if self.state is not DeviceState.ARMED:
            raise NakReply(NakCode.BAD_STATE, int(self.state), f"TRIGGER while {self.state.name} (ARM first)")
        if req.n_frames < 1:
            raise NakReply(NakCode.OUT_OF_RANGE, 1, "TRIGGER needs n_frames >= 1")
        self.state = DeviceState.RUNNING
        self._abort.clear()
        self._answered.clear()
        first = self.frame_index
        self._run = threading.Thread(target=self._acquire, args=(req.n_frames,), name="mock ADC run", daemon=True)
        self._run.start()
        return TriggerResponse(state=int(self.state), first_frame=first)

    def response_sent(self, frame: Any) -> None:
        if frame.msg_id == MsgId.TRIGGER:
            self._answered.set()

    def on_abort(self, req: Any) -> Any:
        self.stop_run()
        return super().on_abort(req)

    # ------------------------------------------------------------------ the run
    def stop_run(self) -> None:
        """Stop a running acquisition and wait for its thread."""
        self._abort.set()
        run = self._run
        if run is not None and run is not threading.current_thread():
            run.join(timeout=5.0)
        if run is None or not run.is_alive():
            self._run = None  # a thread that did not stop stays known, so ARM answers BUSY

    def _abort_wait(self, seconds: float) -> bool:
        return self._abort.wait(seconds)

    def batch_frames(self, interval_s: float) -> int:
        """Frames synthesised per call of the player for frames ``interval_s`` apart."""
        return max(1, min(self.MAX_BATCH, int(self.BATCH_S / interval_s))) if interval_s > 0 else 1

    def _acquire(self, n_frames: int) -> None:
        cfg = self.config
        mask = self._mask()
        n_samples = int(mask.sum())
        tick = 1.0 / cfg.sample_rate_hz
        interval = cfg.frame_interval_s or mask.size * tick
        duration = mask.size * tick
        fifo_s = max(self.FIFO_S, 2 * interval)
        batch = self.batch_frames(interval)
        # The board answers TRIGGER before its first block (if the answer was lost, it
        # starts anyway after a moment), so a host never finds its answer behind the stream.
        self._answered.wait(0.5)
        wall0 = self.clock() - self.next_frame_s  # wall-clock time of simulated t = 0
        self.max_lag_s = self.max_backlog_s = 0.0
        self.frames_overflowed = self.frames_skipped = 0
        # FIFO model: a board sampling on time starts sending a frame once it is complete
        # and the link has taken the previous one; the wait is how long the frame sits in
        # the FIFO. The link's time per frame is measured (a send waits while the host's
        # window is full; on TCP only that wait counts, so the mock being descheduled in
        # the middle of a send is not charged either); the mock's own lateness
        # (synthesis, a busy machine) is not charged.
        link_free = -math.inf  # when that board's link would have finished the previous frame
        left = n_frames
        try:
            while left:
                if self.realtime:
                    left = self._skip_overdue(left, wall0, interval, duration, n_samples)
                    if not left:
                        break
                if len(self.tables.committed) > 1:
                    # Several tables: ADC_TABLE_NEXT may choose the next frame's at any frame
                    # boundary, so frames are played one at a time, each latched at its start.
                    t0s = [self.next_frame_s]
                    mask = self._latch_table(t0s[0], mask)
                else:
                    t0s = [self.next_frame_s + i * interval for i in range(min(batch, left))]
                # Simulated time never goes back: frames synthesised but not sent (abort) are past.
                self.next_frame_s = t0s[-1] + interval
                frames = self.player(mask, tick, cfg.gate_delay_s, t0s)
                for t0, samples in zip(t0s, frames):
                    if self._abort.is_set():
                        return
                    due = wall0 + t0 + duration
                    if self.realtime:
                        # Hardware has a frame's samples only once its last tick has passed.
                        # Sleeping at least WAKE_S at a time lets frames shorter than that go
                        # out a few at a time (never early), instead of one wake-up per frame.
                        wait = due - self.clock()
                        if wait > 0 and self._sleep(max(wait, self.WAKE_S)):
                            return
                    self.on_frame_out()
                    start = max(due, link_free)
                    if self.realtime and start - due > fifo_s:
                        # The link did not drain the FIFO in time: this frame's samples are
                        # lost in the board, and the next block sent says how many.
                        self._dropped_pending += n_samples
                        self.frames_overflowed += 1
                        log.debug("mock ADC: FIFO overflow, frame %d dropped (link %.3f s behind)",
                                  self.frame_index, start - due)
                    else:
                        sent = self.clock()
                        self.max_lag_s = max(self.max_lag_s, sent - due)
                        self.max_backlog_s = max(self.max_backlog_s, start - due)
                        waited = self.link_wait_s() if self.link_wait_s is not None else None
                        self._stream_frame(samples, cfg.block_samples)
                        # the link's time for the frame: what it made the writes wait, where
                        # the end measures it (TCP), else the send's wall time
                        took = (self.link_wait_s() - waited if waited is not None and self.link_wait_s is not None
                                else self.clock() - sent)
                        link_free = start + took
                    self.frame_index += 1
                    self.counters["frames_done"] += 1
                    left -= 1
            if self.realtime and (self.frames_overflowed or self.max_lag_s > fifo_s):
                log.warning("mock ADC board: %d of %d frames lost (%d in the FIFO: the link behind by more than %.0f ms;"
                            " %d skipped: the simulation more than %.1f s behind its clock); frames sent up to %.0f ms"
                            " after their last tick", self.frames_overflowed, n_frames,
                            self.frames_overflowed - self.frames_skipped, fifo_s * 1e3, self.frames_skipped,
                            self.SIM_SLACK_S, self.max_lag_s * 1e3)
            if self._dropped_pending:
                # Frames dropped after the last block sent: say so before going IDLE.
                self.emit_block(np.zeros((0, 2), np.int16), StreamStatus.OVERFLOW | StreamStatus.FRAME_END,
                                dropped=self._dropped_pending)
                self._dropped_pending = 0
        except Exception:  # a simulator fault: the board goes to FAULT, like real firmware would
            log.exception("mock ADC run failed")
            self.state = DeviceState.FAULT
            return
        finally:
            if self.state is DeviceState.RUNNING:
                self.state = DeviceState.IDLE

    def _skip_overdue(self, left: int, wall0: float, interval: float, duration: float, n_samples: int) -> int:
        """Give up, unsynthesised, frames the simulation is hopelessly late for.

        More than ``SIM_SLACK_S`` behind its clock (a machine too busy, or a simulation
        slower than real time), the board skips every frame complete by now and resumes
        with the one being sampled, announcing the skipped samples as dropped (OVERFLOW),
        so a run stays near real time instead of falling ever further behind. Returns the
        frames still to play.
        """
        now = self.clock()
        if not left or now - (wall0 + self.next_frame_s + duration) <= self.SIM_SLACK_S:
            return left
        while left and wall0 + self.next_frame_s + duration <= now:
            self.on_frame_out()
            self._dropped_pending += n_samples
            self.next_frame_s += interval
            self.frame_index += 1
            self.counters["frames_done"] += 1
            self.frames_overflowed += 1
            self.frames_skipped += 1
            left -= 1
        return left

    def _stream_frame(self, samples: FrameSamples, block_samples: int) -> None:
        codes = samples.codes
        n = codes.shape[0]
        for start in range(0, n, block_samples):
            part = codes[start : start + block_samples]
            status = StreamStatus.CLIPPING if samples.clipped else StreamStatus.NONE
            if start == 0:
                status |= StreamStatus.FRAME_START
            if start + block_samples >= n:
                status |= StreamStatus.FRAME_END
            dropped, self._dropped_pending = self._dropped_pending, 0
            self.emit_block(part, status | (StreamStatus.OVERFLOW if dropped else 0), dropped=dropped)

    def emit_block(self, part: np.ndarray, status: int, *, dropped: int = 0) -> None:
        """Send one block of ci16 samples (``part`` is int16 [n, 2]).

        ``dropped`` samples were lost in the FIFO just before this block: they keep their
        indices, so ``first_sample_index = previous first + previous count + dropped``.
        """
        self.sample_index += dropped
        block = StreamBlock(
            stream_id=0, sample_format=int(SampleFormat.CI16), status=int(status), sample_count=part.shape[0],
            block_counter=self.block_counter & 0xFFFFFFFF, first_sample_index=self.sample_index,
            dropped=dropped, frame_index=self.frame_index, samples=part.astype("<i2").tobytes(),
            table_id=self._frame_tables.get(self.frame_index, self.selected_table),
        )
        self.send_stream(block, seq=self.block_counter)
        self.block_counter += 1
        self.sample_index += part.shape[0]

    # ------------------------------------------------------------------ per-frame table select
    def _reset_tick_line(self) -> None:
        self._next_table: int | None = None  # chosen by ADC_TABLE_NEXT, latched at the next frame start
        self._line_table: int | None = None  # driven on the tick line's select lines (None: not driven)
        self._frame_tables: dict[int, int] = {}  # frame index -> table it played (stream blocks say so)
        self._line_by_tick: dict[int, int] = {}  # frame start (ticks since t = 0) -> table on the line
        self._masks: dict[int, np.ndarray] = {}

    def on_table_next(self, req: Any) -> AdcTableNextResponse:
        """ADC_TABLE_NEXT: checked now, played from the next frame boundary (docs/protocol.md 8.1)."""
        if self.state not in (DeviceState.ARMED, DeviceState.RUNNING):
            raise NakReply(NakCode.BAD_STATE, int(self.state),
                           f"ADC_TABLE_NEXT while {self.state.name} (a run's tables; TABLE_SELECT when IDLE)")
        table = self.tables.get(req.table_id)  # NO_SUCH_TABLE unless committed
        mask = table.as_array("u1") != 0
        if mask.size != self.config.ticks_per_frame:
            raise NakReply(NakCode.OUT_OF_RANGE, self.config.ticks_per_frame,
                           f"table {req.table_id} has {mask.size} ticks, the run plays {self.config.ticks_per_frame} per frame")
        armed = int(self._mask().sum())
        if int(mask.sum()) != armed:
            raise NakReply(NakCode.OUT_OF_RANGE, armed,
                           f"table {req.table_id} opens the gate {int(mask.sum())} times per frame, the run {armed}")
        with self.lock:
            self._next_table = int(req.table_id)
            self._masks[int(req.table_id)] = mask
        return AdcTableNextResponse(table_id=req.table_id, first_frame=self.frame_index + (self.state is DeviceState.RUNNING))

    def _latch_table(self, t0_s: float, mask: np.ndarray) -> np.ndarray:
        """At a frame boundary: take the table chosen by ADC_TABLE_NEXT (if any) onto the
        tick line and return the gate mask this frame plays."""
        with self.lock:
            if self._next_table is not None:
                self._line_table, self._next_table = self._next_table, None
            table = self._line_table if self._line_table is not None else self.selected_table
            self._frame_tables[self.frame_index] = table
            self._frame_tables.pop(self.frame_index - 64, None)
            if self._line_table is None:
                return mask
            start = int(round(t0_s * self.config.sample_rate_hz))
            self._line_by_tick[start] = table
            if len(self._line_by_tick) > 64:
                self._line_by_tick.pop(next(iter(self._line_by_tick)))
            return self._masks[table]

    def tick_line_table(self, t0_s: float) -> int | None:
        """Table id the ADC drives on the tick line for the frame starting at ``t0_s``
        (None: no run-time selection yet, every board plays its own selected table)."""
        if not self._line_by_tick:
            return None
        start = int(round(t0_s * self.config.sample_rate_hz))
        return self._line_by_tick.get(start)
