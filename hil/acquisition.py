"""One acquisition session: arm, trigger N frames, assemble, process, record.

Everything the host does per frame is timed separately (link decode, processing,
recording) as CPU time of the thread doing it (``time.thread_time``), so the mock boards'
signal synthesis running in other threads of the same process is not counted;
``bench/acquire_throughput.py`` reports where the time goes. A link or
device failure mid-run ends the session with the frames so far committed to the
recording and the error written into it.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from drivers.errors import DeviceError
from drivers.stream_assembly import AcquiredFrame
from hil.calibration import calibration_record
from hil.methods import processing_plan
from hil.output import SessionOutputs, open_outputs
from hil.processing import TARGET_DTYPE
from hil.recording import RecordingWriter, provenance

log = logging.getLogger(__name__)


@dataclass
class SessionResult:
    """What a session did."""

    path: Path | None
    frames: int = 0
    invalid_frames: int = 0
    targets_last_frame: np.ndarray = field(default_factory=lambda: np.zeros(0, TARGET_DTYPE))
    link_errors: dict[str, int] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    error: str = ""
    timing_s: dict[str, float] = field(default_factory=dict)  #: host time totals per stage
    frame_duration_s: float = 0.0
    outputs: dict[str, Any] = field(default_factory=dict)  #: summaries of the outputs (``{"can": {...}}``)

    @property
    def ok(self) -> bool:
        return not self.error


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

    Parameters
    ----------
    out_path : path, optional
        Where to write the HDF5 recording; ``None`` records nothing.
    on_frame : callable, optional
        Called after each frame with the frame and its targets (progress bars, live plots).
    stall_timeout_s : float, optional
        How long the ADC stream may stay silent before the session gives up; default
        5 s plus two frame intervals.
    """
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    cfg = bench.config
    schedule = bench.schedule
    mod, sw, adc = bench.boards_checked()
    plan = processing_plan(schedule, **cfg.processing.plan_options())
    interval = cfg.bench.frame_interval_s or schedule.frame_duration_s
    if stall_timeout_s is None:
        stall_timeout_s = 5.0 + 2 * interval
    result = SessionResult(path=Path(out_path) if out_path else None, frame_duration_s=schedule.frame_duration_s)
    timing = {"link_decode": 0.0, "processing": 0.0, "recording": 0.0, "output": 0.0}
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
        )
    adc.decode_s = 0.0
    outputs: SessionOutputs | None = None
    try:
        # Outputs (CAN object list) open before arming, so a bad bus fails before any frame.
        outputs = open_outputs(cfg, frame_period_s=interval, recording_path=out_path)
        bench.arm_all(n_frames)
        adc.trigger(n_frames)
        interval = adc.config.frame_interval_s or interval  # what the board will actually play
        for frame in adc.frames(n_frames, schedule.n_samples, timeout=stall_timeout_s):
            t0 = time.thread_time()
            targets = plan.process(frame.iq, frame.index) if frame.valid else np.zeros(0, TARGET_DTYPE)
            t1 = time.thread_time()
            if writer is not None:
                writer.write_frame(
                    t0_s=frame.index * interval, iq=frame.iq, valid=frame.valid, status=int(frame.status),
                    dropped_samples=frame.dropped_samples, targets=targets,
                )
            t2 = time.thread_time()
            if frame.valid:  # an invalid frame is never output
                outputs.frame(frame.index, frame.index * interval, targets)
            t3 = time.thread_time()
            timing["processing"] += t1 - t0
            timing["recording"] += t2 - t1
            timing["output"] += t3 - t2
            result.frames += 1
            if not frame.valid:
                result.invalid_frames += 1
                result.problems.extend(f"frame {frame.index}: {p}" for p in frame.problems)
            else:
                result.targets_last_frame = targets
            if on_frame is not None:
                on_frame(frame, targets)
    except DeviceError as exc:
        result.error = str(exc)
        log.error("session ended early: %s", exc)
    except BaseException as exc:  # Ctrl-C or a bug: the recording still says why it ended
        result.error = f"{type(exc).__name__}: {exc}"
        raise
    finally:
        timing["link_decode"] = adc.decode_s
        result.timing_s = timing
        if outputs is not None:
            _close_outputs(outputs, result, writer)
        try:
            result.problems.extend(bench.abort_all())
            result.link_errors = {name: b.client.channel.stats.error_count + b.client.stats.stream_dropped
                                  for name, b in bench.boards.items()}
        finally:
            if writer is not None:
                _close_recording(writer, result)
    return result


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
