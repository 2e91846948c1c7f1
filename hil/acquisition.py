"""One acquisition session: arm, trigger N frames, assemble, process, record.

Frames come from the ADC driver in batches (every frame complete when the consumer looks,
at most :func:`batch_cap` frames): one frame at slow frame rates, several with short
frames or when the host fell behind, so what is fixed per hand-over (thread wake-ups,
Python calls, HDF5 writes, commits) is paid per batch. A batch is processed vectorised
where the method allows (``process_batch``), recorded in one write per dataset (committed
at most ``[recording] flush_interval_s`` later) and output. The latency of each frame (its
last block's arrival at the host to its targets recorded and handed to the outputs) is
measured and summarised in :attr:`SessionResult.latency_s`.

Everything the host does per frame is timed separately (link decode, processing,
recording, output) as CPU time of the thread doing it (``time.thread_time``), so the mock
boards' signal synthesis running in other threads of the same process is not counted;
``bench/acquire_throughput.py`` reports where the time goes. A lost link mid-run is
reconnected and the run resumed (:func:`run_session`); a failure that cannot be mended
ends the session with the frames so far committed to the recording and the error written
into it. Only intact frames are processed: an invalid frame yields no targets.
"""
from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from threadpoolctl import threadpool_limits

from drivers.errors import DeviceError, LinkError, LinkTimeoutError
from drivers.stream_assembly import AcquiredFrame, FrameStatus
from hil.calibration import calibration_record
from hil.methods import processing_plan
from hil.output import SessionOutputs, open_outputs
from hil.processing import TARGET_DTYPE
from hil.recording import RecordingWriter, provenance
from hil.table_select import table_records, table_selection

log = logging.getLogger(__name__)

_NO_TARGETS = np.zeros(0, TARGET_DTYPE)
_NO_TARGETS.flags.writeable = False

#: Recoveries in a row without a frame in between before the session gives up.
MAX_FRUITLESS_RECOVERIES = 5
#: Most frames in one batch, and most samples (8 MiB of complex64): bounds the latency a
#: batch adds and the memory it holds.
MAX_BATCH_FRAMES = 64
MAX_BATCH_SAMPLES = 1 << 20


def batch_cap(n_samples: int) -> int:
    """Most frames of ``n_samples`` samples the session takes in one batch (at least 1)."""
    return max(1, min(MAX_BATCH_FRAMES, MAX_BATCH_SAMPLES // max(1, int(n_samples))))


def latency_summary(latencies_s: np.ndarray) -> dict[str, float]:
    """``{"n", "median", "p99", "max"}`` of per-frame latencies in seconds (NaN values left out)."""
    x = np.asarray(latencies_s, dtype=np.float64)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"n": 0, "median": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {"n": int(x.size), "median": float(np.median(x)), "p99": float(np.percentile(x, 99)),
            "max": float(x.max())}


@dataclass
class SessionResult:
    """What a session did."""

    path: Path | None
    frames: int = 0
    invalid_frames: int = 0
    targets_last_frame: np.ndarray = field(default_factory=lambda: np.zeros(0, TARGET_DTYPE))
    link_errors: dict[str, int] = field(default_factory=dict)  #: corrupted frames detected per board
    problems: list[str] = field(default_factory=list)
    error: str = ""
    timing_s: dict[str, float] = field(default_factory=dict)  #: host time totals per stage
    frame_duration_s: float = 0.0
    reconnects: int = 0
    clipped_frames: int = 0  #: complete frames whose samples hit full scale (recorded, no targets)
    #: Fault and recovery events, as written to the recording's ``events``.
    events: list[dict[str, Any]] = field(default_factory=list)
    #: Per board: the link's error counters, retries, timeouts, late answers, lost blocks.
    fault_counts: dict[str, dict[str, int]] = field(default_factory=dict)
    outputs: dict[str, Any] = field(default_factory=dict)  #: summaries of the outputs (``{"can": {...}}``)
    #: Per-frame latency, last block at the host -> targets recorded and output, s:
    #: ``{"n", "median", "p99", "max"}`` (:func:`latency_summary`).
    latency_s: dict[str, float] = field(default_factory=dict)
    batches: int = 0  #: batches the frames came in (``frames / batches`` frames per batch on average)
    max_batch: int = 0  #: the batch cap (:func:`batch_cap`)
    #: Per-frame table selection (several tables preloaded): frames per table, requests sent.
    tables: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.error


class _Session:
    """The state of one run: recording, timing, events; see :func:`run_session`."""

    def __init__(self, bench: Any, writer: RecordingWriter | None, result: SessionResult, interval: float,
                 on_frame: Callable[[AcquiredFrame, np.ndarray], None] | None) -> None:
        self.bench, self.writer, self.result = bench, writer, result
        self.interval, self.on_frame = interval, on_frame
        self.plan = processing_plan(bench.schedule, **bench.config.processing.plan_options())
        # several tables on the boards: each frame is processed with its own, the next chosen per frame
        self.selection = table_selection(bench, interval, **bench.config.processing.plan_options())
        self.timing = {"link_decode": 0.0, "processing": 0.0, "recording": 0.0, "output": 0.0}
        self.outputs: SessionOutputs | None = None
        self.started = time.monotonic()
        self.decode_s = 0.0  # of ADC drivers replaced by reconnects
        self.prior_counts: dict[str, dict[str, int]] = {}  # counters of drivers replaced by reconnects
        self.fruitless = 0  # recoveries since the last frame
        self.latencies: list[float] = []  # per frame, s (SessionResult.latency_s)

    def event(self, board: str, kind: str, detail: str = "", frame: int = -1) -> None:
        self.events([(board, kind, detail, frame)])

    def events(self, events: list[tuple[str, str, str, int]]) -> None:
        """Record ``(board, kind, detail, frame)`` events (one recording write for all)."""
        t_s = time.monotonic() - self.started
        rows = [{"t_s": t_s, "frame": frame, "board": board, "kind": kind, "detail": detail}
                for board, kind, detail, frame in events]
        self.result.events.extend(rows)
        for board, kind, detail, frame in events:
            log.info("event %s %s (frame %d): %s", board, kind, frame, detail)
        if self.writer is not None:
            self.writer.write_events(rows)

    def take_batch(self, batch: list[AcquiredFrame], first: int) -> None:
        """Process (intact frames), record and report session frames ``first, first + 1, ...``."""
        n = len(batch)
        if n == 0:  # the stream is quiet: commit what waits, so a crash loses at most the interval
            if self.writer is not None:
                t0 = time.thread_time()
                self.writer.commit_due()
                self.timing["recording"] += time.thread_time() - t0
            return
        t0 = time.thread_time()
        # Targets only from intact, unsaturated samples: a clipped frame is recorded (valid:
        # every sample arrived) but its harmonics must not become targets.
        usable = [f.valid and not f.status & FrameStatus.CLIPPING for f in batch]
        iq = batch[0].iq[None] if n == 1 else np.stack([f.iq for f in batch])
        targets = self._process(iq, usable, first, batch)
        t1 = time.thread_time()
        if self.writer is not None:
            self.writer.write_frames(
                t0_s=[(first + k) * self.interval for k in range(n)], iq=iq, valid=[f.valid for f in batch],
                status=[int(f.status) for f in batch], dropped_samples=[f.dropped_samples for f in batch],
                targets=targets, table=[f.table for f in batch],
            )
        t2 = time.thread_time()
        if self.outputs is not None:  # an invalid or clipped frame is never output
            for k in range(n):
                if usable[k]:
                    self.outputs.frame(first + k, (first + k) * self.interval, targets[k])
        t3 = time.thread_time()
        done = time.monotonic()
        self.latencies.extend(done - f.arrived_s for f in batch)
        self.timing["processing"] += t1 - t0
        self.timing["recording"] += t2 - t1
        self.timing["output"] += t3 - t2
        r = self.result
        r.batches += 1
        self.fruitless = 0
        events = []
        for k, frame in enumerate(batch):
            index = first + k
            r.frames += 1
            if not frame.valid:
                r.invalid_frames += 1
                r.problems.extend(f"frame {index}: {p}" for p in frame.problems)
                events.append(("adc", "frame_invalid", "; ".join(frame.problems), index))
            elif not usable[k]:
                r.clipped_frames += 1
                events.append(("adc", "frame_clipped", "ADC at full scale: no targets from this frame", index))
            else:
                r.targets_last_frame = targets[k]
        if events:
            self.events(events)
        if self.selection is not None:
            # ADC_TABLE_NEXT when the choice after the batch's last frame changed: asked once the
            # batch is recorded and counted, so a link lost here resumes after these frames.
            self.selection.request_next()
        if self.on_frame is not None:
            for k, frame in enumerate(batch):
                index = first + k
                self.on_frame(frame if frame.index == index else dataclasses.replace(frame, index=index), targets[k])

    def _process(self, iq: np.ndarray, usable: list[bool], first: int,
                 batch: list[AcquiredFrame]) -> list[np.ndarray]:
        """Target rows of each frame of the batch (none for unusable frames); runs of usable
        frames go to the plan's ``process_batch`` where it has one. With several tables on
        the boards each frame is processed with the table it played, frame by frame (the
        tracker behind the selection needs every frame's rows before choosing the next)."""
        n = len(usable)
        out = [_NO_TARGETS] * n
        if self.selection is not None:
            for k in range(n):
                if usable[k]:
                    out[k] = self.selection.process(iq[k], first + k, (first + k) * self.interval, batch[k].table)
            return out
        batched = getattr(self.plan, "process_batch", None)
        k = 0
        while k < n:
            if not usable[k]:
                k += 1
                continue
            stop = k + 1
            while stop < n and usable[stop]:
                stop += 1
            if batched is not None and stop - k > 1:
                out[k:stop] = batched(iq[k:stop], first + k)
            else:
                for j in range(k, stop):
                    out[j] = self.plan.process(iq[j], first + j)
            k = stop
        return out

    def recover(self, exc: DeviceError, frame: int) -> None:
        """A board's link was lost mid-run: reconnect every unreachable board, or raise."""
        bench, within = self.bench, self.bench.config.bench.reconnect_s
        if self.writer is not None:
            self.writer.commit()  # what arrived before the outage is safe before the waiting starts
        lost = bench.unreachable() or ["adc"]
        for name in lost:
            self.event(name, "link_lost", str(exc), frame=frame)
        self.fruitless += 1
        if within <= 0 or self.fruitless > MAX_FRUITLESS_RECOVERIES:
            raise exc
        t0 = time.monotonic()
        for name in lost:
            old = getattr(bench, name)
            if old is not None:
                if name == "adc":
                    self.decode_s += old.decode_s
                _add_counts(self.prior_counts.setdefault(name, {}), fault_counts(old))
            try:
                attempts = bench.reconnect(name, within_s=within)
            except DeviceError as gone:
                self.event(name, "gave_up", str(gone), frame=frame)
                raise LinkError(f"{gone} (the link was lost: {exc})") from exc
            self.result.reconnects += 1
            self.event(name, "reconnected", f"after {time.monotonic() - t0:.3f} s, {attempts} attempt(s);"
                                            " HELLO, tables re-uploaded and CRC-checked", frame=frame)


def run_session(
    bench: Any,
    n_frames: int,
    *,
    out_path: str | Path | None = None,
    overwrite: bool = False,
    on_frame: Callable[[AcquiredFrame, np.ndarray], None] | None = None,
    stall_timeout_s: float | None = None,
) -> SessionResult:
    """Acquire ``n_frames`` frames on an open :class:`~hil.bench.Bench`.

    A board whose link is lost mid-run (unplugged, silent past ``stall_timeout_s``) is
    reconnected with backoff for up to ``bench.reconnect_s`` (HELLO again, tables uploaded
    again and CRC-checked), the boards are armed again and the run resumes for the frames
    still owed; the outage is written to the recording's events. Frames lost in the outage
    are not in the recording (the session still delivers ``n_frames`` frames); after a
    resume ``t0_s`` continues on the nominal frame clock.

    Parameters
    ----------
    out_path : path, optional
        Where to write the HDF5 recording; ``None`` records nothing.
    on_frame : callable, optional
        Called after each frame with the frame (its ``index`` the session frame) and its
        targets (progress bars, live plots).
    stall_timeout_s : float, optional
        How long the ADC stream may stay silent before its link counts as lost; default
        ``bench.stall_timeout_s`` plus two frame intervals.
    """
    if isinstance(n_frames, bool) or not isinstance(n_frames, (int, np.integer)) or n_frames < 1:
        raise ValueError(f"n_frames must be an integer >= 1, got {n_frames!r}")
    # BLAS on one thread meanwhile: the processing's matrices are a few elements wide (5 x 5
    # covariances), where OpenBLAS's second thread only spins (docs/architecture.md).
    with threadpool_limits(limits=1, user_api="blas"):
        return _run(bench, n_frames, out_path=out_path, overwrite=overwrite, on_frame=on_frame,
                    stall_timeout_s=stall_timeout_s)


def _run(bench: Any, n_frames: int, *, out_path: str | Path | None, overwrite: bool,
         on_frame: Callable[[AcquiredFrame, np.ndarray], None] | None, stall_timeout_s: float | None) -> SessionResult:
    """The body of :func:`run_session`."""
    cfg = bench.config
    schedule = bench.schedule
    bench.boards_checked()
    interval = cfg.bench.frame_interval_s or schedule.frame_duration_s
    if stall_timeout_s is None:
        stall_timeout_s = cfg.bench.stall_timeout_s + 2 * interval
    result = SessionResult(path=Path(out_path) if out_path else None, frame_duration_s=schedule.frame_duration_s)
    writer = None
    if out_path is not None:
        writer = RecordingWriter(
            out_path, config_toml=cfg.to_toml(),
            provenance=provenance(mock_seed=cfg.mock.seed if cfg.bench.mode == "mock" else None),
            hello=bench.hello_info(), schedule_labels=schedule.labels(), schedule_ticks=schedule.ticks(),
            schedule_attrs={"tick_period_s": schedule.tick_period_s, "gate_delay_s": schedule.gate_delay_s,
                            "waveform": dict(schedule.waveform)},
            positions_m=bench.positions_m, n_samples=schedule.n_samples,
            calibration=calibration_record(bench.vf_table), overwrite=overwrite,
            compression=None if cfg.recording.compression == "none" else cfg.recording.compression,
            flush_interval_s=cfg.recording.flush_interval_s,
            table_schedules=table_records(bench),
        )
    session = _Session(bench, writer, result, interval, on_frame)
    # With tables chosen per frame the host asks for the next table after every frame, as
    # early as it can: frames come one at a time (they are long: batching would gain nothing).
    result.max_batch = 1 if session.selection is not None else batch_cap(schedule.n_samples)
    # Every batch's write commits what is due (RecordingWriter.commit_due); besides, the
    # session is woken when the oldest uncommitted frame nears its deadline and no batch came
    # (RecordingWriter.commit_wait_s), so no recorded frame waits longer than
    # flush_interval_s for its commit, and a stream whose batches come in time costs no
    # wake-up of its own.
    flush_s = cfg.recording.flush_interval_s
    idle_s = writer.commit_wait_s if writer is not None and flush_s > 0 else None
    bench.adc.decode_s = 0.0
    try:
        # Outputs (CAN object list) open before arming, so a bad bus fails before any frame.
        session.outputs = open_outputs(cfg, frame_period_s=interval, recording_path=out_path)
        while result.frames < n_frames:
            owed = n_frames - result.frames
            try:
                bench.arm_all(owed)
                if session.selection is not None:
                    session.selection.armed(bench.adc)  # the run starts with the base table
                bench.adc.trigger(owed)
                session.interval = bench.adc.config.frame_interval_s or interval  # what the board plays
                for batch in bench.adc.frame_batches(owed, schedule.n_samples, timeout=stall_timeout_s,
                                                     max_batch=result.max_batch, idle_s=idle_s):
                    session.take_batch(batch, result.frames)
            except (LinkError, LinkTimeoutError) as exc:
                session.recover(exc, result.frames)
    except DeviceError as exc:
        result.error = str(exc)
        log.error("session ended early: %s", exc)
    except BaseException as exc:  # Ctrl-C or a bug: the recording still says why it ended
        result.error = f"{type(exc).__name__}: {exc}"
        raise
    finally:
        _finish(session)
    return result


def _finish(session: _Session) -> None:
    """Abort the boards, collect the counters, close the recording (never masking the error)."""
    bench, result, writer = session.bench, session.result, session.writer
    if writer is not None:
        try:  # the frames so far are safe before the outputs drain and the boards are aborted
            writer.commit()
        except Exception as exc:  # closing below reports it; the session's own error stays first
            log.error("committing %s failed: %s", writer.path, exc)
    if session.outputs is not None:
        _close_outputs(session.outputs, result, writer)
    try:
        result.problems.extend(bench.abort_all())
        for name, board in bench.boards.items():
            counts = _add_counts(dict(session.prior_counts.get(name, {})), fault_counts(board))
            result.fault_counts[name] = counts
            result.link_errors[name] = counts["corrupted_detected"]
            if any(counts.get(k) for k in ("corrupted_detected", "retries", "timeouts", "late_responses")):
                detail = ", ".join(f"{k} {v}" for k, v in counts.items() if v)
                session.event(name, "link_counts", detail)  # the session's totals, in the recording too
        adc = bench.adc
        session.timing["link_decode"] = session.decode_s + (adc.decode_s if adc is not None else 0.0)
        result.timing_s = session.timing
        result.latency_s = latency_summary(np.asarray(session.latencies))
        if session.selection is not None:
            result.tables = session.selection.summary()
    finally:
        if writer is not None:
            _close_recording(writer, result)


def fault_counts(board: Any) -> dict[str, int]:
    """What the host saw of a board's link: corrupted frames, retries, timeouts, late answers."""
    stats, channel = board.client.stats, board.client.channel.stats
    return {"corrupted_detected": channel.error_count, "retries": stats.retries, "timeouts": stats.timeouts,
            "late_responses": stats.late_responses, "stream_waits": stats.stream_waits,
            **{f"decoder_{k}": v for k, v in channel.errors.items()}}


def _close_outputs(outputs: SessionOutputs, result: SessionResult, writer: RecordingWriter | None) -> None:
    """Stop the outputs; their summaries go into the result and the recording, their trouble into problems."""
    try:
        result.outputs = outputs.close()
        if writer is not None and result.outputs:
            writer.write_outputs(result.outputs)
    except Exception as exc:  # a failing log close must not hide the session's own outcome
        log.error("closing the outputs failed: %s", exc)
        result.problems.append(f"closing the outputs failed: {exc}")
        return
    can = result.outputs.get("can")
    if can:
        dropped = can["dropped_queue_full"] + can["dropped_bus_error"]
        if dropped or can["truncated_bus_error"]:
            result.problems.append(f"CAN output: {dropped} of {can['cycles']} cycles dropped "
                                   f"({can['dropped_queue_full']} queue full, {can['dropped_bus_error']} bus error), "
                                   f"{can['truncated_bus_error']} truncated")


def _add_counts(into: dict[str, int], more: dict[str, int]) -> dict[str, int]:
    for key, value in more.items():
        into[key] = into.get(key, 0) + value
    return into


def _close_recording(writer: RecordingWriter, result: SessionResult) -> None:
    """Close the recording, marking why the session ended; never mask the session's own error."""
    try:
        if result.error:
            writer.close_with_error(result.error)
        else:
            writer.close()
    except Exception as exc:
        log.error("closing %s failed: %s", writer.path, exc)
        if not result.error:
            raise
        result.problems.append(f"closing the recording failed: {exc}")
