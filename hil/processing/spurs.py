"""Spurs of a commanded frequency grid that is not exactly uniform (DAC quantisation).

The DAC commands whole codes, so a sweep's frequencies ``f_n`` deviate from the uniform
grid the range FFT assumes by ``e_n`` (at most half a code step, ~8-11 kHz on the mock's
16-bit DAC over 1 GHz), and the deviation repeats with the code pattern (76.8 codes a step
rounds as 77, 77, 77, 77, 76, ...). A target at delay ``tau`` then has the phase error
``2 pi e_n tau`` (small), i.e. ``s_n ~ s_n^0 (1 + j 2 pi tau e_n)``: next to its peak
(window response ``K``) it carries the spectrum of ``w e`` shifted to its bin,

    |X(b + d)| <= A (K(d) + 2 pi tau |E(d)|),       E = FFT(w e) / sum(w),

which reads as ghost targets 40-55 dB below a strong one. The schedule records every
commanded frequency, so ``E`` is known exactly: :func:`grid_spur_spectrum` computes it and
:class:`hil.processing.Detector` drops peaks explained by a stronger peak's spurs, exactly
as it drops window sidelobes.
"""
from __future__ import annotations

import numpy as np
import scipy.fft
from numpy.typing import ArrayLike
from scipy.ndimage import maximum_filter1d

__all__ = ["grid_spur_spectrum", "grid_error_hz"]


def grid_error_hz(freq_hz: ArrayLike) -> np.ndarray:
    """Deviation of each row of ``freq_hz`` (processing order) from its least-squares uniform grid, Hz."""
    f = np.atleast_2d(np.asarray(freq_hz, dtype=np.float64))
    n = np.arange(f.shape[-1], dtype=np.float64)
    nc = n - n.mean()
    slope = (f - f.mean(axis=-1, keepdims=True)) @ nc / (nc @ nc)
    return f - f.mean(axis=-1, keepdims=True) - slope[:, None] * nc


def grid_spur_spectrum(freq_hz: ArrayLike, window: ArrayLike, n_fft: int, *, spread: int = 1) -> np.ndarray:
    """Spur spectrum ``|FFT(w e)| / sum(w)`` of a frequency grid's deviation, per Hz of ``e``.

    Parameters
    ----------
    freq_hz : array_like, shape (n_rows, n) or (n,)
        Commanded frequency of each FFT input, processing order, one row per chirp/sweep.
    window : array_like, shape (n,)
        The range window.
    n_fft : int
        FFT length.
    spread : int, optional
        Bins of the local maximum taken each side (a peak between bins). Default 1.

    Returns
    -------
    numpy.ndarray of float64, shape (n_fft,)
        ``G[d]``: a target of amplitude ``A`` at delay ``tau`` has spurs up to
        ``A 2 pi tau G[d]`` at ``d`` bins from it (RMS over the rows, as power integrates).
    """
    e = grid_error_hz(freq_hz)
    w = np.asarray(window, dtype=np.float64)
    spec = scipy.fft.fft(e * (w / w.sum()), n=int(n_fft), axis=-1)
    g = np.sqrt(np.mean(np.abs(spec) ** 2, axis=0))
    return maximum_filter1d(g, size=2 * int(spread) + 1, mode="wrap")
