"""FMCW sawtooth: up-chirps as a staircase of one frequency step per tick.

Waveform: :class:`FmcwSawtooth`. Processing (:class:`FmcwPlan`): per-chirp range FFT,
non-coherent integration over chirps, CFAR, sub-bin interpolation
(:class:`hil.processing.ProcessingPlan`); then, at each detected peak, a Doppler FFT over
the chirps of each element (velocity modulo the per-element span, unfolded with the range
walk across the frame) and the range corrected for range-Doppler coupling
(docs/methods.md, "fmcw_sawtooth").
"""
from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from hil.errors import ConfigError
from hil.methods import register_method
from hil.processing.ml import MlRefinedPlan, plan_refiner
from hil.processing import ProcessingPlan, make_targets
from hil.processing.doppler import DopplerPlan, peak_offset, unfold
from hil.schedule.types import TickPlan
from hil.schedule.waveforms import Waveform, register_waveform, repeat_period

__all__ = ["FmcwSawtooth", "FmcwPlan"]

# A target with another peaking within this many resolution bins has its fold checked
# with the neighbour subtracted (its leakage biases the range walk).
_CLOSE_BINS = 6.0
# Folds either side of the range walk's tried by likelihood for such a target.
_FOLDS = 4


@register_waveform
@dataclasses.dataclass(frozen=True)
class FmcwSawtooth(Waveform):
    """Sawtooth FMCW: up-chirps as a staircase of one frequency step per tick.

    Each chirp is ``flyback_ticks`` gated-off ticks at ``f_start_hz`` (the VCO returns
    from the previous chirp's top and settles; the element switch settles too), then
    ``samples_per_chirp`` gated ticks at ``f_start_hz + n * bandwidth_hz /
    samples_per_chirp``. The ``N`` steps of ``B / N`` span the bandwidth ``B``, so the
    range bin is ``c / (2 B)``.

    Parameters
    ----------
    f_start_hz : float
        Frequency of the first sample of a chirp, Hz.
    bandwidth_hz : float
        Swept bandwidth, Hz (> 0; up-chirp).
    samples_per_chirp : int
        Samples (gated ticks) per chirp, >= 2.
    chirps : int
        Chirps per frame, >= 1.
    flyback_ticks : int, optional
        Gated-off ticks at each chirp start. Default 4.
    elements : sequence of int, optional
        Receive elements selected in turn, one per chirp. Default ``(0,)``.
    element_per : {"chirp"}, optional
        What an element is held for. Only ``"chirp"`` so far.
    """

    kind: ClassVar[str] = "fmcw_sawtooth"
    code_rounding: ClassVar[str] = "dither"  # no periodic DAC error, so no DAC ghost targets

    f_start_hz: float
    bandwidth_hz: float
    samples_per_chirp: int
    chirps: int
    flyback_ticks: int = 4
    elements: tuple[int, ...] = (0,)
    element_per: str = "chirp"

    def __post_init__(self) -> None:
        self._float("f_start_hz", positive=True)
        self._float("bandwidth_hz", positive=True)
        self._int("samples_per_chirp", 2)
        self._int("chirps", 1)
        self._int("flyback_ticks", 0)
        self._elements()
        self._choice("element_per", ("chirp",))

    def tick_plan(self) -> TickPlan:
        """Per-tick plan of one frame (see the class docstring for the layout)."""

        def chirp() -> dict[str, np.ndarray]:
            n_fly, n = self.flyback_ticks, self.samples_per_chirp
            index = np.concatenate([np.full(n_fly, -1), np.arange(n)]).astype(np.int32)
            step_hz = self.bandwidth_hz / n
            return {
                "freq_hz": self.f_start_hz + np.maximum(index, 0) * step_hz,
                "gate": index >= 0,
                "ramp": np.ones(index.size, dtype=np.int8),
                "index_in_chirp": index,
            }

        return repeat_period(chirp, self.chirps, self.elements)


class FmcwPlan(MlRefinedPlan, ProcessingPlan):
    """Range, radial velocity and coupling-corrected range of a sawtooth FMCW frame.

    Parameters are those of :class:`~hil.processing.ProcessingPlan`; the Doppler FFT uses
    the same window (4x zero padded).

    Notes
    -----
    The beat of a target at range ``R`` moving at ``v`` is ``f_b = S 2 R / c + 2 v f_c / c``
    (``S`` chirp slope), so the range FFT reads ``R + v f_c / S``; that term is removed
    once ``v`` is known. The velocity comes from the slow-time phase of the peak's range
    bin over one element's chirps (span ``c / (2 f_c PRI)``, PRI = chirp period times the
    number of elements cycled); the fold is chosen by the range walk between the first and
    the second half of the frame's chirps (``dR / dt``), which needs ``sigma_R`` well below
    ``span * T_frame / 4``. With one chirp per element the velocity is NaN.
    """

    def __init__(self, schedule, **options) -> None:
        super().__init__(schedule, **options)
        rp = self.range_plan
        first = rp.index_map[:, 0]
        t_chirp = schedule.t_s[first]
        elements = np.unique(rp.chirp_element)
        rows = [np.flatnonzero(rp.chirp_element == e) for e in elements]
        n_per = min(r.size for r in rows)
        self._rows = np.stack([r[:n_per] for r in rows])  # (n_elements, n_per) chirp indices
        self.doppler: DopplerPlan | None = None
        if n_per >= 2:
            pri = np.diff(t_chirp[self._rows], axis=1)
            if np.allclose(pri, pri.flat[0], rtol=1e-9, atol=0.0):
                # A few chirps: the window may leave too little to interpolate; boxcar then.
                for window in ((rp.window_name, "boxcar") if n_per >= 4 else ("boxcar",)):
                    try:
                        self.doppler = DopplerPlan(n_per, float(pri.flat[0]), rp.center_freq_hz, window=window)
                        break
                    except ConfigError:
                        continue
        half = rp.n_chirps // 2
        self._halves = (slice(0, half), slice(half, 2 * half))
        self._walk_dt = float(t_chirp[half:2 * half].mean() - t_chirp[:half].mean()) if half else float("nan")
        self.coupling_s = rp.center_freq_hz / rp.slope_hz_per_s  # R_apparent - R = v * coupling_s
        # ML refinement over each element's chirps coherently (their slow-time phase is the velocity).
        self.ml = plan_refiner(schedule, rp, coherent="element" if self.doppler is not None else "chirp",
                               with_rate=self.doppler is not None)

    def detected_rows(self, spectra: np.ndarray, power: np.ndarray, found: list,
                      first_index: int) -> list[np.ndarray]:
        """The frames' detections with ``velocity_mps`` and the coupling-corrected range
        (one Doppler stage over every peak of the batch; see :meth:`ProcessingPlan.detected_rows`)."""
        sizes = [f.bin.size for f in found]
        bins = np.concatenate([np.asarray(f.bin, dtype=np.intp) for f in found]) if found else np.zeros(0, np.intp)
        velocity = self._velocity(spectra, np.repeat(np.arange(len(found)), sizes), bins)
        out, stop = [], 0
        for k, f in enumerate(found):
            v = velocity[stop:stop + sizes[k]]
            stop += sizes[k]
            range_m = f.range_m - np.nan_to_num(v) * self.coupling_s
            out.append(make_targets(first_index + k, range_m, f.power_db, velocity_mps=v))
        return out


    def refine(self, iq: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """ML refinement of the frame's rows, then the fold of targets with a close neighbour
        checked on the residual (see :meth:`refine_batch`)."""
        return self.refine_batch(np.asarray(iq)[None, :], [rows])[0]

    def refine_batch(self, iq: np.ndarray, rows: list[np.ndarray]) -> list[np.ndarray]:
        """ML refinement of a batch's rows; then each target with a neighbour within
        ``_CLOSE_BINS`` resolution bins has its velocity's fold chosen again, by the range
        walk of the residual with the other targets' fits subtracted (a neighbour's leakage
        biases the walk by a fold and more), and is refined again if it changed."""
        rows = self.ml.refine_rows_batch(iq, rows)
        if self.doppler is None or not np.isfinite(self._walk_dt):
            return rows
        for k, r in enumerate(rows):
            if r.size > 1:
                self._refold_close(np.asarray(iq[k]), r)
        return rows

    def _refold_close(self, x: np.ndarray, rows: np.ndarray) -> None:
        """:meth:`refine_batch`'s fold check on one frame's rows, in place.

        Each target with a neighbour within ``_CLOSE_BINS`` is read on the residual (the
        others' joint fits subtracted): the folds ``v + m span`` (``m`` within
        ``+-_FOLDS`` of the range walk's, and the current one), each refined there from the
        same peak (range ``- m span f_c / S``), and the one of the largest likelihood (the
        matched energy over each element's chirps) kept. The folds differ only in the range
        walk over the frame (``span T_frame``, ~0.05 bin) and its beat across the chirp
        band; the walk read from two half-frame peaks is biased by a neighbour's leakage by a
        fold and more, the likelihood with the neighbour's fit removed is not, but its margin
        between folds is small (~0.07 % of the target's matched energy per fold, measured at
        the truth of two scenes), so a weak target's fold stays noise-limited.
        """
        rp = self.range_plan
        v = np.nan_to_num(rows["velocity_mps"])
        apparent = rows["range_m"] + v * self.coupling_s  # where each peaks in the range FFT
        gap = np.abs(apparent[:, None] - apparent[None, :]) + np.diag(np.full(rows.size, np.inf))
        close = np.flatnonzero(gap.min(axis=1) < _CLOSE_BINS * rp.bin_m * rp.zero_pad)
        changed = False
        span = self.doppler.span_mps
        for i in close:
            others = np.arange(rows.size) != i
            residual = (x - self.ml.fitted(x, rows["range_m"][others], v[others])).astype(np.complex64)
            b = np.array([int(round(apparent[i] / rp.bin_m)) % rp.n_fft])
            v_walk = self._velocity(rp.spectrum(residual)[None], np.zeros(1, dtype=np.intp), b)[0]
            walk = np.round((v_walk - v[i]) / span) if np.isfinite(v_walk) else 0.0
            folds = np.unique(np.concatenate([[0.0], walk + np.arange(-_FOLDS, _FOLDS + 1)]))
            r0 = rows["range_m"][i] - folds * span * self.coupling_s
            v0 = v[i] + folds * span
            r_f, v_f = self.ml.refine_batch(np.broadcast_to(residual, (folds.size, residual.size)), r0,
                                            np.arange(folds.size), v0)
            sums = self.ml.group_sums(residual, r_f, v_f)
            best = int(np.argmax(np.sum(np.abs(sums) ** 2, axis=1)))
            if folds[best] != 0:
                rows["velocity_mps"][i] = v_f[best]
                rows["range_m"][i] = r_f[best]
                changed = True
        if changed:
            self.ml.refine_rows(x, rows)

    def _velocity(self, spectra: np.ndarray, frame: np.ndarray, bins: np.ndarray) -> np.ndarray:
        """Velocity of each peak (``frame``: its row of ``spectra``, ``bins``: its range bin)."""
        if self.doppler is None or bins.size == 0:
            return np.full(bins.size, np.nan)
        # One gather of the 5 bins around each peak on every chirp; all else works on it.
        cols = (bins[:, None] + np.arange(-2, 3)) % self.range_plan.n_fft
        near = np.ascontiguousarray(np.moveaxis(spectra[frame[:, None], :, cols], 2, 0))  # (chirps, peaks, 5)
        v_alias = self.doppler.velocity(near[self._rows, :, 2].transpose(2, 0, 1))
        if not np.isfinite(self._walk_dt):
            return v_alias
        near_power = near.real.astype(np.float64) ** 2 + near.imag.astype(np.float64) ** 2
        ranges = []
        for h in self._halves:  # each half's own peak near the frame's: a fast target crosses bins
            p5 = near_power[h].mean(axis=0)
            k = 1 + np.argmax(p5[:, 1:4], axis=1)
            around = np.take_along_axis(p5, k[:, None] + np.array([-1, 0, 1]), axis=1)
            delta, _ = peak_offset(self.range_plan.kernel, around)
            ranges.append((bins + k - 2 + delta) * self.range_plan.bin_m)
        v_walk = (ranges[1] - ranges[0]) / self._walk_dt
        return unfold(v_alias, v_walk, self.doppler.span_mps)


register_method(FmcwSawtooth, FmcwPlan)
