"""Offline processing: recorded I/Q -> targets with the same code as a live session.

Live sessions and this module both build the processing with
:func:`hil.methods.processing_plan` from the recorded schedule (looked up by its
``kind``) and the ``[processing]`` options, and feed it the valid frames in order; with
unchanged settings the targets are bit-identical to the recorded ones. A recording of
several preloaded tables (per-frame selection, :mod:`hil.table_select`) is processed
frame by frame with the table each frame was played from (``frames/table``).

::

    from hil.offline import reprocess_recording, process_recording, process_fmcw

    result = reprocess_recording("runs/r.h5", overrides=["processing.pfa=1e-4"])
    result.targets, result.matches_recorded
    summary = process_recording("runs/r.h5", out_dir="out")   # writes CSV + JSON

    # I/Q recorded elsewhere, from its chirp parameters alone:
    targets = process_fmcw(iq, sample_rate_hz=1e6, f_start_hz=76.2e9, bandwidth_hz=300e6)

Many recordings in parallel: :func:`hil.batch.process_many` (Dask).
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from drivers.stream_assembly import FrameStatus
from hil.config import load_config_text
from hil.config.overrides import parse_override
from hil.errors import ConfigError
from hil.methods import processing_plan
from hil.processing import TARGET_DTYPE
from hil.recording import Recording, open_recording, provenance
from hil.schedule import Schedule, TickPlan, Waveform, waveform_from_dict
from hil.table_select import TableSelection, table_selection

__all__ = [
    "OfflineResult",
    "schedule_of",
    "check_offline_overrides",
    "reprocess_recording",
    "process_recording",
    "output_paths",
    "write_targets_csv",
    "read_targets_csv",
    "ideal_schedule",
    "process_iq",
    "process_fmcw",
]

_CSV_FIELDS = ("frame", "range_m", "velocity_mps", "azimuth_deg", "power_db")


def schedule_of(rec: Recording, table: int | None = None) -> Schedule:
    """The :class:`Schedule` a recording was acquired with; with ``table``, that preloaded
    table's (``tables/<table>``; the recording's ``schedule`` if it preloaded only one)."""
    recorded = rec.table_schedules if table is not None else []
    s = recorded[int(table)] if recorded and 0 <= int(table) < len(recorded) else rec.schedule
    return Schedule.from_tables(
        s.ticks, s.labels, tick_period_s=s.attrs["tick_period_s"], gate_delay_s=s.attrs["gate_delay_s"],
        waveform=s.attrs.get("waveform", {}),
    )


def recorded_selection(rec: Recording, cfg: Any) -> TableSelection | None:
    """The per-frame table selection of a recording that preloaded several tables (a
    fresh selector over the recorded tables, fed the frames in order as live), or None."""
    recorded = rec.table_schedules
    if len(recorded) < 2:
        return None
    tables = [Schedule.from_tables(s.ticks, s.labels, tick_period_s=s.attrs["tick_period_s"],
                                   gate_delay_s=s.attrs["gate_delay_s"], waveform=s.attrs.get("waveform", {}))
              for s in recorded]
    base = waveform_from_dict(rec.schedule.attrs.get("waveform", {})).table_variants()[1]
    interval = cfg.bench.frame_interval_s or tables[base].frame_duration_s
    bench = SimpleNamespace(tables=tables, base_table=base, adc=None)
    return table_selection(bench, interval, **cfg.processing.plan_options())


def check_offline_overrides(overrides: list[str] | tuple[str, ...]) -> list[str]:
    """Refuse overrides that offline processing cannot honour (anything but ``processing.*``).

    The waveform, clock and array are what was recorded; only the ``[processing]``
    settings change what the recorded I/Q turns into.
    """
    for text in overrides:
        ov = parse_override(text)
        if ov.path[0][0] != "processing":
            raise ConfigError(f"--set {text}: offline processing takes only processing.* keys "
                              f"(the waveform, timing and array of a recording are what was acquired)")
    return list(overrides)


@dataclass
class OfflineResult:
    """Targets of an offline run over one recording.

    Attributes
    ----------
    path : pathlib.Path
    targets : numpy.ndarray of TARGET_DTYPE
        Rows of every valid frame, in frame order.
    n_targets : numpy.ndarray of int64
        Rows per committed frame (0 for invalid frames, as live).
    valid : numpy.ndarray of bool
    recorded_targets : numpy.ndarray of TARGET_DTYPE
        What the live session recorded.
    config_toml : str
        The resolved config the processing ran with (overrides applied).
    overrides : list of str
    elapsed_s : float
        Wall time of the processing loop.
    """

    path: Path
    targets: np.ndarray
    n_targets: np.ndarray
    valid: np.ndarray
    recorded_targets: np.ndarray
    config_toml: str
    overrides: list[str] = field(default_factory=list)
    elapsed_s: float = 0.0

    @property
    def matches_recorded(self) -> bool:
        """Whether the targets are bit-identical to the recorded ones (NaNs included)."""
        return (self.targets.shape == self.recorded_targets.shape
                and self.targets.tobytes() == np.ascontiguousarray(self.recorded_targets, TARGET_DTYPE).tobytes())

    def summary(self) -> dict[str, Any]:
        """Plain-data summary (what :func:`process_recording` writes as JSON)."""
        return {
            "recording": str(self.path),
            "frames": int(self.valid.size),
            "valid_frames": int(np.count_nonzero(self.valid)),
            "invalid_frames": int(np.count_nonzero(~self.valid)),
            "targets": int(self.targets.size),
            "recorded_targets": int(self.recorded_targets.size),
            "matches_recorded": self.matches_recorded,
            "overrides": list(self.overrides),
            "processing": load_config_text(self.config_toml).processing.to_dict(),
            "elapsed_s": round(self.elapsed_s, 6),
        }


def reprocess_recording(path: str | os.PathLike[str], *, overrides: list[str] | tuple[str, ...] = ()) -> OfflineResult:
    """Re-run the processing over every valid frame of a recording, in memory.

    Parameters
    ----------
    path : str or os.PathLike
        A recording (a crashed session's file too: its committed frames).
    overrides : sequence of str
        ``processing.KEY=VALUE`` overrides (:mod:`hil.config.overrides`).

    Raises
    ------
    RecordingError
        If the file is not a readable recording.
    ConfigError
        If an override is malformed, not a ``processing.*`` key, or invalid.
    """
    overrides = check_offline_overrides(list(overrides))
    with open_recording(path) as rec:
        cfg = load_config_text(rec.config_toml, source=str(rec.path), overrides=overrides)
        plan = processing_plan(schedule_of(rec), **cfg.processing.plan_options())
        selection = recorded_selection(rec, cfg)  # several tables: each frame with its own, as live
        tables = np.asarray(rec.table)
        valid = np.asarray(rec.valid, dtype=bool)
        clipped = (np.asarray(rec.status).astype(np.int64) & int(FrameStatus.CLIPPING)) != 0
        rows: list[np.ndarray] = []
        n_targets = np.zeros(rec.n_frames, dtype=np.int64)
        start = time.perf_counter()
        for k in range(rec.n_frames):
            if not valid[k] or clipped[k]:
                continue  # live records no targets for an invalid or clipped frame (nor feeds it to the plan)
            if selection is not None:
                t = selection.process(np.asarray(rec.iq[k]), k, float(rec.t0_s[k]), int(tables[k]))
            else:
                t = plan.process(np.asarray(rec.iq[k]), k)
            n_targets[k] = t.size
            rows.append(t)
        elapsed = time.perf_counter() - start
        targets = np.concatenate(rows) if rows else np.zeros(0, TARGET_DTYPE)
        return OfflineResult(path=Path(path), targets=targets.astype(TARGET_DTYPE, copy=False), n_targets=n_targets,
                             valid=valid, recorded_targets=np.array(rec.targets), config_toml=cfg.to_toml(),
                             overrides=list(overrides), elapsed_s=elapsed)


def output_paths(path: str | os.PathLike[str], out_dir: str | os.PathLike[str] | None = None,
                 name: str | None = None) -> tuple[Path, Path]:
    """``(<name>.targets.csv, <name>.summary.json)`` next to ``path`` or under ``out_dir``.

    ``name`` defaults to the recording's file stem.
    """
    p = Path(path)
    base = (Path(out_dir) if out_dir is not None else p.parent) / (name or p.stem)
    return base.with_name(base.name + ".targets.csv"), base.with_name(base.name + ".summary.json")


def write_targets_csv(targets: np.ndarray, path: str | os.PathLike[str]) -> Path:
    """Write target rows as CSV (``%.17g``: floats read back bit-exact; unmeasured = ``nan``)."""
    path = Path(path)
    cols = np.column_stack([targets[f].astype(np.float64) for f in _CSV_FIELDS]) if targets.size else \
        np.zeros((0, len(_CSV_FIELDS)))
    np.savetxt(path, cols, fmt=["%d"] + ["%.17g"] * (len(_CSV_FIELDS) - 1), delimiter=",",
               header=",".join(_CSV_FIELDS), comments="")
    return path


def read_targets_csv(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a file of :func:`write_targets_csv` back into :data:`TARGET_DTYPE` rows."""
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    rows = np.zeros(data.shape[0], dtype=TARGET_DTYPE)
    for i, name in enumerate(_CSV_FIELDS):
        rows[name] = data[:, i]
    return rows


def process_recording(path: str | os.PathLike[str], *, overrides: list[str] | tuple[str, ...] = (),
                      out_dir: str | os.PathLike[str] | None = None, name: str | None = None) -> dict[str, Any]:
    """Reprocess one recording and write its targets and a summary (:func:`output_paths`).

    This is the task :func:`hil.batch.process_many` runs on each Dask worker.

    Returns
    -------
    dict
        The summary (:meth:`OfflineResult.summary`) plus ``targets_csv``, ``summary_json``
        and ``provenance`` (package version and git revision of the processing code).
    """
    result = reprocess_recording(path, overrides=overrides)
    csv_path, json_path = output_paths(path, out_dir, name)
    csv_path.parent.mkdir(parents=True, exist_ok=True)
    write_targets_csv(result.targets, csv_path)
    summary = result.summary()
    summary.update(targets_csv=str(csv_path), summary_json=str(json_path),
                   provenance={k: v for k, v in provenance().items() if k != "mock_seed"})
    json_path.write_text(json.dumps(summary, indent=2, default=str) + "\n", encoding="utf-8")
    return summary


# -- I/Q recorded elsewhere -----------------------------------------------------------
def ideal_schedule(waveform: Waveform | dict[str, Any], *, sample_rate_hz: float) -> Schedule:
    """A processing-only schedule: the waveform's frequencies taken as exact.

    No V-f table (the commanded frequencies are the wanted ones), gate delay 0 and DAC
    codes 0: such a schedule is for processing I/Q, never for the boards.
    """
    w = waveform if isinstance(waveform, Waveform) else waveform_from_dict(waveform)
    plan: TickPlan = w.tick_plan()
    if not (np.isfinite(sample_rate_hz) and sample_rate_hz > 0):
        raise ConfigError(f"sample_rate_hz = {sample_rate_hz!r} must be finite and > 0")
    period = 1.0 / float(sample_rate_hz)
    gated = plan.gate
    return Schedule(
        tick_period_s=period, gate_delay_s=0.0, dac_code=np.zeros(plan.n_ticks, np.uint16),
        tick_freq_hz=plan.freq_hz, element=plan.element, sample_mask=gated,
        t_s=np.flatnonzero(gated) * period, freq_hz=plan.freq_hz[gated], sample_element=plan.element[gated],
        phase=plan.phase[gated], chirp=plan.chirp[gated], ramp=plan.ramp[gated],
        index_in_chirp=plan.index_in_chirp[gated], waveform=w.to_dict(),
    )


def process_iq(iq: ArrayLike, waveform: Waveform | dict[str, Any], *, sample_rate_hz: float,
               frame_index: int = 0, **processing: Any) -> np.ndarray:
    """Targets of one frame of I/Q acquired with ``waveform`` (any registered kind).

    Parameters
    ----------
    iq : array_like of complex
        The frame's samples in acquisition order, any shape with ``n_samples`` elements
        (e.g. ``(chirps, samples_per_chirp)``), full-scale units.
    waveform : Waveform or Mapping
        ``{"kind": ..., ...}`` as in ``[waveform]``.
    sample_rate_hz : float
        Sample clock (one sample per gated tick), Hz.
    **processing :
        ``[processing]`` keys (``window``, ``n_fft``, ``pfa``, ``min_range_m``, ...).

    Raises
    ------
    ConfigError
        If the waveform or an option is invalid, or ``iq`` does not hold one frame.
    """
    schedule = ideal_schedule(waveform, sample_rate_hz=sample_rate_hz)
    x = np.asarray(iq).reshape(-1)
    if x.size != schedule.n_samples:
        raise ConfigError(f"iq has {x.size} samples, the waveform's frame has {schedule.n_samples}")
    return processing_plan(schedule, **processing).process(x.astype(np.complex64, copy=False), frame_index)


def process_fmcw(iq: ArrayLike, *, sample_rate_hz: float, f_start_hz: float, bandwidth_hz: float,
                 chirp_interval_s: float | None = None, elements: tuple[int, ...] = (0,), frame_index: int = 0,
                 **processing: Any) -> np.ndarray:
    """Targets of FMCW up-chirp I/Q recorded elsewhere, from its chirp parameters alone.

    Parameters
    ----------
    iq : array_like of complex, shape (chirps, samples_per_chirp)
        One frame, one row per chirp, the samples of each chirp in time order.
    sample_rate_hz : float
        ADC sample rate during the chirp, Hz.
    f_start_hz, bandwidth_hz : float
        Frequency of the first sample and the swept bandwidth ``B``, Hz (the ``N`` samples
        span ``N`` steps of ``B / N``, so the range bin is ``c / (2 B)``).
    chirp_interval_s : float, optional
        Chirp start-to-start interval (it times the chirps; ranges do not depend on it);
        default back to back.
    elements : tuple of int, optional
        Receive element of chirp ``k``: ``elements[k % len(elements)]``.
    **processing :
        ``[processing]`` keys.

    Returns
    -------
    numpy.ndarray of TARGET_DTYPE

    Raises
    ------
    ConfigError
        If ``iq`` is not 2-D, a parameter is out of range, or the chirp interval is
        shorter than a chirp or not a whole number of samples.
    """
    x = np.asarray(iq)
    if x.ndim != 2:
        raise ConfigError(f"iq has shape {x.shape}; process_fmcw takes (chirps, samples_per_chirp)")
    chirps, n = x.shape
    idle = 0
    if chirp_interval_s is not None:
        ticks = chirp_interval_s * sample_rate_hz
        idle = int(round(ticks)) - n
        if idle < 0 or abs(ticks - round(ticks)) > 1e-6 * ticks:
            raise ConfigError(f"chirp_interval_s = {chirp_interval_s!r} s must be a whole number of samples "
                              f">= the chirp's {n} samples at {sample_rate_hz!r} Hz")
    waveform = {"kind": "fmcw_sawtooth", "f_start_hz": f_start_hz, "bandwidth_hz": bandwidth_hz,
                "samples_per_chirp": n, "chirps": chirps, "flyback_ticks": idle, "elements": list(elements)}
    return process_iq(x, waveform, sample_rate_hz=sample_rate_hz, frame_index=frame_index, **processing)
