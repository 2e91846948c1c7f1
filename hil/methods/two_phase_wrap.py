"""The two ends of the unambiguous span told apart across frames (``two_phase`` kind, Eq. 12).

Eq. 12's candidates of ``sin(theta)`` are one period ``lambda / d`` apart. With the
examples' ``d = 1.46 lambda`` at Eq. 14's limit for +-20 deg the period (0.6849) exceeds
the span's width in sine (0.6840) by less than 0.001: a target within its estimation
error of one end has a second candidate just beyond the other end, and one frame cannot
tell which is true (:func:`hil.processing.angle.select_true_azimuth` takes the one
nearer the span's centre). Across frames it can: a target seen last frame at one end
whose new detection, at about the same range and velocity, is ambiguous between the two
ends is the same target, on the same side.

:class:`WrapMemory` keeps the rows of the plan's previous frame (after this correction)
and, for each new row whose other candidate lies within ``margin_sine`` beyond the span,
takes the candidate nearer (in sine) the previous row that matches it in range and
velocity. The state comes from the frames themselves in the order they are processed,
so ``hil process`` reproduces a session's rows bit for bit (it processes the valid frames
in order, as the session did). It is used only when frame indices increase; a frame
whose index does not (a new run through one plan) starts afresh. docs/methods.md, "The
wrap at the span's ends".
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["WrapMemory", "WRAP_MARGIN_SINE"]

WRAP_MARGIN_SINE = 0.01  # ~0.6 deg: far beyond the bound's sigma (2e-4 at the bench's SNR), a close pair's bias
_GATE_M = 2.0  # a previous row this near in range (a frame of ~60 ms at 100 km/h moves 1.7 m) ...
_GATE_MPS = 1.0  # ... and in velocity is the same target
_MEAN_FRAMES = 16  # the running mean of a target's sines weighs its last frame at least 1 / 16


class WrapMemory:
    """Per-target sines of one plan's previous frame, to keep a target at an end of the
    span on its side.

    Each row of the previous frame is kept with a running mean of its target's sines
    (over up to ``_MEAN_FRAMES`` frames, each frame's sine taken as the candidate nearest
    the mean). A new row matched to one (range within ``_GATE_M``, velocity within
    ``_GATE_MPS``) whose other candidate lies within ``margin_sine`` beyond the span takes
    the candidate nearest the mean; the mean, updated, is then brought into the span by a
    whole period if it lies outside (the true sine is inside: of the mean's candidates only
    one is), and the row shifted with it. So one frame reported at the wrong end (the
    first, say) is outvoted within a few frames, and a lone target stays on its side. Only
    a one-to-one match carries the history: a row with two previous rows in its gate, or
    a previous row in the gate of two rows (two targets within 2 m and 1 m/s, e.g. at
    opposite ends of the span), starts afresh, as without the memory (the review's pair
    at 0.5 m: a shared history kept one of them at the wrong end for the whole run).

    Parameters
    ----------
    period_sine : float
        ``lambda / d``, the spacing of Eq. 12's candidates of ``sin(theta)``.
    azimuth_min_deg, azimuth_max_deg : float
        The span ``[theta_min, theta_max]``.
    margin_sine : float
        How far beyond the span a candidate may lie and still be the true one (the
        estimate's error), in sine. Default ``WRAP_MARGIN_SINE``.
    """

    def __init__(self, *, period_sine: float, azimuth_min_deg: float, azimuth_max_deg: float,
                 margin_sine: float = WRAP_MARGIN_SINE) -> None:
        self.period = float(period_sine)
        self.lo = math.sin(math.radians(azimuth_min_deg))
        self.hi = math.sin(math.radians(azimuth_max_deg))
        self.margin = float(margin_sine)
        self.clear()

    def clear(self) -> None:
        """Forget the previous frame (the next frame is processed as the first)."""
        self._last_index: int | None = None
        self._prev: list[tuple[float, float, float, int]] = []  # (range, velocity, mean sine, frames)

    def _candidates(self, s: float) -> list[float]:
        """``s`` and its neighbours a period away that lie within the margin of the span."""
        return [s] + [a for a in (s - self.period, s + self.period) if self.lo - self.margin <= a <= self.hi + self.margin]

    def resolve(self, rows: list, frame_index: int) -> list:
        """``rows`` ((range, velocity, azimuth deg, power) tuples of one frame) with each
        ambiguous azimuth set as the class docstring says; the result becomes the
        previous frame of the next call."""
        prev = self._prev if self._last_index is not None and frame_index > self._last_index else []
        finite = [np.isfinite(row[2]) and np.isfinite(row[1]) for row in rows]
        gated = [[j for j, p in enumerate(prev) if abs(p[0] - row[0]) <= _GATE_M and abs(p[1] - row[1]) <= _GATE_MPS]
                 if ok else [] for row, ok in zip(rows, finite)]
        takers = [sum(j in g for g in gated) for j in range(len(prev))]
        out, kept = [], []
        for row, ok, g in zip(rows, finite, gated):
            if not ok:
                out.append(row)
                continue
            r, v, s = row[0], row[1], math.sin(math.radians(row[2]))
            mean, n = s, 1
            # Only a one-to-one match carries a target's history: two rows in one gate (a
            # close pair, possibly at opposite ends of the span) or two previous rows in one
            # row's gate could take each other's side; they start afresh instead.
            if len(g) == 1 and takers[g[0]] == 1:
                _, _, m, k = prev[g[0]]
                cands = self._candidates(s)
                s = min(cands, key=lambda c: abs(c - m))
                n = min(k + 1, _MEAN_FRAMES)
                mean = m + (s - m) / n
                if not self.lo <= mean <= self.hi:  # the true sine is inside: shift by a period if that helps
                    for j in (-self.period, self.period):
                        if self.lo <= mean + j <= self.hi and any(abs(c - (s + j)) < 1e-12 for c in cands):
                            s, mean = s + j, mean + j
                            break
                row = (r, v, math.degrees(math.asin(max(-1.0, min(1.0, s)))), *row[3:])
            out.append(row)
            kept.append((r, v, mean, n))
        self._last_index = int(frame_index)
        self._prev = kept
        return out
