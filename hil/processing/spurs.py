"""Spurs of a commanded frequency grid that is not exactly uniform (DAC quantisation).

The DAC commands whole codes, so a sweep's frequencies ``f_n`` deviate from the uniform
grid the range FFT assumes by ``e_n`` (at most half a code step, ~8-11 kHz on the mock's
16-bit DAC over 1 GHz), and the deviation repeats with the code pattern (76.8 codes a step
rounds as 77, 77, 77, 77, 76, ...). A target at delay ``tau`` then has the phase error
``2 pi e_n tau`` (small), i.e. ``s_n ~ s_n^0 (1 + j 2 pi tau e_n)``: next to its peak
(window response ``K``) it carries the spectrum of ``w e`` shifted to its bin,

    |X(b + d)| <= A (K(d) + 2 pi tau |E(d)|),       E = FFT(w e) / sum(w),

which reads as ghost targets 40-55 dB below a strong one. At the source, the seed-003
kinds round their codes dithered (:func:`hil.schedule.compile_schedule`): the error is
then white (at most one code) and the lines become a floor ~51-56 dB below a 60 m target.
The schedule records every commanded frequency, so ``E`` is known exactly either way:
:func:`grid_spur_spectrum` computes it and :class:`hil.processing.Detector` drops peaks
explained by a stronger peak's spurs or floor, exactly as it drops window sidelobes (for
targets stronger than that floor plus the CFAR threshold; ``dac_spur_screen=False``
turns it off).
"""
from __future__ import annotations

import numpy as np
import scipy.fft
from numpy.typing import ArrayLike
from scipy.ndimage import maximum_filter1d

__all__ = ["grid_spur_spectrum", "grid_error_hz", "motion_spur_spectrum", "explained_peaks",
           "velocity_and_motion_sidelobes"]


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


def motion_spur_spectrum(t_s: ArrayLike, doppler_hz: ArrayLike, window: ArrayLike, n_fft: int, *,
                         spread: int = 1, freq_hz: ArrayLike | None = None) -> np.ndarray:
    """Response of a sweep to a moving target, per unit amplitude, around its peak.

    A target moving at ``v`` adds the phase ``2 pi f_D t`` to each sample (``f_D = 2 v f /
    c``). In a time-ordered sweep that is a ramp over the steps (a shift of the peak) plus,
    as ``f`` changes along the sweep, a quadratic phase that raises the near sidelobes; in
    a permuted order the ramp is scrambled and spreads into sidelobes
    ``|FFT(w exp(j 2 pi f_D t_k))| / sum(w)``, ``t_k`` the instant step ``k`` was sampled.

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Sample instant of each FFT input (processing order), s.
    doppler_hz : array_like, shape (n_peaks,)
        Doppler frequency of each peak at the sweep's mean frequency, Hz.
    window : array_like, shape (n,)
    n_fft : int
    spread : int, optional
        Bins of the local maximum each side. Default 1.
    freq_hz : array_like, shape (n,), optional
        Frequency of each FFT input: the Doppler then scales as ``f_k / mean(f)``.

    Returns
    -------
    numpy.ndarray, shape (n_peaks, n_fft)
        Magnitude ``d`` bins from each peak's maximum, relative to that maximum.
    """
    t = np.asarray(t_s, dtype=np.float64)
    t = t - t.mean()
    w = np.asarray(window, dtype=np.float64)
    f = np.atleast_1d(np.asarray(doppler_hz, dtype=np.float64))
    scale = np.ones(t.size) if freq_hz is None else np.asarray(freq_hz, dtype=np.float64) / np.mean(freq_hz)
    ramp = np.exp(2j * np.pi * f[:, None] * (scale * t)[None, :]) * (w / w.sum())
    mag = np.abs(scipy.fft.fft(ramp, n=int(n_fft), axis=-1))
    peak = np.argmax(mag, axis=-1)
    mag = mag[np.arange(mag.shape[0])[:, None], (np.arange(int(n_fft))[None, :] + peak[:, None]) % int(n_fft)]
    mag /= np.maximum(mag[:, :1], np.finfo(float).tiny)  # peak-normalised, peak at d = 0
    return maximum_filter1d(mag, size=2 * int(spread) + 1, axis=-1, mode="wrap")


def explained_peaks(position: ArrayLike, bin_power: ArrayLike, level: ArrayLike, response: np.ndarray, *,
                    margin_db: float = 6.0) -> np.ndarray:
    """Keep-mask of peaks that no stronger peak's known response explains.

    Parameters
    ----------
    position : array_like, shape (n_peaks,)
        Peak positions, FFT bins (fractional).
    bin_power, level : array_like, shape (n_peaks,)
        Power at the peak's bin and its scalloping-corrected level.
    response : numpy.ndarray, shape (n_peaks, n_fft)
        Magnitude response of each peak at ``d`` bins from it (peak-normalised).
    margin_db : float, optional
        A peak must exceed the stronger peak's response by this much to be kept.

    Returns
    -------
    numpy.ndarray of bool
    """
    pos = np.asarray(position, dtype=np.float64)
    pw = np.asarray(bin_power, dtype=np.float64)
    lv = np.asarray(level, dtype=np.float64)
    n_fft = response.shape[-1]
    gap = np.rint(pos[None, :] - pos[:, None]).astype(np.int64) % n_fft  # [i, j]: from i to j
    leak = np.take_along_axis(response, gap, axis=1) ** 2 * lv[:, None] * 10.0 ** (margin_db / 10.0)
    hidden = (lv[:, None] > lv[None, :]) & (pw[None, :] < leak)
    return ~np.any(hidden, axis=0)


def velocity_and_motion_sidelobes(found, spectrum: np.ndarray, power: np.ndarray, range_plan, doppler,
                                  t_in_order: ArrayLike):
    """Velocity of each detected peak of a permuted-order sweep, and the peaks its motion explains dropped.

    Parameters
    ----------
    found : hil.processing.Detections
        Peaks of the frame.
    spectrum : numpy.ndarray, shape (n_chirps, n_fft)
    power : numpy.ndarray, shape (n_fft,)
    range_plan : RangePlan
    doppler : (DopplerPlan, rows) or None
        From :func:`hil.processing.doppler.element_doppler`; None: velocity NaN, nothing dropped.
    t_in_order : array_like, shape (n,)
        Sample instant of each FFT input of one sweep, s.

    Returns
    -------
    found : Detections
        The peaks kept.
    velocity : numpy.ndarray
        Their velocity, m/s (modulo the Doppler plan's span).
    """
    from hil.constants import C

    velocity = np.full(found.bin.size, np.nan)
    if doppler is None or found.bin.size == 0:
        return found, velocity
    plan, rows = doppler
    velocity = plan.velocity(spectrum[:, found.bin][rows].transpose(2, 0, 1))
    if found.bin.size > 1:
        f_d = 2.0 * velocity * range_plan.center_freq_hz / C
        response = motion_spur_spectrum(t_in_order, f_d, range_plan.window, range_plan.n_fft,
                                        spread=max(1, int(round(range_plan.zero_pad))))
        level = 10.0 ** (found.power_db / 10.0)
        keep = explained_peaks(found.bin + found.delta, power[found.bin], level, response)
        found = type(found)(*(a[keep] for a in found))
        velocity = velocity[keep]
    return found, velocity
