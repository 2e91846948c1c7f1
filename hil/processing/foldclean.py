"""Targets of a Doppler-bank frame one at a time: detect, unfold, fit, subtract, look again.

The mixin :class:`BankTargets` is the target search of :class:`hil.processing.permuted.SweepDopplerRows`
when a Doppler hypothesis bank (:mod:`hil.processing.foldbank`) runs. One model serves every
step: a target is ``A_g exp(j 4 pi f_n (R + v (t_n - t_ref)) / c)`` in the time domain (one
amplitude per coherence group), fitted by an ML refiner (:mod:`hil.processing.ml`: range
and rate to the likelihood's maximum, all targets' amplitudes jointly); the residual frame
``x - fit`` is put through the bank's FFTs again, so what the targets leave in every
hypothesis is measured, not predicted.

**What subtraction leaves** (derived in docs/methods.md, "Beyond the velocity fold"): in
hypothesis ``h`` and bin ``d``, with ``m_i`` target ``i``'s fitted model and ``L_i`` its power,

    E|r_h[d]|^2 = noise_h[d] (1 - O(p / N))  +  sum_i eps |m_i,h[d]|^2  +  sum_i L_i lack(R_i),

the noise less its projection on the fitted models' tangent space (``p = 2 + G`` of the
frame's ``N`` degrees of freedom per target: what a fit at the likelihood's maximum does;
a fit off it, a detector's biased sub-bin offset for one, leaves ``|dm/dtheta|^2 dtheta^2``
instead: -30 dB of a target at 0.035 bin off, the old bank's floor), the error of each
model's own shape (``eps``: amplitude, rate and position off by their noise, the commanded
instants for the true ones; local to the model's own spread), and what the model lacks
whatever its shape: the VCO's true frequencies (calibration, settling; the DAC codes are in
the model), a white phase error ``2 pi tau e_n`` whose floor is the target's power times
``(2 pi tau sigma_e)^2 sum(w^2) / sum(w)^2`` in every cell, growing as ``tau^2``. The noise
is the CFAR threshold's; a further target must also exceed ``MODEL_ERROR`` times the fitted
models' own power at its cell plus ``MODEL_LACK (R_i / 60 m)^2`` of each fitted target's
power: local, so a target 35 dB under a strong one is reported anywhere the strong one's
spread is under it.
"""
from __future__ import annotations

import logging

import numpy as np

from hil.processing.detect import Detections
from hil.processing.foldbank import fold_misfit

__all__ = ["BankTargets", "MODEL_ERROR", "MODEL_LACK", "MAX_TARGETS", "RELAX_PASSES", "FOLD_LLR"]

_log = logging.getLogger(__name__)

# The error of a fitted model's own shape, relative to its power in each cell of the bank:
# a 0.5 FS target's fit leaves -48 to -53 dB of it where the model is 50 dB over the noise
# (3 kinds x 0, 1, 5, 12, -20, 33 m/s x 2 noise seeds; tests/test_seed003_foldbank.py holds
# it 10 dB under this); 13 dB of margin on the worst.
MODEL_ERROR = 10.0 ** (-35.0 / 10.0)
# ... and what the model lacks whatever its shape, per cell, relative to the target's power,
# at 60 m (as tau^2 elsewhere): -62.5 dB (band_hop, 7 bins off) and -66 dB (bitreversed)
# measured through the session (the examples' counter calibration, 0.3 FS at 60 m:
# tests/test_seed003_dac_spurs.py, which fails without this term); 6.5 dB of margin.
MODEL_LACK = 10.0 ** (-56.0 / 10.0)
MODEL_LACK_RANGE_M = 60.0
MAX_TARGETS = 16  # targets a frame: the cost bound (~2 ms each, docs/methods.md); more are not searched
RELAX_PASSES = 2  # each target's fold re-decided with the others subtracted
# Log-likelihood ratio a target's fold must have over the next one, else its velocity is NaN:
# the posterior odds of the two are e^LLR, so a fold reported is the wrong one of them with
# probability under 1 %.
FOLD_LLR = float(np.log(100.0))
_KEEP = 0.1  # a target keeping less of its power with the others subtracted was their sidelobe
_PICK_PEAKS = 8  # the strongest residual peaks whose models are compared (and all within 10 dB of the
_PICK_PEAKS_MAX = 32  # strongest, up to this: the cost bound of a pick) ...
_PICK_FOLDS = 3  # ... each at the folds its hypothesis powers fit best (all folds: _refold)
# A fold whose matched energy leads the next by this fraction of its own is not chosen again
# after each new target (pn_stepped, bitreversed: ~1, one fold off loses the peak; band_hop
# ~0.007): another target's leakage into the matched filter would have to be of the order
# of the target itself. The RELAX pass still chooses every fold again.
_SURE_LEAD = 0.5
_START_STEP, _START_REACH = 0.125, 8  # the refiner's start: the best of +-1 bin in 1/8 bin steps (_range_start)
# The CLEAN stops after this many targets whose fold the data could not tell at their pick (each
# would be a NaN row): what a fit leaves of a stronger target a bin or so off, or of one whose
# weaker neighbour it absorbed, sits in band_hop's range sidelobes and was taken as target after
# target, each fit leaving more (review 8, 1.1: 8-16 rows for a 2-target frame, up to 96 ms).
# Targets are taken strongest first, so a later one's fold is told no better. Set on those
# scenes: 2 cut a real (NaN-velocity) weak target that came after 4 ghosts; 3 and 4 keep it.
_UNDECIDED_STOP = 4


class BankTargets:
    """Mixin: the frame's targets with a Doppler bank (see the module docstring).

    The host plan provides ``bank``, ``range_plan``, ``detector``, ``ml``, ``coupling_s``,
    ``fold_mps``, ``doppler``, ``_bank_cfar``, ``_fft_into``, ``_bank_fft_into`` and the fold
    tables of ``_setup_sweep_doppler``, and keeps the frames and their bank in
    ``_bank_frames`` and ``_bank_spectra`` (:meth:`_spectra`).
    """

    def _bank_of(self, y: np.ndarray) -> np.ndarray:
        """Every hypothesis' range spectra of one frame ``y`` (n_samples,): (n_hyp, n_chirps, n_fft)."""
        bank, rp = self.bank, self.range_plan
        y1 = np.ascontiguousarray(y, dtype=np.complex64)[None]
        out = np.empty((bank.n_hyp, 1, rp.n_chirps, rp.n_fft), dtype=np.complex64)
        xc = np.empty_like(y1)
        for h in range(bank.n_hyp):
            if h == bank.zero:
                self._fft_into(y1.copy(), out[h])
            else:
                self._bank_fft_into(bank.compensate(y1, h, out=xc), out[h])
        return out[:, 0]

    def _bank_at(self, y: np.ndarray, bins: np.ndarray) -> np.ndarray:
        """Every hypothesis' spectra of one frame ``y`` at ``bins`` only (direct sums, for a few
        bins cheaper than :meth:`_bank_of`): (n_hyp, n_chirps, bins.size)."""
        rp = self.range_plan
        wy = rp.window_into(y[None], np.empty((1, rp.n_chirps, rp.n_fft), dtype=np.complex64))[0, :, :rp.samples_per_chirp]
        k = np.arange(rp.samples_per_chirp)
        kernel = self.bank._undo[:, None, :] * np.exp((-2j * np.pi / rp.n_fft) * np.outer(bins, k))[None]
        return np.einsum("ck,hbk->hcb", wy, kernel)

    def _ml_fold(self, y: np.ndarray, range_m: float, velocity_mps: float) -> tuple[float, float, float]:
        """The fold of one fitted target by likelihood: the candidates ``v + m D`` inside the
        bank's cover, each at ``R - m D c_b`` (``c_b`` the coupling: a fold moves a reading by
        it), compared by matched energy in ``y`` (the frame with the other targets' fits
        subtracted; amplitudes free per group); returns the best one's range and rate.

        ``range_m``, ``velocity_mps`` is the target's ML fit: a fold changes the
        sweep-to-sweep phase by whole cycles and the reading by the coupling only, so the
        other folds' maxima lie where the candidates are put, to second order. The third value
        is the best candidate's matched energy less the second best's (``inf`` with one): over
        the noise variance, the log-likelihood ratio of the two folds."""
        m = np.arange(-self._fold_m, self._fold_m + 1)
        cand = velocity_mps + self.fold_mps * m
        cand = cand[np.abs(cand) <= self._fold_reach]
        if cand.size < 2:
            return range_m, velocity_mps, np.inf
        r0 = range_m - (cand - velocity_mps) * self.coupling_s
        sums = self._bank_ml.group_sums(y, r0, cand)  # (candidates, groups)
        energy = np.sum(np.abs(sums) ** 2 / self._group_sizes, axis=1)
        i = int(np.argmax(energy))
        return float(r0[i]), float(cand[i]), float(energy[i] - np.partition(energy, -2)[-2])

    def _range_start(self, y: np.ndarray, range_m: float, velocity_mps: float) -> float:
        """The range within a bin of ``range_m`` (steps of ``_START_STEP`` bin) whose model at
        ``velocity_mps`` has the largest matched energy in ``y``: the refiner's start.

        A detection in a stronger target's skirt can be most of a bin off (review 8, 1.1: a
        weak target 0.6 bin off, where the joint refiner stayed, its residual 10x the one from
        the true range); what that misfit left in band_hop's range sidelobes was taken as new
        targets, one after another."""
        grid = range_m + self.range_plan.bin_m * _START_STEP * np.arange(-_START_REACH, _START_REACH + 1)
        sums = self._bank_ml.group_sums(y, grid, np.full(grid.size, velocity_mps))
        return float(grid[int(np.argmax(np.sum(np.abs(sums) ** 2 / self._group_sizes, axis=1)))])

    def _refold(self, x: np.ndarray, r: np.ndarray, v: np.ndarray, which) -> bool:
        """:meth:`_ml_fold` of targets ``which`` (indices into ``r``, ``v``, changed in place),
        each with all the others' joint fit subtracted; a new fold is taken only if the whole
        set's joint fit explains more of ``x`` with it (:meth:`_joint_gain`); True if a
        fold changed."""
        changed = False
        for n in which:
            others = np.arange(r.size) != n
            y = x - self._bank_ml.fitted(x, r[others], v[others]).astype(np.complex64) if others.any() else x
            rn, vn, _ = self._ml_fold(y, float(r[n]), float(v[n]))
            if abs(vn - v[n]) > 0.5 * self.fold_mps and self._joint_gain(x, r, v, n, rn, vn) > 0.0:
                r[n], v[n], changed = rn, vn, True
        return changed

    def _joint_gain(self, x: np.ndarray, r: np.ndarray, v: np.ndarray, n: int, rn: float, vn: float) -> float:
        """How much less of ``x`` target ``n`` at (``rn``, ``vn``) leaves than at its present
        fold, all the targets' amplitudes fitted jointly (over the noise variance, the
        log-likelihood ratio of the whole set with the new fold to the set as it is).

        A fold chosen with the others' fits subtracted is conditional on them: a weaker
        target fitted a fold off (band_hop: its folds differ by ~0.7 % of its energy) leaves
        its error, and its amplitude absorbs part of the stronger one's, which has flipped a
        strong target's fold (review 8, 1.1). The joint fit of the set has no such bias."""
        if r.size < 2:
            return np.inf
        r2, v2 = r.copy(), v.copy()
        r2[n], v2[n] = rn, vn
        now = x - self._bank_ml.fitted(x, r, v).astype(np.complex64)
        new = x - self._bank_ml.fitted(x, r2, v2).astype(np.complex64)
        return float(np.vdot(now, now).real) - float(np.vdot(new, new).real)

    def _bank_targets(self, found: Detections, k: int):
        """Frame ``k``'s targets: (range at ``t_ref`` m, velocity m/s, power dB) arrays, by range.

        CLEAN: of the detections, the one (and fold) whose model explains most of what is left
        (:meth:`_pick`), its refiner start the best range within a bin (:meth:`_range_start`),
        is taken; the folds of the targets taken before are chosen again by likelihood with it
        subtracted (:meth:`_refold`: its spread had biased them; a new fold only where the
        set's joint fit gains, :meth:`_joint_gain`); all are
        fitted jointly (ML range and rate, joint amplitudes) and subtracted from the frame;
        the residual's bank is detected again against the floor of what subtraction leaves
        (the module docstring: ``MODEL_ERROR`` times the fitted models' power per cell plus
        ``MODEL_LACK`` of each one's power); until nothing is left (at most ``MAX_TARGETS``,
        and no more than ``_UNDECIDED_STOP`` picks whose fold the data cannot tell).
        RELAX: each target with the *others'* fits subtracted must hold, at its cell, more
        than the noise threshold, that floor of the others and ``_KEEP`` of the power it was
        detected with, else it is dropped (it was the others' residue); its fold is chosen
        again (taken where the joint fit gains); the set is refitted if anything changed. A fold less than ``FOLD_LLR`` (log
        odds) likelier than the next is not reported (NaN velocity, the likelier one's range).
        """
        x = self._bank_frames[k]
        full = self._bank_spectra[:, k]
        residual, y = full, x
        r, v, bins, start, level, lead = np.zeros(0), np.zeros(0), [], [], [], []
        floor, undecided = None, 0
        for _ in range(MAX_TARGETS):
            if r.size:
                found = self._bank_detect(self.detector.integrate(residual), floor)
            if found.bin.size == 0:
                break
            i, vi, pi, lead_i, gap_i = self._pick(found, residual, y)
            if gap_i < FOLD_LLR * float(np.vdot(y, y).real) / max(y.size - 3 * r.size, 1):
                undecided += 1
                if undecided > _UNDECIDED_STOP:
                    break
            r = np.append(r, self._range_start(y, float(found.range_m[i]) - vi * self.coupling_s, vi))
            v = np.append(v, vi)
            bins.append(int(found.bin[i]))
            start.append(pi)
            level.append(float(found.power_db[i]))
            lead.append(lead_i)
            if r.size > 1:  # only folds another target's spread could overturn (the cost bound)
                self._refold(x, r, v, [n for n in range(r.size - 1) if lead[n] < _SURE_LEAD])
            r, v = self._bank_ml.refine(x, r, v)
            y = x - self._bank_ml.fitted(x, r, v).astype(np.complex64)
            residual = self._bank_of(y)
            lack = float(np.sum(10.0 ** (np.array(level) / 10.0) * MODEL_LACK * (r / MODEL_LACK_RANGE_M) ** 2))
            floor = MODEL_ERROR * self.detector.integrate(full - residual) + lack
        else:  # the cost bound reached: what is left is not searched (said once per plan)
            if not getattr(self, "_bank_truncated", False):
                self._bank_truncated = True
                _log.warning("Doppler bank: a frame has more than %d targets; the rest are not searched", MAX_TARGETS)
        keep = np.ones(r.size, dtype=bool)
        noise = self.detector.integrate(residual)
        margin = np.full(r.size, np.inf)  # log-likelihood ratio of each target's best fold to the next, x sigma^2
        for _ in range(RELAX_PASSES):
            changed = False
            for n in range(r.size):
                others = keep.copy()
                others[n] = False
                if not keep[n]:
                    continue
                fit = self._bank_ml.fitted(x, r[others], v[others]).astype(np.complex64) if others.any() else 0.0 * x
                if others.any():
                    b = np.array([bins[n]])
                    p = np.mean(np.abs(self._bank_at(x - fit, b)) ** 2, axis=1)[:, 0]  # (hyp,)
                    h = int(np.argmax(p))
                    spread = MODEL_ERROR * np.mean(np.abs(self._bank_at(fit, b)[h]) ** 2) + float(np.sum(
                        10.0 ** (np.array(level)[others] / 10.0) * MODEL_LACK * (r[others] / MODEL_LACK_RANGE_M) ** 2))
                    threshold = self._bank_cfar.threshold_at(noise, b)[h, 0]
                    if p[h] < max(_KEEP * start[n], spread, threshold):
                        keep[n], changed = False, True
                        continue
                rn, vn, margin[n] = self._ml_fold(x - fit, float(r[n]), float(v[n]))
                if abs(vn - v[n]) > 0.5 * self.fold_mps:  # another fold, conditional on the others
                    gain = self._joint_gain(x, r[keep], v[keep], int(np.sum(keep[:n])), rn, vn)
                    if gain > 0.0:
                        r[n], v[n], changed = rn, vn, True
                    else:  # the set keeps this fold: its odds are the joint fit's, not the conditional's
                        margin[n] = -gain
            if not changed:
                break
            if keep.any():
                r[keep], v[keep] = self._bank_ml.refine(x, r[keep], v[keep])
        # A fold the data cannot tell from the next (band_hop at a low SNR: 0.7 % of the power
        # tells one fold from the next) is not reported: NaN velocity, the likelier fold's range.
        sigma2 = float(np.vdot(y, y).real) / max(y.size - 3 * r.size, 1)
        v = np.where(margin >= FOLD_LLR * sigma2, v, np.nan)
        order = np.argsort(r[keep], kind="stable")
        return r[keep][order], v[keep][order], np.array(level)[keep][order]

    def _pick(self, found: Detections, spectra: np.ndarray, y: np.ndarray) -> tuple[int, float, float, float, float]:
        """The detection whose model explains the most of ``y``: its index, rate, power, fold
        lead (its fold's matched energy less the next evaluated one's, over its own) and that
        difference itself (over the noise variance, the log-likelihood ratio of the two).

        ``spectra`` (n_hyp, n_chirps, n_fft) is the bank of ``y`` (the frame, or what the
        taken targets' fits leave of it). For each of the ``_PICK_PEAKS`` strongest peaks (and
        every one within 10 dB of the strongest, up to ``_PICK_PEAKS_MAX``) the
        ``_PICK_FOLDS`` fold candidates ``v_a + m D`` (``v_a`` the peak's sweep-to-sweep rate)
        whose hypothesis powers fit best are models, at the detected range less their
        coupling (the others are for :meth:`_refold`); the peak and fold whose model has the
        largest matched energy in ``y`` (amplitudes free per group) is taken. A sidelobe as
        strong as its target (a bit-reversed order copies a target ``N/2^m`` bins away one
        fold off at nearly its level, and the copy's model holds ~60 % of the target's
        energy) then loses to its target, whose model holds all of it.
        """
        x = spectra[:, :, found.bin]  # (hyp, chirps, peaks)
        p = np.mean(np.abs(x) ** 2, axis=1).T  # (peaks, hyp)
        hyp = np.argmax(p, axis=1)
        observed = p[np.arange(p.shape[0]), hyp]
        order = np.argsort(observed)[::-1]
        # The strongest peaks and every one within 10 dB of the strongest (a target's own peak
        # is up to 3.9 dB under its best hypothesis' at the fold's edge, and a bit-reversed
        # order makes several copies near its level), at most _PICK_PEAKS_MAX.
        n_top = max(min(_PICK_PEAKS, order.size), int(np.sum(observed >= 0.1 * observed[order[0]])))
        top = order[:min(n_top, _PICK_PEAKS_MAX)]
        cand, misfit = self._fold_candidates(p[top], x[:, :, top], found.delta[top])  # (peaks, candidates)
        ok = np.zeros(cand.shape, dtype=bool)
        np.put_along_axis(ok, np.argsort(misfit, axis=1)[:, :_PICK_FOLDS], True, axis=1)
        ok &= np.isfinite(misfit)
        r0 = found.range_m[top][:, None] - cand * self.coupling_s
        sums = self._bank_ml.group_sums(y, r0[ok], cand[ok])
        energy = np.full(cand.shape, -np.inf)
        energy[ok] = np.sum(np.abs(sums) ** 2 / self._group_sizes, axis=1)
        i, c = np.unravel_index(int(np.argmax(energy)), energy.shape)
        e = np.sort(energy[i][np.isfinite(energy[i])])
        gap = e[-1] - e[-2] if e.size > 1 else np.inf
        lead = gap / e[-1] if e.size > 1 and e[-1] > 0 else 1.0
        return int(top[i]), float(cand[i, c]), float(observed[top[i]]), float(lead), float(gap)

    def _bank_detect(self, hyp_power: np.ndarray, floor: np.ndarray | None = None) -> Detections:
        """Local maxima over bins of the largest hypothesis power per bin above that hypothesis'
        own CFAR threshold; with ``floor`` (per hypothesis and bin), only the hypotheses above
        it count in a bin (a weaker target is seen in its own hypothesis though a stronger
        one's residue is larger in another)."""
        seen = hyp_power if floor is None else np.where(hyp_power > floor * (1.0 + 1e-9), hyp_power, 0.0)
        power = seen.max(axis=0)
        ring = np.concatenate((power[-1:], power, power[:1]))
        centre = ring[1:-1]
        candidates = np.flatnonzero((centre > ring[:-2]) & (centre >= ring[2:]) & (centre > 0))
        if candidates.size:
            best = np.argmax(seen[:, candidates], axis=0)
            threshold = self._bank_cfar.threshold_at(hyp_power, candidates)[best, np.arange(candidates.size)]
            candidates = candidates[power[candidates] > threshold]
        return self.detector.report(power, candidates)

    def _fold(self, p: np.ndarray, x: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """Velocity of peaks with hypothesis powers ``p`` (peaks, hyp) and values ``x`` (hyp,
        chirps, peaks): the aliased sweep-to-sweep rate at the fold whose predicted hypothesis
        powers (:func:`~hil.processing.foldbank.fold_gains`) fit ``p`` best."""
        candidates, misfit = self._fold_candidates(p, x, delta)
        return candidates[np.arange(p.shape[0]), np.argmin(misfit, axis=1)]

    def _fold_candidates(self, p: np.ndarray, x: np.ndarray, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The fold candidates ``v_a + m D`` of each peak (peaks, candidates) and their misfit
        of the hypothesis powers (:func:`~hil.processing.foldbank.fold_misfit`; inf outside
        the bank's cover)."""
        rp, bank = self.range_plan, self.bank
        n = p.shape[0]
        plan, rows = self.doppler
        best = np.argmax(p, axis=1)
        aliased = plan.velocity(x[best, :, np.arange(n)][:, rows])  # (peaks,)
        m, j = self._fold_m, (bank.n_hyp - 1) // 2
        candidates = aliased[:, None] + self.fold_mps * np.arange(-m, m + 1)[None, :]
        # Residual of candidate m' in hypothesis j' is aliased + (m' - j') D: its gain is one of
        # 2 (m + j) + 1 (a table of exp(j q D phi) times each peak's own factor).
        k = np.arange(rp.samples_per_chirp)
        own = self._fold_window * np.exp(1j * (aliased[:, None] * self._fold_phi[None, :]
                                               + (2.0 * np.pi / rp.n_fft) * delta[:, None] * k[None, :]))
        table = np.abs(self._fold_table @ own.T).T ** 2  # (peaks, q)
        q = (np.arange(-m, m + 1)[:, None] - np.arange(-j, j + 1)[None, :]) + m + j  # (candidates, hyp)
        gains = table[:, q]  # (peaks, candidates, hyp)
        gains = np.where((np.abs(candidates) <= self._fold_reach)[:, :, None], gains, np.nan)
        return candidates, fold_misfit(p, gains)
