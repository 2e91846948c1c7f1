"""Processing of a stepped sweep sent in a known permuted order (US 8,232,914, claim 6).

:class:`PermutedSweepPlan` rearranges every sweep by the stored pattern before the range
FFT and then processes it as a stepped sweep. :class:`SweepDopplerRows`, shared with the
bit-reversed plan, adds what a moving target needs when the steps are not sent in time
order: with several sweeps per element, velocity from the sweep-to-sweep phase; and,
when the waveform's ``max_speed_mps`` reaches beyond the velocity fold ``lambda / (4
T_sweep)``, the Doppler hypothesis bank of :mod:`hil.processing.foldbank` (detection on
the best-compensated hypothesis per bin, the fold chosen from the hypotheses' powers, the
sidelobes of every hypothesis screened). Used by the ``pn_stepped``, ``band_hop`` and
``bitreversed`` kinds (their waveform gives the pattern).
"""
from __future__ import annotations

import copy
from typing import Any

import numpy as np
import scipy.fft
from numpy.typing import ArrayLike

from hil.constants import C
from hil.errors import ConfigError
from hil.processing.detect import Detections, ca_cfar_alpha, os_cfar_alpha
from hil.processing.doppler import coupling_s, element_doppler
from hil.processing.foldbank import (DopplerBank, bank_velocities, choose_fold, explained_by_stronger, fold_gains,
                                     residual_response)
from hil.processing.ml import MlRefinedPlan, plan_refiner
from hil.processing.range import check_iq
from hil.processing.rearrange import rearrangement_index
from hil.processing.spurs import velocity_and_motion_sidelobes
from hil.processing.targets import ProcessingPlan, RangeProfile, make_targets
from hil.schedule.types import Schedule

__all__ = ["PermutedSweepPlan", "SweepDopplerRows", "DEFAULT_MAX_SPEED_MPS", "sweep_fold_mps"]

DEFAULT_MAX_SPEED_MPS = 40.0
"""Default ``waveform.max_speed_mps`` of the permuted kinds (a schedule recorded without it
is processed with one hypothesis, as it was)."""

_GRID_PER_FOLD = 4  # candidate velocities per fold with one sweep per element (no aliased rate)


def sweep_fold_mps(t_in_order: ArrayLike, center_freq_hz: float, doppler) -> float:
    """The velocity fold ``D``: the Doppler plan's span ``c / (2 f_c T_rep)``, or with one sweep
    per element ``c / (2 f_c T)``, ``T`` the sweep's sample span (n samples, n - 1 intervals)."""
    if doppler is not None:
        return float(doppler[0].span_mps)
    t = np.asarray(t_in_order, dtype=np.float64)
    span = (t.max() - t.min()) * t.size / max(t.size - 1, 1)
    return C / (2.0 * center_freq_hz * span)


class SweepDopplerRows:
    """Mixin of a plan whose sweeps are permuted and may repeat per element.

    ``detected_rows`` gives each frame's detections ``velocity_mps`` from the sweep-to-sweep
    phase (NaN with one sweep per element), drops a moving target's sidelobes and corrects
    range for range-Doppler coupling. With a Doppler bank (``max_speed_mps`` beyond the
    fold) the spectra are the best-compensated hypothesis per bin, the detection's CFAR is
    each cell's hypothesis' own (false-alarm probability ``pfa / n_hyp`` each, so at most
    ``pfa`` per cell over the bank), and the velocity is unfolded. The plan calls
    :meth:`_setup_sweep_doppler` and provides ``_fft_into(x, out)`` (window and FFT of
    frames ``x`` (n_frames, n_samples) into ``out`` (n_frames, n_chirps, n_fft)).
    """

    def _setup_sweep_doppler(self, schedule: Schedule) -> None:
        rp = self.range_plan
        self._t_in_order = schedule.t_s[rp.index_map[0]]
        self.doppler = element_doppler(rp, schedule.t_s[rp.index_map[:, 0]])
        # Range-Doppler coupling: the part of the Doppler phase 2 pi f_D t_k that is linear in
        # the step index k shifts the peak by v f_c (dt/dk) / df (stepped: v f_c T / B; a
        # pseudo-random order: ~0); removed once v is measured.
        self.coupling_s = coupling_s(self._t_in_order, rp.center_freq_hz, rp.step_hz)
        # ML refinement: with a velocity, over each element's sweeps coherently (the phase
        # from sweep to sweep is what measures it); without, sweep by sweep.
        self.ml = plan_refiner(schedule, rp, coherent="chirp" if self.doppler is None else "element",
                               with_rate=self.doppler is not None)
        self.fold_mps = sweep_fold_mps(self._t_in_order, rp.center_freq_hz, self.doppler)
        self.max_speed_mps = float(schedule.waveform.get("max_speed_mps", 0.0))
        velocities = bank_velocities(self.max_speed_mps, self.fold_mps)
        self.bank = None
        self._bank_power = None
        if velocities.size > 1:
            self.bank = DopplerBank(schedule.freq_hz[rp.index_map], schedule.t_s[rp.index_map], rp.index_map,
                                    schedule.n_samples, velocities)
            cfar = copy.copy(self.detector.cfar)
            cfar.pfa = self.detector.cfar.pfa / velocities.size
            n_train = int(cfar.offsets.size)
            cfar.alpha = (ca_cfar_alpha(cfar.pfa, n_train, rp.n_chirps) if cfar.rank is None
                          else os_cfar_alpha(cfar.pfa, n_train, int(cfar.rank), rp.n_chirps))
            self._bank_cfar = cfar
            edge = np.array([[-0.5, 0.5]]) * self.fold_mps
            self._gain_floor = float(fold_gains(self.bank.offsets_s, self.bank.freq_hz, rp.window, edge,
                                                np.array([0.5]), rp.n_fft).min())
            self._bank_x = np.zeros((0, schedule.n_samples), dtype=np.complex64)
            self._bank_spectrum = np.zeros((0, rp.n_chirps, rp.n_fft), dtype=np.complex64)

    # -- range stage ------------------------------------------------------------------

    def _spectra(self, x: np.ndarray) -> np.ndarray:
        """Range spectra of frames ``x`` into the plan's batch buffer; with a bank, per bin the
        hypothesis of largest integrated power (``self._bank_power`` keeps every hypothesis')."""
        rp, n_frames = self.range_plan, x.shape[0]
        if self._batch_spectrum.shape[0] < n_frames:
            self._batch_spectrum = np.zeros((n_frames, rp.n_chirps, rp.n_fft), dtype=np.complex64)
        out = self._fft_into(x, self._batch_spectrum[:n_frames])
        bank = self.bank
        if bank is None:
            return out
        if self._bank_x.shape[0] < n_frames:
            self._bank_x = np.zeros((n_frames, x.shape[1]), dtype=np.complex64)
            self._bank_spectrum = np.zeros((n_frames, rp.n_chirps, rp.n_fft), dtype=np.complex64)
        xc, tmp = self._bank_x[:n_frames], self._bank_spectrum[:n_frames]
        power = np.empty((bank.n_hyp, n_frames, rp.n_fft))
        power[bank.zero] = best = self.detector.integrate(out)
        best = best.copy()
        for h in range(bank.n_hyp):
            if h == bank.zero:
                continue
            bank.compensate(x, h, out=xc)
            spectrum = self._fft_into(xc, tmp)
            p = power[h] = self.detector.integrate(spectrum)
            better = p > best
            np.copyto(out, spectrum, where=better[:, None, :])
            np.maximum(best, p, out=best)
        self._bank_power = power
        return out

    def _range_stage(self, iq, frame_index: int):
        """As :meth:`ProcessingPlan._range_stage`, through :meth:`_spectra` (the bank, if any)."""
        x = np.asarray(iq)
        check_iq(x, self.schedule.n_samples, where=f"frame {frame_index}: iq", one_frame=True)
        spectrum = self._spectra(x[None])[0]
        power = self.detector.integrate(spectrum)
        found = self._peaks(power, 0)
        self.last_profile = RangeProfile(int(frame_index), self.range_plan.range_m, spectrum, power,
                                         self.detector.cfar.threshold)
        return spectrum, power, found

    def _peaks(self, power: np.ndarray, k: int) -> Detections:
        """Detections of frame ``k`` of the last :meth:`_spectra`: local maxima of the best
        hypothesis' power above that hypothesis' own CFAR threshold."""
        if self.bank is None:
            return self.detector.peaks(power)
        hyp_power = self._bank_power[:, k]
        ring = np.concatenate((power[-1:], power, power[:1]))
        centre = ring[1:-1]
        candidates = np.flatnonzero((centre > ring[:-2]) & (centre >= ring[2:]))
        if candidates.size:
            best = np.argmax(hyp_power[:, candidates], axis=0)
            threshold = self._bank_cfar.threshold_at(hyp_power, candidates)[best, np.arange(candidates.size)]
            candidates = candidates[power[candidates] > threshold]
        return self.detector.report(power, candidates)

    # -- rows -------------------------------------------------------------------------

    def detected_rows(self, spectra: np.ndarray, power: np.ndarray, found: list,
                      first_index: int) -> list[np.ndarray]:
        """Each frame's detections with ``velocity_mps`` from the sweep-to-sweep phase (NaN with
        one sweep per element; unfolded with a bank), a moving target's sidelobes dropped,
        range coupling-corrected."""
        rp, out = self.range_plan, []
        for k, detections in enumerate(found):
            if self.bank is None:
                detections, velocity = velocity_and_motion_sidelobes(detections, spectra[k], power[k], rp,
                                                                     self.doppler, self._t_in_order)
            else:
                detections, velocity = self._unfold_and_screen(detections, spectra[k], self._bank_power[:, k])
                if self.doppler is None:
                    velocity = np.full(velocity.size, np.nan)  # one sweep: the bank's guess is not a measurement
            range_m = detections.range_m - np.nan_to_num(velocity) * self.coupling_s
            out.append(make_targets(first_index + k, range_m, detections.power_db, velocity_mps=velocity))
        return out

    def _unfold_and_screen(self, found: Detections, spectrum: np.ndarray, hyp_power: np.ndarray):
        """Velocity of each peak (the fold chosen by the bank's powers) and the peaks that a
        stronger kept peak's sidelobes, in the hypothesis they were taken from, explain dropped."""
        rp, bank = self.range_plan, self.bank
        n = found.bin.size
        if n == 0:
            return found, np.zeros(0)
        p = hyp_power[:, found.bin].T  # (peaks, hypotheses)
        reach = bank.velocities[-1] + 0.5 * self.fold_mps  # the bank's cover
        if self.doppler is not None:
            plan, rows = self.doppler
            aliased = plan.velocity(spectrum[:, found.bin][rows].transpose(2, 0, 1))
            m = int(np.ceil(reach / self.fold_mps))
            candidates = aliased[:, None] + self.fold_mps * np.arange(-m, m + 1)[None, :]
            candidates = np.where(np.abs(candidates) <= reach, candidates, np.nan)  # outside: never chosen
        else:
            step = self.fold_mps / _GRID_PER_FOLD
            grid = np.arange(-np.floor(reach / step), np.floor(reach / step) + 1) * step
            candidates = np.broadcast_to(grid, (n, grid.size))
        residual = candidates[:, :, None] - bank.velocities[None, None, :]
        delta = np.broadcast_to(found.delta[:, None], candidates.shape)
        gains = fold_gains(bank.offsets_s, bank.freq_hz, rp.window, residual, delta, rp.n_fft)
        velocity = candidates[np.arange(n), choose_fold(p, gains)]
        velocity = np.nan_to_num(velocity)  # (no candidate inside the cover: a peak of noise)
        margin = self.detector.sidelobe_margin_db
        if n == 1 or margin is None:
            return found, velocity
        response = np.abs(residual_response(bank.offsets_s, bank.freq_hz, rp.window,
                                            velocity[:, None] - bank.velocities[None, :], found.delta, rp.n_fft)) ** 2
        hyp = np.argmax(p, axis=1)
        observed = p[np.arange(n), hyp]
        # Fully compensated power; the own gain floored at the fold edge's (a real target's best
        # hypothesis is within half a fold), so a sidelobe's misfit cannot claim a huge parent.
        amplitude = observed / np.maximum(response[np.arange(n), hyp, 0], self._gain_floor)
        gap = (found.bin[None, :] - found.bin[:, None]) % rp.n_fft  # [i, j]: from peak i to peak j
        leak = amplitude[:, None] * response[np.arange(n)[:, None], hyp[None, :], gap]
        keep = explained_by_stronger(observed, leak, margin_db=margin)
        return Detections(*(a[keep] for a in found)), velocity[keep]


class PermutedSweepPlan(SweepDopplerRows, MlRefinedPlan, ProcessingPlan):
    """Stepped-sweep processing after rearranging each sweep by ``pattern``; range corrected for coupling.

    Parameters
    ----------
    schedule : Schedule
    pattern : array_like of int, shape (steps,)
        Step index sent at each position of a sweep (the same for every sweep).
    **options :
        As for :class:`~hil.processing.ProcessingPlan`.

    Notes
    -----
    The gather index of every sweep is :func:`~hil.processing.rearrange.rearrangement_index`
    of the pattern; it is checked against the schedule's frequency labels (a recording
    whose pattern does not match its labels is refused) and is the range plan's index
    map, so rearrangement and window are one pass per frame.
    """

    def __init__(self, schedule: Schedule, pattern: ArrayLike, **options: Any) -> None:
        super().__init__(schedule, **options)
        kind = schedule.waveform.get("kind")
        pattern = np.asarray(pattern, dtype=np.int64)
        if float(schedule.waveform.get("step_hz", 1.0)) < 0:
            pattern = pattern.size - 1 - pattern  # frequency rank ascending = step index descending
        gather = rearrangement_index(pattern)
        rp = self.range_plan
        starts = np.searchsorted(schedule.chirp, np.arange(rp.n_chirps))
        if gather.size != rp.samples_per_chirp or not np.array_equal(starts[:, None] + gather[None, :], rp.index_map):
            raise ConfigError(f"{kind}: the recorded frequencies do not follow the waveform's pattern; "
                              "cannot rearrange")
        self.pattern = pattern
        self._setup_sweep_doppler(schedule)

    def _fft_into(self, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Rearranged, windowed range FFT of frames ``x`` (n_frames, n_samples) in ``out``."""
        self.range_plan.window_into(x, out)
        result = scipy.fft.fft(out, axis=-1, overwrite_x=True, workers=1)
        if not np.may_share_memory(result, out):
            np.copyto(out, result)
        return out
