"""The resolved bench configuration and the checks that span several sections."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import tomli_w

from hil.config._reader import plain, show
from hil.config.calibration import CalibrationSection
from hil.config.mock import MockSection
from hil.config.output import OutputSection
from hil.config.rates import check_adc_rate
from hil.config.sections import (
    ArraySection,
    BenchSection,
    LinksSection,
    ProcessingSection,
    RecordingSection,
    TimingSection,
)
from hil.errors import ConfigError
from hil.schedule import TickPlan, Waveform

__all__ = ["BenchConfig", "check_consistency"]


@dataclass(frozen=True)
class BenchConfig:
    """A validated bench configuration with every default filled in.

    Build with :func:`hil.config.load_config` or :func:`hil.config.load_config_text`.
    Two configs compare equal when every resolved value is equal, wherever they were
    read from (``source`` and ``waveform_table`` take no part in ``==``).

    Attributes
    ----------
    bench, links, timing, array, calibration, processing, recording, mock, output :
        The sections (see their classes).
    waveform : hil.schedule.Waveform
        The validated waveform (``FmcwSawtooth``, ``SteppedSweep``, ...).
    waveform_table : Mapping
        The ``[waveform]`` table as written (defaults not filled in).
    source : str
        Where the config was read from: a path, ``"<built-in default>"`` or ``"<string>"``.
    """

    bench: BenchSection
    links: LinksSection
    timing: TimingSection
    array: ArraySection
    waveform: Waveform
    waveform_table: Mapping[str, Any] = field(compare=False)
    calibration: CalibrationSection
    processing: ProcessingSection
    recording: RecordingSection
    mock: MockSection
    output: OutputSection = field(default_factory=OutputSection)
    source: str = field(default="<string>", compare=False)

    def to_dict(self) -> dict[str, Any]:
        """The resolved config as plain TOML-ready data, one table per section."""
        return {
            "bench": self.bench.to_dict(),
            "links": self.links.to_dict(),
            "timing": self.timing.to_dict(),
            "array": self.array.to_dict(),
            "waveform": plain(self.waveform.to_dict()),
            "calibration": self.calibration.to_dict(),
            "processing": self.processing.to_dict(),
            "recording": self.recording.to_dict(),
            "mock": self.mock.to_dict(),
            "output": self.output.to_dict(),
        }

    def to_toml(self) -> str:
        """The resolved config (defaults filled in) as TOML text.

        ``load_config_text(cfg.to_toml()) == cfg``. Optional keys left unset
        (``processing.n_fft``, ``processing.max_range_m``, ...) are omitted.
        """
        header = f"# radar-hil bench configuration, resolved from {self.source}\n\n"
        return header + tomli_w.dumps(self.to_dict())


def check_consistency(cfg: BenchConfig) -> None:
    """Checks that need more than one section, run before anything is sent to a board.

    Raises
    ------
    ConfigError
        If the waveform selects an element the array lacks, sweeps outside the
        calibrated span (table/linear mode) or the mock VCO's range (mock mode), a frame
        is longer than ``bench.frame_interval_s``, the processing does not fit the
        chirp length, or the ADC's sample data rate exceeds what its link carries
        (unless ``bench.allow_overflow``; :mod:`hil.config.rates`).
    """
    plan = cfg.waveform.tick_plan()
    kind = cfg.waveform.kind
    _check_elements(cfg, plan, kind)
    _check_span(cfg, plan, kind)
    frame_s = plan.n_ticks / cfg.timing.sample_rate_hz
    interval = cfg.bench.frame_interval_s
    if interval != 0.0 and interval < frame_s:
        raise ConfigError(f"bench.frame_interval_s = {show(interval)} s is shorter than one frame of waveform "
                          f"{kind!r} ({plan.n_ticks} ticks / timing.sample_rate_hz = {show(frame_s)} s); "
                          "use 0 for back to back")
    _check_processing(cfg.processing, plan, kind)
    _check_data_rate(cfg, plan)
    cfg.waveform.check_bench(positions_m=cfg.array.phase_centres_m, sample_rate_hz=cfg.timing.sample_rate_hz,
                             source=str(cfg.source))


def _check_data_rate(cfg: BenchConfig, plan: TickPlan) -> None:
    over = check_adc_rate(cfg, samples_per_frame=int(plan.gate.sum()), ticks_per_frame=plan.n_ticks)
    if over is not None:
        rate, capacity = over
        raise ConfigError(f"links.adc = {show(cfg.links.adc)}: the ADC sample data rate {rate} exceeds what the link "
                          f"carries, {capacity}; the board would drop samples (OVERFLOW frames). Lower the rate "
                          "(fewer samples per frame, a longer bench.frame_interval_s), use a faster link, or set "
                          "bench.allow_overflow = true")


def _check_elements(cfg: BenchConfig, plan: TickPlan, kind: str) -> None:
    n = cfg.array.n_elements
    highest = int(plan.element.max())
    if highest >= n:
        key = "waveform.elements" if hasattr(cfg.waveform, "elements") else "waveform"
        value = getattr(cfg.waveform, "elements", None)
        shown = f" = {show(list(value))}" if value is not None else ""
        raise ConfigError(f"{key}{shown} ({kind}) selects element {highest}, but the array has {n} element"
                          f"{'s' if n != 1 else ''} (array.positions_m indices 0..{n - 1})")


def _ghz(f_hz: float) -> str:
    return f"{f_hz / 1e9:.6f} GHz"


def _check_span(cfg: BenchConfig, plan: TickPlan, kind: str) -> None:
    lo, hi = float(plan.freq_hz.min()), float(plan.freq_hz.max())
    limits: list[tuple[str, float, float]] = []
    span = cfg.calibration.span_hz
    if span is not None:
        keys = "calibration.freqs_hz" if cfg.calibration.mode == "table" else "calibration.f_min_hz .. f_max_hz"
        limits.append((f"{keys} (calibration.mode = {cfg.calibration.mode!r})", *span))
    if cfg.bench.is_mock:
        limits.append(("mock.vco.f_min_hz .. f_max_hz", cfg.mock.vco["f_min_hz"], cfg.mock.vco["f_max_hz"]))
    for where, f_min, f_max in limits:
        if lo < f_min or hi > f_max:
            raise ConfigError(f"waveform ({kind}) sweeps {_ghz(lo)} .. {_ghz(hi)}, outside the span "
                              f"{_ghz(f_min)} .. {_ghz(f_max)} of {where}")


def _check_processing(p: ProcessingSection, plan: TickPlan, kind: str) -> None:
    """The range FFT and the CFAR window must fit the samples of one chirp."""
    _, counts = np.unique(plan.chirp[plan.gate], return_counts=True)
    n = int(counts.max())
    n_fft = n if p.n_fft is None else p.n_fft
    if n_fft < n:
        raise ConfigError(f"processing.n_fft = {n_fft} must be >= the {n} samples per chirp of waveform {kind!r}")
    # same reach as hil.processing.detect.CaCfar, scaled by the zero padding
    reach = round((p.guard_cells + 1 + (p.train_cells - 1) * p.train_spacing) * n_fft / n)
    if 2 * reach >= n_fft:
        raise ConfigError(f"processing.train_cells = {p.train_cells} with guard_cells = {p.guard_cells} and "
                          f"train_spacing = {p.train_spacing} reaches {reach} bins each side, more than half "
                          f"the {n_fft}-bin range profile of waveform {kind!r}")
