"""Two stepped FFT periods: rate from the peak-frequency difference (US 8,232,914, third
embodiment, FIG. 8, Eqs. 10-15).

Waveform: :class:`TwoPeriod` — pairs of identical stepped sweeps T1, T2 back to back
(``phase`` label 0 and 1). Processing (:class:`TwoPeriodPlan`): range FFT of every period,
detection on the integrated power, then at each peak the sub-bin peak of each period
``fp1``, ``fp2``; ``Rate = c dfp / (2 n df)`` (Eq. 14: the range moved by ``Rate T``
between the periods) and the range corrected for the Doppler part of ``fp`` (Eq. 15).
"""
from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from hil.errors import ConfigError
from hil.methods import register_method
from hil.processing import ProcessingPlan, make_targets
from hil.processing.doppler import coupling_s
from hil.constants import C
from hil.processing.ml import plan_refiner
from hil.processing.residual import search_residual
from hil.processing.spurs import explained_peaks, motion_spur_spectrum
from hil.processing.twolook import look_positions, solve_looks
from hil.schedule.types import TickPlan
from hil.schedule.waveforms import Waveform, register_waveform

__all__ = ["TwoPeriod", "TwoLookPlan"]

# A target with another reading within this many resolution bins is read again with the
# other's fit subtracted (its leakage biases the readings, hence the rate).
_CLOSE_BINS = 6.0


@register_waveform
@dataclasses.dataclass(frozen=True)
class TwoPeriod(Waveform):
    """Pairs of stepped sweeps (FFT periods T1, T2), one step per sample.

    Each period: ``flyback_ticks`` blank ticks at the first step, then per step
    ``settle_ticks`` blank ticks and one sample at ``f_start_hz + k step_hz``. Period ``2j``
    is labelled ``phase = 0`` (T1), ``2j + 1`` ``phase = 1`` (T2).

    Parameters
    ----------
    f_start_hz, step_hz, steps, settle_ticks, flyback_ticks :
        As for ``stepped`` (``flyback_ticks`` default 1).
    pairs : int, optional
        (T1, T2) pairs per frame. Default 1.
    element : int, optional
        Receive element. Default 0.
    """

    kind: ClassVar[str] = "two_period"
    code_rounding: ClassVar[str] = "dither"  # no periodic DAC error, so no DAC ghost targets

    f_start_hz: float
    step_hz: float
    steps: int
    pairs: int = 1
    settle_ticks: int = 0
    flyback_ticks: int = 1
    element: int = 0

    def __post_init__(self) -> None:
        self._float("f_start_hz", positive=True)
        self._float("step_hz", nonzero=True)
        self._int("steps", 2)
        self._int("pairs", 1)
        self._int("settle_ticks", 0)
        self._int("flyback_ticks", 0)
        self._int("element", 0, 255)

    def tick_plan(self) -> TickPlan:
        """Per-tick plan of one frame (see the class docstring)."""
        per_step = self.settle_ticks + 1
        step = np.concatenate([np.zeros(self.flyback_ticks, dtype=np.int64), np.repeat(np.arange(self.steps), per_step)])
        gate = np.concatenate([np.zeros(self.flyback_ticks, dtype=bool),
                               np.tile(np.arange(per_step) == per_step - 1, self.steps)])
        n_periods = 2 * self.pairs
        ticks = step.size
        return TickPlan(
            freq_hz=np.tile(self.f_start_hz + step * self.step_hz, n_periods),
            element=np.full(ticks * n_periods, self.element, dtype=np.uint8),
            gate=np.tile(gate, n_periods),
            phase=np.repeat(np.arange(n_periods) % 2, ticks).astype(np.uint8),
            chirp=np.repeat(np.arange(n_periods), ticks).astype(np.int32),
            ramp=np.zeros(ticks * n_periods, dtype=np.int8),
            index_in_chirp=np.tile(np.where(gate, step, -1), n_periods).astype(np.int32),
        )


class TwoLookPlan(ProcessingPlan):
    """Range and rate from the peak of every period (:mod:`hil.processing.twolook`).

    Period ``p`` reads ``R_p = R + v c_p`` with ``c_p = f_c (dt/dk)_p / df + (t_p - t_mid)``
    (coupling of its step-time order plus its mean time from the frame's mean sample
    time); ``R`` and ``v`` are the least-squares solution, which for one (T1, T2) pair is
    Eqs. 14-15 exactly and for more pairs averages them. Range is reported at the frame's
    mean sample time. A reading wraps at the axis' span ``c / (2 df)`` (an approaching
    target near the radar reads at the far end), so the reading's fold is the one that puts
    the solved range on the axis, and ``min_range_m`` / ``max_range_m`` apply to the solved
    range, not to the reading.

    Raises
    ------
    ConfigError
        If all periods read range and rate alike (spread of ``c_p`` below 1e-6 s: no rate
        can be separated), naming ``key``.
    """

    def __init__(self, schedule, *, key: str = "waveform", **options) -> None:
        self.min_range_m = float(options.pop("min_range_m", 0.0))
        upper = options.pop("max_range_m", None)
        self.max_range_m = np.inf if upper is None else float(upper)
        super().__init__(schedule, **options)
        rp = self.range_plan
        self.span_m = rp.n_fft * rp.bin_m
        t_mid = float(schedule.t_s.mean())
        t = schedule.t_s[rp.index_map]  # (periods, steps): instant of each FFT input
        self._t_order = t[0]
        self._f_order = schedule.freq_hz[rp.index_map[0]]
        self.coefficients_s = np.array([coupling_s(row, rp.center_freq_hz, rp.step_hz) + row.mean() - t_mid
                                        for row in t])
        if np.ptp(self.coefficients_s) < 1e-6:
            raise ConfigError(f"{key}: the periods read range and rate alike (coefficients "
                              f"{self.coefficients_s.tolist()!r} s); no rate can be separated")
        # Period by period: the phase between periods folds the rate far below its spread here.
        # Joint amplitudes: two targets may share a reading in one period (fmcw_pattern).
        self.ml = plan_refiner(schedule, rp, coherent="chirp", with_rate=True, joint_amplitudes=True)

    def process(self, iq, frame_index: int) -> np.ndarray:
        """Process one frame: targets with ``range_m`` and ``velocity_mps``.

        Detected, solved and refined; targets next to another read again
        (:meth:`_restart_close`); then the residual (all fits subtracted) searched once for
        targets the others' main lobes hid (:func:`hil.processing.residual.new_targets`), and
        the frame refined again with them.
        """
        x = np.asarray(iq)
        rows = self.ml.refine_rows(x, self._detect(x, frame_index))
        if rows.size > 1:
            self._restart_close(x, rows)
        return self._limit(search_residual(self, x, rows, frame_index))

    def _detect(self, iq, frame_index: int) -> np.ndarray:
        """Detection, the readings solved, the motion-sidelobe screen: rows before refinement."""
        rp = self.range_plan
        spectrum, power, found = self._range_stage(iq, frame_index)
        if found.bin.size == 0:
            return make_targets(int(frame_index), found.range_m, found.power_db, velocity_mps=found.range_m)
        cols = (found.bin[:, None] + np.arange(-2, 3)) % rp.n_fft
        near = spectrum[:, cols]  # (periods, peaks, 5)
        near_power = near.real.astype(np.float64) ** 2 + near.imag.astype(np.float64) ** 2
        readings = (found.bin + look_positions(near_power, rp.kernel)) * rp.bin_m
        range_m, velocity = solve_looks(readings, self.coefficients_s)
        range_m = np.where(range_m >= self.span_m, range_m - self.span_m, range_m)  # the reading's fold below 0
        if found.bin.size > 1:  # a fast target's quadratic Doppler phase raises its near sidelobes
            f_d = 2.0 * velocity * rp.center_freq_hz / C
            response = motion_spur_spectrum(self._t_order, f_d, rp.window, rp.n_fft, freq_hz=self._f_order,
                                            spread=max(1, int(round(rp.zero_pad))))
            keep = explained_peaks(found.bin + found.delta, power[found.bin], 10.0 ** (found.power_db / 10.0),
                                   response)
            range_m, velocity, found = range_m[keep], velocity[keep], type(found)(*(a[keep] for a in found))
        return make_targets(int(frame_index), range_m, found.power_db, velocity_mps=velocity)

    def _restart_close(self, x: np.ndarray, rows: np.ndarray, skip: np.ndarray | None = None) -> None:
        """Targets with a neighbour within ``_CLOSE_BINS`` in some period (``skip``: those
        not to touch): readings again with the others' fits subtracted, and all refined
        again from there (in place).

        A neighbour's leakage biases a weak target's readings in every period alike but not
        equally, and the rate is their difference over one period: started 1.4 m/s off, the
        refinement stays on the likelihood's ridge ``R + v c`` short of the maximum.
        """
        rp = self.range_plan
        # Each target's reading in each period, R + v c_p (unwrapped: it may lie below 0).
        reading = rows["range_m"][None, :] + rows["velocity_mps"][None, :] * self.coefficients_s[:, None]
        gap = np.abs(reading[:, :, None] - reading[:, None, :]).min(axis=0) + np.diag(np.full(rows.size, np.inf))
        close = gap.min(axis=1) < _CLOSE_BINS * rp.bin_m * rp.zero_pad
        close = np.flatnonzero(close if skip is None else close & ~skip)
        periods = np.arange(self.coefficients_s.size)
        for i in close:
            others = np.arange(rows.size) != i
            residual = x - self.ml.fitted(x, rows["range_m"][others], rows["velocity_mps"][others])
            spectrum = rp.spectrum(residual.astype(np.complex64))
            b = np.round(reading[:, i] / rp.bin_m).astype(np.int64)  # (periods,)
            near = spectrum[periods[:, None], (b[:, None] + np.arange(-2, 3)) % rp.n_fft]
            near_power = near.real.astype(np.float64) ** 2 + near.imag.astype(np.float64) ** 2
            readings = (b + look_positions(near_power, rp.kernel)) * rp.bin_m
            r_i, v_i = solve_looks(readings[:, None], self.coefficients_s)
            rows["range_m"][i], rows["velocity_mps"][i] = r_i[0], v_i[0]
        if close.size:
            self.ml.refine_rows(x, rows)

    def _limit(self, rows: np.ndarray) -> np.ndarray:
        """Rows with a solved range within [min_range_m, max_range_m], range ascending."""
        rows = rows[(rows["range_m"] >= self.min_range_m) & (rows["range_m"] <= self.max_range_m)]
        return rows[np.argsort(rows["range_m"], kind="stable")]


register_method(TwoPeriod, TwoLookPlan)
