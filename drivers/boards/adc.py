"""Driver of the ADC board, the bench's clock master."""
from __future__ import annotations

import logging
import queue
import time
from typing import Callable, Iterator

import numpy as np

from drivers.boards.base import Board, CapabilityError
from drivers.errors import DeviceError, LinkTimeoutError
from drivers.stream_assembly import AcquiredFrame, FrameAssembler
from firmware_protocol import ProtocolError, decode_body
from firmware_protocol.boards import (
    AdcConfigRequest,
    AdcConfigResponse,
    AdcInfoRequest,
    AdcInfoResponse,
    AdcTableNextRequest,
    TableKind,
)
from firmware_protocol.messages import (
    STREAM_BLOCK_OVERHEAD,
    BoardKind,
    DeviceState,
    MsgId,
    SampleFormat,
    StatusRequest,
    StreamBlock,
    StreamStatus,
    TriggerRequest,
    stream_block_status,
)


log = logging.getLogger(__name__)

_FRAME_END = int(StreamStatus.FRAME_END)
_STREAM_BLOCK = int(MsgId.STREAM_BLOCK)


def _ends_a_frame(frame) -> bool:
    """Whether a stream frame is worth waking the consumer for: a frame's last block (or
    an end-of-run announcement, which carries FRAME_END too), or anything not a block."""
    return frame.msg_id != _STREAM_BLOCK or bool(stream_block_status(frame.payload) & _FRAME_END)


class ADCBoard(Board):
    """Complex I/Q sampling with a per-tick reception gate; streams STREAM_BLOCKs."""

    KIND = BoardKind.ADC
    NAME = "ADC board"
    info: AdcInfoResponse

    def __init__(self, client) -> None:
        super().__init__(client)
        self.config: AdcConfigResponse | None = None
        self.decode_s = 0.0  #: CPU time this thread spent decoding and assembling blocks (benchmarks)

    def read_info(self) -> AdcInfoResponse:
        return self.client.request(AdcInfoRequest())

    def configure(
        self,
        *,
        sample_rate_hz: float,
        gate_delay_s: float,
        ticks_per_frame: int,
        frame_interval_s: float = 0.0,
        block_samples: int = 1024,
    ) -> AdcConfigResponse:
        """Sample clock, gate delay, frame length and block size, checked against ADC_INFO."""
        info = self.info
        # A block must fit one frame on this link (CAN ISO-TP packets are smaller than a
        # stream link's frames): block_samples is an upper bound, lowered to fit.
        fit = (self.client.max_payload - STREAM_BLOCK_OVERHEAD) // 4
        if block_samples > fit:
            log.info("%s: %d samples per block do not fit the link; using %d", self.url, block_samples, fit)
            block_samples = fit
        self._limit("sample rate", sample_rate_hz, info.min_sample_rate_hz, info.max_sample_rate_hz, " Hz")
        self._limit("gate delay", gate_delay_s, 0.0, np.nextafter(1.0 / sample_rate_hz, 0.0), " s")
        self._limit("ticks per frame", ticks_per_frame, 1, info.max_ticks_per_frame)
        self._limit("block size", block_samples, 1, info.max_block_samples, " samples")
        if not info.sample_formats & (1 << SampleFormat.CI16):
            raise CapabilityError(f"ADC board at {self.url} does not offer the ci16 sample format")
        self.config = self.client.request(
            AdcConfigRequest(
                sample_rate_hz=sample_rate_hz, gate_delay_s=gate_delay_s, ticks_per_frame=ticks_per_frame,
                frame_interval_s=frame_interval_s, block_samples=block_samples, sample_format=int(SampleFormat.CI16),
            )
        )
        return self.config

    def upload_gate_mask(self, table_id: int, mask: np.ndarray) -> int:
        """Upload the per-tick reception gate (True = sample this tick)."""
        return self.upload(table_id, np.asarray(mask, dtype=bool).astype(np.uint8), table_kind=TableKind.SAMPLE_MASK)

    def trigger(self, n_frames: int) -> int:
        """Start ``n_frames`` frames; returns the index of the first."""
        return self.client.request(TriggerRequest(n_frames=n_frames)).first_frame

    def select_next(self, table_id: int) -> int:
        """During a run: play committed table ``table_id`` (on every board, through the
        tick line) from the next frame boundary on (ADC_TABLE_NEXT). Returns the first frame
        that can play it; each frame's ``AcquiredFrame.table`` says which one it played."""
        return self.client.request(AdcTableNextRequest(table_id=table_id)).first_frame

    def drain(self) -> int:
        """Discard stream frames waiting from an earlier run; returns how many."""
        return len(self._drain_queue())

    def abort(self) -> DeviceState:
        """ABORT the run, throwing away the stream still arriving so the answer gets through."""
        with self.client.discarding_streams():
            return super().abort()

    def _board_state(self, timeout: float) -> DeviceState | None:
        """The board's state from one quick STATUS (None if it does not answer in time)."""
        try:
            return DeviceState(self.client.request(StatusRequest(), timeout=timeout, retries=0).state)
        except (DeviceError, ValueError):
            return None

    def _stall_message(self, timeout: float, emitted: int, n_frames: int) -> str:
        answer = self._board_state(0.5)
        state = answer.name if answer is not None else "unknown: no answer to STATUS"
        interval = self.config.frame_interval_s if self.config is not None else float("nan")
        return (
            f"ADC board at {self.url}: stream stalled for {timeout:g} s after {emitted} of {n_frames} frames"
            f" (board state {state}, frame interval {interval:g} s, {self.client.channel.stats.error_count}"
            f" link errors)"
        )

    def _drain_queue(self) -> list[object]:
        out = []
        while True:
            try:
                out.append(self.client.streams.get_nowait())
            except queue.Empty:
                return out

    def _next_stream_frames(self, timeout: float, max_items: int) -> list[tuple[float, object]]:
        """Every queued stream frame (up to ``max_items``) with its arrival time, waiting up to
        ``timeout`` s for the first; an empty list after silence or a link failure."""
        deadline = time.monotonic() + timeout
        while True:
            items = self.client.streams.get_many(max_items, timeout=min(0.1, max(0.0, deadline - time.monotonic())))
            if items:
                return items
            if self.client.failure is not None or time.monotonic() >= deadline:
                return []

    def frames(self, n_frames: int, n_samples: int, *, timeout: float = 2.0) -> Iterator[AcquiredFrame]:
        """Yield the next ``n_frames`` frames from the stream, in order, one at a time.

        The frames of :meth:`frame_batches`, unbatched; see there.
        """
        for batch in self.frame_batches(n_frames, n_samples, timeout=timeout):
            yield from batch

    def frame_batches(self, n_frames: int, n_samples: int, *, timeout: float = 2.0, max_batch: int = 1,
                      idle_s: float | Callable[[], float | None] | None = None) -> Iterator[list[AcquiredFrame]]:
        """Yield the next ``n_frames`` frames from the stream, in order, in batches.

        A batch is every frame completed by the stream frames queued when it was taken, at
        most ``max_batch``: one frame when the host keeps up with a slow frame rate (no
        added latency), several when frames are short or the host fell behind, so what is
        fixed per hand-over is paid per batch. Each frame's :attr:`AcquiredFrame.arrived_s`
        is the arrival time of the block that completed it. With ``idle_s`` an empty batch
        is yielded whenever ``idle_s`` has passed without a batch, whether the stream is
        silent or its blocks complete no frame yet (the consumer's chance to flush). A
        callable ``idle_s`` is asked before every wait for the seconds until the consumer
        needs its next turn (``None``: no turn needed), so a consumer with a deadline (a
        commit) is woken once, at the deadline, and not at all when a batch comes first.

        A frame with missing samples is yielded with ``valid=False``. When the stream goes
        quiet the board is asked for its state: if its run is over (IDLE), the frames whose
        blocks were lost on the link are yielded as invalid and the iterator ends; if it is
        still running, waiting goes on up to ``timeout`` seconds of silence, after which the
        frame in progress is yielded (invalid) and :class:`LinkTimeoutError` names the
        board's state; a board in FAULT raises :class:`DeviceError` at once. If the link
        fails, its error is raised.
        """
        if max_batch < 1:
            raise ValueError(f"max_batch must be >= 1, got {max_batch!r}")
        take = max(16, 4 * max_batch)  # stream frames per hand-over from the reader
        # The consumer is woken by a frame's last block (or `take` blocks), not by every
        # block: the blocks before it wait in the queue and are decoded together with it.
        streams = self.client.streams
        streams.wake_on(_ends_a_frame, take)
        try:
            yield from self._frame_batches(n_frames, n_samples, timeout, max_batch, idle_s, take)
        finally:
            streams.wake_on(None)

    def _frame_batches(self, n_frames: int, n_samples: int, timeout: float, max_batch: int,
                       idle_s: float | Callable[[], float | None] | None, take: int) -> Iterator[list[AcquiredFrame]]:
        """The body of :meth:`frame_batches`."""
        assembler = FrameAssembler(n_samples, n_frames)
        emitted = 0
        errors_seen = self.client.channel.stats.error_count
        interval = self.config.frame_interval_s if self.config is not None else 0.0
        quiet_s = min(timeout, max(0.25, 3.0 * interval))
        turn_by = idle_s if callable(idle_s) else None  # the consumer's own deadline

        def turn_wait() -> float:
            """Seconds to wait for stream frames before the consumer's next turn."""
            if turn_by is None:
                return wait_s
            left = turn_by()
            return quiet_s if left is None else min(quiet_s, max(0.0, left))

        wait_s = quiet_s if idle_s is None or turn_by is not None else min(quiet_s, max(0.001, idle_s))
        last_block = next_check = time.monotonic()
        pending: list[tuple[float, object]] = []  # stream frames taken off the queue, not yet assembled
        ready: list[AcquiredFrame] = []
        streams = self.client.streams

        def stamped(frames: list[AcquiredFrame]) -> list[AcquiredFrame]:
            for f in frames:  # frames completed by no block: when they "arrived" is unknown
                f.arrived_s = float("nan")
            return frames

        last_yield = time.monotonic()  # the consumer's last chance to act (commit deadlines)

        while emitted < n_frames:
            items, pending = (pending, []) if pending else (self._next_stream_frames(turn_wait(), take), [])
            if not items:
                if ready:  # (the queue was emptied under us, e.g. discarded)
                    yield ready
                    ready = []
                if self.client.failure is not None:
                    yield stamped(assembler.flush())
                    raise self.client.failure
                now = time.monotonic()
                silent = now - last_block
                if silent < quiet_s or now < next_check:
                    last_yield = now
                    yield []  # idle: nothing new for idle_s
                    continue
                next_check = now + quiet_s  # ask the board at most once per quiet_s
                state = self._board_state(min(quiet_s, max(0.05, timeout - silent)))
                if state is DeviceState.IDLE or state is DeviceState.FAULT:
                    # The run is over. Blocks it sent before saying so are already queued.
                    pending = [(time.monotonic(), f) for f in self._drain_queue()]
                    if pending:
                        continue
                    tail = assembler.flush()
                    if state is DeviceState.FAULT:
                        yield stamped(tail[: n_frames - emitted])
                        raise DeviceError(f"ADC board at {self.url} went to FAULT after {emitted} of {n_frames} frames")
                    tail += assembler.missing_until(assembler.next_frame + n_frames - emitted - len(tail))
                    tail = stamped(tail[: n_frames - emitted])  # what never arrived was lost on the link
                    for i in range(0, len(tail), max_batch):
                        yield tail[i : i + max_batch]
                    return
                if time.monotonic() - last_block < timeout:
                    continue
                tail = stamped(assembler.flush())
                emitted += len(tail)
                yield tail
                raise LinkTimeoutError(self._stall_message(time.monotonic() - last_block, emitted, n_frames))
            last_block = time.monotonic()
            t0 = time.thread_time()
            for arrived, frame in items:
                errors_now = self.client.channel.stats.error_count
                if errors_now != errors_seen:
                    assembler.mark_link_error(f"{errors_now - errors_seen} link error(s) on {self.url}")
                    errors_seen = errors_now
                try:
                    block = decode_body(frame, views=True)  # samples: a view of the payload, not a copy
                except ProtocolError as exc:
                    assembler.mark_link_error(f"undecodable stream block: {exc}")
                    continue
                if not isinstance(block, StreamBlock):
                    continue
                for f in assembler.add(block):
                    if emitted < n_frames:
                        f.arrived_s = arrived
                        ready.append(f)
                        emitted += 1
            self.decode_s += time.thread_time() - t0
            # Hand over what is complete once the queue is empty (adaptive) or a batch is full.
            while len(ready) >= max_batch or (ready and (not streams.has_ready() or emitted >= n_frames)):
                batch, ready = ready[:max_batch], ready[max_batch:]
                last_yield = time.monotonic()
                yield batch
            if turn_by is not None:
                left = turn_by()
                if left is not None and left <= 0:  # blocks came, no frame: the deadline is here
                    last_yield = time.monotonic()
                    yield []
            elif idle_s is not None and time.monotonic() - last_yield >= wait_s:
                # Blocks keep coming but no frame completed (long frames in many blocks):
                # the consumer still gets its turn every idle_s.
                last_yield = time.monotonic()
                yield []
