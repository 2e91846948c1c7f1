"""Tests of a shared peak's split: is a second tone there, and is each target one target?

A method that pairs peaks of two looks (``fmcw_pattern``'s descending and ascending
periods) may give one peak of a look two targets, split by a two-tone fit
(:meth:`hil.methods.fmcw_pattern.PatternPlan`). Two questions decide whether to keep it:

- **Is the second tone above the noise?** With ``P`` periods of the look (one unknown
  complex amplitude per period and tone) and complex white noise of variance ``sigma^2``
  per sample, the energy a second tone adds to the best single tone's least-squares fit
  is, when there is no second tone, ``sigma^2 Gamma(P, 1)`` for a fixed split (each
  period's extra column takes an exponential share). The split is searched over
  ``trials`` independent resolution cells, so the statistic ``(E_2 - E_1) / sigma^2`` is
  held to :func:`split_threshold`, the ``Gamma(P)`` quantile of ``pfa / trials``.
  ``sigma^2`` comes from the look's spectrum (:func:`noise_variance`).
- **Is each row one target in every period?** A point target's amplitude is the same in
  every period once its range and rate are right: its model (range and rate) predicts the
  phase from one period to the next. Its amplitudes per period with the other rows'
  fits removed (:func:`period_amplitudes`; the others fitted coherently over the frame,
  so a shared peak's two targets are apart) then add in phase: :func:`coherence` ``|sum_p a_p|^2 / (P sum_p |a_p|^2)`` is near
  1. A wrong pairing's hypothesis misses that phase by ``4 pi f_c dv dt / c``, tens of
  radians: its periods' amplitudes add at random (coherence ``1 / P`` on average).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import gammainccinv

__all__ = ["noise_variance", "split_threshold", "coherent_fit", "period_amplitudes", "coherence"]


def noise_variance(spectrum: np.ndarray, window: ArrayLike) -> float:
    """Per-sample complex noise variance from range spectra (median of ``|X|^2`` over all cells).

    Parameters
    ----------
    spectrum : numpy.ndarray of complex, shape (n_chirps, n_fft)
        Windowed FFT divided by the window sum (:meth:`hil.processing.RangePlan.spectrum`).
    window : array_like, shape (N,)
        The unscaled window.

    Returns
    -------
    float
        ``sigma^2``: a cell holds ``sigma^2 sum(w^2) / sum(w)^2`` of noise, exponentially
        distributed (median ``ln 2`` times the mean); the few cells targets occupy hardly
        move the median. Zero-padded spectra's cells are correlated, not biased.
    """
    w = np.asarray(window, dtype=np.float64)
    cell = np.median(spectrum.real.astype(np.float64) ** 2 + spectrum.imag.astype(np.float64) ** 2) / np.log(2.0)
    return float(cell * w.sum() ** 2 / np.sum(w * w))


def split_threshold(n_periods: int, pfa: float, trials: float) -> float:
    """Least ``(E_2 - E_1) / sigma^2`` for a second tone: ``P(Gamma(n_periods) > t) = pfa / trials``."""
    return float(gammainccinv(float(n_periods), pfa / max(1.0, trials)))


def coherent_fit(iq: ArrayLike, k: ArrayLike, t: ArrayLike, range_m: ArrayLike,
                 velocity_mps: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Targets ``exp(j k_n (R_i + v_i t_n))`` fitted jointly with one amplitude each over all samples.

    Parameters
    ----------
    iq : array_like of complex, shape (n,)
    k, t : array_like, shape (n,)
        ``4 pi f_n / c`` (rad/m) and the instant from the ranges' reference (s) of each sample.
    range_m, velocity_mps : array_like, shape (n_targets,)

    Returns
    -------
    fits : numpy.ndarray of complex128, shape (n_targets, n)
        Each target's fitted signal (least squares, double precision).
    steer : numpy.ndarray of complex128, shape (n_targets, n)
    amplitudes : numpy.ndarray of complex128, shape (n_targets,)
    """
    x = np.asarray(iq, dtype=np.complex128)
    kk = np.asarray(k, dtype=np.float64)
    tt = np.asarray(t, dtype=np.float64)
    r = np.atleast_1d(np.asarray(range_m, dtype=np.float64))
    v = np.atleast_1d(np.asarray(velocity_mps, dtype=np.float64))
    phase = kk[None, :] * (r[:, None] + v[:, None] * tt[None, :])  # (n_t, n)
    steer = np.empty(phase.shape, dtype=np.complex128)  # cos and sin: numpy's complex exp is slower
    np.cos(phase, out=steer.real)
    np.sin(phase, out=steer.imag)
    if r.size == 0:
        return steer, steer, np.zeros(0, dtype=np.complex128)
    gram = np.conj(steer) @ steer.T
    gram += 1e-9 * x.size * np.eye(r.size)
    amp = np.linalg.solve(gram, np.conj(steer) @ x)  # (n_t,): one per target over the frame
    return amp[:, None] * steer, steer, amp


def period_amplitudes(iq: ArrayLike, k: ArrayLike, t: ArrayLike, groups: ArrayLike, range_m: ArrayLike,
                      velocity_mps: ArrayLike) -> np.ndarray:
    """Each target's amplitude per group with the other targets' frame-coherent fits removed.

    All targets are first fitted jointly with one amplitude each over the whole frame (least
    squares over every sample: well conditioned even where two targets' readings coincide
    in one look, since they lie apart in the other); then target ``i``'s amplitude in group
    ``q`` is its matched sum over the group's samples of ``x`` less the others' fits, over
    the group's size. A right hypothesis' groups then all hold its amplitude; a wrong one's
    phase from group to group is off (and so are the others' fits of a wrong partner).

    Parameters
    ----------
    iq : array_like of complex, shape (n,)
    k : array_like, shape (n,)
        ``4 pi f_n / c`` of each sample, rad/m.
    t : array_like, shape (n,)
        Instant of each sample from the reference instant the ranges refer to, s.
    groups : array_like of int, shape (n,)
        Group (period) ``0 .. G-1`` of each sample.
    range_m, velocity_mps : array_like, shape (n_targets,)

    Returns
    -------
    numpy.ndarray of complex128, shape (n_targets, G)
        In double precision (``k R`` is ~1e5 rad).
    """
    x = np.asarray(iq, dtype=np.complex128)
    g = np.asarray(groups, dtype=np.intp)
    fits, steer, amp = coherent_fit(x, k, t, range_m, velocity_mps)
    residual = x - fits.sum(axis=0)
    n_groups = int(g.max()) + 1
    member = (g[None, :] == np.arange(n_groups)[:, None]).astype(np.float64)  # (G, n)
    # target i's matched sum of x less the others' fits: conj(s_i) residual + a_i |s_i|^2
    own = np.conj(steer) * residual[None, :] + amp[:, None]
    return (own @ member.T) / member.sum(axis=1)


def coherence(amplitudes: ArrayLike) -> np.ndarray:
    """``|sum_p a_p|^2 / (P sum_p |a_p|^2)`` of each row of ``amplitudes`` (n_targets, P): 0..1."""
    a = np.asarray(amplitudes)
    total = np.abs(a.sum(axis=-1)) ** 2
    return total / np.maximum(a.shape[-1] * np.sum(np.abs(a) ** 2, axis=-1), 1e-300)
