"""Switched-array radar of US 7,928,897 B2: velocity and true azimuth from two switching phases.

Waveform: :class:`TwoPhaseSwitched` (kind ``"two_phase"``; claims 1-2, 10, FIG. 2). The
embodiments are fields of this one kind, not separate kinds: unequal spacing (``slots``,
claims 7/16, FIG. 12), virtual spacing (``virtual_spacing_m``, claims 9/15), the spectrum
(``spectrum``), the high-speed mode (``high_speed``, FIG. 7). Processing:
:class:`hil.methods.two_phase_plan.TwoPhasePlan` (range from the up and down beats, per
phase directional spectra, Eq. 1 velocity, Eq. 12 true azimuth). Design rules (Eqs. 9, 14,
17) are refused in :meth:`TwoPhaseSwitched.check_bench`. Equations: ``docs/methods.md``,
"Switched-array radar (US 7,928,897 B2)".
"""
from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import numpy as np

from hil.constants import C
from hil.methods import register_method
from hil.processing.angle import SPECTRA
from hil.schedule.types import TickPlan
from hil.schedule.waveforms import Waveform, register_waveform

__all__ = ["TwoPhaseSwitched", "SHAPES"]

SHAPES = ("triangle", "sawtooth", "sawtooth_pair", "triangle_gap")
"""Modulated-section shapes: ``"triangle"`` = an up ramp then a down ramp (FIG. 2);
``"sawtooth"`` = an up ramp only (FIG. 14); ``"sawtooth_pair"`` = two up ramps per
transmission cycle, the first of phase 1, the second of phase 2 after a gap growing by
``dt`` from cycle to cycle (FIG. 16); ``"triangle_gap"`` = an up ramp (phase 1), an
unmodulated gap at the top growing by ``dt`` from cycle to cycle, a down ramp (phase 2)
(FIG. 17)."""

_KMH = 1.0 / 3.6


@register_waveform
@dataclasses.dataclass(frozen=True)
class TwoPhaseSwitched(Waveform):
    """Two measurement phases of element switching at intervals ``T1`` and ``T2 = T1 + dt``.

    A frame is phase 1 then phase 2 (FIG. 16's ``"sawtooth_pair"``: interleaved, see
    ``shape``). Each phase repeats the switching pattern ``cycles``
    times; pattern entry ``i`` (element ``elements[i]``) gets one *modulated section*
    starting ``slots[i] * T`` after its cycle start (``T = T1`` in phase 1, ``T2`` in phase
    2; a cycle lasts ``(slots[-1] + 1) * T``). The element is switched at the section
    start; the section is ``settle_ticks`` gated-off ticks at ``f_start_hz`` (switch and VCO
    settle), an up ramp of ``samples_per_ramp`` gated ticks ``f_start + n B / N`` and a
    down ramp ``f_start + (N - n) B / N``; the rest of the slot is unmodulated (gated off at
    ``f_start_hz``). Labels: ``phase`` 1/2, ``ramp`` +1/-1, ``element``, ``chirp`` (one per
    ramp, counting from 0), ``index_in_chirp`` 0..N-1.

    Parameters
    ----------
    f_start_hz, bandwidth_hz : float
        Bottom of the triangle and swept bandwidth, Hz.
    samples_per_ramp : int
        Gated ticks per ramp ``N`` (>= 2).
    interval_ticks : int
        ``T1`` in ticks of the sample clock.
    delta_ticks : int
        ``dt = T2 - T1`` in ticks (>= 1).
    element_spacing_m : float
        ``d``: the element spacing, or the greatest common divisor of unequal spacings, m.
    elements : sequence of int
        Switching pattern (distinct elements, ascending position). Default 0..4.
    slots : sequence of int
        Offsets of the pattern entries in units of ``T`` (``slots[0] = 0``, increasing).
        ``()`` = ``0, 1, 2, ...`` (equal spacing). For unequal spacing the offsets follow
        the positions, ``x_i - x_0 = slots[i] d`` (3rd embodiment, FIG. 12).
    cycles : int
        Pattern repetitions per phase (snapshots of the covariance). Default 1.
    settle_ticks : int
        Gated-off ticks at each section start. Default 4.
    shape : {"triangle", "sawtooth", "sawtooth_pair"}
        Modulated-section shape: up and down ramp (FIG. 2), or up ramp only (FIG. 14; the
        range is then the up beat corrected with the Doppler of Eq. 1), or two up ramps per
        transmission cycle (FIG. 16): entry ``i``'s first ramp (phase 1) at ``slots[i] T1``,
        its second (phase 2) ``settle_ticks`` after the first ends plus ``slots[i] dt``, so
        the second ramps follow each other at ``T1 + dt``; the frame holds one run of
        ``cycles`` transmission cycles, not two phases one after the other. Or
        ``"triangle_gap"`` (FIG. 17): the same timing with the up ramp as phase 1 and a
        down ramp as phase 2, the gap held at the top frequency.
    v_min_mps, v_max_mps : float
        Velocity range of the targets, m/s (default -40 .. +100 km/h).
    azimuth_min_deg, azimuth_max_deg : float
        Detection azimuth range, degrees (default -20 .. +20).
    spectrum : {"capon", "beamformer"}
        Directional spectrum. Default ``"capon"``.
    diagonal_loading : float
        Capon/Beamformer covariance loading, fraction of ``tr R / M``. Default 0.01.
    grid_points : int
        Spectrum grid points over the search range (refined around peaks). Default 128.
    virtual_spacing_m : float
        ``d'`` for the spectra when ``d < lambda / 2`` (claims 9, 15); 0 = the real ``d``.
    max_peaks : int
        Spectrum peaks per phase and range cell paired into targets (5th embodiment). Default 3.
    search_limit_deg : float
        Bound of the spectrum search, degrees of the computing array; 0 (default) =
        ``theta_cal = asin(lambda / (2 d_calc))`` (Eq. 17); larger values are refused.
    dynamic_range_db : float
        Range detections more than this below the frame's strongest are dropped (the
        chain's spur-free dynamic range: DAC frequency steps and the ADC leave spurs
        45-60 dB below a target on the mock bench); 0 = keep all. Default 40.
    high_speed : int
        High-speed mode (FIG. 7): switch only the first ``high_speed`` pattern entries; 0
        (default) = normal mode, all entries.
    table_delta_ticks : sequence of int
        Variable dt (claims 4, 12): the ``dt`` of every schedule preloaded on the boards
        as a table of its own, ticks, increasing, ``delta_ticks`` (the run's first, Eq. 9
        for ``[v_min, v_max]``) among them; smaller ones narrow an ambiguous pairing,
        larger ones serve tracked targets (:mod:`hil.methods.two_phase_variable`). Every
        table is padded to the longest (gate closed), so frames keep one interval.
        ``()`` (default) = one table, fixed ``dt``.
    max_accel_mps2, max_decel_mps2 : float
        ``alpha`` and ``beta`` of Eq. 9's second form (defaults 5 and 10 m/s^2).
    """

    kind: ClassVar[str] = "two_phase"

    f_start_hz: float
    bandwidth_hz: float
    samples_per_ramp: int
    interval_ticks: int
    delta_ticks: int
    element_spacing_m: float
    elements: tuple[int, ...] = (0, 1, 2, 3, 4)
    slots: tuple[int, ...] = ()
    cycles: int = 1
    settle_ticks: int = 4
    shape: str = "triangle"
    v_min_mps: float = -40.0 * _KMH
    v_max_mps: float = 100.0 * _KMH
    azimuth_min_deg: float = -20.0
    azimuth_max_deg: float = 20.0
    spectrum: str = "capon"
    diagonal_loading: float = 0.01
    grid_points: int = 128
    virtual_spacing_m: float = 0.0
    max_peaks: int = 3
    search_limit_deg: float = 0.0
    dynamic_range_db: float = 40.0
    high_speed: int = 0
    table_delta_ticks: tuple[int, ...] = ()
    max_accel_mps2: float = 5.0
    max_decel_mps2: float = 10.0

    def __post_init__(self) -> None:
        self._float("f_start_hz", positive=True)
        self._float("bandwidth_hz", positive=True)
        self._int("samples_per_ramp", 2)
        self._int("interval_ticks", 1)
        self._int("delta_ticks", 1)
        self._float("element_spacing_m", positive=True)
        self._elements()
        if len(set(self.elements)) != len(self.elements) or len(self.elements) < 2:
            raise self._fail("elements", list(self.elements), "must list at least two distinct elements")
        self._slots()
        self._int("cycles", 1)
        self._int("settle_ticks", 1)
        self._choice("shape", SHAPES)
        for name in ("v_min_mps", "v_max_mps", "azimuth_min_deg", "azimuth_max_deg"):
            self._float(name)
        if not self.v_min_mps < self.v_max_mps:
            raise self._fail("v_max_mps", self.v_max_mps, f"must exceed waveform.v_min_mps = {self.v_min_mps!r}")
        if not -90.0 < self.azimuth_min_deg < self.azimuth_max_deg < 90.0:
            raise self._fail("azimuth_max_deg", self.azimuth_max_deg,
                             f"needs -90 < azimuth_min_deg ({self.azimuth_min_deg!r}) < azimuth_max_deg < 90")
        self._choice("spectrum", SPECTRA)
        self._float("diagonal_loading")
        if not self.diagonal_loading >= 0.0:
            raise self._fail("diagonal_loading", self.diagonal_loading, "must be >= 0")
        self._int("grid_points", 16)
        self._float("virtual_spacing_m")
        if self.virtual_spacing_m < 0.0:
            raise self._fail("virtual_spacing_m", self.virtual_spacing_m, "must be >= 0 (0: none)")
        self._int("max_peaks", 1)
        self._float("search_limit_deg")
        if not 0.0 <= self.search_limit_deg < 90.0:
            raise self._fail("search_limit_deg", self.search_limit_deg, "must be in [0, 90) (0: theta_cal)")
        self._float("dynamic_range_db")
        if self.dynamic_range_db < 0.0:
            raise self._fail("dynamic_range_db", self.dynamic_range_db, "must be >= 0 (0: keep all)")
        self._int("high_speed", 0, len(self.elements))
        if self.high_speed == 1:
            raise self._fail("high_speed", 1, "needs at least 2 elements (0 = normal mode, all)")
        self._tables()
        used = self.active_slots
        gap = int(np.diff(used).min())
        section = self.section_ticks
        if section > gap * self.interval_ticks:
            raise self._fail("interval_ticks", self.interval_ticks,
                             f"the modulated section (settle_ticks + {self.ramps_per_section} samples_per_ramp = "
                             f"{section} ticks) must fit in the shortest switching interval ({gap} x interval_ticks)")

    def _slots(self) -> None:
        if not self.slots:
            object.__setattr__(self, "slots", tuple(range(len(self.elements))))
        value = self.slots
        ok = isinstance(value, (tuple, list)) and len(value) == len(self.elements) and all(
            isinstance(s, (int, np.integer)) and not isinstance(s, bool) for s in value)
        if not ok or value[0] != 0 or any(b <= a for a, b in zip(value, value[1:])):
            raise self._fail("slots", list(value) if isinstance(value, (tuple, list)) else value,
                             f"must be {len(self.elements)} increasing integers from 0 (one per waveform.elements)")
        object.__setattr__(self, "slots", tuple(int(s) for s in value))

    def _tables(self) -> None:
        value = self.table_delta_ticks
        items = tuple(value) if isinstance(value, (tuple, list)) else None
        if items is None or any(isinstance(v, bool) or not isinstance(v, (int, np.integer)) for v in items) or any(
                v < 1 for v in items) or any(b <= a for a, b in zip(items, items[1:])):
            raise self._fail("table_delta_ticks", value, "must be increasing integers >= 1 (ticks), or [] for one table")
        if items and self.delta_ticks not in items:
            raise self._fail("table_delta_ticks", list(items),
                             f"must include waveform.delta_ticks = {self.delta_ticks} (the run's first table)")
        object.__setattr__(self, "table_delta_ticks", tuple(int(v) for v in items))
        for name in ("max_accel_mps2", "max_decel_mps2"):
            self._float(name)
            if getattr(self, name) < 0:
                raise self._fail(name, getattr(self, name), "must be >= 0")
        if self.max_accel_mps2 + self.max_decel_mps2 <= 0:
            raise self._fail("max_decel_mps2", self.max_decel_mps2, "max_accel_mps2 + max_decel_mps2 must be > 0")

    def table_variants(self) -> tuple[tuple["TwoPhaseSwitched", ...], int]:
        """One waveform per ``table_delta_ticks`` entry (each with that ``delta_ticks``),
        and the index of ``delta_ticks``; ``((self,), 0)`` without variable dt."""
        if not self.table_delta_ticks:
            return (self,), 0
        variants = tuple(dataclasses.replace(self, delta_ticks=dt) for dt in self.table_delta_ticks)
        return variants, self.table_delta_ticks.index(self.delta_ticks)

    # -- derived quantities the processing and the rules use -------------------------
    @property
    def ramps_per_section(self) -> int:
        """Ramps of one phase per pattern entry and cycle: 2 for a triangle, 1 otherwise."""
        return 2 if self.shape == "triangle" else 1

    @property
    def section_ticks(self) -> int:
        """Length of a modulated section, ticks (settle + ramps; FIG. 16: both ramps and the
        largest gap)."""
        if self.shape in ("sawtooth_pair", "triangle_gap"):
            return 2 * (self.settle_ticks + self.samples_per_ramp) + self.active_slots[-1] * self.delta_ticks
        return self.settle_ticks + self.ramps_per_section * self.samples_per_ramp

    @property
    def active_elements(self) -> tuple[int, ...]:
        """Elements switched in this run (all, or the first ``high_speed`` in FIG. 7's mode)."""
        return self.elements[: self.high_speed] if self.high_speed else self.elements

    @property
    def active_slots(self) -> tuple[int, ...]:
        """Slots of :attr:`active_elements`."""
        return self.slots[: len(self.active_elements)]

    @property
    def wavelength_m(self) -> float:
        """``lambda = c / (f_start + B / 2)``, the sweep's centre, m."""
        return C / (self.f_start_hz + 0.5 * self.bandwidth_hz)

    @property
    def calc_spacing_m(self) -> float:
        """Spacing the spectra are computed with: ``d'`` if set, else ``d``."""
        return self.virtual_spacing_m or self.element_spacing_m

    def tick_plan(self) -> TickPlan:
        """Per-tick plan of one frame (see the class docstring)."""
        n, settle = self.samples_per_ramp, self.settle_ticks
        slots = np.asarray(self.active_slots)
        elements = np.asarray(self.active_elements)
        span = int(slots[-1]) + 1
        periods = [self.interval_ticks, self.interval_ticks + self.delta_ticks]
        pair = self.shape in ("sawtooth_pair", "triangle_gap")
        top = self.shape == "triangle_gap"
        if pair:  # one run of transmission cycles at T1 holds both phases (FIG. 16)
            periods = [self.interval_ticks]
        total = sum(self.cycles * span * p for p in periods)
        f0, step = self.f_start_hz, self.bandwidth_hz / n
        freq = np.full(total, f0)
        element = np.zeros(total, dtype=np.int64)
        gate = np.zeros(total, dtype=bool)
        phase = np.zeros(total, dtype=np.int64)
        chirp = np.zeros(total, dtype=np.int64)
        ramp = np.zeros(total, dtype=np.int64)
        index = np.full(total, -1, dtype=np.int64)
        up = f0 + np.arange(n) * step
        down = f0 + (n - np.arange(n)) * step
        start, k = 0, 0
        for p, period in enumerate(periods, start=1):
            for _ in range(self.cycles):
                for slot, elem in zip(slots, elements):
                    s = start + int(slot) * period
                    element[s:] = elem  # switched at the section start, held until the next switch
                    phase[s:] = p
                    chirp[s:] = k
                    a = s + settle
                    freq[a:a + n] = up
                    gate[a:a + n] = True
                    ramp[a:a + n] = 1
                    index[a:a + n] = np.arange(n)
                    if pair:  # the phase-2 ramp, after a gap of settle + slot * dt
                        b = a + n + settle + int(slot) * self.delta_ticks
                        phase[a + n:] = 2
                        chirp[a + n:] = k + 1
                        if top:  # FIG. 17: hold the top, then ramp down
                            freq[a + n:b] = f0 + n * step
                            freq[b:b + n] = down
                            ramp[b:b + n] = -1
                        else:
                            freq[b:b + n] = up
                            ramp[b:b + n] = 1
                        gate[b:b + n] = True
                        index[b:b + n] = np.arange(n)
                        k += 1
                    if self.shape == "triangle":
                        freq[a + n:a + 2 * n] = down
                        gate[a + n:a + 2 * n] = True
                        ramp[a + n:a + 2 * n] = -1
                        chirp[a + n:] = k + 1
                        index[a + n:a + 2 * n] = np.arange(n)
                    k += self.ramps_per_section
                start += span * period
        return TickPlan(freq_hz=freq, element=element, gate=gate, phase=phase, chirp=chirp, ramp=ramp,
                        index_in_chirp=index)

    def check_bench(self, *, positions_m: np.ndarray, sample_rate_hz: float, source: str) -> None:
        """Design rules of US 7,928,897 (Eqs. 9, 14, 17, claims 5-9, 13-17); see :mod:`hil.methods.two_phase_rules`."""
        from hil.methods.two_phase_rules import check_two_phase

        check_two_phase(self, positions_m=positions_m, sample_rate_hz=sample_rate_hz)

    @property
    def speed_span_mps(self) -> float:
        """``|v_max - v_min|``, m/s."""
        return abs(self.v_max_mps - self.v_min_mps)

    def theta_cal_deg(self) -> float:
        """``theta_cal = asin(lambda / (2 d_calc))`` (Eq. 17), degrees (90 if the ratio exceeds 1)."""
        ratio = self.wavelength_m / (2.0 * self.calc_spacing_m)
        return 90.0 if ratio >= 1.0 else math.degrees(math.asin(ratio))

    def search_sine(self) -> float:
        """Half-width of the spectrum search in sine of the computing array (<= 1)."""
        limit = self.search_limit_deg or self.theta_cal_deg()
        return min(math.sin(math.radians(limit)), self.wavelength_m / (2.0 * self.calc_spacing_m), 1.0)


def _plan(schedule, **options):
    from hil.methods.two_phase_plan import TwoPhasePlan

    return TwoPhasePlan(schedule, **options)


register_method(TwoPhaseSwitched, _plan)
