"""One paced session on the mock bench, measured as a user runs it (helper of the bench scripts).

:func:`run_paced` opens the bench of a config (``[mock] process`` as the config says:
"separate" unless it sets "inline"), acquires with recording, processing and the session
outputs (CAN object list) exactly as ``hil acquire`` does, and reports frames lost, the
wall-clock frame rate, host and mock process CPU per frame and the sample data rate.
"""
from __future__ import annotations

import os
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from hil.bench import Bench
from hil.config import load_config
from hil.derived import frame_duration_s, frame_period_s

__all__ = ["PacedRun", "run_paced", "child_cpu_s", "load_average"]


def child_cpu_s(pid: int | None) -> float:
    """User + system CPU time of process ``pid`` so far (Linux /proc), 0 if none."""
    if pid is None:
        return 0.0
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def load_average() -> float:
    """The 1-minute load average (the machine is shared: every figure is stated with it)."""
    return os.getloadavg()[0]


@dataclass
class PacedRun:
    """What one paced session did."""

    frames: int
    frames_lost: int  #: frames that arrived invalid (gap, overflow) or never arrived
    frame_period_s: float  #: start-to-start: frame_interval_s, or the frame duration when 0
    frame_duration_s: float
    samples_per_frame: int
    wall_s: float
    frames_per_s: float  #: frames per wall-clock second of the run (the clock gives 1 / frame_period_s)
    sample_MBps: float  #: ci16 sample bytes per wall-clock second, 1e6 B/s
    host_cpu_ms_per_frame: float  #: CPU of the whole host process per frame (every thread)
    mock_cpu_ms_per_frame: float  #: CPU of the mock server child per frame (0 when inline)
    #: How long after the clock's end of the run the host had the last frame: wall time
    #: minus frames x period. Socket buffers on loopback hold megabytes, so a short run can
    #: lose nothing while the host falls behind; a growing lag is what shows it.
    behind_s: float
    load_average: float  #: 1-minute load average at the start of the run
    error: str = ""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def run_paced(config: str | None, n_frames: int, *, overrides: list[str] | tuple[str, ...] = (),
              warmup: int = 5, out_dir: Path | None = None) -> PacedRun:
    """Run ``config`` (a path, or None for the built-in default) paced for ``n_frames`` frames.

    ``overrides`` are ``--set`` strings; ``mock.realtime`` is forced on (paced). A short
    warm-up session first pays one-off costs (imports, FFT plans), as a user's second
    run would not see them either.
    """
    cfg = load_config(config, overrides=[*overrides, "mock.realtime=true"])
    plan = cfg.waveform.tick_plan()
    samples = int(plan.gate.sum())
    duration, period = frame_duration_s(cfg), frame_period_s(cfg)
    load = load_average()
    with tempfile.TemporaryDirectory() as tmp, Bench.open(cfg) as bench:
        out = Path(out_dir or tmp)
        if warmup:
            bench.acquire(warmup, out_path=out / "warmup.h5")
        pid = getattr(bench.mock, "pid", None)
        cpu0, child0 = time.process_time(), child_cpu_s(pid)
        t0 = time.perf_counter()
        result = bench.acquire(n_frames, out_path=out / "recording.h5")
        wall = time.perf_counter() - t0
        cpu, child = time.process_time() - cpu0, child_cpu_s(pid) - child0
    n = max(1, result.frames)
    return PacedRun(
        frames=result.frames, frames_lost=result.invalid_frames + (n_frames - result.frames),
        frame_period_s=period, frame_duration_s=duration, samples_per_frame=samples,
        wall_s=wall, frames_per_s=result.frames / wall, sample_MBps=result.frames * samples * 4 / wall / 1e6,
        host_cpu_ms_per_frame=cpu / n * 1e3, mock_cpu_ms_per_frame=child / n * 1e3,
        behind_s=wall - n_frames * period, load_average=load,
        error=result.error,
    )
