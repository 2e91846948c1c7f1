"""What a config will measure, derived before anything is sent to a board.

``hil config show`` and ``hil report`` print these; each is a plain function of a
validated :class:`~hil.config.BenchConfig`, computed from the waveform's own tick plan
(so a new method kind gets them without code here)::

    cfg = load_config("examples/fmcw.toml")
    range_resolution_m(cfg)          # c / (2 N df) = c / (2 B) for FMCW
    [q.line() for q in derive(cfg)]

Definitions (``N`` samples per chirp/sweep, ``df`` the frequency step between consecutive
range-FFT inputs, ``fs`` the sample clock, ``T_rep`` the interval between successive chirps
on the same receive element, ``lambda = c / f_c`` at the samples' mean commanded frequency):

* range resolution ``c / (2 N df)`` (= ``c / (2 B)`` for an FMCW staircase of ``N`` steps of
  ``B / N``; ``c / (2 steps step_hz)`` for a stepped sweep), range bin ``c / (2 n_fft df)``;
* maximum (unambiguous) range ``c / (2 df)``: complex I/Q, bins wrap circularly;
* unambiguous radial velocity ``+- lambda / (4 T_rep)`` and velocity resolution
  ``lambda / (2 M T_rep)`` (``M`` chirps per element), for up-chirp (FMCW) schedules only;
* frame duration ``n_ticks / fs``; frame period ``bench.frame_interval_s`` or the duration;
* ADC data rate ``4 n_samples / frame period`` (CI16 samples: int16 I + int16 Q), and
  with the stream framing of ``timing.block_samples``-sample blocks on a byte link.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_protocol.frame import OVERHEAD as FRAME_OVERHEAD
from firmware_protocol.messages import STREAM_BLOCK_OVERHEAD
from hil.config import BenchConfig
from hil.constants import C
from hil.schedule import TickPlan

__all__ = [
    "BYTES_PER_SAMPLE",
    "Quantity",
    "derive",
    "format_derived",
    "sweep_step_hz",
    "samples_per_chirp",
    "range_resolution_m",
    "range_bin_m",
    "max_range_m",
    "center_freq_hz",
    "chirp_repetition_s",
    "unambiguous_velocity_mps",
    "velocity_resolution_mps",
    "frame_duration_s",
    "frame_period_s",
    "adc_data_rate_bps",
    "adc_wire_rate_bps",
]

BYTES_PER_SAMPLE = 4
"""CI16 stream samples: int16 I and int16 Q (firmware_protocol ``SampleFormat.CI16``)."""


def _plan(cfg: BenchConfig) -> TickPlan:
    return cfg.waveform.tick_plan()


def _first_chirp_freqs(plan: TickPlan) -> np.ndarray:
    gated = plan.gate
    first = plan.chirp[gated][0]
    return np.sort(plan.freq_hz[gated & (plan.chirp == first)])


def sweep_step_hz(cfg: BenchConfig) -> float:
    """Frequency step between consecutive range-FFT inputs ``df``, Hz (median over chirp 0)."""
    return float(np.median(np.abs(np.diff(_first_chirp_freqs(_plan(cfg))))))


def samples_per_chirp(cfg: BenchConfig) -> int:
    """Samples of the first chirp/sweep ``N``."""
    return int(_first_chirp_freqs(_plan(cfg)).size)


def range_resolution_m(cfg: BenchConfig) -> float:
    """Range resolution ``c / (2 N df)``, m."""
    return C / (2.0 * samples_per_chirp(cfg) * sweep_step_hz(cfg))


def range_bin_m(cfg: BenchConfig) -> float:
    """Range bin spacing of the FFT ``c / (2 n_fft df)``, m (``processing.n_fft``, default ``N``)."""
    n_fft = cfg.processing.n_fft or samples_per_chirp(cfg)
    return C / (2.0 * n_fft * sweep_step_hz(cfg))


def max_range_m(cfg: BenchConfig) -> float:
    """Maximum unambiguous range ``c / (2 df)``, m."""
    return C / (2.0 * sweep_step_hz(cfg))


def center_freq_hz(cfg: BenchConfig) -> float:
    """Mean commanded frequency of the sampled ticks, Hz (the carrier of ``lambda``)."""
    plan = _plan(cfg)
    return float(np.mean(plan.freq_hz[plan.gate]))


def chirp_repetition_s(cfg: BenchConfig) -> float | None:
    """Interval ``T_rep`` between successive chirps on the same element, s.

    ``None`` unless the schedule is up-chirps (FMCW, ``ramp == +1``) with at least two
    chirps on the first chirp's element, evenly spaced.
    """
    plan = _plan(cfg)
    if not np.all(plan.ramp[plan.gate] == 1):
        return None
    starts = np.flatnonzero(np.diff(plan.chirp, prepend=plan.chirp[0] - 1) != 0)
    elements = plan.element[starts]
    same = starts[elements == elements[0]]
    if same.size < 2:
        return None
    gaps = np.diff(same)
    if not np.all(gaps == gaps[0]):
        return None
    return float(gaps[0]) / cfg.timing.sample_rate_hz


def unambiguous_velocity_mps(cfg: BenchConfig) -> float | None:
    """Unambiguous radial velocity ``lambda / (4 T_rep)`` (measured within +-), m/s; ``None`` if not FMCW."""
    t_rep = chirp_repetition_s(cfg)
    return None if t_rep is None else C / center_freq_hz(cfg) / (4.0 * t_rep)


def velocity_resolution_mps(cfg: BenchConfig) -> float | None:
    """Velocity resolution ``lambda / (2 M T_rep)`` with ``M`` chirps per element, m/s; ``None`` if not FMCW."""
    t_rep = chirp_repetition_s(cfg)
    if t_rep is None:
        return None
    plan = _plan(cfg)
    starts = np.flatnonzero(np.diff(plan.chirp, prepend=plan.chirp[0] - 1) != 0)
    m = int(np.count_nonzero(plan.element[starts] == plan.element[starts[0]]))
    return C / center_freq_hz(cfg) / (2.0 * m * t_rep)


def frame_duration_s(cfg: BenchConfig) -> float:
    """Duration of one frame ``n_ticks / fs``, s (with several tables preloaded for
    per-frame selection, the longest: every table is padded to it, hil.table_select)."""
    variants, _ = cfg.waveform.table_variants()
    return max(w.tick_plan().n_ticks for w in variants) / cfg.timing.sample_rate_hz


def frame_period_s(cfg: BenchConfig) -> float:
    """Start-to-start frame period: ``bench.frame_interval_s``, or the frame duration when 0, s."""
    return cfg.bench.frame_interval_s or frame_duration_s(cfg)


def adc_data_rate_bps(cfg: BenchConfig) -> float:
    """Sample payload of the ADC stream ``4 n_samples / frame period``, bytes/s."""
    n_samples = int(np.count_nonzero(_plan(cfg).gate))
    return BYTES_PER_SAMPLE * n_samples / frame_period_s(cfg)


def adc_wire_rate_bps(cfg: BenchConfig) -> float:
    """ADC stream on a byte link (serial/USB), bytes/s.

    Per block of ``timing.block_samples`` samples: the STREAM_BLOCK fields, the frame header
    and CRC, COBS (one byte per 254 started) and the 0x00 delimiter. The ADC driver may
    lower the block size to what its link carries (CAN: 2036 samples per ISO-TP message),
    which adds a little overhead this estimate does not include.
    """
    n_samples = int(np.count_nonzero(_plan(cfg).gate))
    block = cfg.timing.block_samples
    full, rest = divmod(n_samples, block)
    sizes = [block] * full + ([rest] if rest else [])
    total = 0
    for n in sizes:
        frame = FRAME_OVERHEAD + STREAM_BLOCK_OVERHEAD + BYTES_PER_SAMPLE * n
        total += frame + math.ceil(frame / 254) + 1
    return total / frame_period_s(cfg)


@dataclass(frozen=True)
class Quantity:
    """One derived quantity: ``key`` (function name), label, SI value (``None``: not applicable), unit, formula."""

    key: str
    label: str
    value: float | None
    unit: str
    formula: str

    def shown(self) -> str:
        """The value in a bench-friendly unit (``0.4997 m``, ``33.28 ms``, ``3.94 MB/s``)."""
        if self.value is None:
            return "n/a"
        v, unit = self.value, self.unit
        if unit == "s":
            return f"{v * 1e3:.4g} ms" if v >= 1e-3 else f"{v * 1e6:.4g} us"
        if unit == "B/s":
            return f"{v / 1e6:.4g} MB/s"
        if unit == "Hz":
            return f"{v / 1e9:.6g} GHz" if v >= 1e9 else f"{v / 1e6:.6g} MHz" if v >= 1e6 else f"{v / 1e3:.6g} kHz"
        if unit == "m/s":
            return f"{v:.4g} m/s ({v * 3.6:.4g} km/h)"
        return f"{v:.4g} {unit}".rstrip()

    def line(self) -> str:
        """``label  value  (formula)`` for text output."""
        return f"{self.label:30s} {self.shown():>24s}   {self.formula}"


def derive(cfg: BenchConfig) -> list[Quantity]:
    """Every derived quantity of ``cfg``, in display order."""
    v_max = unambiguous_velocity_mps(cfg)
    from hil.config.rates import adc_link as _adc_link

    adc_link = _adc_link(cfg).split("://", 1)[0]  # mock: the kind; hardware: the URL's scheme
    rows = [
        Quantity("samples_per_chirp", "samples per chirp/sweep N", samples_per_chirp(cfg), "", "from the tick plan"),
        Quantity("sweep_step_hz", "frequency step df", sweep_step_hz(cfg), "Hz", "between range-FFT inputs"),
        Quantity("center_freq_hz", "centre frequency f_c", center_freq_hz(cfg), "Hz", "mean commanded frequency"),
        Quantity("range_resolution_m", "range resolution", range_resolution_m(cfg), "m", "c / (2 N df)"),
        Quantity("range_bin_m", "range bin (FFT)", range_bin_m(cfg), "m", "c / (2 n_fft df)"),
        Quantity("max_range_m", "maximum range (unambiguous)", max_range_m(cfg), "m", "c / (2 df)"),
        Quantity("chirp_repetition_s", "chirp repetition per element", chirp_repetition_s(cfg), "s",
                 "T_rep (FMCW only)"),
        Quantity("unambiguous_velocity_mps", "unambiguous velocity (+-)", v_max, "m/s",
                 "lambda / (4 T_rep) (FMCW only)"),
        Quantity("velocity_resolution_mps", "velocity resolution", velocity_resolution_mps(cfg), "m/s",
                 "lambda / (2 M T_rep) (FMCW only)"),
        Quantity("frame_duration_s", "frame duration", frame_duration_s(cfg), "s", "n_ticks / fs"),
        Quantity("frame_period_s", "frame period", frame_period_s(cfg), "s", "bench.frame_interval_s or duration"),
        Quantity("adc_data_rate_bps", f"ADC sample data ({adc_link} link)", adc_data_rate_bps(cfg), "B/s",
                 "4 B/sample x n_samples / frame period"),
        Quantity("adc_wire_rate_bps", "ADC stream with framing", adc_wire_rate_bps(cfg), "B/s",
                 f"blocks of {cfg.timing.block_samples} samples, COBS"),
        Quantity("adc_link_capacity_bps", "ADC link capacity", adc_link_capacity(cfg).bytes_per_s, "B/s",
                 adc_link_capacity(cfg).how),
    ]
    return rows


def adc_link_capacity(cfg: BenchConfig):
    """What the ADC's link carries (:func:`hil.config.rates.link_capacity`; a mock bench in its
    own process serves every board on loopback TCP)."""
    from hil.config.rates import adc_link, link_capacity

    return link_capacity(adc_link(cfg), mock=cfg.bench.is_mock)


def format_derived(quantities: list[Quantity], *, prefix: str = "") -> str:
    """Text lines of :func:`derive`, each prefixed (``"# "`` keeps ``hil config show`` valid TOML)."""
    return "\n".join(prefix + q.line() for q in quantities)
