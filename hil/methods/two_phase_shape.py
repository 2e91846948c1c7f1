"""Shape of a detected beat's power profile for the ``two_phase`` kind: one tone or two?

The detector reports two beats within the window's main lobe as one peak. One tone at a
beat ``pos`` (FFT bins at the plan's ``t_ref``) migrating at ``velocity`` over the frame
has the integrated power profile ``E(b) = mean_j K(b - p_j)^2`` (``K`` the window's
kernel, :class:`hil.processing.range.WindowKernel`; ``p_j`` its beat in ramp ``j``, the
ramps taken as evenly spread over the frame, so the mean is the running integral of
``K^2`` over the beat's excursion); a second tone within a few bins shows as a departure
from it. :func:`single_tone_excess` screens every row of a frame in one pass of array
operations (no transform); :func:`shape_excess` fits known neighbouring tones too. Used by
:mod:`hil.methods.two_phase_close` (docs/methods.md, "Beats merged on both ramp
directions").
"""
from __future__ import annotations

import weakref
from typing import Any

import numpy as np

__all__ = ["SHAPE_BINS", "kernel_tables", "shape_excess", "single_tone_excess"]

SHAPE_BINS = 3  # half-width of the shape test, unpadded bins
_KERNEL_STEP = 1.0 / 64  # resolution of the tabulated K^2, padded bins
_KERNEL_TABLES: "weakref.WeakKeyDictionary[Any, tuple[np.ndarray, np.ndarray, np.ndarray]]" = (
    weakref.WeakKeyDictionary())


def kernel_tables(plan: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``K(nu)^2`` of the plan's window on a fine grid and its running integral (built
    once per plan)."""
    table = _KERNEL_TABLES.get(plan.kernel)
    if table is None:
        reach = (SHAPE_BINS + 8) * plan.n_fft / plan.waveform.samples_per_ramp
        grid = np.arange(-reach, reach + _KERNEL_STEP / 2, _KERNEL_STEP)
        k2 = plan.kernel.magnitude(grid) ** 2
        cum = np.concatenate(([0.0], np.cumsum(0.5 * (k2[1:] + k2[:-1]) * _KERNEL_STEP)))
        table = _KERNEL_TABLES.setdefault(plan.kernel, (grid, k2, cum))
    return table


def _migrating_kernel(plan: Any, nu: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Mean of ``K(nu - x)^2`` over ``x`` uniform between ``a`` and ``b`` (a tone whose beat
    moves from ``a`` to ``b`` bins over the ramps, evenly spread in time): the running
    integral's difference, or ``K^2`` itself where the tone hardly moves."""
    grid, k2, cum = kernel_tables(plan)
    span = b - a
    moving = np.abs(span) > 1e-3
    safe = np.where(moving, span, 1.0)
    spread = (np.interp(nu - a, grid, cum, left=0.0, right=cum[-1])
              - np.interp(nu - b, grid, cum, left=0.0, right=cum[-1])) / safe
    if moving.all():
        return spread
    still = np.interp(nu - 0.5 * (a + b), grid, k2, left=0.0, right=0.0)
    return np.where(moving, spread, still)


def _excursion(plan: Any, sides: tuple, velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Beat offsets (bins, from the position at ``t_ref``) at the first and last ramp of
    the frame for tones at ``velocity``."""
    present = [s for s in sides if s is not None]
    lo = min(float(s.times[0]) for s in present) - plan._t_ref
    hi = max(float(s.times[-1]) for s in present) - plan._t_ref
    v = np.asarray(velocity, dtype=np.float64)
    v = np.where(v == v, v, 0.0) * plan._migration_bins_per_mps_s  # NaN (no velocity): no migration
    return v * lo, v * hi


def shape_excess(plan: Any, side: Any, pos: float, velocity: float, others: list | tuple = ()) -> float:
    """How far the integrated power around a detected beat departs from one tone's.

    One tone at ``pos`` (FFT bins at ``t_ref``) that migrates at ``velocity`` gives the
    profile ``E(b) = mean_j K(b - p_j)^2`` (``p_j`` its beat in ramp ``j``, the ramps taken
    as evenly spread over the frame: :func:`_migrating_kernel`); the side's
    profile ``P(b)`` over ``+-SHAPE_BINS`` unpadded bins is fitted as ``A E(b) + c`` (level
    and noise floor; plus a level for each of ``others``, the (position, velocity) of
    known tones on this side, least squares) and the largest ``|P - fit| / A`` is
    returned (a known tone within an unpadded bin of ``pos`` is taken as the same tone:
    closer tones' profiles are too alike to be told apart). A second tone within a few bins (beats within a main lobe, which the
    detector reports as one peak) shows as an excess of about its relative power times
    ``K^2`` at its distance; one target leaves only its noise and spurs (well under
    ``two_phase_close.SHAPE_EXCESS``). Cheap: a few interpolations, no transform.
    """
    half = int(np.ceil(SHAPE_BINS * plan.n_fft / plan.waveform.samples_per_ramp))
    bins = int(round(pos)) + np.arange(-half, half + 1)
    same = plan.n_fft / plan.waveform.samples_per_ramp
    columns = []
    for p, v in [(pos, velocity), *others]:
        if columns and not same <= abs(p - pos) <= 2 * half:
            continue
        a, b = _excursion(plan, (side,), np.array([v]))
        columns.append(_migrating_kernel(plan, bins - p, a, b))
    got = side.power[bins % plan.n_fft]
    if len(columns) == 1:  # level and floor in closed form (the common case: one tone)
        e = columns[0]
        ec, gc = e - e.mean(), got - got.mean()
        level = float(ec @ gc / (ec @ ec))
        fit = level * e + (got.mean() - level * e.mean())
    else:
        design = np.stack([*columns, np.ones(bins.size)], axis=1)
        coef, *_ = np.linalg.lstsq(design, got, rcond=None)
        level, fit = float(coef[0]), design @ coef
    if not level > 0:
        return float("inf")
    return float(np.max(np.abs(got - fit)) / level)


def single_tone_excess(plan: Any, sides: tuple, positions: np.ndarray, velocities: np.ndarray) -> np.ndarray:
    """:func:`shape_excess` without known tones for many beats at once (a few array
    operations for all of a frame's rows: the screen every measured row goes through).

    ``positions`` (n, 2): each row's beat on the up and the down ramps (NaN: none);
    returns (n, 2), ``-1`` where there is no beat or no side.
    """
    out = np.full(positions.shape, -1.0)
    have = np.isfinite(positions) & np.array([s is not None for s in sides])[None, :]
    rows, k = np.nonzero(have)
    if rows.size == 0:
        return out
    half = int(np.ceil(SHAPE_BINS * plan.n_fft / plan.waveform.samples_per_ramp))
    pos = positions[rows, k]
    bins = np.rint(pos)[:, None] + np.arange(-half, half + 1)  # (q, b)
    a, b = _excursion(plan, sides, np.asarray(velocities)[rows])
    e = _migrating_kernel(plan, bins - pos[:, None], a[:, None], b[:, None])  # (q, b)
    idx = bins.astype(np.int64) % plan.n_fft
    got = np.empty(bins.shape)
    for j, side in enumerate(sides):
        if side is not None:
            got[k == j] = side.power[idx[k == j]]
    ec = e - e.sum(axis=1, keepdims=True) / e.shape[1]
    gm = got.sum(axis=1, keepdims=True) / got.shape[1]
    level = (ec * got).sum(axis=1) / (ec * ec).sum(axis=1)
    res = np.abs(got - gm - level[:, None] * ec).max(axis=1)
    out[rows, k] = np.where(level > 0, res / np.where(level > 0, level, 1.0), np.inf)
    return out
