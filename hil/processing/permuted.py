"""Processing of a stepped sweep sent in a known permuted order (US 8,232,914, claim 6).

:class:`PermutedSweepPlan` rearranges every sweep by the stored pattern before the range
FFT and then processes it as a stepped sweep. :class:`SweepDopplerRows`, shared with the
bit-reversed plan, adds what a moving target needs when the steps are not sent in time
order: with several sweeps per element, velocity from the sweep-to-sweep phase; and,
when the waveform's ``max_speed_mps`` reaches beyond the velocity fold ``lambda / (4
T_sweep)``, the Doppler hypothesis bank of :mod:`hil.processing.foldbank` (detection on
the best-compensated hypothesis per bin, each target fitted by likelihood, its fold chosen
by likelihood too, and subtracted, one target at a time: :mod:`hil.processing.foldclean`).
Used by the ``pn_stepped``, ``band_hop`` and ``bitreversed`` kinds (their waveform gives
the pattern).
"""
from __future__ import annotations

import copy
from typing import Any, NamedTuple

import numpy as np
import scipy.fft
from numpy.typing import ArrayLike

from hil.constants import C
from hil.errors import ConfigError
from hil.processing.detect import Detections, ca_cfar_alpha, os_cfar_alpha
from hil.processing.doppler import coupling_s, element_doppler
from hil.processing.foldbank import DopplerBank, bank_velocities, fold_contrast, scramble_offsets_s
from hil.processing.foldclean import BankTargets
from hil.processing.ml import MlRefinedPlan, plan_refiner
from hil.processing.range import check_iq
from hil.processing.rearrange import rearrangement_index
from hil.processing.spurs import velocity_and_motion_sidelobes
from hil.processing.targets import ProcessingPlan, RangeProfile, make_targets
from hil.schedule.types import Schedule

__all__ = ["PermutedSweepPlan", "SweepDopplerRows", "DEFAULT_MAX_SPEED_MPS", "sweep_fold_mps", "BankDesign",
           "bank_design", "check_max_speed"]

DEFAULT_MAX_SPEED_MPS = 0.0
"""Default ``waveform.max_speed_mps`` of the permuted kinds: no Doppler bank (one hypothesis,
rates within the fold). The bank is opt-in (the shipped examples set 40 m/s) for its host
CPU: ~0.3 ms plus ~2 ms per target of a 1,024-sample frame with 11 hypotheses (the
examples' three targets: ~6 ms of one core per 2 ms frame), where one hypothesis costs
0.5-0.8 ms; and for its refusal of frames too long for the speed (range walk). Its rows
are right beyond the fold, within it and 35 dB under a strong target (docs/methods.md,
"Beyond the velocity fold"). A schedule recorded without the key is processed with one
hypothesis."""


_BANK_PASSES = 2  # alternating ML passes of the bank's fits


def sweep_fold_mps(t_in_order: ArrayLike, center_freq_hz: float, doppler) -> float:
    """The velocity fold ``D``: the Doppler plan's span ``c / (2 f_c T_rep)``, or with one sweep
    per element ``c / (2 f_c T)``, ``T`` the sweep's sample span (n samples, n - 1 intervals)."""
    if doppler is not None:
        return float(doppler[0].span_mps)
    t = np.asarray(t_in_order, dtype=np.float64)
    span = (t.max() - t.min()) * t.size / max(t.size - 1, 1)
    return C / (2.0 * center_freq_hz * span)


class BankDesign(NamedTuple):
    """What a permuted kind's waveform asks of the Doppler bank (:func:`bank_design`)."""

    fold_mps: float  #: sweep-to-sweep span ``c / (2 f_c T_rep)`` (the fold; unambiguous +- half of it), or None
    hypotheses: int  #: range FFTs per sweep (1: no bank)
    contrast: float  #: fold contrast of the pattern (:func:`~hil.processing.foldbank.fold_contrast`)
    walk_limit_mps: float  #: speed that walks one range bin over the frame


def bank_design(waveform, sample_rate_hz: float) -> BankDesign:
    """The Doppler bank a ``pn_stepped`` / ``bitreversed`` / ``band_hop`` waveform gets, from its tick plan.

    With fewer than two sweeps per element there is no sweep-to-sweep rate and no bank
    (``fold_mps`` NaN, one hypothesis).
    """
    plan = waveform.tick_plan()
    ticks = np.flatnonzero(plan.gate)
    first = ticks[plan.chirp[ticks] == plan.chirp[ticks[0]]]
    element = plan.element[first[0]]
    f = plan.freq_hz[first]
    order = np.argsort(f, kind="stable")  # FFT-input order: ascending frequency
    t = first[order] / float(sample_rate_hz)
    f = f[order]
    starts = np.array([ticks[plan.chirp[ticks] == c][0] for c in np.unique(plan.chirp[ticks])])
    same = starts[plan.element[starts] == element]
    fc = float(np.mean(plan.freq_hz[ticks]))
    bin_m = C / (2.0 * f.size * abs(float(np.median(np.diff(f)))))
    walk = bin_m / (plan.freq_hz.size / float(sample_rate_hz))
    if same.size < 2:
        return BankDesign(float("nan"), 1, float("nan"), walk)
    fold = C / (2.0 * fc * (same[1] - same[0]) / float(sample_rate_hz))
    n = bank_velocities(float(waveform.max_speed_mps), fold).size
    return BankDesign(float(fold), int(n), fold_contrast(scramble_offsets_s(t), f, fold), float(walk))


def check_max_speed(waveform, sample_rate_hz: float) -> None:
    """``waveform.max_speed_mps`` against what the bank can do (a ``ConfigError`` naming the key).

    Refused: a speed that walks a target more than a range bin over the frame (the bank's
    model keeps each sweep's peak within its bin), and a span beyond the fold for a pattern
    whose scramble cannot tell one fold from the next (fold contrast below 1e-3).
    """
    d = bank_design(waveform, sample_rate_hz)
    v = float(waveform.max_speed_mps)
    if v >= d.walk_limit_mps:
        raise waveform._fail("max_speed_mps", v, f"a target at this speed walks more than a range bin over the frame "
                                                 f"(limit {d.walk_limit_mps:.4g} m/s = bin / frame duration): shorten "
                                                 "the frame or lower max_speed_mps")
    if d.hypotheses > 1 and d.contrast < 1e-3:
        raise waveform._fail("max_speed_mps", v, f"exceeds the velocity fold +-{d.fold_mps / 2:.4g} m/s, and the step "
                                                 f"order's fold contrast {d.contrast:.2g} < 1e-3 cannot tell one fold "
                                                 f"from the next: give max_speed_mps <= {d.fold_mps / 2:.4g}")


class SweepDopplerRows(BankTargets):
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
        # One sweep per element: no bank (its model needs each target's rate, which only the
        # sweep-to-sweep phase measures; a grid guess left split peaks in the residual).
        if velocities.size > 1 and self.doppler is not None:
            self.bank = DopplerBank(schedule.freq_hz[rp.index_map], schedule.t_s[rp.index_map], rp.index_map,
                                    schedule.n_samples, velocities)
            cfar = copy.copy(self.detector.cfar)
            cfar.pfa = self.detector.cfar.pfa / velocities.size
            n_train = int(cfar.offsets.size)
            cfar.alpha = (ca_cfar_alpha(cfar.pfa, n_train, rp.n_chirps) if cfar.rank is None
                          else os_cfar_alpha(cfar.pfa, n_train, int(cfar.rank), rp.n_chirps))
            self._bank_cfar = cfar
            # The fold's candidates: aliased + m D, |m| <= _fold_m, kept within the bank's cover.
            self._fold_reach = velocities[-1] + 0.5 * self.fold_mps
            self._fold_m = int(np.ceil(self._fold_reach / self.fold_mps))
            self._fold_phi = (4.0 * np.pi / C) * self.bank.freq_hz * self.bank.offsets_s  # phase per m/s
            q = np.arange(-(self._fold_m + velocities.size // 2), self._fold_m + velocities.size // 2 + 1)
            self._fold_table = np.exp(1j * q[:, None] * self.fold_mps * self._fold_phi[None, :])
            self._fold_window = rp.window / rp.window.sum()
            # The bank's fits: a scrambled target spreads over every bin, so the targets' models
            # overlap and their amplitudes are solved jointly; passes until the weak converge.
            self._bank_ml = plan_refiner(schedule, rp, coherent="element", with_rate=True, iterations=_BANK_PASSES,
                                         joint_amplitudes=True)
            # samples per coherence group, in group_sums' order (numpy.unique of the groups)
            self._group_sizes = np.unique(self._bank_ml.groups, return_counts=True)[1].astype(np.float64)
            self._bank_x = np.zeros((0, schedule.n_samples), dtype=np.complex64)
            self._bank_spectrum = np.zeros((velocities.size, 0, rp.n_chirps, rp.n_fft), dtype=np.complex64)

    # -- range stage ------------------------------------------------------------------

    def _spectra(self, x: np.ndarray) -> np.ndarray:
        """Range spectra of frames ``x`` as received, into the plan's batch buffer; with a bank,
        every hypothesis' spectra and integrated power kept (``_bank_spectra``, ``_bank_power``)."""
        rp, n_frames = self.range_plan, x.shape[0]
        if self._batch_spectrum.shape[0] < n_frames:
            self._batch_spectrum = np.zeros((n_frames, rp.n_chirps, rp.n_fft), dtype=np.complex64)
        out = self._fft_into(x, self._batch_spectrum[:n_frames])
        bank = self.bank
        if bank is None:
            return out
        if self._bank_x.shape[0] < n_frames:
            self._bank_x = np.zeros((n_frames, x.shape[1]), dtype=np.complex64)
            self._bank_spectrum = np.zeros((bank.n_hyp, n_frames, rp.n_chirps, rp.n_fft), dtype=np.complex64)
        xc, spectra = self._bank_x[:n_frames], self._bank_spectrum[:, :n_frames]
        for h in range(bank.n_hyp):
            if h == bank.zero:
                np.copyto(spectra[h], out)
            else:
                self._bank_fft_into(bank.compensate(x, h, out=xc), spectra[h])
        self._bank_power = self.detector.integrate(spectra)  # (n_hyp, n_frames, n_fft)
        self._bank_spectra = spectra
        self._bank_frames = x
        return out

    def _bank_fitted(self) -> bool:
        """True when the rows come from the bank's own ML fits (:meth:`_bank_targets`)."""
        return self.bank is not None and self.detector.sidelobe_margin_db is not None

    def refine(self, iq: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """The plan's ML refinement, except for rows the bank has fitted already (jointly)."""
        return rows if self._bank_fitted() else super().refine(iq, rows)

    def refine_batch(self, iq: np.ndarray, rows: list[np.ndarray]) -> list[np.ndarray]:
        """:meth:`refine` of a batch."""
        return rows if self._bank_fitted() else super().refine_batch(iq, rows)

    def _bank_fft_into(self, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Window and range FFT of the compensated hypotheses' frames (the plan's own FFT by
        default; any FFT equal to it within rounding will do)."""
        return self._fft_into(x, out)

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
        """Detections of frame ``k`` of the last :meth:`_spectra`: with a bank, local maxima of
        the largest hypothesis power per bin above that hypothesis' own CFAR threshold
        (``power``, the frame as received, is then not used)."""
        if self.bank is None:
            return self.detector.peaks(power)
        return self._bank_detect(self._bank_power[:, k])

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
            elif self.detector.sidelobe_margin_db is None:  # no screening asked for: every peak, unfolded
                x = self._bank_spectra[:, k][:, :, detections.bin]
                velocity = self._fold(np.mean(np.abs(x) ** 2, axis=1).T, x, detections.delta)
            else:
                range_m, velocity, power_db = self._bank_targets(detections, k)
                out.append(make_targets(first_index + k, range_m, power_db, velocity_mps=velocity))
                continue
            range_m = detections.range_m - np.nan_to_num(velocity) * self.coupling_s
            out.append(make_targets(first_index + k, range_m, detections.power_db, velocity_mps=velocity))
        return out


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
