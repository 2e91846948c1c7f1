"""FMCW principle with an arbitrary step pattern over two FFT periods (US 8,232,914, sixth
embodiment, FIG. 13-14, Eqs. 16-19).

Waveform: :class:`FmcwPattern` — two periods of the same ``steps`` frequencies, each sent
in its own order (``phase`` label 0 and 1). Processing
(:class:`hil.methods.two_period.TwoLookPlan`): each period rearranged into step order, range
FFT, and at each peak the readings of both periods, ``R_p = R + v c_p`` with
``c_p = f_c (dt/dk)_p / df + (t_p - t_mid)``, solved for range and rate. For the seed's
pattern (``"triangle"``: the first period descending, the second ascending in time) the
two readings are ``fp-`` and ``fp+`` and the solution is Eqs. 18-19,
``Range = (fp+ + fp-) c T / (4 n df)``, ``Rate = (fp- - fp+) c / (4 f_c)`` (with the
motion between the periods also taken out).
"""
from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from hil.methods import register_method
from hil.methods.two_period import TwoLookPlan
from hil.processing.ml import plan_refiner
from hil.processing.range import check_iq
from hil.processing import Cfar, RangeProfile, make_targets
from hil.processing.pairing import coherence, coherent_fit, noise_variance, period_amplitudes, split_threshold
from hil.processing.twolook import solve_two_looks
from hil.schedule.pn import pn_order
from hil.schedule.types import TickPlan
from hil.schedule.waveforms import Waveform, register_waveform

__all__ = ["FmcwPattern", "plan"]

PATTERNS = ("triangle", "up_down", "pn", "custom")
# Weight of (1 - coherence across periods) in the pairing cost, in dB of level mismatch.
_COHERENCE_WEIGHT = 6.0
# A peak holding two targets is split by up to this many resolution bins: two readings that
# close merge into one peak under the Hann window (a weak one up to ~3 bins from a strong).
_SPLIT_BINS = 3.0
# Least coherence across periods of each row of a kept split (hil.processing.pairing): a
# wrong pairing's periods add at random (1 / P on average); four amplitudes of uniform
# phase and Rayleigh magnitude reach 0.8 with probability 0.8 % (2e5 draws).
_MIN_COHERENCE = 0.8
# A shared peak's level may lie this far below its leftover's (two tones in antiphase).
_SHARED_LEVEL_DB = 10.0
# Candidate peaks tried per leftover (best first by level).
_MAX_CANDIDATES = 3
# Extra refinement calls for a frame with a split peak (its two targets' fits are coupled).
_SHARED_PASSES = 1


@register_waveform
@dataclasses.dataclass(frozen=True)
class FmcwPattern(Waveform):
    """Two FFT periods, each sending the ``steps`` frequencies in its own order.

    Parameters
    ----------
    f_start_hz, step_hz, steps, settle_ticks, flyback_ticks :
        As for ``stepped`` (``flyback_ticks`` default 1).
    pattern : {"triangle", "up_down", "pn", "custom"}, optional
        ``"triangle"`` (default): period 1 descending, period 2 ascending in time (the
        seed's FIG. 13-14); ``"up_down"``: the reverse; ``"pn"``: both M-sequence orders
        (different seeds: the rate then comes only from the motion between the periods);
        ``"custom"``: ``order_1`` and ``order_2``.
    order_1, order_2 : sequence of int, optional
        With ``pattern = "custom"``: the step index sent at each position of period 1 / 2
        (permutations of ``0 .. steps-1``).
    pairs : int, optional
        Period pairs per frame. Default 1.
    element : int, optional
        Receive element. Default 0.
    max_speed_mps : float, optional
        Largest |radial velocity| expected: a peak of period 1 and one of period 2 are the
        same target only if the velocity they imply is within it. Default 40.
    """

    kind: ClassVar[str] = "fmcw_pattern"
    code_rounding: ClassVar[str] = "dither"  # no periodic DAC error, so no DAC ghost targets

    f_start_hz: float
    step_hz: float
    steps: int
    pattern: str = "triangle"
    order_1: tuple[int, ...] = ()
    order_2: tuple[int, ...] = ()
    pairs: int = 1
    settle_ticks: int = 0
    flyback_ticks: int = 1
    element: int = 0
    max_speed_mps: float = 40.0

    def __post_init__(self) -> None:
        self._float("max_speed_mps", positive=True)
        self._float("f_start_hz", positive=True)
        self._float("step_hz", nonzero=True)
        self._int("steps", 2)
        self._choice("pattern", PATTERNS)
        self._int("pairs", 1)
        self._int("settle_ticks", 0)
        self._int("flyback_ticks", 0)
        self._int("element", 0, 255)
        for name in ("order_1", "order_2"):
            value = tuple(int(v) for v in getattr(self, name))
            object.__setattr__(self, name, value)
            if self.pattern == "custom" and sorted(value) != list(range(self.steps)):
                raise self._fail(name, list(value)[:8], f"must be a permutation of 0..{self.steps - 1} "
                                 "(pattern = 'custom')")
            if self.pattern != "custom" and value:
                raise self._fail(name, list(value)[:8], "is only used with pattern = 'custom'")

    def orders(self) -> tuple[np.ndarray, np.ndarray]:
        """Step index sent at each position of period 1 and period 2."""
        up = np.arange(self.steps)
        if self.pattern == "triangle":
            return up[::-1].copy(), up
        if self.pattern == "up_down":
            return up, up[::-1].copy()
        if self.pattern == "pn":
            return pn_order(self.steps, seed=1), pn_order(self.steps, seed=2)
        return np.array(self.order_1), np.array(self.order_2)

    def tick_plan(self) -> TickPlan:
        """Per-tick plan: per period flyback ticks, then per position settle ticks and a sample."""
        per_step = self.settle_ticks + 1
        parts = {k: [] for k in ("freq_hz", "gate", "phase", "chirp", "index")}
        for p in range(2 * self.pairs):
            order = self.orders()[p % 2]
            step = np.concatenate([np.full(self.flyback_ticks, order[0]), np.repeat(order, per_step)])
            gate = np.concatenate([np.zeros(self.flyback_ticks, dtype=bool),
                                   np.tile(np.arange(per_step) == per_step - 1, self.steps)])
            position = np.concatenate([np.full(self.flyback_ticks, -1), np.repeat(np.arange(self.steps), per_step)])
            parts["freq_hz"].append(self.f_start_hz + step * self.step_hz)
            parts["gate"].append(gate)
            parts["phase"].append(np.full(step.size, p % 2))
            parts["chirp"].append(np.full(step.size, p))
            parts["index"].append(np.where(gate, position, -1))
        n = sum(a.size for a in parts["gate"])
        return TickPlan(freq_hz=np.concatenate(parts["freq_hz"]), element=np.full(n, self.element),
                        gate=np.concatenate(parts["gate"]), phase=np.concatenate(parts["phase"]),
                        chirp=np.concatenate(parts["chirp"]), ramp=np.zeros(n, dtype=np.int8),
                        index_in_chirp=np.concatenate(parts["index"]))


class PatternPlan(TwoLookPlan):
    """Per-period detection and pairing, then range and rate from the pair (Eqs. 16-19).

    With a triangle the two periods see a moving target ``2 v f_c T / (n df)`` apart (the
    seed's fp- and fp+), often several bins: peaks are detected in each period's own
    integrated power (CFAR set for its number of looks) and paired — strongest pairs of
    similar level first, only if the velocity they imply is within ``max_speed_mps``. A
    peak left unpaired may be a second target of a paired peak of the other period
    (:meth:`_share`, candidates from :func:`shared_peak_candidates`): that peak's two
    readings are split (:meth:`_split_shared`) and the split kept only if its second tone is
    significant against the noise and both rows are coherent across the periods
    (:mod:`hil.processing.pairing`); a leftover no candidate passes for is not reported. A
    crossed one-to-one pair (incoherent) is tried as two leftovers. After the ML refinement
    targets next to another (not sharing a peak) are read again on the residual
    (:meth:`TwoLookPlan._restart_close`). docs/methods.md, "fmcw_pattern", states the rules.
    """

    def __init__(self, schedule, **options) -> None:
        super().__init__(schedule, key="waveform.pattern", **options)
        rp = self.range_plan
        det_keys = {"pfa": "pfa", "cfar": "method", "guard_cells": "guard_cells", "train_cells": "train_cells",
                    "train_spacing": "train_spacing", "os_rank": "os_rank"}
        cfar_opts = {det_keys[k]: v for k, v in options.items() if k in det_keys}
        self._looks = []
        for look in (0, 1):
            rows = np.flatnonzero(rp.chirp_phase == look)
            cfar = Cfar(rp.n_fft, n_looks=int(rows.size), zero_pad=rp.zero_pad, **cfar_opts)
            self._looks.append((rows, cfar, float(self.coefficients_s[rows].mean())))
        self.max_speed_mps = float(schedule.waveform.get("max_speed_mps", 40.0))
        self._pfa = float(self.detector.cfar.pfa)
        # One amplitude per target over the whole frame: the phase from period to period is
        # used (sharp in rate, ambiguous by lambda / (2 T)), for a split peak's two targets.
        self._frame_ml = plan_refiner(schedule, self.range_plan, coherent="element", with_rate=True,
                                      joint_amplitudes=True)
        self._period = np.unique(self.ml.groups, return_inverse=True)[1].ravel()  # period of each sample

    def process(self, iq, frame_index: int) -> np.ndarray:
        """Process one frame: paired peaks with ``range_m`` and ``velocity_mps``."""
        x = np.asarray(iq)
        check_iq(x, self.schedule.n_samples, where=f"frame {frame_index}: iq", one_frame=True)
        rp = self.range_plan
        det = self.detector
        spectrum = rp.spectrum(x, out=self._spectrum)
        power = det.integrate(spectrum)
        self.last_profile = RangeProfile(int(frame_index), rp.range_m, spectrum, power, det.cfar.threshold)
        looks = []
        for rows, cfar, c in self._looks:
            p = det.integrate(spectrum[rows])
            ring = np.concatenate((p[-1:], p, p[:1]))
            is_max = (ring[1:-1] > ring[:-2]) & (ring[1:-1] >= ring[2:])
            cand = np.flatnonzero(is_max)
            bins = cand[p[cand] > cfar.threshold_at(p, cand)]
            looks.append(det.report(p, bins))  # interpolation, range limits, sidelobe/spur rejection
        (a, c1), (b, c2) = (looks[0], self._looks[0][2]), (looks[1], self._looks[1][2])
        if a.bin.size == 0 or b.bin.size == 0:
            return make_targets(int(frame_index), np.zeros(0), np.zeros(0), velocity_mps=np.zeros(0))
        # Readings wrap at the axis' span (a fast target near the radar reads at the far end
        # in one period): each pair is taken with the fold of their difference that gives a
        # rate within max_speed_mps (one fold changes it by span / |c1 - c2|, ~100 m/s), and
        # the solved range modulo the span.
        r2 = b.range_m[None, :] + np.array([-self.span_m, 0.0, self.span_m])[:, None, None]  # (fold, 1, n_b)
        v_all = (a.range_m[None, :, None] - r2) / (c1 - c2)
        ok = np.abs(v_all) <= self.max_speed_mps
        fold = np.argmin(np.where(ok, np.abs(v_all), np.inf), axis=0)
        r2 = np.take_along_axis(np.broadcast_to(r2, v_all.shape), fold[None], axis=0)[0]
        v = (a.range_m[:, None] - r2) / (c1 - c2)
        cost = np.abs(a.power_db[:, None] - b.power_db[None, :]) + np.abs(v) / self.max_speed_mps
        cost[~np.any(ok, axis=0)] = np.inf
        pre = self._coherence(x, a.range_m, r2, c1, c2, np.isfinite(cost))
        cost += _COHERENCE_WEIGHT * (1.0 - pre)
        feasible = np.isfinite(cost)
        pairs = []
        while np.isfinite(cost).any():
            i, j = np.unravel_index(int(np.argmin(cost)), cost.shape)
            pairs.append((i, j))
            cost[i, :] = np.inf
            cost[:, j] = np.inf
        looks = (a, b, r2, c1, c2)
        if not pairs:
            return make_targets(int(frame_index), np.zeros(0), np.zeros(0), velocity_mps=np.zeros(0))
        peaks = (feasible, a.power_db, b.power_db, np.abs(v) / self.max_speed_mps)
        rows, _, rank = self._pair_rows(x, frame_index, pairs, looks, spectrum)
        single = list(pairs)
        pairs, rows, rank = self._share(x, frame_index, pairs, rows, rank, looks, spectrum, peaks)
        # A one-to-one pair whose row is not one target in every period (two peaks that each
        # hold two targets of a chain, read as one crossed pair): its two peaks are tried as
        # leftovers instead, and that is kept if both find a share, or if no row is lost and
        # every row is then coherent (a peak of a target read twice, left unused).
        # (Screened by the pairing's coherence, before refinement: a crossed pair's periods add
        # at random there too, so one reaching _MIN_COHERENCE is not looked at again.)
        suspects = [q for q in single if pre[q] < _MIN_COHERENCE]
        if len(pairs) > 1 and suspects:
            coh = self._row_coherence(x, rows)
            for pair in [q for q in suspects if q in pairs and coh[rank[pairs.index(q)]] < _MIN_COHERENCE]:
                if pair not in pairs or any(q != pair and (q[0] == pair[0] or q[1] == pair[1]) for q in pairs):
                    continue  # gone already, or one of its peaks is shared
                base = [q for q in pairs if q != pair]
                b_rows, _, b_rank = self._pair_rows(x, frame_index, base, looks, spectrum)
                if b_rows is None:
                    continue
                t_pairs, t_rows, t_rank = self._share(x, frame_index, base, b_rows, b_rank, looks, spectrum, peaks)
                placed = any(q[0] == pair[0] for q in t_pairs) and any(q[1] == pair[1] for q in t_pairs)
                if placed or (t_rows.size >= rows.size and self._row_coherence(x, t_rows).min() >= _MIN_COHERENCE):
                    pairs, rows, rank = t_pairs, t_rows, t_rank
        return self._limit(rows)

    def _duplicates(self, rows: np.ndarray) -> bool:
        """Whether two rows read within a resolution bin of each other in both periods (one
        target twice: no processing of these looks tells such two apart)."""
        c = np.array([self._looks[0][2], self._looks[1][2]])
        reading = rows["range_m"][None, :] + rows["velocity_mps"][None, :] * c[:, None]  # (2, n)
        gap = np.abs(reading[:, :, None] - reading[:, None, :]).max(axis=0)
        gap = np.minimum(gap, self.span_m - gap)  # on the axis' circle
        np.fill_diagonal(gap, np.inf)
        return bool(np.any(gap < self.range_plan.bin_m * self.range_plan.zero_pad))

    def _row_coherence(self, x, rows: np.ndarray) -> np.ndarray:
        """Each row's coherence across the periods (:func:`hil.processing.pairing.coherence`)."""
        return coherence(period_amplitudes(x, self.ml.k, self.ml.t, self._period, rows["range_m"],
                                           rows["velocity_mps"]))

    def _share(self, x, frame_index: int, pairs: list, rows: np.ndarray, rank: np.ndarray, looks, spectrum,
               peaks) -> tuple[list, np.ndarray, np.ndarray]:
        """Peaks left unpaired given a second target of a paired peak of the other period.

        Per leftover (strongest first) up to ``_MAX_CANDIDATES`` candidates
        (:func:`shared_peak_candidates`); of those whose split is significant and whose rows
        of every split are each one target in every period (coherence at least
        ``_MIN_COHERENCE``), the most coherent is kept. A leftover none passes for gives no
        row (a miss, not a ghost). Returns the pairs, their rows and each pair's row.
        """
        done: set[tuple[int, int]] = set()
        while True:  # candidates again after each leftover: a leftover placed may hold the next
            todo = [c for c in shared_peak_candidates(pairs, *peaks) if (c[0], c[1]) not in done]
            if not todo:
                break
            left, side, candidates = todo[0]
            done.add((left, side))
            best = None
            for cand in candidates[:_MAX_CANDIDATES]:
                extra = (left, cand) if side == 0 else (cand, left)
                if sum(p[1 - side] == cand for p in pairs) >= 2:  # a peak holds two at most
                    continue
                trial, groups, t_rank = self._pair_rows(x, frame_index, pairs + [extra], looks, spectrum)
                if groups is None:
                    continue
                if self._duplicates(trial):  # the leftover's row took another's target
                    continue
                coh = self._row_coherence(x, trial)
                score = min(min(coh[g[0]], coh[g[1]]) for g in groups)
                if score >= _MIN_COHERENCE and (best is None or score > best[0]):
                    best = (score, pairs + [extra], trial, t_rank)
            if best is not None:
                _, pairs, rows, rank = best
        return pairs, rows, rank

    def _pair_rows(self, x, frame_index: int, pairs: list, looks, spectrum):
        """Rows of the pairs, shared peaks split (:meth:`_split_shared`), refined.

        Returns the rows (range ascending), per split the rows of its two targets, and each
        pair's row; ``None`` for all three if a split's second tone is not significant.
        """
        a, b, r2, c1, c2 = looks
        i, j = (np.array(t) for t in zip(*pairs))
        readings = [a.range_m[i].astype(np.float64), r2[i, j].astype(np.float64)]
        sharing = np.zeros(i.size, dtype=bool)
        shared_peaks = [np.flatnonzero(np.bincount(peaks) == 2) for peaks in (i, j)]  # one peak, two targets
        # a split uses its targets' readings in the other period: with shared peaks in both
        # (a chain of three targets) each side is split again with the other's split readings
        for sweep in range(2 if all(sp.size for sp in shared_peaks) else 1):
            splits = []
            for side, (peaks, own) in enumerate(((i, a), (j, b))):
                for shared in shared_peaks[side]:
                    two = np.flatnonzero(peaks == shared)
                    t_stat, t_min = self._split_shared(x, side, two, readings, float(own.range_m[shared]),
                                                       c1, c2, spectrum)
                    if sweep and not t_stat >= t_min:
                        return None, None, None
                    splits.append(two)
                    sharing[two] = True
        range_m, velocity = solve_two_looks(readings[0], readings[1], c1, c2)
        range_m = np.mod(range_m, self.span_m)
        order = np.argsort(range_m)
        rank = np.argsort(order)
        level = 0.5 * (a.power_db[i] + b.power_db[j])
        rows = self.ml.refine_rows(x, make_targets(int(frame_index), range_m[order], level[order],
                                                   velocity_mps=velocity[order]))
        if splits:  # two targets of one peak: their fits are coupled, RELAX needs more passes
            for _ in range(_SHARED_PASSES):
                self._frame_ml.refine_rows(x, rows)
                self.ml.refine_rows(x, rows)
        if rows.size > 1:  # a shared peak's pair keeps its split: read alone, each would take the whole peak
            self._restart_close(x, rows, skip=sharing[order])
        return rows, [(int(rank[two[0]]), int(rank[two[1]])) for two in splits], rank

    def _split_shared(self, x, side: int, two: np.ndarray, readings: list, peak_m: float, c1: float, c2: float,
                      spectrum: np.ndarray) -> tuple[float, float]:
        """The two readings of one peak of period ``side`` that holds two targets, in place;
        returns the split's statistic and its threshold (:mod:`hil.processing.pairing`).

        The targets' readings in the other period are their own peaks, so each target's
        reading here fixes its range and rate. Both readings are searched over
        ``+-_SPLIT_BINS`` around the peak's ``peak_m`` (each in its own pair's fold of the
        axis; 0.05-bin grid): the pair whose two targets' frame-coherent fit (one amplitude
        each over every period, the phase from period to period included) explains the most
        energy. A fit of this period alone cannot tell two tones of one peak apart (the ML
        refinement from the peak stayed 0.1-0.3 m off); the phase between periods can. The
        statistic is ``(E_2 - E_1) / sigma^2`` over this period's samples (one amplitude per
        period and tone): the two tones found against the best single tone near the peak.
        """
        rp = self.range_plan
        rows = np.flatnonzero(rp.chirp_phase == side)
        samples = np.flatnonzero(np.isin(self.schedule.chirp, rows))
        group = np.searchsorted(rows, self.schedule.chirp[samples])
        # the other pairs' targets (their current readings) fitted over the frame and removed
        others = np.setdiff1d(np.arange(readings[0].size), two)
        xx = np.asarray(x).astype(np.complex128)
        if others.size:
            r_o, v_o = solve_two_looks(readings[0][others], readings[1][others], c1, c2)
            xx = xx - coherent_fit(xx, self.ml.k, self.ml.t, np.mod(r_o, self.span_m), v_o)[0].sum(axis=0)
        # each pair's fold of the shared reading (0 or +-span; the reading may be split already)
        fold = (np.round((readings[side][two] - peak_m) / self.span_m) * self.span_m)[:, None]
        cells = np.linspace(-_SPLIT_BINS, _SPLIT_BINS, 40 * int(_SPLIT_BINS) + 1)
        d = cells * rp.bin_m * rp.zero_pad
        own = readings[1 - side][two][:, None]
        # Each target's shared reading over +-_SPLIT_BINS; the pair (u, w) whose two targets'
        # frame-coherent fit (one amplitude each over every period: the phase from period to
        # period is used, which tells two targets of one peak apart) explains the most energy.
        grid = peak_m + d[None, :] + fold  # (2, n_d)
        r, v = solve_two_looks(*((grid, own) if side == 0 else (own, grid)), c1, c2)
        kk, tt = self.ml.k, self.ml.t
        # Along the grid both targets' phases move alike, by alpha_n per step (R and v are
        # linear in the shared reading, with the same slopes): steering at step i is the
        # first step's times exp(j i alpha_n), and the two targets' cross products depend on
        # the difference of their steps only.
        n_d, n = d.size, kk.size
        alpha = kk * ((r[0, 1] - r[0, 0]) + (v[0, 1] - v[0, 0]) * tt)  # (n,)
        shifts = np.empty((2 * n_d - 1, n), dtype=np.complex128)  # exp(j m alpha_n), m = -(n_d - 1) .. n_d - 1
        shifts[n_d - 1] = 1.0
        # products of one factor (numpy's complex exp is ~8x slower; 1e-14 apart after 120 steps)
        np.cumprod(np.broadcast_to(np.exp(1j * alpha), (n_d - 1, n)), axis=0, out=shifts[n_d:])
        shifts[:n_d - 1] = np.conj(shifts[n_d:][::-1])
        base = np.exp(1j * kk[None, :] * (r[:, :1] + v[:, :1] * tt[None, :]))  # (2, n): each target's first step
        steps = shifts[n_d - 1:]  # exp(j i alpha_n), i = 0 .. n_d - 1
        b_all = np.conj(steps) @ (np.conj(base) * xx[None, :]).T  # (n_d, 2): conj(s_t,i) . x
        q = shifts @ (np.conj(base[0]) * base[1])  # (2 n_d - 1,): sum conj(s_0,u) s_1,w at w - u
        cross = q[np.arange(n_d)[None, :] - np.arange(n_d)[:, None] + n_d - 1]  # (n_d, n_d) [u, w]
        det = np.maximum(n * n - np.abs(cross) ** 2, 1e-9 * n * n)
        b0, b1 = b_all[:, 0][:, None], b_all[:, 1][None, :]
        power = (n * np.abs(b0) ** 2 + n * np.abs(b1) ** 2 - 2.0 * (cross * np.conj(b0) * b1).real) / det
        u, w_ = np.unravel_index(int(np.argmax(power)), power.shape)
        r, v = np.array([r[0, u], r[1, w_]]), np.array([v[0, u], v[1, w_]])
        choice = np.array([grid[0, u], grid[1, w_]])
        # The statistic over the shared look's periods (one amplitude per period and tone):
        # the most two tones explain anywhere on the grid against the most one tone does
        # (a likelihood ratio for a second tone: both maximised).
        energy2 = np.zeros((n_d, n_d))
        energy1 = np.zeros(n_d)
        for g in range(rows.size):
            idx = samples[group == g]
            m = idx.size
            bg = np.conj(steps[:, idx]) @ (np.conj(base[:, idx]) * xx[idx][None, :]).T  # (n_d, 2)
            qg = shifts[:, idx] @ (np.conj(base[0, idx]) * base[1, idx])
            cg = qg[np.arange(n_d)[None, :] - np.arange(n_d)[:, None] + n_d - 1]
            dg = np.maximum(m * m - np.abs(cg) ** 2, 1e-6 * m * m)
            b0, b1 = bg[:, 0][:, None], bg[:, 1][None, :]
            energy2 += (m * np.abs(b0) ** 2 + m * np.abs(b1) ** 2 - 2.0 * (cg * np.conj(b0) * b1).real) / dg
            energy1 += (np.abs(bg) ** 2).max(axis=1) / m
        readings[side][two] = choice
        sigma2 = noise_variance(spectrum[rows], rp.window)
        trials = 2.0 * _SPLIT_BINS / 2.0 + 1.0  # independent splits searched: the span in Rayleigh cells (2 bins)
        return float((energy2.max() - energy1.max()) / sigma2), split_threshold(rows.size, self._pfa, trials)

    def _coherence(self, x, r1, r2, c1, c2, mask) -> np.ndarray:
        """Coherence across the periods of each candidate pair's target, 0..1.

        A pair's two readings give a hypothesis ``(R, v)`` (Eqs. 18-19) that predicts every
        sample's phase, the phase from one period to the next included. For the right pair
        the periods' matched sums add in phase (``|sum_p a_p|^2 / (P sum_p |a_p|^2)`` near
        1); two targets at one speed read as the crossed pairs too (same readings, each
        period alone cannot tell), but their hypotheses' phase from period to period is off
        by ``4 pi f_c (v' - v) dt / c``, tens of radians: random.
        """
        coh = np.zeros(mask.shape)
        i, j = np.nonzero(mask)
        if i.size == 0 or self.ml.n_groups < 2:
            return coh
        range_m, velocity = solve_two_looks(r1[i], r2[i, j], c1, c2)
        range_m = np.mod(range_m, self.span_m)
        sums = self.ml.group_sums(x, range_m, velocity)  # (pairs, periods)
        total = np.abs(sums.sum(axis=1)) ** 2
        coh[i, j] = total / np.maximum(sums.shape[1] * np.sum(np.abs(sums) ** 2, axis=1), 1e-300)
        return coh


def shared_peak_candidates(pairs: list[tuple[int, int]], feasible: np.ndarray, level_a: np.ndarray,
                           level_b: np.ndarray, speed_cost: np.ndarray) -> list[tuple[int, int, list[int]]]:
    """Candidate second partners for peaks left unpaired, best first.

    Two targets whose readings in one period coincide within a few bins (fp+ of one at fp+
    of the other, while their fp- lie apart) give one peak there and two in the other period;
    one-to-one pairing leaves one of the two unpaired. A peak left over in one period may be
    paired with an already paired peak of the other that can hold it: the implied rate
    within ``max_speed_mps`` (``feasible``) and that peak's level at least the leftover's
    less ``_SHARED_LEVEL_DB`` (it holds the leftover's power plus its own partner's, give or
    take their relative phase: two tones a fraction of a bin apart in antiphase cancel). They are ordered by how near that peak's level is to the sum of its
    two partners' levels (two tones in one bin add in power on average), then the slowest;
    the caller tries them in turn.

    Parameters
    ----------
    pairs : list of (int, int)
        One-to-one pairs (index into period 1's, period 2's peaks).
    feasible : numpy.ndarray of bool, shape (n_a, n_b)
    level_a, level_b : numpy.ndarray
        Peak levels, dB.
    speed_cost : numpy.ndarray, shape (n_a, n_b)
        ``|v| / max_speed_mps`` of each pair.

    Returns
    -------
    list of (leftover, side, candidates)
        ``side`` 0: a leftover of period 1, candidates peaks of period 2; 1: the reverse.
        Strongest leftover first.
    """
    out = []
    partner = [dict(pairs), {j: i for i, j in pairs}]  # per period: peak -> its partner in the other
    levels = (np.asarray(level_a, dtype=np.float64), np.asarray(level_b, dtype=np.float64))
    left_over = [(levels[side][k], side, int(k)) for side in (0, 1) for k in range(levels[side].size)
                 if int(k) not in partner[side]]
    for _, side, left in sorted(left_over, reverse=True):
        other = 1 - side
        ok = feasible if side == 0 else feasible.T  # [leftover, candidate]
        speed = speed_cost if side == 0 else speed_cost.T
        scored = []
        for cand, its_partner in partner[other].items():
            if not ok[left, cand] or levels[other][cand] < levels[side][left] - _SHARED_LEVEL_DB:
                continue
            both = 10.0 * np.log10(10.0 ** (levels[side][left] / 10.0) + 10.0 ** (levels[side][its_partner] / 10.0))
            scored.append((abs(levels[other][cand] - both) + speed[left, cand], int(cand)))
        if scored:
            out.append((left, side, [c for _, c in sorted(scored)]))
    return out


def plan(schedule, **options) -> PatternPlan:
    """Processing of an ``fmcw_pattern`` schedule (see the module docstring)."""
    return PatternPlan(schedule, **options)


register_method(FmcwPattern, plan)
