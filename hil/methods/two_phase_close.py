"""Targets close in range for the ``two_phase`` kind (US 7,928,897 B2, 5th embodiment).

Two targets whose beats lie within 3 m of each other on the up or the down ramps
(``CLOSE_BINS`` unpadded bins; the window's main lobe and first sidelobes) leak into each
other's array snapshots: every ramp's DTFT at one beat
holds a part of the other target, with its own direction, which biases both phases'
apparent sines and, through ``T1 / dt`` (Eq. 12), the true azimuth by degrees. Here such
a pair found by the first pass (:meth:`TwoPhasePlan.process`) is fitted again:

1. on each ramp direction, both tones are fitted jointly in every ramp
   (:func:`hil.processing.tones.fit_two_tones`, following each target's range migration):
   positions and per-ramp amplitudes with the other tone removed;
2. each separated tone gives its own two phases' apparent sines (the strongest peak of
   each phase's spectrum, refined), hence an Eq. 1 velocity;
3. the up and down tones are associated the way that makes velocity and beat positions
   consistent (up - down = 2 f_D / bin);
4. each target's up and down snapshots together give the final sines, velocity, true
   azimuth (only the far direction's when one direction's tones are much closer than the
   other's, ``ALONE_BINS``: the near one's fit leaves its residual leakage); the range is
   the mean of its up and down positions. Each target's velocity candidate is taken in
   its own window (variable dt: its track's).

A direction on which the two beats coincide (closer than ``MIN_SPLIT_BINS``) cannot be
split by frequency; the pair is then left as the first pass found it. Rows of the first
pass without a velocity within half a metre of a refitted target are its leftovers (a
merged beat counted once more) and are dropped.

FIG. 17 (``shape = "triangle_gap"``: phase 1 on the up ramps, phase 2 on the down) is
handed to :func:`hil.methods.two_phase_close_split.separate_close_split`.
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np

from hil.methods.two_phase_close_split import separate_close_split
from hil.methods.two_phase_close_tones import (
    _LEFTOVER_BINS, _SAME_VELOCITY_MPS, _WEAK_TONE, CLOSE_BINS, COINCIDENT_BINS, MIN_SPLIT_BINS,
    SHAPE_EXCESS, _angle_split, _debug, _fit_side, _one_side_rows, _one_target, _tones, _win, close_bins,
)
from hil.methods.two_phase_shape import SHAPE_BINS, shape_excess, single_tone_excess

__all__ = ["separate_close", "CLOSE_BINS"]

SAME_BEAT_BINS = 0.5  # beats predicted this close on a direction are not split by frequency there
_LEFTOVER_M = 0.5
_LIVE_RATIO = 0.1  # a split's weaker refitted tone on one direction below this of the other's: not there
_MIGRATION_MPS = 0.1  # a velocity change this small moves the migration < 0.01 bin over a frame
ALONE_BINS = (3.0, 6.0)  # tones closer than [0] on one direction, [1] apart on the other: the other's snapshots alone


def _separate_up_only(plan: Any, up: Any, rows: list, used: list,
                      velocity_window: Callable[[float], tuple[float, float] | None] | None) -> tuple[list, list]:
    """:func:`separate_close` for schedules of up ramps only (FIG. 14, 16): measured rows
    whose beats are within ``CLOSE_BINS`` fitted jointly, and a measured row whose
    profile departs from one tone's split in two (the same fit, from +-0.5 bin)."""
    w = plan.waveform
    taken: set[int] = set()

    def window_at(r: float):
        return (w.v_min_mps, w.v_max_mps) if velocity_window is None else velocity_window(r)

    meas = [n for n in range(len(rows)) if np.isfinite(rows[n][1]) and used[n][0] is not None]
    pairs = sorted((abs(used[i][0] - used[k][0]), i, k) for x, i in enumerate(meas) for k in meas[x + 1:]
                   if abs(used[i][0] - used[k][0]) < close_bins(plan))
    for _, i, k in pairs:
        window = window_at(rows[i][0])
        if i in taken or k in taken or window is None:
            continue
        fit = _fit_side(plan, up, [used[i][0], used[k][0]], [rows[i][1], rows[k][1]], 1.0)
        if fit is None:
            continue
        (rows[i], used[i]), (rows[k], used[k]) = _one_side_rows(plan, up, 0, fit, window, predict=False)
        taken.update((i, k))
    screen = single_tone_excess(plan, (up, None), np.array([[np.nan if u[0] is None else u[0], np.nan]
                                                            for u in used]), np.array([r[1] for r in rows]))
    for n in np.flatnonzero(screen[:, 0] >= SHAPE_EXCESS):
        row, pos = rows[n], used[n]
        window = window_at(row[0])
        if n in taken or not np.isfinite(row[1]) or window is None:
            continue
        before = shape_excess(plan, up, pos[0], row[1], _tones(rows, used, 0, n))
        if before < SHAPE_EXCESS:
            continue
        fit = _fit_side(plan, up, [pos[0] - 0.5, pos[0] + 0.5], [row[1], row[1]], 1.0)
        if fit is None:
            continue
        power = np.mean(np.abs(fit[1]) ** 2, axis=1)
        if _one_target(plan, fit[2], window) or power.min() < _WEAK_TONE * power.max():
            continue
        new = _one_side_rows(plan, up, 0, fit, window, predict=False)
        rest = [x for m, x in enumerate(zip(rows, used)) if m != n]
        if any(plan._duplicate(r, [x for x, _ in rest if np.isfinite(x[1])]) for r, _ in new) or not _explains(
                plan, up, None, new, rest, pos, [before, -1.0]):
            continue
        (rows[n], used[n]) = new[0]
        rows.append(new[1][0])
        used.append(new[1][1])
        taken.update((n, len(rows) - 1))
    if not taken:
        return rows, used
    beats = [used[n][0] for n in taken]
    keep = [n for n in range(len(rows)) if n in taken or np.isfinite(rows[n][1]) or used[n][0] is None
            or min(abs(used[n][0] - b) for b in beats) >= _LEFTOVER_BINS]
    return [rows[n] for n in keep], [used[n] for n in keep]


def _refit_pair(plan: Any, up: Any, dn: Any, a: tuple, b: tuple, window: tuple[float, float], *,
                reach: float = 1.0, live: bool = False) -> list | None:
    """New (row, positions) of two first-pass targets ``a``, ``b`` = (row, (pos_up, pos_dn)).

    A direction on which the two beats are predicted (from the other direction's
    positions and the velocities: up - down = 2 f_D / bin) within ``SAME_BEAT_BINS`` is
    not split by frequency; the targets are then measured on the other direction alone.
    With ``live`` (a split of one beat, :func:`_split_beat`), None if the weaker fitted
    tone of one direction holds less than ``_LIVE_RATIO`` of the weaker's power on the
    other: a target has about one level on both, so the split's predicted beat was wrong.
    """
    to_bins = 2.0 / plan.wavelength_m / plan.bin_hz
    vel = [a[0][1], b[0][1]]
    given = [[a[1][k], b[1][k]] for k in (0, 1)]
    if None in given[0] or None in given[1]:
        return None
    predicted = [[given[1][i] + 2.0 * vel[i] * to_bins for i in (0, 1)],
                 [given[0][i] - 2.0 * vel[i] * to_bins for i in (0, 1)]]
    same = [abs(predicted[k][0] - predicted[k][1]) < SAME_BEAT_BINS
            and abs(given[k][0] - given[k][1]) < SAME_BEAT_BINS for k in (0, 1)]
    if all(same):  # merged on both: the positions say nothing, let the fit split both
        same = [False, False]
    fits = []
    for k, side in ((0, up), (1, dn)):
        start = given[k] if abs(given[k][0] - given[k][1]) >= MIN_SPLIT_BINS else predicted[k]
        fits.append(None if same[k] else _fit_side(plan, side, start, vel, reach))
    if fits[0] is None and fits[1] is None:
        _debug("neither direction splits", given, predicted)
        return None
    if fits[0] is None or fits[1] is None:  # one direction only: its snapshots, its beat corrected by f_D
        k = 0 if fits[0] is not None else 1
        return _one_side_rows(plan, (up, dn)[k], k, fits[k], window)
    (pu, au, su), (pd, ad, sd) = fits
    if live:  # the weaker tone about as strong on both directions (one target, one range)
        weaker = [float(np.min(np.mean(np.abs(alpha) ** 2, axis=1))) for alpha in (au, ad)]
        if min(weaker) < _LIVE_RATIO * max(weaker):
            _debug("a tone missing on one direction", weaker)
            return None
    if max(abs(pu[0] - pu[1]), abs(pd[0] - pd[1])) < COINCIDENT_BINS:
        # the fit found no real split on either direction: one beat, two directions
        merged = _angle_split(plan, up, dn, 0.5 * (given[0][0] + given[0][1]), 0.5 * (given[1][0] + given[1][1]),
                              0.5 * (vel[0] + vel[1]), window)
        if merged is not None:
            return merged
    vu = [plan.velocity(u1, u2, _win(window, i)) for i, (u1, u2) in enumerate(su)]  # tones keep their order
    vd = [plan.velocity(u1, u2, _win(window, i)) for i, (u1, u2) in enumerate(sd)]

    def mismatch(i: int, j: int) -> float:  # up tone i with down tone j
        v = 0.5 * (vu[i] + vd[j])
        return abs(vu[i] - vd[j]) / 0.5 + abs(pu[i] - pd[j] - 2.0 * v * to_bins)

    order = (0, 1) if mismatch(0, 0) + mismatch(1, 1) <= mismatch(0, 1) + mismatch(1, 0) else (1, 0)
    # a direction whose tones are much closer than the other's gives biased snapshots (the
    # fit's residual leakage, through T1 / dt, degrees of true azimuth): the far one alone
    gaps = (abs(pu[0] - pu[1]), abs(pd[0] - pd[1]))
    alone = None
    if min(gaps) < ALONE_BINS[0] and max(gaps) >= ALONE_BINS[1]:
        alone = int(np.argmax(gaps))
    out = []
    for i, j in zip((0, 1), order):
        parts = [(au[i], up.phases), (ad[j], dn.phases)] if alone is None else \
            [((au[i], up.phases), (ad[j], dn.phases))[alone]]
        m1 = np.vstack([plan._per_phase(a, ph, 1) for a, ph in parts])
        m2 = np.vstack([plan._per_phase(a, ph, 2) for a, ph in parts])
        u1, u2, level = plan.refine_pair(m1, m2, *(su[i] if alone != 1 else sd[j]))
        v = plan.velocity(u1, u2, _win(window, i))
        row = (0.5 * (pu[i] + pd[j]) * plan.bin_m, v, plan.true_azimuth_deg(u1, v),
               10.0 * np.log10(max(level, 1e-30)))
        out.append((row, (pu[i], pd[j])))
    return out


def _shares_beat(mine: float | None, pos: float | None) -> bool:
    """Whether beats ``mine`` and ``pos`` (bins of one side; None: none) are one detection
    (closer than ``MIN_SPLIT_BINS``): pairings of one cell's peaks."""
    return mine is not None and pos is not None and abs(mine - pos) < MIN_SPLIT_BINS


def _explains(plan: Any, up: Any, dn: Any, new: list, rest: list, pos: tuple, before: list[float]) -> bool:
    """Whether two targets split from the row at beats ``pos`` (``new``: (row, positions))
    explain what the row did not: their beats stay within ``SHAPE_BINS`` of the row's on
    both sides, and on the side split (the larger of ``before``, the row's
    :func:`shape_excess` per side) the stronger departs from tones less than the row
    did, with the weaker and the other rows' beats (``rest``) as known tones. (The
    weaker's own excess is not asked, as in FIG. 17's ``_explains``: it is measured
    against its smaller level, and refused a right split of a pair 1.2 bins apart,
    amplitudes 0.076 and 0.099.)"""
    reach = SHAPE_BINS * plan.n_fft / plan.waveform.samples_per_ramp
    k = int(np.argmax(before))
    side = (up, dn)[k]
    for row, mine in new:
        if any(p is not None and (m is None or abs(m - p) > reach) for m, p in zip(mine, pos)):
            _debug("split moved the beats", pos, mine)
            return False
    i = int(np.argmax([new[0][0][3], new[1][0][3]]))
    if new[1 - i][0][3] < new[i][0][3] + 10.0 * np.log10(_WEAK_TONE):
        _debug("split's weaker target is noise", new)
        return False  # (its spectrum peak, not only its fitted tone's power)
    for i in (i,):
        (row, mine), (other, theirs) = new[i], new[1 - i]
        known = [(theirs[k], other[1])] + [(u[k], r[1]) for r, u in rest if u[k] is not None]
        after = shape_excess(plan, side, mine[k], row[1], known)
        if not after < before[k]:
            _debug("split does not explain side", k, row, mine, "excess", after, "before", before, "new", new)
            return False
    return True


def _split_beat(plan: Any, up: Any, dn: Any, pos: float, window: tuple[float, float], *, side: int = 0,
                velocity: float = 0.0) -> list | None:
    """Two targets from one beat at ``pos`` (bins) of the up (``side`` 0) or the down
    ramps (1): its two tones (following the range migration at ``velocity``), their
    velocities from the separated snapshots, their beats on the other ramps where those
    velocities put them; then the pair refit. None if the tones share one direction (one
    target)."""
    this, other = (up, dn) if side == 0 else (dn, up)
    fit = _fit_side(plan, this, [pos - 0.5, pos + 0.5], [velocity, velocity], 1.0)
    if fit is None:
        return None
    moved, alpha, sines = fit
    power = np.mean(np.abs(alpha) ** 2, axis=1)
    if _one_target(plan, sines, window) or power.min() < _WEAK_TONE * power.max():
        return None  # one target (two halves of it, or it and noise)
    to_bins = 2.0 / plan.wavelength_m / plan.bin_hz
    firsts = []
    for i in (0, 1):
        v = plan.velocity(*sines[i], window)
        shift = 2.0 * v * to_bins * this.sign  # up beat - reversed down beat = 2 f_D / bin
        predicted = moved[i] - shift
        level = float(np.mean(np.abs(alpha[i]) ** 2))
        there = plan._other_position(other, predicted, level)
        there = predicted if there is None else there
        positions = (moved[i], there) if side == 0 else (there, moved[i])
        firsts.append(((0.5 * (moved[i] + there) * plan.bin_m, v, float("nan"), 0.0), positions))
    new = _refit_pair(plan, up, dn, firsts[0], firsts[1], window, live=True)
    if new is None:
        return None
    return _again(plan, up, dn, new, (firsts[0][0][1], firsts[1][0][1]), window, live=True)  # the refit migrated at these


def _again(plan: Any, up: Any, dn: Any, new: list, before: tuple[float, float], window: tuple[float, float], *,
           live: bool = False) -> list | None:
    """Refit once more from the refitted velocities if they moved by more than
    ``_MIGRATION_MPS`` (the range migration the fit followed was off by that)."""
    moved = [abs(row[1] - v) for (row, _), v in zip(new, before)]
    if all(m <= _MIGRATION_MPS for m in moved):  # NaN (no first-pass velocity) compares False
        return new
    again = _refit_pair(plan, up, dn, new[0], new[1], window, reach=0.2, live=live)
    if again is None and live:
        return None  # the split's refit lost a tone: the first refit's migration was wrong too
    return again if again is not None else new


def _fill_beat(plan: Any, n: int, rows: list, used: list) -> tuple:
    """Row ``n``'s beat positions; for a measured row of the up ramps without a down beat
    (its down peak masked by a neighbour's within a main lobe) the down beat predicted from
    the up beat and the velocity (up - down = 2 f_D / bin). Not for a row whose up beat
    another row shares (several pairings of one cell's peaks: :func:`_split_beat`'s and
    the leftover rule's)."""
    row, pos = rows[n], used[n]
    if not np.isfinite(row[1]) or pos[0] is None or pos[1] is not None or any(
            m != n and u[0] is not None and abs(u[0] - pos[0]) < MIN_SPLIT_BINS for m, u in enumerate(used)):
        return pos
    return (pos[0], pos[0] - 2.0 * row[1] * 2.0 / plan.wavelength_m / plan.bin_hz)


def _take_split(rows: list, used: list, taken: set, refitted: list, n: int, new) -> None:
    """Row ``n`` becomes the split's first target and its second is appended; both are
    taken (not split again) and their ranges listed as refitted."""
    (rows[n], used[n]) = new[0]
    rows.append(new[1][0])
    used.append(new[1][1])
    taken.update((n, len(rows) - 1))
    refitted.extend((new[0][0][0], new[1][0][0]))


def separate_close(plan: Any, up: Any, dn: Any, rows: list, used: list,
                   velocity_window: Callable[[float], tuple[float, float] | None] | None) -> tuple[list, list]:
    """Refit pairs of first-pass targets whose beats are close (module docstring).

    ``rows`` are (range, velocity, azimuth, power) tuples, ``used`` their (up, down) beat
    positions; returns both lists with refitted pairs replaced and leftovers dropped.
    """
    if not rows:
        return rows, used
    if getattr(plan, "split", False):  # FIG. 17: phase 1 on the up ramps, phase 2 on the down
        return separate_close_split(plan, up, dn, rows, used, velocity_window)
    if dn is None:
        return _separate_up_only(plan, up, rows, used, velocity_window)
    w = plan.waveform
    filled = [_fill_beat(plan, n, rows, used) for n in range(len(rows))]
    cand = [i for i, (row, pos) in enumerate(zip(rows, filled)) if np.isfinite(row[1]) and None not in pos]
    pairs = []
    for x in range(len(cand)):
        for y in range(x + 1, len(cand)):
            i, k = cand[x], cand[y]
            gap = min(abs(filled[i][0] - filled[k][0]), abs(filled[i][1] - filled[k][1]))
            if gap < close_bins(plan):
                pairs.append((gap, i, k))
    taken: set[int] = set()
    paired: set[int] = set()  # taken by the pair refit (still screened: a third tone may hide in one's beat)
    refitted: list[float] = []
    for _, i, k in sorted(pairs):
        if i in taken or k in taken:
            continue
        window = (w.v_min_mps, w.v_max_mps)
        if velocity_window is not None:  # each target its own (variable dt: from its track)
            window = (velocity_window(rows[i][0]), velocity_window(rows[k][0]))
            if None in window:
                continue
        new = _refit_pair(plan, up, dn, (rows[i], filled[i]), (rows[k], filled[k]), window)
        if new is None:
            continue
        new = _again(plan, up, dn, new, (rows[i][1], rows[k][1]), window)
        taken.update((i, k))
        paired.update((i, k))
        (rows[i], used[i]), (rows[k], used[k]) = new
        refitted += [rows[i][0], rows[k][0]]
    # a velocity-less row (its cell's pairing ambiguous): two targets in one up beat, split it
    for n in range(len(rows)):
        row, pos = rows[n], used[n]
        if n in taken or np.isfinite(row[1]) or pos[0] is None or any(
                abs(row[0] - r) <= _LEFTOVER_M for r in refitted) or any(
                used[m][0] is not None and abs(pos[0] - used[m][0]) < _LEFTOVER_BINS for m in taken):
            continue  # a refitted pair explains its beat (the first pass's merged beat counted once more)
        window = (w.v_min_mps, w.v_max_mps) if velocity_window is None else velocity_window(row[0])
        if window is None:
            continue  # no velocity prior at this dt (variable dt): NaN by design
        new = _split_beat(plan, up, dn, pos[0], window)
        if new is None or any(plan._duplicate(r, [x for x in rows if np.isfinite(x[1])]) for r, _ in new):
            continue
        _take_split(rows, used, taken, refitted, n, new)
    # a measured row whose beat's profile is not one tone's: two targets the detector saw as
    # one peak on both ramp directions (beats within a main lobe); split on the direction
    # whose profile departs more (there the tones are farther apart)
    screen = single_tone_excess(plan, (up, dn), np.array([[np.nan if p is None else p for p in u] for u in used]),
                                np.array([r[1] for r in rows]))
    for n in np.flatnonzero(screen.max(axis=1) >= SHAPE_EXCESS):
        row, pos = rows[n], used[n]
        if (n in taken and n not in paired) or not np.isfinite(row[1]):
            continue
        excess = [-1.0 if p is None else shape_excess(plan, side, p, row[1], _tones(rows, used, k, n))
                  for k, (p, side) in enumerate(zip(pos, (up, dn)))]
        if max(excess) < SHAPE_EXCESS:
            continue
        window = (w.v_min_mps, w.v_max_mps) if velocity_window is None else velocity_window(row[0])
        if window is None:
            continue
        k = int(np.argmax(excess))
        _debug("shape excess", excess, "at", pos)
        new = _split_beat(plan, up, dn, pos[k], window, side=k, velocity=row[1])
        # the other first-pass pairings of the beat split (side k) are no targets to
        # duplicate: the split explains that beat, and the leftover rule drops them
        # (refitted rows are kept, and so are the pairings sharing the other side's beat:
        # FIG. 13's two targets paired in one up cell)
        others = [x for m, x in enumerate(rows) if m != n and np.isfinite(x[1])
                  and (m in taken or not _shares_beat(used[m][k], pos[k]))]
        if new is None or any(plan._duplicate(r, others) for r, _ in new) or not _explains(
                plan, up, dn, new, [x for m, x in enumerate(zip(rows, used)) if m != n], pos, excess):
            continue
        _take_split(rows, used, taken, refitted, n, new)
    # an up beat and a down beat both without a velocity, as far apart as a velocity of the
    # window makes them: two targets at one range and velocity, split in angle
    to_bins = 2.0 / plan.wavelength_m / plan.bin_hz
    ups = [n for n in range(len(rows)) if n not in taken and np.isnan(rows[n][1]) and used[n][1] is None]
    dns = [n for n in range(len(rows)) if n not in taken and np.isnan(rows[n][1]) and used[n][0] is None]
    for n in ups:
        for k in dns:
            if k in taken:
                continue
            v = (used[n][0] - used[k][1]) / (2.0 * to_bins)
            window = (w.v_min_mps, w.v_max_mps) if velocity_window is None else velocity_window(rows[n][0])
            if window is None or not window[0] <= v <= window[1]:
                continue
            new = _angle_split(plan, up, dn, used[n][0], used[k][1], v, window)
            if new is None or any(abs(row[1] - v) > _SAME_VELOCITY_MPS for row, _ in new):
                continue
            (rows[n], used[n]), (rows[k], used[k]) = new
            taken.update((n, k))
            refitted += [rows[n][0], rows[k][0]]
            break
    if not refitted:
        return rows, used
    beats = [used[n] for n in taken]

    def explained(n: int) -> bool:  # each beat of the row lies at a refitted target's beat on that side
        known = [(k, p) for k, p in enumerate(used[n]) if p is not None]
        return bool(known) and all(any(b[k] is not None and abs(p - b[k]) < _LEFTOVER_BINS for b in beats)
                                   for k, p in known)

    def leftover(n: int) -> bool:  # a velocity-less row at a refitted target's range or beat, or
        if n in taken:  # a measured one (a cross-pairing of the merged beat's peaks) whose beats they explain
            return False
        if np.isfinite(rows[n][1]):
            return explained(n)
        if min(abs(rows[n][0] - r) for r in refitted) <= _LEFTOVER_M:
            return True
        return any(mine is not None and theirs is not None and abs(mine - theirs) < _LEFTOVER_BINS
                   for b in beats for mine, theirs in zip(used[n], b))

    keep = [n for n in range(len(rows)) if not leftover(n)]
    return [rows[n] for n in keep], [used[n] for n in keep]
