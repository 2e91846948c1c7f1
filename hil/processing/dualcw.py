"""Dual-frequency CW processing of two interleaved stepped sequences (US 8,232,914, fourth
and fifth embodiments, FIG. 9-12, Eqs. 2 and 10).

The schedule holds, per sweep, a lower sequence (``phase`` label 0) and an upper one
(label 1, ``f_dev`` higher, sampled ``dt`` later, tick by tick). Both range spectra peak at
the same bin; their values differ by ``exp(j dphi)``,

    dphi = 2 pi f_dev tau + 2 pi f_D dt = 4 pi f_dev R / c + 4 pi f_up v dt / c,

so the phase reading ``R_phi = c dphi / (4 pi f_dev) = R + v f_up dt / f_dev`` (Eq. 2,
unambiguous over ``c / (2 f_dev)``) and the peak's own reading ``R_b = R + v c_b``
(Eq. 10: the Doppler part of ``fp``; ``c_b`` the sequence's range-Doppler coupling) are two
looks: ``v = (R_b - R_phi) / (c_b - c_phi)``, ``R = R_b - v c_b``
(:func:`hil.processing.twolook.solve_two_looks`). The phase is taken at the peak's bin,
summed over sweeps (``sum X_up conj(X_lo)``); its 2 pi wrap is chosen nearest the peak's
reading. With two or more sweeps the peak's phase from sweep to sweep gives a finer rate
(modulo ``c / (2 f_c PRI)``), unfolded with the two-look rate, and the range is then
``R_b - v c_b``.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from hil.constants import C
from hil.errors import ConfigError
from hil.processing.doppler import DopplerPlan, coupling_s, unfold
from hil.processing.ml import plan_refiner
from hil.processing.residual import search_residual
from hil.processing.spurs import explained_peaks, motion_spur_spectrum
from hil.processing.targets import ProcessingPlan, make_targets
from hil.processing.twolook import look_positions, solve_two_looks
from hil.schedule.types import Schedule

__all__ = ["DualCwPlan"]

_MAX_SPEED_MPS = 100.0  # a reading beyond this is not a target's rate (reported NaN)
# The sweep-to-sweep rate is used only if its folds are at least this far apart: the
# two-look rate that picks the fold has ~0.1-1 m/s noise at the examples' levels.
_MIN_DOPPLER_SPAN_MPS = 3.0


class DualCwPlan(ProcessingPlan):
    """Range from the dual-CW phase, rate from the peak frequency, for interleaved sequences.

    Parameters are those of :class:`~hil.processing.ProcessingPlan`.

    Attributes
    ----------
    f_dev_hz, dt_s : float
        Upper minus lower frequency and sampling instant (from the schedule).
    coefficients_s : tuple of float
        ``(c_b, c_phi)`` of the peak and phase readings.
    ambiguity_m : float
        ``c / (2 f_dev)``.

    Raises
    ------
    ConfigError
        If the schedule lacks the two sequences, they do not pair up sweep by sweep, or
        ``c_b == c_phi`` (no rate can be separated).
    """

    def __init__(self, schedule: Schedule, **options: Any) -> None:
        # The range limits apply to the solved range, not to the peak's reading R + v c_b
        # (an approaching target near the radar reads below min_range_m, or folds).
        self.min_range_m = float(options.pop("min_range_m", 0.0))
        upper = options.pop("max_range_m", None)
        self.max_range_m = np.inf if upper is None else float(upper)
        super().__init__(schedule, **options)
        rp = self.range_plan
        kind = schedule.waveform.get("kind")
        self._lo = np.flatnonzero(rp.chirp_phase == 0)
        self._up = np.flatnonzero(rp.chirp_phase == 1)
        if self._lo.size == 0 or self._lo.size != self._up.size:
            raise ConfigError(f"{kind}: needs as many upper (phase 1) as lower (phase 0) sequences, "
                              f"got {self._up.size} and {self._lo.size}")
        f = schedule.freq_hz[rp.index_map]
        t = schedule.t_s[rp.index_map]
        self.f_dev_hz = float(f[self._up].mean() - f[self._lo].mean())
        self.dt_s = float(t[self._up].mean() - t[self._lo].mean())
        if not self.f_dev_hz > 0:
            raise ConfigError(f"{kind}: the upper sequence is not above the lower one (f_dev {self.f_dev_hz!r} Hz)")
        t_mid = float(schedule.t_s.mean())
        c_b = coupling_s(t[self._lo[0]], rp.center_freq_hz, rp.step_hz) + float(t[self._lo].mean()) - t_mid
        c_phi = float(f[self._up].mean()) * self.dt_s / self.f_dev_hz + float(t[self._lo].mean()) - t_mid
        self.coefficients_s = (c_b, c_phi)
        if abs(c_b - c_phi) < 1e-6:
            raise ConfigError(f"{kind}: the peak and the phase read range and rate alike (c_b = c_phi = "
                              f"{c_b!r} s); change waveform.f_dev_hz")
        self.ambiguity_m = C / (2.0 * self.f_dev_hz)
        # With several sweeps, the peak's phase from sweep to sweep (lower sequences) gives
        # a finer rate, modulo c / (2 f_c PRI); the two-look rate picks the fold.
        self.doppler = None
        first = t[self._lo, 0]
        if self._lo.size >= 2 and np.allclose(np.diff(first), first[1] - first[0], rtol=1e-9, atol=0.0):
            for window in ((rp.window_name, "boxcar") if self._lo.size >= 4 else ("boxcar",)):
                try:
                    self.doppler = DopplerPlan(self._lo.size, float(first[1] - first[0]), rp.center_freq_hz,
                                               window=window)
                    break
                except ConfigError:
                    continue
            if self.doppler is not None and self.doppler.span_mps < _MIN_DOPPLER_SPAN_MPS:
                self.doppler = None  # folds closer than the two-look rate can tell apart
        # Rate error of the two-look solution per radian of phase error; if 10 mrad of it
        # (a weak neighbour's leakage) exceeds a quarter fold, the fold is not chosen from it
        # and |v| < span / 2 is assumed (dual_cw_random: its scrambling limit is far lower).
        self.rate_per_rad_mps = self.ambiguity_m / (2 * np.pi) / abs(c_b - c_phi)
        self._unfold = self.doppler is not None and 0.01 * self.rate_per_rad_mps < self.doppler.span_mps / 4
        self._t_order = t[self._lo[0]]
        self._f_order = f[self._lo[0]]
        # ML refinement: a sweep's two sequences share one amplitude (their phase difference
        # is the range); with the sweep-to-sweep rate in use, all sweeps do.
        self.ml = plan_refiner(schedule, rp, coherent="element" if self.doppler is not None else "pair",
                               with_rate=True, joint_amplitudes=True)

    def process(self, iq: ArrayLike, frame_index: int) -> np.ndarray:
        """Process one frame: targets with ``range_m`` and ``velocity_mps``.

        The detections are refined (ML), their fitted signals subtracted, and the residual
        searched once more: a weaker target under a stronger one's motion sidelobes (a
        pseudo-random order scrambles a moving target's Doppler phase into a floor over
        the whole axis) is found there (:func:`hil.processing.residual.new_targets`), and
        all are refined together.
        """
        x = np.asarray(iq)
        rows = self.ml.refine_rows(x, self._detect(x, frame_index))
        rows = search_residual(self, x, rows, frame_index)
        rows = rows[(rows["range_m"] >= self.min_range_m) & (rows["range_m"] <= self.max_range_m)]
        return rows[np.argsort(rows["range_m"], kind="stable")]

    def _detect(self, iq: ArrayLike, frame_index: int) -> np.ndarray:
        """Detection, the two looks and the motion-sidelobe screen: rows before refinement."""
        rp = self.range_plan
        spectrum, power, found = self._range_stage(iq, frame_index)
        if found.bin.size == 0:
            return make_targets(int(frame_index), found.range_m, found.power_db, velocity_mps=found.range_m)
        cols = (found.bin[:, None] + np.arange(-2, 3)) % rp.n_fft
        near = spectrum[:, cols]
        near_power = near.real.astype(np.float64) ** 2 + near.imag.astype(np.float64) ** 2
        r_b = (found.bin + look_positions(near_power.mean(axis=0), rp.kernel)) * rp.bin_m
        cross = np.sum(near[self._up, :, 2].astype(np.complex128) * np.conj(near[self._lo, :, 2]), axis=0)
        r_phi = np.angle(cross) / (2 * np.pi) * self.ambiguity_m
        # The peak's reading R + v c_b wraps at the axis' span (an approaching target near the
        # radar reads at the far end): of the reading and its fold below zero, the one that
        # with the phase gives the smaller rate.
        span = rp.n_fft * rp.bin_m
        best = None
        for fold in (0.0, -span):
            rb = r_b + fold
            rphi = r_phi + np.round((rb - r_phi) / self.ambiguity_m) * self.ambiguity_m  # the wrap nearest the peak
            rng_k, vel_k = solve_two_looks(rb, rphi, *self.coefficients_s)
            if best is None:
                best = [rb, rng_k, vel_k]
                continue
            take = np.abs(vel_k) < np.abs(best[2])
            for slot, value in enumerate((rb, rng_k, vel_k)):
                best[slot] = np.where(take, value, best[slot])
        r_b, range_m, velocity = best
        if self.doppler is not None:
            v_alias = self.doppler.velocity(near[self._lo, :, 2].T[:, None, :])
            velocity = unfold(v_alias, velocity, self.doppler.span_mps) if self._unfold else v_alias
            range_m = r_b - velocity * self.coefficients_s[0]
        velocity[np.abs(velocity) > _MAX_SPEED_MPS] = np.nan  # a peak no target explains (noise, a sidelobe)
        if found.bin.size > 1:  # motion sidelobes (scrambled or quadratic Doppler phase)
            response = motion_spur_spectrum(self._t_order, 2.0 * np.nan_to_num(velocity) * rp.center_freq_hz / C,
                                            rp.window,
                                            rp.n_fft, freq_hz=self._f_order, spread=max(1, int(round(rp.zero_pad))))
            keep = explained_peaks(found.bin + found.delta, power[found.bin], 10.0 ** (found.power_db / 10.0),
                                   response)
            range_m, velocity, found = range_m[keep], velocity[keep], type(found)(*(a[keep] for a in found))
        return make_targets(int(frame_index), range_m, found.power_db, velocity_mps=velocity)

