"""The beat tones of a batch of frames played with one tick table (the fast path).

:func:`beat_batch` returns, per frame and sample, the sum over targets of
``A exp(j 2 pi integral_{t - tau}^{t} f(u) du)`` as separate real and imaginary arrays.
The phase is computed in float64 from the precomputed :class:`~mocks.rf.plan.TargetPlan`
terms (or the general closed form where they do not apply) and reduced to
``[-1/2, 1/2]`` cycles before the sine and cosine, which run in float32 when the ADC
cannot tell the difference (``precise=False``) and in float64 otherwise. Every operation
is elementwise over the (frames, samples) arrays, so a frame's values do not depend on
the batch it was computed in.

With an :class:`~mocks.rf.iffilter.IfFilter`, each tone is also multiplied by ``H`` at its
instantaneous frequency ``f(t) - (1 - 2 v / c) f(t - tau)`` (the time derivative of the
beat phase, the element's switched path length held), computed in float64 from the same
terms as the phase: ``f'(t_s) - (1 - beta) (F_j + Re(p e^{p d} A_s))`` plus the free decay.
"""
from __future__ import annotations

import cmath
import math
from collections.abc import Sequence

import numpy as np

from mocks.rf.iffilter import IfFilter
from mocks.rf.plan import ETA_CYCLES, FrameState, TablePlan, TargetPlan
from mocks.rf.scene import SPEED_OF_LIGHT, PointTarget
from mocks.rf.trajectory import VcoTrajectory

_TWO_PI = 2.0 * math.pi


class _Trajectories:
    """Per frame, the general closed form over the history and as many ticks as asked."""

    def __init__(self, plan: TablePlan, states: Sequence[FrameState]) -> None:
        self.plan, self.states = plan, states
        self._cache: dict[int, VcoTrajectory] = {}

    def get(self, b: int, n_ticks: int) -> VcoTrajectory:
        traj = self._cache.get(b)
        n_ticks = min(n_ticks, self.plan.n)
        if traj is None or traj.start_s.size - self.states[b].h_start.size < n_ticks:
            traj = self.plan.trajectory(self.states[b], n_ticks)
            self._cache[b] = traj
        return traj


def beat_batch(plan: TablePlan, targets: Sequence[PointTarget], t0s: Sequence[float],
               states: Sequence[FrameState], scene_epoch_s: float, max_delay_s: float,
               precise: bool, if_filter: IfFilter | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Sum of the target beat tones, shape ``(len(t0s), n_samples)`` each for I and Q.

    ``states[b]`` is frame ``b``'s VCO state (:meth:`TablePlan.frame_state`); dtype float64
    if ``precise`` else float32. ``if_filter``: the IF low-pass applied to each tone.
    """
    ftype = np.float64 if precise else np.float32
    n_frames, ns = len(t0s), plan.idx.size
    live = [(k, t) for k, t in enumerate(targets) if t.amplitude != 0.0]
    if ns == 0 or not live:
        return np.zeros((n_frames, ns), ftype), np.zeros((n_frames, ns), ftype)
    trajs = _Trajectories(plan, states)
    # All targets at once from here on: one pass of each ufunc over (targets, frames, samples).
    cyc = np.empty((len(live), n_frames, ns))
    tmp = np.empty((n_frames, ns))
    fb = None if if_filter is None else np.empty_like(cyc)  # instantaneous beat frequency, Hz
    unseen = []
    for row, (k, tgt) in enumerate(live):
        seen = _target_cycles(plan, k, tgt, t0s, states, scene_epoch_s, max_delay_s, trajs,
                              cyc[row], tmp, None if fb is None else fb[row])
        if seen is not None:
            unseen.append((row, ~seen))
    whole = np.rint(cyc)
    np.subtract(cyc, whole, out=cyc)  # whole cycles dropped: |cyc| <= 1/2
    del whole
    if precise:
        ph = np.multiply(cyc, _TWO_PI, out=cyc)
    else:
        ph = cyc.astype(np.float32)
        ph *= np.float32(_TWO_PI)
    cs = np.cos(ph)
    np.sin(ph, out=ph)
    for row, mask in unseen:  # a target outside (0, max_delay] returns no echo there
        cs[row][mask] = 0.0
        ph[row][mask] = 0.0
    if fb is not None:
        cs, ph = _filtered(if_filter, fb if precise else fb.astype(np.float32), cs, ph)
    # Elementwise, in target order (a BLAS product could sum differently by batch size).
    amps = [ftype(t.amplitude) for _, t in live]
    re = np.multiply(cs[0], amps[0])
    im = np.multiply(ph[0], amps[0])
    for row in range(1, len(live)):
        cs[row] *= amps[row]
        ph[row] *= amps[row]
        re += cs[row]
        im += ph[row]
    return re, im


def _filtered(filt: IfFilter, f_hz: np.ndarray, cs: np.ndarray,
              sn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(cs + j sn) H(f)`` as (real, imaginary), in place where it can (``H = conj B / |B|^2``)."""
    br, bi = filt.denominator(f_hz)
    inv = np.multiply(br, br)
    bi2 = np.multiply(bi, bi)
    inv += bi2
    np.reciprocal(inv, out=inv)
    br *= inv
    bi *= inv
    re = np.multiply(cs, br)
    np.multiply(sn, bi, out=bi2)
    re += bi2
    sn *= br
    cs *= bi
    sn -= cs
    return re, sn


def _target_cycles(plan: TablePlan, k: int, tgt: PointTarget, t0s: Sequence[float],
                   states: Sequence[FrameState], epoch: float, max_delay_s: float,
                   trajs: _Trajectories, cyc: np.ndarray, tmp: np.ndarray,
                   fb: np.ndarray | None) -> np.ndarray | None:
    """Beat cycles (mod 1) of target ``k`` into ``cyc``, its instantaneous frequency into
    ``fb`` (unless None); returns the ``seen`` mask or None (all)."""
    T, g, pole = plan.T, plan.g, plan.pole
    tv = plan.tau_var(k, tgt)
    tv_min, tv_max = plan.tau_var_range(k)
    v = tgt.velocity_mps
    keep = 1.0 - 2.0 * v / SPEED_OF_LIGHT  # d(t - tau)/dt
    # Per-frame scalars in plain Python (math, cmath), the same for a batch as for one frame.
    groups: dict[int, list[tuple[int, float, float, float, complex]]] = {}
    slow: list[int] = []
    for b, t0 in enumerate(t0s):
        a = 2.0 * (tgt.range_m + v * (t0 - epoch)) / SPEED_OF_LIGHT
        tau_lo, tau_hi = a + tv_min, a + tv_max
        if not (tau_lo > 0.0 and tau_hi <= max_delay_s):
            slow.append(b)
            continue
        m = max(0, math.ceil((tau_hi - g) / T))
        d = g + m * T - a
        if d - tv_max < -1e-14 * T or d - tv_min > T * (1.0 + 1e-14):
            slow.append(b)  # the window start crosses a tick boundary during the frame
            continue
        z = cmath.exp(pole * d) if pole is not None else 0j
        groups.setdefault(m, []).append((b, a, d, math.fmod(plan.f_ref * a, 1.0), z))
    for m, frames in groups.items():
        tp = plan.target(k, tgt, m)
        whole = len(frames) == len(t0s)
        out = cyc if whole else np.empty((len(frames), cyc.shape[1]))
        t2 = tmp if whole else np.empty_like(out)
        np.multiply.outer(np.array([f[2] for f in frames]), tp.C, out=out)
        np.subtract(tp.P, out, out=out)
        out += np.array([[f[3]] for f in frames])
        if tp.Ar is not None:
            np.multiply.outer(np.array([f[4].real for f in frames]), tp.Ar, out=t2)
            out -= t2
            np.multiply.outer(np.array([f[4].imag for f in frames]), tp.Ai, out=t2)
            out += t2
        fo = None
        if fb is not None:
            fo = fb if whole else np.empty_like(out)
            base = tp.f_base.get(keep)
            if base is None:
                base = tp.f_base.setdefault(keep, plan.f_at_t - keep * tp.F_win)
            fo[...] = base
            if tp.Ar is not None:  # f' at the window start: F_j + Re(p e^{p d} A)
                q = [keep * pole * f[4] for f in frames]
                np.multiply.outer(np.array([z.real for z in q]), tp.Ar, out=t2)
                fo -= t2
                np.multiply.outer(np.array([z.imag for z in q]), tp.Ai, out=t2)
                fo += t2
        _fix_first_samples(plan, tp, out, frames, tv, tv_max, states, trajs, fo, keep)
        if not whole:
            cyc[[f[0] for f in frames]] = out
            if fo is not None:
                fb[[f[0] for f in frames]] = fo
    seen_all = None
    for b in slow:
        traj = trajs.get(b, plan.n)
        r = (tgt.range_m + v * (t0s[b] - epoch)) + v * plan.t_s
        tau = (2.0 * r - plan.x_sum * math.sin(tgt.azimuth_rad)) / SPEED_OF_LIGHT
        seen = (tau > 0.0) & (tau <= max_delay_s)
        cyc[b] = 0.0
        cyc[b, seen] = traj.beat_cycles(plan.t_s[seen], tau[seen])
        if fb is not None:
            fb[b] = 0.0
            fb[b, seen] = _inst_freq(traj, plan.t_s[seen], tau[seen], keep)
        if not seen.all():
            if seen_all is None:
                seen_all = np.ones(cyc.shape, bool)
            seen_all[b] = seen
    return seen_all


def _inst_freq(traj: VcoTrajectory, t: np.ndarray, tau: np.ndarray, keep: float) -> np.ndarray:
    """``f(t) - keep f(t - tau)``: the time derivative of the beat phase, Hz."""
    return traj.frequency(t) - keep * traj.frequency(t - tau)


def _fix_first_samples(plan: TablePlan, tp: TargetPlan, out: np.ndarray,
                       frames: list[tuple[int, float, float, float, complex]], tv: np.ndarray,
                       tv_max: float, states: Sequence[FrameState], trajs: _Trajectories,
                       fo: np.ndarray | None = None, keep: float = 1.0) -> None:
    """Add the free decay of each frame's initial VCO state where it matters, and evaluate
    windows reaching back before the frame with the general closed form.

    ``out[row]`` holds frame ``frames[row] = (b, a, d, frac(f_ref a), e^{p d})``; ``fo``
    (unless None) its instantaneous frequency, corrected the same way.
    """
    n_back = tp.n_back
    pole = plan.pole
    if pole is not None:
        sigma = -pole.real
        by_end: dict[int, list[int]] = {}
        for row, (b, a, _, _, _) in enumerate(frames):
            s0 = states[b].s0
            if s0 == 0.0:
                continue
            # |Re(s0 (e^{p t} - e^{p u}) / p)| <= 2 |s0| / |p| e^{-sigma u}: below ETA after t_cut.
            t_cut = math.log(max(2.0 * abs(s0) / (abs(pole) * ETA_CYCLES), 1.0)) / sigma
            end = int(np.searchsorted(plan.t_s, t_cut + a + tv_max, side="right"))
            if end > n_back:
                by_end.setdefault(end, []).append(row)
        for end, rows in by_end.items():  # frames of a steady run share s0, hence end
            sl = slice(n_back, end)
            e_t, e_u = tp.decay(plan, tv, end)
            w_t = np.array([states[frames[r][0]].s0 / pole for r in rows])
            w_u = np.array([states[frames[r][0]].s0 * frames[r][4] / pole for r in rows])
            corr = (np.multiply.outer(w_t, e_t) - np.multiply.outer(w_u, e_u)).real
            if rows[-1] - rows[0] + 1 == len(rows):  # consecutive: a view, no fancy indexing
                out[rows[0]:rows[-1] + 1, sl] += corr
            else:
                out[rows, sl] += corr
            if fo is not None:  # Re(s0 e^{p t}) - keep Re(s0 e^{p (t - tau)})
                fcorr = (np.multiply.outer(w_t * pole, e_t)
                         - keep * np.multiply.outer(w_u * pole, e_u)).real
                fo[rows, sl] += fcorr
    if n_back:
        for row, (b, a, _, _, _) in enumerate(frames):
            traj = trajs.get(b, int(plan.idx[n_back - 1]) + 1)
            out[row, :n_back] = traj.beat_cycles(plan.t_s[:n_back], a + tv[:n_back])
            if fo is not None:
                fo[row, :n_back] = _inst_freq(traj, plan.t_s[:n_back], a + tv[:n_back], keep)
