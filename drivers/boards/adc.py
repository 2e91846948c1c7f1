"""Driver of the ADC board, the bench's clock master."""
from __future__ import annotations

import logging
import queue
import time
from typing import Iterator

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
    SampleFormat,
    StatusRequest,
    StreamBlock,
    TriggerRequest,
)


log = logging.getLogger(__name__)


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

    def _next_stream_frame(self, timeout: float):
        """The next stream frame, or None after ``timeout`` s of silence or a link failure."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                return self.client.streams.get(timeout=min(0.1, max(0.0, deadline - time.monotonic())))
            except queue.Empty:
                if self.client.failure is not None or time.monotonic() >= deadline:
                    return None

    def frames(self, n_frames: int, n_samples: int, *, timeout: float = 2.0) -> Iterator[AcquiredFrame]:
        """Yield the next ``n_frames`` frames from the stream, in order.

        A frame with missing samples is yielded with ``valid=False``. When the stream goes
        quiet the board is asked for its state: if its run is over (IDLE), the frames whose
        blocks were lost on the link are yielded as invalid and the iterator ends; if it is
        still running, waiting goes on up to ``timeout`` seconds of silence, after which the
        frame in progress is yielded (invalid) and :class:`LinkTimeoutError` names the
        board's state; a board in FAULT raises :class:`DeviceError` at once. If the link
        fails, its error is raised.
        """
        assembler = FrameAssembler(n_samples, n_frames)
        emitted = 0
        errors_seen = self.client.channel.stats.error_count
        interval = self.config.frame_interval_s if self.config is not None else 0.0
        quiet_s = min(timeout, max(0.25, 3.0 * interval))
        last_block = time.monotonic()
        pending: list[object] = []  # stream frames taken off the queue, not yet assembled
        while emitted < n_frames:
            frame = pending.pop(0) if pending else self._next_stream_frame(quiet_s)
            if frame is None:
                if self.client.failure is not None:
                    for f in assembler.flush():
                        yield f
                    raise self.client.failure
                silent = time.monotonic() - last_block
                state = self._board_state(min(quiet_s, max(0.05, timeout - silent)))
                if state is DeviceState.IDLE or state is DeviceState.FAULT:
                    # The run is over. Blocks it sent before saying so are already queued.
                    pending = self._drain_queue()
                    if pending:
                        continue
                    tail = assembler.flush()
                    if state is DeviceState.FAULT:
                        yield from tail[: n_frames - emitted]
                        raise DeviceError(f"ADC board at {self.url} went to FAULT after {emitted} of {n_frames} frames")
                    tail += assembler.missing_until(assembler.next_frame + n_frames - emitted - len(tail))
                    yield from tail[: n_frames - emitted]  # what never arrived was lost on the link
                    return
                if time.monotonic() - last_block < timeout:
                    continue
                for f in assembler.flush():
                    yield f
                    emitted += 1
                raise LinkTimeoutError(self._stall_message(time.monotonic() - last_block, emitted, n_frames))
            last_block = time.monotonic()
            t0 = time.thread_time()
            errors_now = self.client.channel.stats.error_count
            if errors_now != errors_seen:
                assembler.mark_link_error(f"{errors_now - errors_seen} link error(s) on {self.url}")
                errors_seen = errors_now
            try:
                block = decode_body(frame)
            except ProtocolError as exc:
                assembler.mark_link_error(f"undecodable stream block: {exc}")
                continue
            if not isinstance(block, StreamBlock):
                continue
            done = assembler.add(block)
            self.decode_s += time.thread_time() - t0
            for f in done:
                if emitted < n_frames:
                    yield f
                    emitted += 1
