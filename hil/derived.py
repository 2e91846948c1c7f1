"""What a config will measure, derived before anything is sent to a board.

``hil config show`` and ``hil report`` print these; each is a plain function of a
validated :class:`~hil.config.BenchConfig`, computed from the waveform's own tick plan
(so a new method kind gets them without code here)::

    cfg = load_config("examples/fmcw.toml")
    range_resolution_m(cfg)          # c / (2 N df) = c / (2 B) for FMCW
    [q.line() for q in derive(cfg)]

Definitions (``N`` samples per chirp/sweep, ``df`` the frequency step between consecutive
range-FFT inputs, ``fs`` the sample clock, ``lambda = c / f_c`` at the samples' mean
commanded frequency; equations of US 8,232,914 B2 and US 7,928,897 B2, docs/methods.md):

* every kind: range resolution ``c / (2 N df)`` (= ``c / (2 B)`` for an FMCW staircase of
  ``N`` steps of ``B / N``; ``c / (2 steps step_hz)`` for a stepped sweep), range bin
  ``c / (2 n_fft df)``, maximum (unambiguous) range ``c / (2 df)`` (complex I/Q: bins wrap
  circularly), frame duration ``n_ticks / fs``, frame period ``bench.frame_interval_s`` or
  the duration, ADC data rate ``4 n_samples / frame period`` (CI16 samples) and with the
  stream framing of ``timing.block_samples``-sample blocks, the link's capacity and load,
  the estimated host load (:mod:`hil.host_cost`), the CAN output's worst-case bus load;
* the velocity the kind measures, each kind its own (generic rows that do not fit a kind
  are replaced, ``_OWN_RULES``):

  - Doppler over repetitions (:data:`DOPPLER_KINDS`: ``fmcw_sawtooth``, ``pn_stepped``,
    ``bitreversed``, ``band_hop``, and the dual-CW kinds' sweep-to-sweep phase):
    ``T_rep`` between repetitions of a chirp/sweep on one element (same phase),
    unambiguous velocity ``+- lambda / (4 T_rep)``, resolution ``lambda / (2 M T_rep)``;
  - ``pn_stepped``, ``bitreversed``, ``band_hop``: also the velocity searched
    (``waveform.max_speed_mps`` when it reaches beyond the fold: a Doppler bank of ``n``
    hypotheses, :mod:`hil.processing.foldbank`) and the pattern's fold contrast;
  - ``stepped``: none (range only);
  - ``dual_cw``, ``dual_cw_random``: also the phase's range span ``c / (2 f_dev)`` (Eq. 2);
  - ``two_period``: rate per range bin ``c / (2 n df T)`` (Eq. 14 with ``dfp = 1 / T``);
  - ``fmcw_pattern``: rate per beat bin ``lambda / (4 n dt/dk)`` (Eq. 19);
  - ``two_phase``: ``T1``, ``dt``, ``theta_cal = asin(lambda / (2 d))`` (Eq. 17) and the
    velocity ambiguity ``lambda / (2 dt)`` (Eq. 7), with the waveform's own ``lambda``
    (the sweep's centre) and computing spacing ``d`` (``virtual_spacing_m`` if set).

Kinds not listed in ``_OWN_RULES`` get the Doppler rows when their chirps repeat.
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


def _chirp_starts(plan: TickPlan) -> np.ndarray:
    """First gated tick of each chirp/sweep label, in time order."""
    ticks = np.flatnonzero(plan.gate)
    _, first = np.unique(plan.chirp[ticks], return_index=True)
    return np.sort(ticks[first])


def _repeats_of_first_chirp(plan: TickPlan) -> np.ndarray:
    """Start ticks of the chirps on the first chirp's element, phase and ramp (its repetitions)."""
    starts = _chirp_starts(plan)
    same = ((plan.element[starts] == plan.element[starts[0]]) & (plan.phase[starts] == plan.phase[starts[0]])
            & (plan.ramp[starts] == plan.ramp[starts[0]]))
    return starts[same]


def _doppler(cfg: BenchConfig) -> bool:
    kind = cfg.waveform.kind
    return kind in DOPPLER_KINDS or kind not in _OWN_RULES


def chirp_repetition_s(cfg: BenchConfig) -> float | None:
    """Interval ``T_rep`` between repetitions of a chirp/sweep on the same element, s.

    ``None`` unless the kind measures velocity from chirp to chirp (:data:`DOPPLER_KINDS`)
    and the first chirp repeats (same element, phase and ramp) at even intervals.
    """
    if not _doppler(cfg):
        return None
    same = _repeats_of_first_chirp(_plan(cfg))
    if same.size < 2:
        return None
    gaps = np.diff(same)
    if not np.all(gaps == gaps[0]):
        return None
    return float(gaps[0]) / cfg.timing.sample_rate_hz


def unambiguous_velocity_mps(cfg: BenchConfig) -> float | None:
    """Unambiguous radial velocity ``lambda / (4 T_rep)`` (measured within +-), m/s; ``None`` without ``T_rep``."""
    t_rep = chirp_repetition_s(cfg)
    return None if t_rep is None else C / center_freq_hz(cfg) / (4.0 * t_rep)


def velocity_resolution_mps(cfg: BenchConfig) -> float | None:
    """Velocity resolution ``lambda / (2 M T_rep)`` with ``M`` repetitions per frame, m/s; ``None`` without ``T_rep``."""
    t_rep = chirp_repetition_s(cfg)
    if t_rep is None:
        return None
    m = int(_repeats_of_first_chirp(_plan(cfg)).size)
    return C / center_freq_hz(cfg) / (2.0 * m * t_rep)


def sample_spacing_s(cfg: BenchConfig) -> float:
    """Time between consecutive samples of the first chirp/sweep ``dt/dk``, s (median)."""
    plan = _plan(cfg)
    ticks = np.flatnonzero(plan.gate)
    first = ticks[plan.chirp[ticks] == plan.chirp[ticks[0]]]
    return float(np.median(np.diff(first))) / cfg.timing.sample_rate_hz


def look_interval_s(cfg: BenchConfig) -> float | None:
    """Start-to-start time of the two looks (periods T1, T2) of ``two_period``, s."""
    if cfg.waveform.kind != "two_period":
        return None
    starts = _chirp_starts(_plan(cfg))
    return float(starts[1] - starts[0]) / cfg.timing.sample_rate_hz


def rate_per_range_bin_mps(cfg: BenchConfig) -> float | None:
    """Rate that moves a two-look reading by one range bin, m/s.

    ``two_period`` (Eq. 14, ``Rate = c dfp / (2 n df)`` with ``dfp = 1 / T``): the range
    resolution over the look interval. ``fmcw_pattern`` (Eq. 19, ``Rate = (fp- - fp+) c /
    (4 f_c)`` with a bin of ``1 / T``): ``lambda / (4 T)``, ``T = n dt/dk`` the period's
    sampling time. ``None`` for other kinds.
    """
    kind = cfg.waveform.kind
    if kind == "two_period":
        return range_resolution_m(cfg) / look_interval_s(cfg)  # type: ignore[operator]
    if kind == "fmcw_pattern":
        return C / center_freq_hz(cfg) / (4.0 * samples_per_chirp(cfg) * sample_spacing_s(cfg))
    return None


def dual_cw_offset_hz(cfg: BenchConfig) -> float | None:
    """``f_dev``: mean frequency of the upper (phase 1) samples minus the lower (phase 0), Hz."""
    if cfg.waveform.kind not in ("dual_cw", "dual_cw_random"):
        return None
    plan = _plan(cfg)
    g = plan.gate
    return float(np.mean(plan.freq_hz[g & (plan.phase == 1)]) - np.mean(plan.freq_hz[g & (plan.phase == 0)]))


def phase_range_span_m(cfg: BenchConfig) -> float | None:
    """Range span of the dual-CW phase ``c / (2 f_dev)`` (Eq. 2, modulo this), m."""
    f_dev = dual_cw_offset_hz(cfg)
    return None if f_dev is None else C / (2.0 * f_dev)


def switch_interval_s(cfg: BenchConfig) -> float | None:
    """``T1``, the switching interval of phase 1 (``two_phase``), s."""
    w = cfg.waveform
    return w.interval_ticks / cfg.timing.sample_rate_hz if w.kind == "two_phase" else None


def switch_delta_s(cfg: BenchConfig) -> float | None:
    """``dt = T2 - T1`` (``two_phase``), s."""
    w = cfg.waveform
    return w.delta_ticks / cfg.timing.sample_rate_hz if w.kind == "two_phase" else None


def theta_cal_rad(cfg: BenchConfig) -> float | None:
    """``theta_cal = asin(lambda / (2 d))`` (US 7,928,897 Eq. 17; ``d`` the computing spacing), rad."""
    w = cfg.waveform
    if w.kind != "two_phase":
        return None
    ratio = w.wavelength_m / (2.0 * w.calc_spacing_m)
    return math.pi / 2 if ratio >= 1.0 else math.asin(ratio)


def velocity_ambiguity_mps(cfg: BenchConfig) -> float | None:
    """Spacing of the velocity candidates ``lambda / (2 dt)`` (Eq. 7: ``+ n lambda / (2 dt)``), m/s."""
    dt = switch_delta_s(cfg)
    return None if dt is None else cfg.waveform.wavelength_m / (2.0 * dt)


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
        """The value in a bench-friendly unit (``0.4997 m``, ``33.28 ms``, ``3.94 MB/s``, ``20.03 deg``)."""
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
        if unit == "rad":
            return f"{math.degrees(v):.4g} deg"
        if unit == "load":
            return f"{v:.3g} ({v * 100:.3g} %)"
        return f"{v:.4g} {unit}".rstrip()

    def line(self) -> str:
        """``label  value  (formula)`` for text output."""
        return f"{self.label:30s} {self.shown():>24s}   {self.formula}"


#: Kinds whose processing measures velocity from the phase of a chirp/sweep repeated on one
#: element (a Doppler FFT over the repetitions): :func:`unambiguous_velocity_mps` applies.
DOPPLER_KINDS = frozenset({"fmcw_sawtooth", "pn_stepped", "bitreversed", "band_hop", "dual_cw", "dual_cw_random"})


def _doppler_rows(cfg: BenchConfig) -> list[Quantity]:
    return [
        Quantity("chirp_repetition_s", "sweep repetition per element", chirp_repetition_s(cfg), "s",
                 "T_rep (needs >= 2 sweeps per element)"),
        Quantity("unambiguous_velocity_mps", "unambiguous velocity (+-)", unambiguous_velocity_mps(cfg), "m/s",
                 "lambda / (4 T_rep)"),
        Quantity("velocity_resolution_mps", "velocity resolution", velocity_resolution_mps(cfg), "m/s",
                 "lambda / (2 M T_rep)"),
    ]


def _permuted_rows(cfg: BenchConfig) -> list[Quantity]:
    from hil.processing.permuted import bank_design

    d = bank_design(cfg.waveform, cfg.timing.sample_rate_hz)
    searched = float(cfg.waveform.max_speed_mps) if d.hypotheses > 1 else unambiguous_velocity_mps(cfg)
    return [
        *_doppler_rows(cfg),
        Quantity("max_speed_mps", "velocity searched (+-)", searched, "m/s",
                 f"waveform.max_speed_mps, Doppler bank of {d.hypotheses} hypotheses" if d.hypotheses > 1
                 else "no Doppler bank (max_speed_mps within the fold, or one sweep per element)"),
        Quantity("fold_contrast", "fold contrast", None if d.hypotheses == 1 else d.contrast, "",
                 "peak power lost one fold off (docs/methods.md)"),
    ]


def _stepped_rows(cfg: BenchConfig) -> list[Quantity]:
    return [Quantity("velocity", "velocity", None, "m/s", "not measured by 'stepped' (range only)")]


def _dual_cw_rows(cfg: BenchConfig) -> list[Quantity]:
    return [
        Quantity("dual_cw_offset_hz", "dual-CW offset f_dev", dual_cw_offset_hz(cfg), "Hz", "upper - lower sample"),
        Quantity("phase_range_span_m", "dual-CW phase range span", phase_range_span_m(cfg), "m",
                 "c / (2 f_dev) (Eq. 2, modulo)"),
        *_doppler_rows(cfg),
    ]


def _two_period_rows(cfg: BenchConfig) -> list[Quantity]:
    return [
        Quantity("look_interval_s", "period T (look to look)", look_interval_s(cfg), "s", "T1 start to T2 start"),
        Quantity("rate_per_range_bin_mps", "rate per range bin", rate_per_range_bin_mps(cfg), "m/s",
                 "c / (2 n df T) (Eq. 14, dfp = 1 / T)"),
    ]


def _fmcw_pattern_rows(cfg: BenchConfig) -> list[Quantity]:
    return [
        Quantity("sample_spacing_s", "time per step dt/dk", sample_spacing_s(cfg), "s", "between samples"),
        Quantity("rate_per_range_bin_mps", "rate per beat bin", rate_per_range_bin_mps(cfg), "m/s",
                 "lambda / (4 n dt/dk) (Eq. 19, bin 1 / T)"),
    ]


def _two_phase_rows(cfg: BenchConfig) -> list[Quantity]:
    return [
        Quantity("switch_interval_s", "switching interval T1", switch_interval_s(cfg), "s", "waveform.interval_ticks / fs"),
        Quantity("switch_delta_s", "interval difference dt", switch_delta_s(cfg), "s", "T2 - T1"),
        Quantity("theta_cal_rad", "theta_cal", theta_cal_rad(cfg), "rad", "asin(lambda / (2 d)) (Eq. 17)"),
        Quantity("velocity_ambiguity_mps", "velocity ambiguity", velocity_ambiguity_mps(cfg), "m/s",
                 "lambda / (2 dt) (Eq. 7)"),
    ]


# The kinds' own velocity/angle quantities, replacing the Doppler rows that do not fit them;
# a kind not listed gets the Doppler rows (from its tick plan) if its chirps repeat.
_OWN_RULES = {"stepped": _stepped_rows, "dual_cw": _dual_cw_rows, "dual_cw_random": _dual_cw_rows,
              "two_period": _two_period_rows, "fmcw_pattern": _fmcw_pattern_rows, "two_phase": _two_phase_rows,
              "pn_stepped": _permuted_rows, "bitreversed": _permuted_rows, "band_hop": _permuted_rows}


def samples_per_frame(cfg: BenchConfig) -> int:
    """Sampled ticks per frame."""
    return int(np.count_nonzero(_plan(cfg).gate))


def adc_link_load(cfg: BenchConfig) -> float:
    """ADC sample data rate over its link's capacity (:mod:`hil.config.rates`; > 1 overflows)."""
    from hil.config.rates import adc_data_rate

    plan = _plan(cfg)
    rate = adc_data_rate(samples_per_frame=int(plan.gate.sum()), ticks_per_frame=plan.n_ticks,
                         sample_rate_hz=cfg.timing.sample_rate_hz, frame_interval_s=cfg.bench.frame_interval_s)
    return rate.bytes_per_s / adc_link_capacity(cfg).bytes_per_s


def host_load(cfg: BenchConfig):
    """Estimated host load, fraction of one core (:mod:`hil.host_cost`; > 1 cannot keep up)."""
    from hil import host_cost

    return host_cost.host_load(cfg.waveform.kind, samples_per_frame(cfg), frame_period_s(cfg))


def can_bus_load(cfg: BenchConfig) -> tuple[float, int] | None:
    """Worst-case CAN bus load of the object list per cycle and its object cap; ``None`` if disabled.

    :func:`hil.output.can_output.planned_bus_load`: the session's own budget rule.
    """
    if not cfg.output.can.enabled:
        return None
    from hil.output.can_output import OutputError, planned_bus_load

    try:
        return planned_bus_load(cfg.output.can, frame_period_s=frame_period_s(cfg))
    except OutputError:
        return float("inf"), 0  # not even the status message fits


def derive(cfg: BenchConfig) -> list[Quantity]:
    """Every derived quantity of ``cfg``, in display order."""
    from hil.config.rates import adc_link as _adc_link

    adc_link = _adc_link(cfg).split("://", 1)[0]  # mock: the kind; hardware: the URL's scheme
    kind = cfg.waveform.kind
    rows = [
        Quantity("samples_per_chirp", "samples per chirp/sweep N", samples_per_chirp(cfg), "", "from the tick plan"),
        Quantity("sweep_step_hz", "frequency step df", sweep_step_hz(cfg), "Hz", "between range-FFT inputs"),
        Quantity("center_freq_hz", "centre frequency f_c", center_freq_hz(cfg), "Hz", "mean commanded frequency"),
        Quantity("range_resolution_m", "range resolution", range_resolution_m(cfg), "m", "c / (2 N df)"),
        Quantity("range_bin_m", "range bin (FFT)", range_bin_m(cfg), "m", "c / (2 n_fft df)"),
        Quantity("max_range_m", "maximum range (unambiguous)", max_range_m(cfg), "m", "c / (2 df)"),
        *_OWN_RULES.get(kind, _doppler_rows)(cfg),
        Quantity("frame_duration_s", "frame duration", frame_duration_s(cfg), "s", "n_ticks / fs"),
        Quantity("frame_period_s", "frame period", frame_period_s(cfg), "s", "bench.frame_interval_s or duration"),
        Quantity("adc_data_rate_bps", f"ADC sample data ({adc_link} link)", adc_data_rate_bps(cfg), "B/s",
                 "4 B/sample x n_samples / frame period"),
        Quantity("adc_wire_rate_bps", "ADC stream with framing", adc_wire_rate_bps(cfg), "B/s",
                 f"blocks of {cfg.timing.block_samples} samples, COBS"),
        Quantity("adc_link_capacity_bps", "ADC link capacity", adc_link_capacity(cfg).bytes_per_s, "B/s",
                 adc_link_capacity(cfg).how),
        Quantity("adc_link_load", "ADC link load", adc_link_load(cfg), "load", "sample data / link capacity"),
    ]
    host = host_load(cfg)
    rows.append(Quantity("host_load", "host load (one core)", host.load, "load", f"per frame {host.how} / period"))
    bus = can_bus_load(cfg)
    c = cfg.output.can
    rows.append(Quantity("can_bus_load", "CAN output bus load (worst)", None if bus is None else bus[0], "load",
                         "output.can.enabled = false" if bus is None else
                         f"{bus[1]} objects max, worst-case stuffed frames / ({c.bitrate} bit/s x max(period, min_cycle_s))"))
    return rows


def warnings(quantities: list[Quantity], *, paced: bool = True) -> list[str]:
    """What cannot keep up: a link, host or CAN load above 1 (from :func:`derive`).

    ``paced = False`` (an unpaced mock run, ``mock.realtime = false``: the boards wait for
    the host) leaves the link and host loads out; nothing is lost for them there.
    """
    what = {"adc_link_load": "the ADC's link cannot carry the sample data: the board will drop samples",
            "host_load": "the host cannot keep up with the frame rate (estimated): frames will be lost",
            "can_bus_load": "not even the object-list status message fits output.can.max_bus_load"}
    if not paced:
        what = {k: v for k, v in what.items() if k == "can_bus_load"}
    return [f"WARNING: {q.label} {q.shown()} > 1: {what[q.key]}" for q in quantities
            if q.key in what and q.value is not None and q.value > 1.0]


def is_paced(cfg: BenchConfig) -> bool:
    """Whether frames come at the sample clock's pace (hardware, or a real-time mock)."""
    return not (cfg.bench.is_mock and not cfg.mock.realtime)


def adc_link_capacity(cfg: BenchConfig):
    """What the ADC's link carries (:func:`hil.config.rates.link_capacity`; a mock bench in its
    own process serves every board on loopback TCP)."""
    from hil.config.rates import adc_link, link_capacity

    return link_capacity(adc_link(cfg), mock=cfg.bench.is_mock)


def format_derived(quantities: list[Quantity], *, prefix: str = "", paced: bool = True) -> str:
    """Text lines of :func:`derive` and its :func:`warnings`, each prefixed (``"# "`` keeps
    ``hil config show`` valid TOML)."""
    return "\n".join([prefix + q.line() for q in quantities] + [prefix + w for w in warnings(quantities, paced=paced)])
