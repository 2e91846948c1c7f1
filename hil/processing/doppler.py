"""Doppler processing over the chirps of a frame: slow-time FFT, sub-bin peak, unfolding.

Compile once (:class:`DopplerPlan`) for a number of chirps per receive element and their
repetition interval, then apply to the range-spectrum values of a few detected peaks.
The slow-time signal of a target at range bin ``b`` is ``X_k[b] = a exp(j 2 pi f_D k PRI)``
(docs/conventions.md: ``s = exp(j 2 pi f tau)``, ``tau`` grows for a receding target, so
``f_D = 2 v f_c / c > 0`` when receding). Per element the FFT over ``k`` peaks at
``f_D`` modulo ``1 / PRI``; the elements' powers are summed (their phases differ by the
array geometry only) before the peak is interpolated, so the velocity is measured modulo
``span = c / (2 f_c PRI)``. :func:`unfold` picks the fold nearest a coarse velocity (e.g.
the range walk across the frame).
"""
from __future__ import annotations

import numpy as np
import scipy.fft
from numpy.typing import ArrayLike
from scipy.signal import get_window

from hil.constants import C
from hil.errors import ConfigError
from hil.processing.range import WindowKernel

__all__ = ["DopplerPlan", "unfold", "peak_offset", "element_doppler", "coupling_s"]


def peak_offset(kernel: WindowKernel, around: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sub-bin offset and scalloping loss from the power of the 3 bins around each peak.

    Parameters
    ----------
    kernel : WindowKernel
        Response of the window and FFT length that made the bins.
    around : numpy.ndarray, shape (n_peaks, 3)
        Power at bins ``b - 1, b, b + 1`` of each peak ``b``.

    Returns
    -------
    delta, scallop_db : numpy.ndarray, shape (n_peaks,)
        See :meth:`WindowKernel.sub_bin`.
    """
    a = np.asarray(around, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ConfigError(f"peak_offset: around has shape {a.shape}, expected (n_peaks, 3)")
    if a.shape[0] == 0:
        return np.zeros(0), np.zeros(0)
    # The rows laid end to end: peak i's neighbours are 3 i .. 3 i + 2, never wrapped.
    return kernel.sub_bin(a.ravel(), 1 + 3 * np.arange(a.shape[0]))


def unfold(v_alias: ArrayLike, v_coarse: ArrayLike, span: float) -> np.ndarray:
    """``v_alias + j span`` with the integer ``j`` that brings it nearest ``v_coarse``."""
    va = np.asarray(v_alias, dtype=np.float64)
    vc = np.asarray(v_coarse, dtype=np.float64)
    j = np.where(np.isfinite(vc), np.round((vc - va) / span), 0.0)
    return va + j * span


class DopplerPlan:
    """Slow-time FFT over ``n_chirps`` chirps ``pri_s`` apart, at carrier ``center_freq_hz``.

    Parameters
    ----------
    n_chirps : int
        Chirps per element in a frame (>= 2).
    pri_s : float
        Repetition interval of one element's chirps, s.
    center_freq_hz : float
        Mean transmitted frequency, Hz (``f_D = 2 v f_c / c``).
    window : str or tuple, optional
        scipy.signal window. Default ``"hann"``.
    n_fft : int, optional
        FFT length (zero padding). Default: ``4 n_chirps`` rounded up to a power of two.

    Attributes
    ----------
    span_mps : float
        Unambiguous velocity interval ``c / (2 f_c pri_s)``, m/s.
    bin_mps : float
        Velocity per FFT bin, ``span_mps / n_fft``.
    """

    def __init__(self, n_chirps: int, pri_s: float, center_freq_hz: float, *, window: str | tuple = "hann",
                 n_fft: int | None = None) -> None:
        if n_chirps < 2:
            raise ConfigError(f"Doppler plan: n_chirps = {n_chirps!r} must be >= 2")
        if not (np.isfinite(pri_s) and pri_s > 0):
            raise ConfigError(f"Doppler plan: pri_s = {pri_s!r} s must be > 0")
        self.n_chirps = int(n_chirps)
        self.n_fft = int(n_fft) if n_fft is not None else 1 << int(np.ceil(np.log2(4 * n_chirps)))
        if self.n_fft < self.n_chirps:
            raise ConfigError(f"Doppler plan: n_fft = {n_fft!r} must be >= n_chirps = {n_chirps}")
        win = np.asarray(get_window(window, self.n_chirps, fftbins=True), dtype=np.float64)
        self.window = win
        self._scaled = (win / win.sum()).astype(np.complex64)
        self.kernel = WindowKernel(win, self.n_fft)
        self.pri_s = float(pri_s)
        self.center_freq_hz = float(center_freq_hz)
        self.span_mps = C / (2.0 * self.center_freq_hz * self.pri_s)
        self.bin_mps = self.span_mps / self.n_fft

    def power(self, slow_time: ArrayLike) -> np.ndarray:
        """Doppler power spectra summed over all but the last two axes' first.

        Parameters
        ----------
        slow_time : array_like of complex, shape (n_peaks, n_elements, n_chirps)
            Range-spectrum value of each peak on each chirp of each element.

        Returns
        -------
        numpy.ndarray of float64, shape (n_peaks, n_fft)
            ``sum over elements |FFT_k(w_k x_k)|^2`` (window scaled by its sum).
        """
        x = np.asarray(slow_time)
        if x.ndim != 3 or x.shape[-1] != self.n_chirps:
            raise ConfigError(f"Doppler plan: slow_time has shape {x.shape}, expected (n_peaks, n_elements, "
                              f"{self.n_chirps})")
        spec = scipy.fft.fft(x * self._scaled, n=self.n_fft, axis=-1)
        return np.sum(spec.real.astype(np.float64) ** 2 + spec.imag.astype(np.float64) ** 2, axis=1)

    def velocity(self, slow_time: ArrayLike) -> np.ndarray:
        """Aliased radial velocity of each peak, m/s, in ``[-span_mps / 2, span_mps / 2)``."""
        p = self.power(slow_time)
        if p.shape[0] == 0:
            return np.zeros(0)
        b = np.argmax(p, axis=1)
        around = np.take_along_axis(p, (b[:, None] + np.array([-1, 0, 1])) % self.n_fft, axis=1)
        delta, _ = peak_offset(self.kernel, around)
        nu = (b + delta + self.n_fft / 2) % self.n_fft - self.n_fft / 2  # signed bins
        return nu * self.bin_mps


def element_doppler(range_plan, chirp_t_s: ArrayLike) -> tuple[DopplerPlan, np.ndarray] | None:
    """Doppler plan over each element's chirps/sweeps of a range plan, and their indices.

    Parameters
    ----------
    range_plan : RangePlan
        Gives ``chirp_element``, ``center_freq_hz`` and ``window_name``.
    chirp_t_s : array_like, shape (n_chirps,)
        Time of each chirp/sweep (e.g. its first FFT input), s.

    Returns
    -------
    (DopplerPlan, rows) or None
        ``rows`` (n_elements, n_per): chirp indices of each element, equally many. None when
        an element has a single chirp or the chirps are not equally spaced; the range
        window, or boxcar if too few chirps for it.
    """
    t = np.asarray(chirp_t_s, dtype=np.float64)
    elements = np.unique(range_plan.chirp_element)
    rows = [np.flatnonzero(range_plan.chirp_element == e) for e in elements]
    n_per = min(r.size for r in rows)
    if n_per < 2:
        return None
    stacked = np.stack([r[:n_per] for r in rows])
    pri = np.diff(t[stacked], axis=1)
    if not np.allclose(pri, pri.flat[0], rtol=1e-9, atol=0.0):
        return None
    for window in ((range_plan.window_name, "boxcar") if n_per >= 4 else ("boxcar",)):
        try:
            return DopplerPlan(n_per, float(pri.flat[0]), range_plan.center_freq_hz, window=window), stacked
        except ConfigError:
            continue
    return None


def coupling_s(t_in_order: ArrayLike, center_freq_hz: float, step_hz: float) -> float:
    """Range shift per unit velocity of a sweep whose step ``k`` is sampled at ``t_in_order[k]``, s.

    The Doppler phase ``2 pi f_D t_k`` has a part linear in ``k``, ``2 pi f_D (dt/dk) k``,
    which the range FFT reads as a delay ``f_D (dt/dk) / df``: a range ``v f_c (dt/dk) / df``
    too far (stepped in time order: ``v f_c T / B``; a pseudo-random order: about 0). The
    least-squares ``dt/dk`` is used.
    """
    t = np.asarray(t_in_order, dtype=np.float64)
    k = np.arange(t.size, dtype=np.float64) - (t.size - 1) / 2.0
    return float(center_freq_hz * (k @ (t - t.mean())) / (k @ k) / step_hz)
