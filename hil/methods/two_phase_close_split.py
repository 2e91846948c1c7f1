"""Targets close in range for FIG. 17 (``shape = "triangle_gap"``) of the ``two_phase`` kind.

Phase 1 lives on the up ramps and phase 2 on the down ramps, so neither direction alone
gives a velocity: the close-target handling of :mod:`hil.methods.two_phase_close` is done
here across the two directions.

For a pair of first-pass rows whose beats are within ``CLOSE_BINS`` on a direction, and
for a row whose beat profile departs from one tone's (``SHAPE_EXCESS``,
:func:`hil.methods.two_phase_shape.single_tone_excess`) or that has no velocity (its
cell's peaks paired with no down beat: a masked one):

1. on each direction the beat is split in two tones (:func:`hil.processing.tones.fit_two_tones`,
   following the range migration; two rows' beats ``CLOSE_BINS`` apart there keep their
   own snapshots); a direction whose fit finds no real split (the tones closer than
   ``COINCIDENT_BINS``, or, split from one beat, of one direction or one of them weak)
   stays one beat, whose phase's spectrum may still show both targets' peaks;
2. each up item (a tone, or a peak of the merged beat) gives a phase-1 sine, each down
   item a phase-2 sine; two disjoint (up, down) associations are chosen whose Eq. 1
   velocities put the down beats where they are (``up - down = 2 f_D / bin``) with the
   least total mismatch; a merged direction's beat of each target is the one its velocity
   predicts (the masked beat);
3. each target's phase-1 and phase-2 snapshots give the refined sines, velocity and true
   azimuth; the range is the mean of its up and down positions.

First-pass rows pairing one target's up beat with another's down beat (both beats shared
with rows that each have a beat of their own) are dropped (:func:`_drop_cross_pairings`).
A split is kept only when both associations are consistent within the down-peak search's
reach, both targets differ in velocity or phase-1 sine, neither duplicates another row and
(for a row split by its shape) the split explains the profile (:func:`_explains`). A
velocity-less row is first tried as one target whose down beat a neighbour's masks
(:func:`_masked_down`); a down peak no row explains within a measured row's Doppler span
is a second target in the row's up beat (the first pass searches the up ramps only).
docs/methods.md, "FIG. 17: close targets across the ramp directions".
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np

from hil.methods.two_phase_cells import _DOWN_MIN_LEVEL, _DOWN_SEARCH_BINS
from hil.methods.two_phase_close_tones import (
    _LEFTOVER_BINS, _ONE_DIRECTION, _WEAK_TONE, COINCIDENT_BINS, MIN_SPLIT_BINS, SHAPE_EXCESS, _tones,
)
from hil.methods.two_phase_close_tones import close_bins as _close_bins
from hil.methods.two_phase_shape import SHAPE_BINS, shape_excess, single_tone_excess
from hil.processing import angle_batch
from hil.processing.tones import fit_two_tones

__all__ = ["separate_close_split"]


def _spectrum_peaks(plan: Any, snaps: np.ndarray) -> list:
    """Peaks (PhasePeak, strongest first) of one phase's spectrum of snapshots (K, M)."""
    spectra = angle_batch.product_spectra(plan.waveform.spectrum, plan._cov_stack(snaps[None]), plan._mode_products)
    return plan._grid_peaks(spectra)[0]


def _items(plan: Any, side: Any, phase: int, starts: list[float], vel: list[float]) -> list:
    """(position or None, snapshots (K, M), sine, level) of the targets' candidates on one
    direction: two tones if the beat splits there, else the merged beat's peaks (position
    None: predicted later from the velocity)."""
    mig = plan._migration_bins_per_mps_s
    if len(starts) == 2 and abs(starts[0] - starts[1]) >= _close_bins(plan):  # apart here: each beat's own snapshots
        snaps = [plan._per_phase(plan._snapshots(side.windowed, p, side.sign, side.times, v), side.phases, phase)
                 for p, v in zip(starts, vel)]
        peaks = [_spectrum_peaks(plan, x) for x in snaps]
        if not (peaks[0] and peaks[1]):
            return []
        return [(starts[i], snaps[i], peaks[i][0].u, peaks[i][0].level) for i in (0, 1)]
    given = len(starts) == 2 and abs(starts[0] - starts[1]) >= MIN_SPLIT_BINS  # two measured beats
    pos = list(starts) if given else [float(np.mean(starts)) - 0.5, float(np.mean(starts)) + 0.5]
    track = [p + v * mig * (side.times - plan._t_ref) for p, v in zip(pos, vel)]
    pa, pb, alpha = fit_two_tones(side.windowed, plan._window.astype(np.float64), track[0], track[1],
                                  n_fft=plan.n_fft, sign=side.sign, reach=1.0, min_split=MIN_SPLIT_BINS)
    moved = [float(np.mean(pa - track[0])) + pos[0], float(np.mean(pb - track[1])) + pos[1]]
    power = np.mean(np.abs(alpha) ** 2, axis=1)
    snaps = [plan._per_phase(alpha[i], side.phases, phase) for i in (0, 1)]
    peaks = [_spectrum_peaks(plan, s) for s in snaps]
    # from one beat, two tones of one direction (or one of them weak) are one target's halves
    if abs(moved[0] - moved[1]) >= COINCIDENT_BINS and peaks[0] and peaks[1] and (given or (
            power.min() >= _WEAK_TONE * power.max() and abs(peaks[0][0].u - peaks[1][0].u) >= _ONE_DIRECTION)):
        return [(moved[i], snaps[i], peaks[i][0].u, float(power[i])) for i in (0, 1)]
    centre = float(np.mean(starts))
    merged = plan._per_phase(plan._snapshots(side.windowed, centre, side.sign, side.times, float(np.mean(vel))),
                             side.phases, phase)
    return [(None, merged, p.u, p.level) for p in _spectrum_peaks(plan, merged)[:2]]


def _solve(plan: Any, up: Any, dn: Any, ups: list[float], dns: list[float], vel: list[float],
           window: tuple[float, float]) -> list | None:
    """Two targets from beats ``ups`` / ``dns`` (one or two start positions each, FFT bins)
    at about velocities ``vel``: (row, (pos_up, pos_dn)) of each, or None."""
    to_bins = 2.0 / plan.wavelength_m / plan.bin_hz
    a, b = _items(plan, up, 1, ups, vel), _items(plan, dn, 2, dns, vel)
    if not a or not b or (len(a) == 1 and len(b) == 1):
        return None
    a, b = (a * 2)[:2], (b * 2)[:2]  # one item: both targets share it
    centre = (float(np.mean(ups)), float(np.mean(dns)))
    tolerance = _DOWN_SEARCH_BINS * plan.n_fft / plan.waveform.samples_per_ramp

    def pair(i: int, j: int):
        v = plan.velocity(a[i][2], b[j][2], window)
        pu, pd = a[i][0], b[j][0]
        shift = 2.0 * v * to_bins
        if pu is None and pd is None:
            pu, pd = centre
        pu = pd + shift if pu is None else pu
        pd = pu - shift if pd is None else pd
        return v, pu, pd, abs(pu - pd - shift) + max(abs(pu - centre[0]), abs(pd - centre[1])) / 4.0

    best = None
    for order in ((0, 1), (1, 0)):
        got = [pair(i, j) for i, j in zip((0, 1), order)]
        if any(not np.isfinite(g[0]) or abs(g[1] - g[2] - 2.0 * g[0] * to_bins) > tolerance for g in got):
            continue
        cost = sum(g[3] for g in got)
        if best is None or cost < best[0]:
            best = (cost, order, got)
    if best is None:
        return None
    out = []
    for i, j, (v, pu, pd, _) in zip((0, 1), best[1], best[2]):
        u1, u2, level = plan.refine_pair(a[i][1], b[j][1], a[i][2], b[j][2])
        v = plan.velocity(u1, u2, window)
        out.append(((0.5 * (pu + pd) * plan.bin_m, v, plan.true_azimuth_deg(u1, v),
                     10.0 * np.log10(max(level, 1e-30))), (pu, pd)))
    (r0, _), (r1, _) = out
    if abs(r0[1] - r1[1]) < 0.1 and abs(r0[2] - r1[2]) < 0.3:
        return None  # one target found twice
    return out


def _down_beats(plan: Any, dn: Any, pos: float, level: float, window: tuple[float, float]) -> list[float]:
    """Down peaks within the velocity window's Doppler span of an up beat at ``pos``."""
    to_bins = 2.0 / plan.wavelength_m / plan.bin_hz
    lo, hi = pos - 2.0 * window[1] * to_bins, pos - 2.0 * window[0] * to_bins
    cells = np.arange(int(np.floor(lo)) - 1, int(np.ceil(hi)) + 2)
    vals = dn.power[cells % plan.n_fft]
    peak = (vals[1:-1] > vals[:-2]) & (vals[1:-1] >= vals[2:]) & (vals[1:-1] >= _DOWN_MIN_LEVEL * level)
    out = []
    for c in cells[1:-1][peak]:
        delta, _ = plan.kernel.sub_bin(dn.power, np.array([int(c % plan.n_fft)]))
        out.append(float(c + delta[0]))
    return out


def _explains(plan: Any, sides: tuple, new: list, rest: list, pos: tuple, before: list[float]) -> bool:
    """Whether two targets split from a row at beats ``pos`` explain its profile: their
    beats within ``SHAPE_BINS`` of the row's on both directions, and on the direction that
    departed more (``before``) the stronger target, with the weaker and the other rows'
    beats (``rest``) as known tones, departs less than the row did. (The weaker's own
    excess is not asked: it is measured against its smaller level, and a beat masked by
    the stronger's is where its velocity puts it, not where the profile peaks.)"""
    reach = SHAPE_BINS * plan.n_fft / plan.waveform.samples_per_ramp
    if any(p is not None and (m is None or abs(m - p) > reach) for _, mine in new for m, p in zip(mine, pos)):
        return False
    k = int(np.argmax(before))
    (row, mine), (other, theirs) = sorted(new, key=lambda x: -x[0][3])
    known = [(theirs[k], other[1])] + [(u[k], r[1]) for r, u in rest if u[k] is not None]
    return shape_excess(plan, sides[k], mine[k], row[1], known) < before[k]


def _masked_down(plan: Any, up: Any, dn: Any, pos: float, level: float, window: tuple[float, float],
                 known: list[tuple[float, float]]) -> tuple | None:
    """One target at up beat ``pos`` whose down beat no down peak marks (masked by a
    neighbour's within a main lobe): the down beat ``d`` swept over the velocity window's
    Doppler span (quarter bins); at each ``d`` the phase-2 peaks, paired with the up beat's
    phase-1 peaks by Eq. 1, give velocities; the pairing whose velocity puts the down beat
    at ``d`` (within 0.25 bin) with the strongest phase-2 peak is kept, and refitted with
    the down tones of ``known`` (position, velocity) within ``CLOSE_BINS`` removed.
    Returns (row, (pos, d)) or None."""
    to_bins = 2.0 / plan.wavelength_m / plan.bin_hz
    m, cycles = plan.n_elements, plan.waveform.cycles
    lo, hi = pos - 2.0 * window[1] * to_bins, pos - 2.0 * window[0] * to_bins
    grid = np.arange(np.floor(4 * lo) / 4, hi + 0.25, 0.25)
    peaks1 = _spectrum_peaks(plan, plan._per_phase(plan._snapshots(up.windowed, pos, up.sign, up.times), up.phases, 1))
    if not peaks1 or not grid.size:
        return None
    snaps = plan._dtft(dn.windowed, np.repeat(grid[:, None], dn.times.size, axis=1), dn.sign)  # (T, J)
    x = snaps[:, dn.phases == 2].reshape(grid.size, cycles, m)
    spectra = angle_batch.product_spectra(plan.waveform.spectrum, plan._cov_stack(x), plan._mode_products)
    best = None
    for t, peaks2 in enumerate(plan._grid_peaks(spectra)):
        if dn.power[int(round(grid[t])) % plan.n_fft] < _DOWN_MIN_LEVEL * level:
            continue
        for p1 in peaks1:
            for p2 in peaks2:
                v = plan.velocity(p1.u, p2.u, window)
                if np.isfinite(v) and abs(pos - 2.0 * v * to_bins - grid[t]) <= 0.25 and (
                        best is None or p2.level > best[0]):
                    best = (p2.level, grid[t], p1.u, p2.u, v)
    if best is None:
        return None
    _, d, u1, u2, v = best
    near = [(p, w) for p, w in known if abs(p - d) < _close_bins(plan)]
    if near:  # the neighbour's tone removed: the strongest known one
        p, w = near[0]
        track = [q + vv * plan._migration_bins_per_mps_s * (dn.times - plan._t_ref) for q, vv in ((d, v), (p, w))]
        _, _, alpha = fit_two_tones(dn.windowed, plan._window.astype(np.float64), track[0], track[1],
                                    n_fft=plan.n_fft, sign=dn.sign, reach=0.25, min_split=MIN_SPLIT_BINS)
        s2 = plan._per_phase(alpha[0], dn.phases, 2)
    else:
        s2 = plan._per_phase(plan._snapshots(dn.windowed, d, dn.sign, dn.times, v), dn.phases, 2)
    s1 = plan._per_phase(plan._snapshots(up.windowed, pos, up.sign, up.times, v), up.phases, 1)
    u1, u2, lv = plan.refine_pair(s1, s2, u1, u2)
    v = plan.velocity(u1, u2, window)
    if not np.isfinite(v):
        return None
    d = pos - 2.0 * v * to_bins
    return (0.5 * (pos + d) * plan.bin_m, v, plan.true_azimuth_deg(u1, v), 10.0 * np.log10(max(lv, 1e-30))), (pos, d)


def _drop_cross_pairings(rows: list, used: list) -> tuple[list, list]:
    """Rows of the first pass that pair one target's up beat with another's down beat: a
    measured row whose up beat another measured row has and whose down beat a third one
    has, each of those two with its other beat its own (shared with no row). Such a ghost
    passes the Eq. 1 consistency test by chance; left in, the pair refit takes it for a
    target. Returns both lists without them."""
    meas = [n for n in range(len(rows)) if np.isfinite(rows[n][1]) and None not in used[n]]

    def sharing(n: int, k: int) -> list[int]:
        return [m for m in meas if m != n and abs(used[m][k] - used[n][k]) < MIN_SPLIT_BINS]

    ghosts = set()
    for n in meas:
        ups, dns = sharing(n, 0), sharing(n, 1)
        if any(not sharing(a, 1) and not sharing(b, 0) for a in ups for b in dns if a != b):
            ghosts.add(n)
    if not ghosts:
        return rows, used
    keep = [n for n in range(len(rows)) if n not in ghosts]
    return [rows[n] for n in keep], [used[n] for n in keep]


def separate_close_split(plan: Any, up: Any, dn: Any, rows: list, used: list,
                         velocity_window: Callable[[float], tuple[float, float] | None] | None) -> tuple[list, list]:
    """FIG. 17's close-target handling (module docstring); the same contract as
    :func:`hil.methods.two_phase_close.separate_close`."""
    if not rows or dn is None:
        return rows, used
    w = plan.waveform

    def window_at(r: float):
        return (w.v_min_mps, w.v_max_mps) if velocity_window is None else velocity_window(r)

    rows, used = _drop_cross_pairings(rows, used)
    measured = [n for n in range(len(rows)) if np.isfinite(rows[n][1]) and None not in used[n]]
    pairs = sorted((min(abs(used[i][k] - used[j][k]) for k in (0, 1)), i, j)
                   for x, i in enumerate(measured) for j in measured[x + 1:])
    taken: set[int] = set()
    new_rows: list = []
    for gap, i, j in pairs:
        window = window_at(rows[i][0])
        if gap >= _close_bins(plan) or i in taken or j in taken or window is None:
            continue
        new = _solve(plan, up, dn, [used[i][0], used[j][0]], [used[i][1], used[j][1]], [rows[i][1], rows[j][1]], window)
        if new is not None:
            (rows[i], used[i]), (rows[j], used[j]) = new
            taken.update((i, j))
    screen = single_tone_excess(plan, (up, dn), np.array([[np.nan if p is None else p for p in u] for u in used]),
                                np.array([r[1] for r in rows]))
    for n in range(len(rows)):
        row, pos = rows[n], used[n]
        window = window_at(row[0])
        if n in taken or window is None or pos[0] is None or any(
                m in taken and abs(used[m][0] - pos[0]) < _LEFTOVER_BINS for m in range(len(rows))):
            continue
        if not np.isfinite(row[1]) and n not in taken:  # masked down beat: one target, swept
            one = _masked_down(plan, up, dn, pos[0], 10.0 ** (row[3] / 10.0), window,
                               [(u[1], r[1]) for r, u in zip(rows, used) if u[1] is not None and np.isfinite(r[1])])
            if one is not None and not plan._duplicate(one[0], [x for x in rows if np.isfinite(x[1])]):
                rows[n], used[n] = one
                taken.add(n)
                continue
        if screen[n].max() < SHAPE_EXCESS:
            continue
        rest = [x for m, x in enumerate(zip(rows, used)) if m != n]
        before = [-1.0 if p is None else shape_excess(plan, side, p, row[1], _tones(rows, used, k, n))
                  for k, (p, side) in enumerate(zip(pos, (up, dn)))]
        if max(before) < SHAPE_EXCESS:
            continue  # the neighbours' known tones explain the profile
        if np.isfinite(row[1]):
            if pos[1] is None:
                continue
            candidates = [(pos[1], row[1])]
        else:  # no down beat paired: every down peak of the span, at the velocity that puts it there
            level = 10.0 ** (row[3] / 10.0)
            to_bins = 2.0 / plan.wavelength_m / plan.bin_hz
            candidates = [(d, (pos[0] - d) / (2.0 * to_bins)) for d in _down_beats(plan, dn, pos[0], level, window)]
        others = [x for m, x in enumerate(rows) if m != n and np.isfinite(x[1])]
        for d, v in candidates:
            new = _solve(plan, up, dn, [pos[0]], [d], [v, v], window)
            if new is None or any(plan._duplicate(r, others + [x for x, _ in new_rows]) for r, _ in new) or not _explains(
                    plan, (up, dn), new, rest, pos, before):
                continue
            rows[n], used[n] = new[0]
            new_rows.append(new[1])
            taken.add(n)
            break
    # a down peak no row explains within a measured row's Doppler span: a second target whose
    # up beat merged with the row's (the first pass searches the up ramps only)
    to_bins = 2.0 / plan.wavelength_m / plan.bin_hz
    downs = [u[1] for u in used if u[1] is not None] + [u[1] for _, u in new_rows]
    for n in range(len(rows)):
        row, pos = rows[n], used[n]
        window = window_at(row[0])
        if n in taken or window is None or not np.isfinite(row[1]) or None in pos:
            continue
        level = 10.0 ** (row[3] / 10.0)
        for d in _down_beats(plan, dn, pos[0], level, window):
            if any(abs(d - e) < _LEFTOVER_BINS for e in downs):
                continue
            new = _solve(plan, up, dn, [pos[0]], [pos[1], d], [row[1], (pos[0] - d) / (2.0 * to_bins)], window)
            others = [x for m, x in enumerate(rows) if m != n and np.isfinite(x[1])] + [x for x, _ in new_rows]
            if new is None or any(plan._duplicate(r, others) for r, _ in new):
                continue
            mine = min(new, key=lambda x: abs(x[1][1] - pos[1]))  # the row's own target
            if abs(mine[1][1] - pos[1]) > _LEFTOVER_BINS or abs(mine[0][1] - row[1]) > 1.0:
                continue  # the row itself must stay about where it was
            rows[n], used[n] = mine
            new_rows.append(new[1] if mine is new[0] else new[0])
            downs.append(d)
            taken.add(n)
            break
    for r, u in new_rows:
        rows.append(r)
        used.append(u)
        taken.add(len(rows) - 1)
    if not taken:
        return rows, used
    beats = [used[n] for n in taken]

    def leftover(n: int) -> bool:  # each beat of the row lies at a refitted target's on that side
        known = [(k, p) for k, p in enumerate(used[n]) if p is not None]
        return n not in taken and bool(known) and all(
            any(b[k] is not None and abs(p - b[k]) < _LEFTOVER_BINS for b in beats) for k, p in known)

    keep = [n for n in range(len(rows)) if not leftover(n)]
    return [rows[n] for n in keep], [used[n] for n in keep]
