"""One acquisition session: arm, trigger N frames, assemble, process, record.

Everything the host does per frame is timed separately (link decode, processing,
recording) as CPU time of the thread doing it (``time.thread_time``), so the mock boards'
signal synthesis running in other threads of the same process is not counted;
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

from drivers.errors import DeviceError, LinkError, LinkTimeoutError
from drivers.stream_assembly import AcquiredFrame, FrameStatus
from hil.calibration import calibration_record
from hil.methods import processing_plan
from hil.output import SessionOutputs, open_outputs
from hil.processing import TARGET_DTYPE
from hil.recording import RecordingWriter, provenance
from hil.table_select import table_records, table_selection

log = logging.getLogger(__name__)

#: Recoveries in a row without a frame in between before the session gives up.
MAX_FRUITLESS_RECOVERIES = 5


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

    def event(self, board: str, kind: str, detail: str = "", frame: int = -1) -> None:
        row = {"t_s": time.monotonic() - self.started, "frame": frame, "board": board, "kind": kind,
               "detail": detail}
        self.result.events.append(row)
        log.info("event %s %s (frame %d): %s", board, kind, frame, detail)
        if self.writer is not None:
            self.writer.write_event(**row)

    def take(self, frame: AcquiredFrame, index: int) -> None:
        """Process (if intact), record and report session frame ``index``."""
        t0 = time.thread_time()
        # Targets only from intact, unsaturated samples: a clipped frame is recorded (valid:
        # every sample arrived) but its harmonics must not become targets.
        usable = frame.valid and not frame.status & FrameStatus.CLIPPING
        if usable and self.selection is not None:
            targets = self.selection.process(frame.iq, index, index * self.interval, frame.table)
            self.selection.request_next()  # ADC_TABLE_NEXT when the choice changed
        else:
            targets = self.plan.process(frame.iq, index) if usable else np.zeros(0, TARGET_DTYPE)
        t1 = time.thread_time()
        if self.writer is not None:
            self.writer.write_frame(
                t0_s=index * self.interval, iq=frame.iq, valid=frame.valid, status=int(frame.status),
                dropped_samples=frame.dropped_samples, targets=targets, table=frame.table,
            )
        t2 = time.thread_time()
        if usable and self.outputs is not None:  # an invalid or clipped frame is never output
            self.outputs.frame(index, index * self.interval, targets)
        t3 = time.thread_time()
        self.timing["processing"] += t1 - t0
        self.timing["recording"] += t2 - t1
        self.timing["output"] += t3 - t2
        r = self.result
        r.frames += 1
        self.fruitless = 0
        if not frame.valid:
            r.invalid_frames += 1
            r.problems.extend(f"frame {index}: {p}" for p in frame.problems)
            self.event("adc", "frame_invalid", "; ".join(frame.problems), frame=index)
        elif not usable:
            r.clipped_frames += 1
            self.event("adc", "frame_clipped", "ADC at full scale: no targets from this frame", frame=index)
        else:
            r.targets_last_frame = targets
        if self.on_frame is not None:
            on_frame_index = frame if frame.index == index else dataclasses.replace(frame, index=index)
            self.on_frame(on_frame_index, targets)

    def recover(self, exc: DeviceError, frame: int) -> None:
        """A board's link was lost mid-run: reconnect every unreachable board, or raise."""
        bench, within = self.bench, self.bench.config.bench.reconnect_s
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
            table_schedules=table_records(bench),
        )
    session = _Session(bench, writer, result, interval, on_frame)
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
                for frame in bench.adc.frames(owed, schedule.n_samples, timeout=stall_timeout_s):
                    session.take(frame, result.frames)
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
