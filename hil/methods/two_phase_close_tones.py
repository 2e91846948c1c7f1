"""Shared pieces of the ``two_phase`` close-target handling (US 7,928,897 B2, 5th
embodiment): the thresholds both :mod:`hil.methods.two_phase_close` and
:mod:`hil.methods.two_phase_close_split` (FIG. 17) apply, the joint fit of one ramp
direction's two tones, and the rows a fit gives. One module, so the two handlers import
the same values and functions instead of mirroring them (the FIG. 17 module used to keep
copies of these constants and import the other handler lazily to avoid a cycle).
"""
from __future__ import annotations

import logging
from typing import Any

import numpy as np

from hil.processing import angle
from hil.processing.tones import fit_two_tones

__all__ = ["CLOSE_BINS", "MIN_SPLIT_BINS", "COINCIDENT_BINS", "SHAPE_EXCESS", "close_bins"]

log = logging.getLogger("hil.methods.two_phase_close")

CLOSE_BINS = 6.0  # beats this close (unpadded bins, either direction: 3 m) are fitted jointly (_close_bins)
MIN_SPLIT_BINS = 0.35  # least distance of the two fitted tones (a tone and its derivative fit anything)
_LEFTOVER_BINS = 1.5  # ... or with a beat this close to a refitted target's (the first pass's merged beat)
_ONE_DIRECTION = 0.03  # separated tones whose phase-1 sines differ less (and velocities, _one_target) are one target
_WEAK_TONE = 0.03  # a second tone weaker than this (power ratio, Capon's peak floor) is noise
COINCIDENT_BINS = 0.6  # fitted beats this close on both directions: one beat, split in angle
_MIN_ANGLE_SPLIT = 0.03  # least sine distance of the two plane waves (a fifth of the beamwidth)
_SAME_VELOCITY_MPS = 0.5  # an angle split must give about the velocity the beats' distance says
SHAPE_EXCESS = 0.08  # a peak whose profile departs from one tone's by this (of its power) may hold two


def _win(window: tuple, i: int) -> tuple[float, float]:
    """Target ``i``'s velocity window: ``window`` is one (lo, hi) for both targets or a
    pair of them, one per first-pass target (variable dt: each from its own track)."""
    return window[i] if isinstance(window[0], tuple) else window


def _union(window: tuple) -> tuple[float, float]:
    """The smallest window holding both targets' (:func:`_win`)."""
    a, b = _win(window, 0), _win(window, 1)
    return (min(a[0], b[0]), max(a[1], b[1]))


def close_bins(plan: Any) -> float:
    """``CLOSE_BINS`` in the plan's FFT bins (zero padding counted)."""
    return CLOSE_BINS * plan.n_fft / plan.waveform.samples_per_ramp


def _debug(*args: Any) -> None:
    log.debug("two_phase close targets: %s", " ".join(map(str, args)))


def _tone_sines(plan: Any, snaps: np.ndarray, phases: np.ndarray) -> tuple[float, float] | None:
    """Apparent sines of one separated tone: the strongest peak of each phase, refined."""
    return plan.strongest_sines(np.asarray(snaps)[None], phases)[0]


def _fit_side(plan: Any, side: Any, pos: list[float], vel: list[float], reach: float):
    """Both tones of one ramp direction: (positions at t_ref, per-ramp amplitudes (2, J),
    apparent sines of each) or None."""
    mig = plan._migration_bins_per_mps_s
    if abs(pos[0] - pos[1]) < MIN_SPLIT_BINS:  # start them apart; the fit moves them
        pos = [pos[0] - 0.5, pos[1] + 0.5]
    track = [p + v * mig * (side.times - plan._t_ref) for p, v in zip(pos, vel)]
    pa, pb, alpha = fit_two_tones(side.windowed, plan._window.astype(np.float64), track[0], track[1],
                                  n_fft=plan.n_fft, sign=side.sign, reach=reach, min_split=MIN_SPLIT_BINS)
    moved = [float(np.mean(pa - track[0])) + pos[0], float(np.mean(pb - track[1])) + pos[1]]
    sines = plan.strongest_sines(alpha, side.phases)  # _tone_sines of both tones at once
    if sines[0] is None or sines[1] is None:
        _debug("no sines", side.sign, pos, moved)
        return None
    return moved, alpha, sines


def _one_target(plan: Any, sines: list, window: tuple[float, float]) -> bool:
    """Whether two tones split from one beat, with apparent sines ``sines`` = ((u1, u2),
    (u1, u2)), are one target: their phase-1 sines within ``_ONE_DIRECTION`` and their
    Eq. 1 velocities within ``_SAME_VELOCITY_MPS``. (Phase 1's sine alone does not tell:
    the apparent sine carries the velocity's phase advance, and two targets 12 deg and
    1.4 m/s apart had phase-1 sines 0.01 apart, velocities 13.89 and 12.50 m/s.)"""
    if abs(sines[0][0] - sines[1][0]) >= _ONE_DIRECTION:
        return False
    return abs(plan.velocity(*sines[0], window) - plan.velocity(*sines[1], window)) < _SAME_VELOCITY_MPS


def _angle_split(plan: Any, up: Any, dn: Any, pos_up: float, pos_dn: float, v: float,
                 window: tuple[float, float]) -> list | None:
    """Two targets in one beat on both ramp directions (same range and velocity): two plane
    waves fitted to each phase's covariance (:func:`hil.processing.angle.two_source_fit`),
    paired across the phases by level within Eq. 18's window."""
    window = _union(window)
    m_up = plan._snapshots(up.windowed, pos_up, up.sign, up.times, v)
    m_dn = plan._snapshots(dn.windowed, pos_dn, dn.sign, dn.times, v)
    found = []
    for p in (1, 2):
        x = np.vstack([plan._per_phase(m_up, up.phases, p), plan._per_phase(m_dn, dn.phases, p)]).astype(np.complex128)
        cov = x.T @ x.conj() / x.shape[0]
        u, power = angle.two_source_fit(cov, plan.grid, positions_m=plan.calc_positions_m,
                                        wavelength_m=plan.wavelength_m, min_separation=_MIN_ANGLE_SPLIT)
        found.append((plan._to_real(plan._fold(u)), power))
    (u1, p1), (u2, p2) = found
    if min(p1.min() / p1.max(), p2.min() / p2.max()) < _WEAK_TONE:
        return None
    w = plan.waveform
    pairs = angle.pair_peaks(u1, p1, np.ones(2), u2, p2, np.ones(2), spacing_m=w.element_spacing_m,
                             delta_t_s=plan.delta_t_s, wavelength_m=plan.wavelength_m, v_min_mps=window[0],
                             v_max_mps=window[1])
    if len(pairs) != 2:
        return None
    out = []
    for i, j in pairs:
        vel = plan.velocity(float(u1[i]), float(u2[j]), window)
        row = (0.5 * (pos_up + pos_dn) * plan.bin_m, vel, plan.true_azimuth_deg(float(u1[i]), vel),
               10.0 * np.log10(max(float(p1[i]), 1e-30)))
        out.append((row, (pos_up, pos_dn)))
    return out


def _one_side_rows(plan: Any, side: Any, k: int, fit: tuple, window: tuple[float, float], *,
                   predict: bool = True) -> list:
    """(row, positions) of both tones of one ramp direction's fit (``k``: 0 up, 1 down):
    its separated snapshots give the sines and velocity, its beat corrected by ``f_D`` the
    range; the other direction's beat predicted from the velocity (or None without
    ``predict``: a schedule of up ramps only)."""
    to_bins = 2.0 / plan.wavelength_m / plan.bin_hz
    moved, alpha, sines = fit
    out = []
    for i in (0, 1):
        s1, s2 = plan._per_phase(alpha[i], side.phases, 1), plan._per_phase(alpha[i], side.phases, 2)
        u1, u2, level = plan.refine_pair(s1, s2, *sines[i])
        v = plan.velocity(u1, u2, _win(window, i))
        shift = 2.0 * v * to_bins
        pos = (moved[i], moved[i] - shift) if k == 0 else (moved[i] + shift, moved[i])
        row = (0.5 * (pos[0] + pos[1]) * plan.bin_m, v, plan.true_azimuth_deg(u1, v),
               10.0 * np.log10(max(level, 1e-30)))
        out.append((row, pos if predict else (moved[i], None)))
    return out


def _tones(rows: list, used: list, k: int, skip: int) -> list[tuple[float, float]]:
    """(position, velocity) on side ``k`` of every row but ``skip`` (the known tones there)."""
    return [(u[k], r[1]) for m, (r, u) in enumerate(zip(rows, used)) if m != skip and u[k] is not None]
