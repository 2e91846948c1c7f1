"""Doppler hypothesis bank for stepped sweeps sent out of time order (velocities beyond the fold).

A target at radial velocity ``v`` adds the phase ``theta_k = 4 pi f_k v t_k / c`` to step
``k`` of a sweep (``t_k`` the instant step ``k`` is sampled). Split ``t_k`` into its
least-squares line over the step index and the rest, ``t_k = a + b k + e_k``: the line is
a phase ramp over the steps (a range shift ``v f_c b / df``, range-Doppler coupling, as in
time order), the rest ``e_k`` (the *scramble offsets*, up to +-T/2 for a pseudo-random or
bit-reversed order, a few steps' time for band-restricted hopping) scatters the target
into sidelobes ``|FFT(w exp(j 4 pi f_k v e_k / c))|``. Within ``|v| < lambda / (4 T)``
(``T`` the sweep) the scattered part is small and the sweep-to-sweep phase measures ``v``;
at one fold ``lambda / (2 T)`` the residual phase ``4 pi f v e_k / c`` spans a whole
cycle and a pseudo-random order loses its peak entirely (-20 dB for 128 steps): the
energy is all sidelobes, which read as 4-11 ghost targets.

The bank multiplies the frame by ``exp(-j 4 pi f_n v_h e_n / c)`` for hypotheses ``v_h =
j D`` (``D`` the fold) and transforms each: in the hypothesis nearest ``v`` the residual
is within half a fold (at most the loss of the fold's edge, 3.9 dB for a permuted order).
As the bank compensates only ``e``, which is the same in every sweep, it changes neither
the coupling shift nor the sweep-to-sweep phase, so the aliased velocity is measured in
any hypothesis, and the fold is chosen by the hypotheses' powers at the peak, whose
pattern over ``h`` is known for each candidate ``v_a + n D`` (:func:`fold_gains`,
:func:`fold_misfit`): it ranks the candidates, and the plan chooses among them by
likelihood. The sidelobes a target leaves in each hypothesis are known too
(:func:`residual_response`, :meth:`DopplerBank.response`); the plan fits each target found
in time, subtracts it and puts the residual through the bank again, so the peaks that were
its sidelobes vanish (:mod:`hil.processing.foldclean`).
"""
from __future__ import annotations

import math

import numpy as np
import scipy.fft
from numpy.typing import ArrayLike

from hil.constants import C
from hil.errors import ConfigError

__all__ = ["scramble_offsets_s", "bank_velocities", "residual_response", "fold_gains", "choose_fold", "fold_misfit",
           "fold_contrast", "DopplerBank"]


def scramble_offsets_s(t_s: ArrayLike) -> np.ndarray:
    """Sample instants minus their least-squares line over the FFT-input index, per row, s.

    Parameters
    ----------
    t_s : array_like, shape (..., n)
        Instant of each FFT input (processing order), one sweep per row.

    Returns
    -------
    numpy.ndarray of float64, shape (..., n)
        ``e_k = t_k - a - b k`` (zero for a sweep sampled in time order at a constant rate).
    """
    t = np.asarray(t_s, dtype=np.float64)
    k = np.arange(t.shape[-1], dtype=np.float64)
    k -= k.mean()
    centred = t - t.mean(axis=-1, keepdims=True)
    slope = centred @ k / (k @ k)
    return centred - slope[..., None] * k


def bank_velocities(max_speed_mps: float, spacing_mps: float) -> np.ndarray:
    """Hypotheses ``j D``, ``|j| <= J``, the fewest whose half-spacing cells cover ``+-max_speed_mps``."""
    if not (math.isfinite(spacing_mps) and spacing_mps > 0):
        raise ConfigError(f"Doppler bank: spacing {spacing_mps!r} m/s must be > 0")
    j = max(0, math.ceil(float(max_speed_mps) / spacing_mps - 0.5))
    return np.arange(-j, j + 1, dtype=np.float64) * spacing_mps


def _residual_phase(offsets_s, freq_hz, window, residual_mps, offset_bins, n_fft) -> tuple[np.ndarray, np.ndarray]:
    """Per-step phase ``4 pi f_k rho e_k / c + 2 pi k delta / n_fft`` (shape (..., m, n)) and the window."""
    e = np.asarray(offsets_s, dtype=np.float64)
    f = np.asarray(freq_hz, dtype=np.float64)
    rho = np.asarray(residual_mps, dtype=np.float64)
    delta = np.asarray(offset_bins, dtype=np.float64)[..., None, None]
    k = np.arange(e.size, dtype=np.float64)
    phase = (4.0 * np.pi / C) * rho[..., None] * (f * e) + (2.0 * np.pi / n_fft) * delta * k
    return phase, np.asarray(window, dtype=np.float64)


def residual_response(offsets_s: ArrayLike, freq_hz: ArrayLike, window: ArrayLike, residual_mps: ArrayLike,
                      offset_bins: ArrayLike, n_fft: int) -> np.ndarray:
    """Range spectrum of a target left with residual velocity ``rho`` by the compensation.

    Parameters
    ----------
    offsets_s : array_like, shape (n,)
        Scramble offsets ``e_k`` of one sweep (:func:`scramble_offsets_s`), s.
    freq_hz : array_like, shape (n,)
        Frequency of each FFT input, Hz.
    window : array_like, shape (n,)
        The range window.
    residual_mps : array_like, shape (..., m)
        Residual velocities ``rho``, m/s.
    offset_bins : array_like, shape (...)
        The target's position minus its integer bin (the interpolated ``delta``).
    n_fft : int

    Returns
    -------
    numpy.ndarray of complex128, shape (..., m, n_fft)
        ``R[d] = sum_k w_k exp(j (4 pi f_k rho e_k / c + 2 pi k delta / n_fft - 2 pi k d / n_fft)) / sum(w)``:
        the value ``d`` bins after the target's bin relative to a target of unit amplitude
        (``|R[0]| = K(delta)`` for ``rho = 0``, the window's scalloping).
    """
    phase, w = _residual_phase(offsets_s, freq_hz, window, residual_mps, offset_bins, n_fft)
    return scipy.fft.fft(np.exp(1j * phase) * (w / w.sum()), n=int(n_fft), axis=-1)


def fold_gains(offsets_s: ArrayLike, freq_hz: ArrayLike, window: ArrayLike, residual_mps: ArrayLike,
               offset_bins: ArrayLike, n_fft: int) -> np.ndarray:
    """``|R[0]|^2`` of :func:`residual_response`: a target's power at its own bin, per unit power."""
    phase, w = _residual_phase(offsets_s, freq_hz, window, residual_mps, offset_bins, n_fft)
    return np.abs(np.exp(1j * phase) @ (w / w.sum())) ** 2


def choose_fold(power: np.ndarray, gains: np.ndarray) -> np.ndarray:
    """Candidate whose predicted hypothesis powers fit the observed ones best (least squares):
    the argmin of :func:`fold_misfit`, shapes as there; returns (n_peaks,) int."""
    return np.argmin(fold_misfit(power, gains), axis=-1)


def fold_misfit(power: np.ndarray, gains: np.ndarray) -> np.ndarray:
    """Residual sum of squares of each candidate's fit of the observed hypothesis powers.

    Parameters
    ----------
    power : numpy.ndarray, shape (n_peaks, n_hyp)
        Each peak's power at its bin in every hypothesis.
    gains : numpy.ndarray, shape (n_peaks, n_cand, n_hyp)
        Predicted power per unit target power of each candidate velocity in each hypothesis
        (NaN for a candidate left out).

    Returns
    -------
    numpy.ndarray of float, shape (n_peaks, n_cand)
        The residual of ``power ~ a gains + b`` (``a >= 0`` the target's power, ``b`` the
        noise in the peak's bin) per candidate; ``inf`` for a candidate left out.
    """
    y = power[:, None, :]
    g = gains
    gm = g.mean(axis=-1, keepdims=True)
    ym = y.mean(axis=-1, keepdims=True)
    gc, yc = g - gm, y - ym
    sgg = np.sum(gc * gc, axis=-1)
    sgy = np.sum(gc * yc, axis=-1)
    a = np.where(sgg > 0, sgy / np.where(sgg > 0, sgg, 1.0), 0.0)
    a = np.maximum(a, 0.0)
    rss = np.sum((yc - a[..., None] * gc) ** 2, axis=-1)
    return np.where(np.isfinite(rss), rss, np.inf)  # NaN gains: a candidate left out


def fold_contrast(offsets_s: ArrayLike, freq_hz: ArrayLike, fold_mps: float, *, folds: int = 1) -> float:
    """``1 - max_{0 < |n| <= folds} |mean_k exp(j 4 pi f_k n D e_k / c)|^2``: the peak power a
    target loses when compensated one or more folds off (boxcar; 0 = the fold is invisible)."""
    e = np.asarray(offsets_s, dtype=np.float64)
    f = np.asarray(freq_hz, dtype=np.float64)
    n = np.array([m for m in range(-folds, folds + 1) if m], dtype=np.float64)
    g = np.abs(np.exp(1j * (4.0 * np.pi / C) * n[:, None] * fold_mps * f * e).mean(axis=-1)) ** 2
    return float(1.0 - g.max())


class DopplerBank:
    """The compensations of one schedule: ``exp(-j 4 pi f_n v_h e_n / c)`` per hypothesis and sample.

    Parameters
    ----------
    freq_hz, t_s : array_like, shape (n_chirps, n)
        Frequency and instant of each FFT input (processing order), one sweep per row.
    index_map : array_like of int, shape (n_chirps, n)
        Sample index of each FFT input (:attr:`RangePlan.index_map`).
    n_samples : int
        Samples per frame.
    velocities : array_like, shape (n_hyp,)
        Hypotheses, m/s (:func:`bank_velocities`); the one at 0 needs no multiplication.

    Attributes
    ----------
    velocities : numpy.ndarray
    zero : int
        Index of the hypothesis ``v = 0``.
    offsets_s, freq_hz : numpy.ndarray, shape (n,)
        The first sweep's scramble offsets and frequencies (every sweep's are the same for a
        repeated pattern), for :func:`residual_response` and :func:`fold_gains`.
    """

    def __init__(self, freq_hz: ArrayLike, t_s: ArrayLike, index_map: ArrayLike, n_samples: int,
                 velocities: ArrayLike) -> None:
        f = np.asarray(freq_hz, dtype=np.float64)
        e = scramble_offsets_s(t_s)
        self.velocities = np.asarray(velocities, dtype=np.float64)
        self.zero = int(np.argmin(np.abs(self.velocities)))
        self.offsets_s = e[0].copy()
        self.freq_hz = f[0].copy()
        idx = np.asarray(index_map).ravel()
        phase = np.zeros(int(n_samples))
        phase[idx] = ((4.0 * np.pi / C) * f * e).ravel()  # per m/s; samples outside the FFT inputs keep 0
        self._phasors = np.exp(-1j * self.velocities[:, None] * phase[None, :]).astype(np.complex64)
        self._phi = (4.0 * np.pi / C) * self.freq_hz * self.offsets_s  # one sweep's phase per m/s
        self._undo = np.exp(-1j * self.velocities[:, None] * self._phi[None, :])  # (n_hyp, n)

    @property
    def n_hyp(self) -> int:
        """Number of hypotheses."""
        return int(self.velocities.size)

    def response(self, velocity_mps: ArrayLike, offset_bins: ArrayLike, window: ArrayLike, n_fft: int) -> np.ndarray:
        """:func:`residual_response` of targets at ``velocity_mps`` in every hypothesis, (..., n_hyp, n_fft).

        ``velocity_mps`` and ``offset_bins`` broadcast to one shape (...); the hypotheses'
        factors ``exp(-j 4 pi f_k v_h e_k / c)`` are tabled once, so a call costs one
        exponential per target and FFT input (not per hypothesis) and the FFTs.
        """
        w = np.asarray(window, dtype=np.float64)
        v, delta = np.broadcast_arrays(np.asarray(velocity_mps, dtype=np.float64),
                                       np.asarray(offset_bins, dtype=np.float64))
        k = np.arange(self._phi.size, dtype=np.float64)
        own = np.exp(1j * (v[..., None] * self._phi + (2.0 * np.pi / n_fft) * delta[..., None] * k)) * (w / w.sum())
        return scipy.fft.fft(own[..., None, :] * self._undo, n=int(n_fft), axis=-1)

    def compensate(self, x: np.ndarray, h: int, out: np.ndarray | None = None) -> np.ndarray:
        """``x * exp(-j 4 pi f_n v_h e_n / c)`` for frames ``x`` of shape (..., n_samples)."""
        return np.multiply(x, self._phasors[h], out=out)
