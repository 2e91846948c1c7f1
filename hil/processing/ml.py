"""Maximum-likelihood refinement of range (and rate) that reaches the Cramér-Rao bound.

For a target ``A_g exp(j (4 pi / c) f_n (R + v (t_n - t_ref)))`` in white noise, with one
unknown complex amplitude per coherence group ``g`` (a chirp, a period, an element), the
likelihood is maximised by

    L(R, v) = sum_g | sum_{n in g} x_n exp(-j (4 pi / c) f_n (R + v (t_n - t_ref))) |^2,

the periodogram matched to the schedule's actual frequencies and instants (DAC steps and a
permuted order included; no window, so no window loss: the estimate is efficient, unlike
a windowed 3-bin interpolator, which loses 1.4-2x in RMSE on a Hann window). Started from
a detector's estimate (within the main lobe), :func:`refine` maximises ``L`` locally
(bounded scalar search for range alone, Nelder-Mead for range and rate). With several
targets the others' fitted signals are subtracted first and the fits alternate
(``iterations``; the RELAX scheme), so a neighbour's leakage does not bias the estimate,
whatever window the detector used.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import minimize, minimize_scalar

from hil.constants import C

__all__ = ["refine"]


def _steer(f: np.ndarray, t: np.ndarray, r: float, v: float) -> np.ndarray:
    return np.exp(1j * (4 * np.pi / C) * f * (r + v * t))


def _fit(x: np.ndarray, f: np.ndarray, t: np.ndarray, inv: np.ndarray, n_groups: int, r: float, v: float):
    """Per-group least-squares amplitudes and the fitted signal."""
    s = _steer(f, t, r, v)
    num = np.bincount(inv, weights=(x * np.conj(s)).real, minlength=n_groups) + 1j * np.bincount(
        inv, weights=(x * np.conj(s)).imag, minlength=n_groups)
    den = np.bincount(inv, minlength=n_groups).astype(float)
    a = num / den
    return a, a[inv] * s


def _objective(x, f, t, inv, n_groups, r, v):
    s = np.conj(_steer(f, t, r, v)) * x
    re = np.bincount(inv, weights=s.real, minlength=n_groups)
    im = np.bincount(inv, weights=s.imag, minlength=n_groups)
    return -float(np.sum(re * re + im * im))


def refine(iq: ArrayLike, freq_hz: ArrayLike, t_s: ArrayLike, groups: ArrayLike, range_m: ArrayLike,
           velocity_mps: ArrayLike | None = None, *, bin_m: float, iterations: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Refine detected targets' range (and rate) to the maximum of the likelihood.

    Parameters
    ----------
    iq : array_like of complex, shape (n_samples,)
        The frame in acquisition order.
    freq_hz, t_s : array_like, shape (n_samples,)
        Commanded frequency and instant of each sample (the schedule's labels).
    groups : array_like of int, shape (n_samples,)
        Coherence group of each sample (one unknown amplitude each).
    range_m : array_like, shape (n_targets,)
        Starting ranges (e.g. the detector's), m, within the main lobe (< ~0.7 bin off).
    velocity_mps : array_like, optional
        Starting rates; None refines range only (rate taken as 0).
    bin_m : float
        Range bin ``c / (2 B)``: the search scale.
    iterations : int, optional
        Alternating passes over the targets (each fitted with the others subtracted).

    Returns
    -------
    range_m, velocity_mps : numpy.ndarray
        Refined; ``velocity_mps`` is zeros when not refined. Ranges refer to ``t_ref``, the
        mean of ``t_s``.
    """
    x = np.asarray(iq, dtype=np.complex128)
    f = np.asarray(freq_hz, dtype=np.float64)
    t = np.asarray(t_s, dtype=np.float64)
    t = t - t.mean()
    _, inv = np.unique(np.asarray(groups), return_inverse=True)
    n_groups = int(inv.max()) + 1
    r = np.array(range_m, dtype=np.float64, ndmin=1)
    with_rate = velocity_mps is not None
    v = np.array(velocity_mps, dtype=np.float64, ndmin=1) if with_rate else np.zeros(r.size)
    v = np.nan_to_num(v)
    if r.size == 0:
        return r, v
    span_s = float(t.max() - t.min()) or 1.0
    v_scale = bin_m / span_s  # a rate that moves the target a bin over the frame
    fitted = [_fit(x, f, t, inv, n_groups, r[i], v[i])[1] for i in range(r.size)]
    for _ in range(max(1, iterations) if r.size > 1 else 1):
        for i in range(r.size):
            rest = x - (sum(fitted) - fitted[i]) if r.size > 1 else x
            if with_rate:
                res = minimize(lambda p: _objective(rest, f, t, inv, n_groups, r[i] + p[0] * bin_m,
                                                    v[i] + p[1] * v_scale),
                               np.zeros(2), method="Nelder-Mead",
                               options={"xatol": 1e-5, "fatol": 1e-12, "initial_simplex": [[0, 0], [0.3, 0], [0, 0.3]]})
                r[i] += res.x[0] * bin_m
                v[i] += res.x[1] * v_scale
            else:
                res = minimize_scalar(lambda d: _objective(rest, f, t, inv, n_groups, r[i] + d * bin_m, 0.0),
                                      bounds=(-0.75, 0.75), method="bounded", options={"xatol": 1e-6})
                r[i] += res.x * bin_m
            fitted[i] = _fit(rest, f, t, inv, n_groups, r[i], v[i])[1]
    return r, v
