"""Fast synthesis: what a tick table fixes is computed once, each frame adds what moves.

A mock bench plays the same tick tables frame after frame, so most of the beat-phase
integral of ``docs/simulation.md`` is the same every frame. Linearity of the VCO's
second-order response splits the trajectory of a frame into

    f(t) = f'(t) + Re(s0 e^{p t}),

``f'`` the response to the table's own steps from rest (a property of the table) and
``s0 e^{p t}`` the free decay of whatever state the frame starts in (the previous frame,
the gap, the first step). Per table (:class:`TablePlan`) and per target and tick offset
(:class:`TargetPlan`) the phase is precomputed in float64, so that a frame needs, per
target and sample, a handful of multiply-adds with per-frame scalars:

    cycles = P + frac(f_ref a) - C d - Re(Z A)

(``a`` the target's delay at the frame start, ``d`` and ``Z = e^{p d}`` scalars). The
free-decay term is added exactly on the first samples, where it is not yet below
``ETA_CYCLES``; samples whose delay window reaches back before the frame, and targets the
precomputation does not cover (a delay window crossing a tick boundary during the frame,
a target leaving the simulated range), are evaluated with the general closed form of
:class:`~mocks.rf.trajectory.VcoTrajectory`. Derivation and error bounds:
``docs/simulation.md``, "How it is computed fast".
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.signal import lfilter

from mocks.rf.scene import SPEED_OF_LIGHT, PointTarget
from mocks.rf.trajectory import VcoTrajectory
from mocks.rf.vco import VcoModel

#: The free-decay term of the VCO state is added where it can exceed this many cycles.
ETA_CYCLES = 1e-15
#: Segments shorter than this are rounding artefacts of re-basing (as in trajectory.py).
_SLIVER_S = 1e-12
#: Per-target precomputations kept per table (one per target and tick offset in use).
_TARGET_PLANS_KEPT = 64
#: Window sums of at most this many tick integrals are added directly (full precision).
_DIRECT_SUM_TICKS = 32


class History(NamedTuple):
    """The VCO before a frame: segments re-based so the previous frame ended at 0.

    ``start`` strictly increasing (s), ``f_cmd`` (Hz), ``state`` (complex deviation at each
    segment start, Hz); the last segment is open-ended (the modulator holds its last code).
    """

    start: np.ndarray
    f_cmd: np.ndarray
    state: np.ndarray


class FrameState(NamedTuple):
    """The VCO's part of one frame: free-decay state and the segments before tick 0."""

    s0: complex            #: initial state of the free decay ``Re(s0 e^{p t})``, Hz
    h_start: np.ndarray    #: history segment starts in frame-local time (all < 0 or = -keep)
    h_f: np.ndarray
    h_c: np.ndarray


class TablePlan:
    """What one tick table fixes for the whole RF world (VCO response from rest, sample times).

    Parameters
    ----------
    tables : TickTables
    vco : VcoModel
    phase_centres_m : ndarray
        ``x_tx + x_rx`` of each switch element.
    """

    def __init__(self, tables, vco: VcoModel, phase_centres_m: np.ndarray) -> None:
        self.tables = tables
        self.vco = vco
        self.pole = vco.pole
        self.f_ref = vco.f_ref_hz
        n, T, g = tables.n_ticks, tables.tick_period_s, tables.gate_delay_s
        self.n, self.T, self.g = n, T, g
        self.duration = tables.duration_s
        self.ticks = np.arange(n, dtype=np.float64) * T
        self.f_cmd = np.asarray(vco.static_frequency(tables.dac_code), dtype=np.float64).reshape(n)
        self.idx = tables.sample_ticks
        self.t_s = self.idx * T + g
        self.x_sum = phase_centres_m[tables.element[self.idx]]
        dev = self.f_cmd - self.f_ref
        p = self.pole
        if p is None:
            self.c0 = np.zeros(n, dtype=np.complex128)
            self.lam_pow = np.zeros(n, dtype=np.complex128)
            seg = dev * T
            e_g = 0.0
        else:
            lam = complex(np.exp(p * T))
            steps = np.diff(self.f_cmd, prepend=self.f_cmd[0])  # the first step depends on the frame
            self.c0 = lfilter([1.0], [1.0, -lam], -vco.step_coupling * steps)
            self.c0[np.abs(self.c0) < 1e-290] = 0.0  # ringing decayed to nothing: no subnormals
            seg = dev * T + (self.c0 * (np.expm1(p * T) / p)).real
            lam_pow = np.exp(p * self.ticks)
            lam_pow[np.abs(lam_pow) < 1e-300] = 0.0  # no subnormal arithmetic later
            self.lam_pow = lam_pow
            e_g = complex(np.expm1(p * g) / p)
        self.seg = seg  # integral of f' - f_ref over each tick, cycles
        self.cum0 = np.concatenate(([0.0], np.cumsum(seg[:-1])))
        i = self.idx
        # I'(t_s): integral of f' - f_ref from 0 to each sample instant (rest start).
        self.i_t0 = self.cum0[i] + dev[i] * g + (self.c0[i] * e_g).real
        # f'(t_s): the frequency at each sample instant (rest start), Hz (IF filter only).
        self.f_at_t = self.f_cmd[i] + (0.0 if p is None else (self.c0[i] * np.exp(p * g)).real)
        self._targets: dict[tuple[int, int], TargetPlan] = {}
        self._tau_var: dict[int, np.ndarray] = {}
        self._tau_range: dict[int, tuple[float, float]] = {}

    def same_as(self, tables) -> bool:
        """Whether ``tables`` holds the same content as the tables this plan was made for."""
        t = self.tables
        return tables is t or (
            tables.tick_period_s == t.tick_period_s and tables.gate_delay_s == t.gate_delay_s
            and tables.n_ticks == t.n_ticks and np.array_equal(tables.dac_code, t.dac_code)
            and np.array_equal(tables.sample_mask, t.sample_mask)
            and np.array_equal(tables.element, t.element))

    # -- per frame: the VCO state --------------------------------------------------------
    def frame_state(self, hist: History | None, gap_s: float, keep_s: float) -> FrameState:
        """Shift the history by the gap, cut it at ``-keep_s`` and find the free-decay state."""
        p = self.pole
        if hist is None:  # settled at the first code forever
            return FrameState(0j, np.array([-keep_s]), self.f_cmd[:1].copy(), np.zeros(1, np.complex128))
        start = hist.start - gap_s
        k0 = max(int(np.searchsorted(start, -keep_s, side="right")) - 1, 0)
        start, f, c = start[k0:].copy(), hist.f_cmd[k0:], hist.state[k0:].copy()
        if start[0] < -keep_s:  # a long gap advances the held segment
            if p is not None:
                c[0] *= np.exp(p * (-keep_s - start[0]))
            start[0] = -keep_s
        if p is None:
            return FrameState(0j, start, f, c)
        c_before = complex(c[-1] * np.exp(p * (0.0 - start[-1])))
        s0 = c_before - self.vco.step_coupling * (self.f_cmd[0] - f[-1])
        return FrameState(s0, start, f, c)

    def history_after(self, st: FrameState, keep_s: float) -> History:
        """The last ``keep_s`` of the frame's trajectory, re-based so the frame's end is 0."""
        p, D = self.pole, self.duration
        t_from = D - keep_s
        if t_from >= 0.0:
            k0 = int(np.searchsorted(self.ticks, t_from, side="right")) - 1
            start = self.ticks[k0:].copy()
            f = self.f_cmd[k0:]
            c = self.c0[k0:] + st.s0 * self.lam_pow[k0:]
        else:  # a frame shorter than the kept history: older segments stay in
            start = np.concatenate((st.h_start, self.ticks))
            f = np.concatenate((st.h_f, self.f_cmd))
            c = np.concatenate((st.h_c, self.c0 + st.s0 * self.lam_pow))
            k0 = max(int(np.searchsorted(start, t_from, side="right")) - 1, 0)
            start, f, c = start[k0:].copy(), f[k0:], c[k0:]
            t_from = max(t_from, float(start[0]))
        if p is not None:
            c[0] *= np.exp(p * (t_from - start[0]))
        start[0] = t_from
        if start.size > 1 and start[1] - start[0] < _SLIVER_S:
            start, f, c = start[1:], f[1:], c[1:]
        return History(start - D, f, c)

    def trajectory(self, st: FrameState, n_ticks: int) -> VcoTrajectory:
        """The general closed form over the history and the first ``n_ticks`` ticks."""
        p, fref = self.pole, self.f_ref
        h_start, h_f, h_c = st.h_start, st.h_f, st.h_c
        dur = np.diff(np.append(h_start, 0.0))
        h_seg = (h_f - fref) * dur
        if p is not None:
            h_seg = h_seg + (h_c * (np.expm1(p * dur) / p)).real
        h_cum = -np.cumsum(h_seg[::-1])[::-1]
        k = slice(0, n_ticks)
        c = self.c0[k] + st.s0 * self.lam_pow[k]
        cum = self.cum0[k].copy()
        if p is not None:
            cum += (st.s0 * (self.lam_pow[k] - 1.0) / p).real
        return VcoTrajectory(np.concatenate((h_start, self.ticks[k])),
                             np.concatenate((h_f, self.f_cmd[k])), np.concatenate((h_c, c)),
                             p, fref, np.concatenate((h_cum, cum)))

    # -- per target ---------------------------------------------------------------------
    def tau_var(self, k: int, tgt: PointTarget) -> np.ndarray:
        """Delay at each sample minus the delay at the frame start ``a``, s."""
        tv = self._tau_var.get(k)
        if tv is None:
            tv = (2.0 * tgt.velocity_mps * self.t_s
                  - self.x_sum * math.sin(tgt.azimuth_rad)) / SPEED_OF_LIGHT
            tv.setflags(write=False)
            self._tau_var[k] = tv
            self._tau_range[k] = (float(tv.min()), float(tv.max())) if tv.size else (0.0, 0.0)
        return tv

    def tau_var_range(self, k: int) -> tuple[float, float]:
        """Smallest and largest :meth:`tau_var` of target ``k`` (after that call), s."""
        return self._tau_range[k]

    def target(self, k: int, tgt: PointTarget, m: int) -> TargetPlan:
        """Precomputed phase of target ``k`` whose delay window starts ``m`` ticks back."""
        tp = self._targets.get((k, m))
        if tp is None:
            if len(self._targets) >= _TARGET_PLANS_KEPT:  # movers change m now and then
                self._targets.clear()
            tp = TargetPlan(self, self.tau_var(k, tgt), m)
            self._targets[(k, m)] = tp
        return tp


class TargetPlan:
    """Phase of one target at every sample, up to the per-frame scalars (see module docstring).

    For a delay ``tau = a + tau_var`` whose window starts in tick ``j = i - m`` of sample
    tick ``i`` (offset ``dt = d - tau_var``, ``d = g + m T - a``)::

        P = F_j tau_var + (cum'_i - cum'_j) + (F_i - f_ref) g + Re(c'_i E_g) + Re(c'_j / p)
        C = F_j - f_ref,          A = (c'_j / p) e^{-p tau_var}

    with ``P`` reduced modulo 1. Samples with ``j < 0`` hold junk and are always replaced.
    """

    def __init__(self, plan: TablePlan, tau_var: np.ndarray, m: int) -> None:
        self.m = m
        i = plan.idx
        j = np.maximum(i - m, 0)
        dev = plan.f_cmd - plan.f_ref
        if m <= _DIRECT_SUM_TICKS:
            window = np.zeros(i.size)
            for back in range(1, m + 1):  # sum of whole tick integrals, no large prefix sums
                window += plan.seg[np.maximum(i - back, 0)]
        else:
            window = plan.cum0[i] - plan.cum0[j]
        P = plan.f_cmd[j] * tau_var + window + (plan.i_t0 - plan.cum0[i])
        self.C = dev[j]
        self.F_win = plan.f_cmd[j]  # command at the window start (IF filter only)
        self.f_base: dict[float, np.ndarray] = {}  # f'(t_s) - (1 - beta) F_j per beta (beat.py)
        if plan.pole is not None:
            q = plan.c0[j] / plan.pole
            P += q.real
            A = q * np.exp(-plan.pole * tau_var)
            self.Ar, self.Ai = A.real.copy(), A.imag.copy()
        else:
            self.Ar = self.Ai = None
        self.P = P - np.floor(P)
        self.n_back = int(np.searchsorted(i, m, side="left"))  # samples whose window starts before tick 0
        self._decay: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def decay(self, plan: TablePlan, tau_var: np.ndarray, end: int) -> tuple[np.ndarray, np.ndarray]:
        """``e^{p t_s}`` and ``e^{p (u_s - d)}`` for samples ``n_back..end`` (free-decay term)."""
        got = self._decay.get(end)
        if got is None:
            sl = slice(self.n_back, end)
            t = plan.t_s[sl]
            got = (np.exp(plan.pole * t),
                   np.exp(plan.pole * ((t - (plan.g + self.m * plan.T)) - tau_var[sl])))
            if len(self._decay) > 16:
                self._decay.clear()
            self._decay[end] = got
        return got
