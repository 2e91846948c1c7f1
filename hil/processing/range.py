"""Range FFT plan: per chirp/sweep complex range spectra from one frame of I/Q.

Compile once per schedule (:class:`RangePlan`), then apply per frame with one gather,
one window multiply and one batched FFT, all in single precision (complex64 in and out,
the float32 window already divided by its sum). When the schedule's samples are already
in processing order (the usual case) the gather is skipped and the window multiply reads
the frame directly; with ``out=`` the FFT runs in place in a caller-owned buffer, so a
frame costs no allocation.

How the schedule's labels are used
----------------------------------
Samples are grouped by ``chirp`` and ordered within each chirp

- by ``index_in_chirp`` (time) for FMCW (``ramp == +1``): the beat tone of a target at
  delay ``tau`` is ``f_b = S tau`` (docs/conventions.md), so ``R = f_b c / (2 S)`` with the
  slope ``S`` fitted to the samples' ``freq_hz`` against ``t_s``;
- by ``freq_hz`` for stepped sweeps (``ramp == 0``): ``s_n = A exp(j 2 pi f_n tau)`` is a
  tone over the step index of period ``1 / (df tau)``, so bin ``k`` is at range
  ``k c / (2 n_fft df)``, with ``df`` fitted to the sorted frequencies. Sorting is the
  rearrangement of US 8,232,914: a permuted (pseudo-random, bit-reversed) order of the
  same steps gives the same spectrum.

Both give a bin spacing ``c / (2 n_fft df)`` where ``df`` is the frequency increment
between consecutive FFT inputs (for FMCW ``df = S dt``). The spectrum covers
``n_fft`` bins of range ``0 .. (n_fft - 1) * bin_m`` (complex I/Q: no negative-range
image, bins wrap circularly).

Scaling follows docs/conventions.md: periodic window (Hann by default), spectrum divided
by the window's sum, so a tone of amplitude ``A`` on a bin centre gives ``|X| = A``.
:class:`WindowKernel` describes the response to a tone between bin centres (sub-bin
interpolation, scalloping, sidelobe envelope).

Validity: the model ``s_n = A exp(j 2 pi f_n tau)`` holds while ``tau < gate_delay_s``
(the delay integral stays within the sampled tick; 90 m at 0.6 us). Beyond, on a
one-step-per-tick FMCW staircase the previous tick's frequency adds the same phase
``-2 pi df (tau - gate_delay)`` to every sample but a chirp's first (which follows a
flyback tick at the same frequency, and has zero Hann weight), so ranges stay correct.
"""

from __future__ import annotations

import numpy as np
import scipy.fft
from numpy.typing import ArrayLike
from scipy.signal import get_window

from hil.constants import C
from hil.errors import ConfigError, InputError
from hil.schedule.types import Schedule

__all__ = ["RangePlan", "WindowKernel", "check_iq", "fft_rows"]

_GRID_TOLERANCE = 0.05  # allowed deviation of a frequency from the uniform grid, in steps
_NEIGHBOURS = np.array([-1, 0, 1])  # bins read around a peak by the sub-bin interpolation
_TINY = np.finfo(np.float64).tiny


def _compiled_c2c():
    """scipy's compiled pocketfft ``c2c``, if it is there and gives ``scipy.fft.fft``'s
    numbers on a probe (it is not public API: any change of it leaves :func:`fft_rows` on
    ``scipy.fft.fft``)."""
    try:
        from scipy.fft._pocketfft.pypocketfft import c2c
        probe = (np.arange(24.0) % 7 + 1j * (np.arange(24.0) % 5)).astype(np.complex64).reshape(2, 12)
        ok = np.array_equal(c2c(probe, (1,), True, 0, None, 1), scipy.fft.fft(probe, axis=-1, workers=1))
    except Exception:  # noqa: BLE001 - whatever a private API does, the public path stays
        return None
    return c2c if ok else None


_C2C = _compiled_c2c()


def _compiled_interp():
    """numpy's compiled real :func:`numpy.interp` (what its Python wrapper calls after
    checking for complex ``fp``), if it is there and gives ``np.interp``'s numbers on a
    probe (not public API: otherwise ``np.interp``). Used on float tables only."""
    try:
        from numpy._core.multiarray import interp
        xp, fp = np.array([0.0, 1.0, 3.0]), np.array([1.0, -1.0, 2.0])
        x = np.array([-1.0, 0.5, 2.0, 4.0])
        ok = np.array_equal(interp(x, xp, fp), np.interp(x, xp, fp))
    except Exception:  # noqa: BLE001 - whatever a private API does, the public path stays
        return np.interp
    return interp if ok else np.interp


_interp = _compiled_interp()


def fft_rows(x: np.ndarray) -> np.ndarray:
    """Forward FFT of each row (last axis) of complex ``x``, one thread, unnormalised:
    ``scipy.fft.fft(x, axis=-1, workers=1)``.

    The same pocketfft transform, called without scipy.fft's Python dispatch when that is
    possible (:func:`_compiled_c2c`): about 85 us less per call on the frame after an idle
    wait, when every Python layer is paid for afresh (docs/architecture.md, "host path").
    """
    if _C2C is not None and x.dtype.kind == "c" and x.ndim >= 1 and x.shape[-1] > 0:
        return _C2C(x, (x.ndim - 1,), True, 0, None, 1)
    return scipy.fft.fft(x, axis=-1, workers=1)


def check_iq(x: np.ndarray, n_samples: int, *, where: str = "iq", one_frame: bool = False) -> None:
    """Refuse I/Q that is not complex or not ``n_samples`` long on its last axis.

    Real samples would silently be read as I with Q = 0, which puts a mirror image of
    every target at its negative beat frequency, 6 dB down on both.

    Raises
    ------
    InputError
        Naming ``where``, the dtype or shape found and what is expected.
    """
    if x.dtype.kind != "c":  # complex floating (no issubdtype: it is Python code, slow cold)
        raise InputError(f"{where} has dtype {x.dtype}; expected complex I/Q samples (complex64 or complex128): "
                         "real samples would be taken as I with Q = 0, mirroring every target 6 dB down")
    if one_frame and x.ndim != 1:
        raise InputError(f"{where} has shape {x.shape}, expected ({n_samples},) (one frame)")
    if x.ndim == 0 or x.shape[-1] != n_samples:
        raise InputError(f"{where} has shape {x.shape}; the schedule has {n_samples} samples per frame (last axis)")


def _fit_slope(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least-squares slope of ``y`` against ``x`` along the last axis."""
    xc = x - x.mean(axis=-1, keepdims=True)
    yc = y - y.mean(axis=-1, keepdims=True)
    return np.sum(xc * yc, axis=-1) / np.sum(xc * xc, axis=-1)


class RangePlan:
    """Range FFT for one schedule.

    Parameters
    ----------
    schedule : Schedule
        The compiled schedule whose frames will be processed.
    window : str or tuple, optional
        Window name for :func:`scipy.signal.get_window` (periodic). Default ``"hann"``
        (the convention).
    n_fft : int, optional
        FFT length, >= samples per chirp (zero padding). Default: samples per chirp.

    Attributes
    ----------
    mode : {"fmcw", "stepped"}
        From the samples' ``ramp`` labels.
    n_chirps, samples_per_chirp, n_fft : int
    zero_pad : float
        ``n_fft / samples_per_chirp``.
    index_map : numpy.ndarray of int64, shape (n_chirps, samples_per_chirp)
        Sample index of each FFT input, in processing order.
    chirp_element, chirp_phase : numpy.ndarray, shape (n_chirps,)
        Receive element and measurement phase of each chirp/sweep.
    window : numpy.ndarray
        Unscaled window, length ``samples_per_chirp``.
    step_hz : float
        Frequency increment between consecutive FFT inputs, Hz.
    slope_hz_per_s, sample_interval_s : float
        FMCW chirp slope and sample spacing (NaN for stepped sweeps).
    center_freq_hz : float
        Mean commanded frequency of the frame's samples, Hz.
    kernel : WindowKernel
        The window's response to a tone (sub-bin interpolation, sidelobe envelope).
    bin_m : float
        Range bin spacing ``c / (2 n_fft step_hz)``, m.
    range_m : numpy.ndarray of float64, shape (n_fft,)
        Range of each bin, m.

    Raises
    ------
    ConfigError
        If the schedule is not processable by a range FFT: chirps of unequal length,
        mixed or down ramps, an element change within a chirp, non-uniform time
        sampling (FMCW) or frequency grid, or a bad ``window`` / ``n_fft``.
    """

    def __init__(self, schedule: Schedule, *, window: str | tuple = "hann", n_fft: int | None = None) -> None:
        self.n_samples = schedule.n_samples
        kind = schedule.waveform.get("kind", "?")
        where = f"range plan for waveform {kind!r}"
        ramps = np.unique(schedule.ramp)
        if ramps.tolist() == [1]:
            self.mode = "fmcw"
        elif ramps.tolist() == [0]:
            self.mode = "stepped"
        else:
            raise ConfigError(f"{where}: ramp labels {ramps.tolist()} are not supported yet "
                              "(all +1 for FMCW up-chirps, or all 0 for stepped sweeps)")

        chirps, counts = np.unique(schedule.chirp, return_counts=True)
        if np.any(counts != counts[0]):
            k = int(np.flatnonzero(counts != counts[0])[0])
            raise ConfigError(f"{where}: chirp {chirps[k]} has {counts[k]} samples, chirp {chirps[0]} has "
                              f"{counts[0]}; the range FFT needs equal-length chirps")
        self.n_chirps = int(chirps.size)
        self.samples_per_chirp = n = int(counts[0])
        key = schedule.index_in_chirp if self.mode == "fmcw" else schedule.freq_hz
        order = np.lexsort((schedule.index_in_chirp, key, schedule.chirp))
        self.index_map = order.reshape(self.n_chirps, n)
        self.index_map.flags.writeable = False

        elements = schedule.sample_element[self.index_map]
        if np.any(elements != elements[:, :1]):
            c = int(np.flatnonzero(np.any(elements != elements[:, :1], axis=1))[0])
            raise ConfigError(f"{where}: the receive element changes within chirp {chirps[c]}")
        self.chirp_element = elements[:, 0].copy()
        self.chirp_phase = schedule.phase[self.index_map[:, 0]].copy()

        freq = schedule.freq_hz[self.index_map]
        self.processing_freq_hz = freq  # commanded frequency of each FFT input (DAC spurs)
        self.center_freq_hz = float(schedule.freq_hz.mean())
        if self.mode == "fmcw":
            t = schedule.t_s[self.index_map]
            dt = np.diff(t, axis=1)
            self.sample_interval_s = float(dt.mean())
            if not np.allclose(dt, self.sample_interval_s, rtol=1e-9, atol=0.0):
                raise ConfigError(f"{where}: samples within a chirp are not uniformly spaced in time "
                                  f"({dt.min()!r} .. {dt.max()!r} s); the FMCW range FFT needs uniform sampling")
            slopes = _fit_slope(t, freq)
            self.slope_hz_per_s = float(slopes.mean())
            if not np.allclose(slopes, self.slope_hz_per_s, rtol=1e-3):
                raise ConfigError(f"{where}: chirp slopes differ ({slopes.min()!r} .. {slopes.max()!r} Hz/s)")
            self.step_hz = self.slope_hz_per_s * self.sample_interval_s
        else:
            self.sample_interval_s = float("nan")
            self.slope_hz_per_s = float("nan")
            self.step_hz = float(_fit_slope(np.arange(n, dtype=np.float64), freq).mean())
        self._check_grid(freq, where)

        self.n_fft = n if n_fft is None else n_fft
        if isinstance(self.n_fft, bool) or not isinstance(self.n_fft, (int, np.integer)) or self.n_fft < n:
            raise ConfigError(f"{where}: n_fft = {n_fft!r} must be an integer >= samples per chirp ({n})")
        self.n_fft = int(self.n_fft)
        self.zero_pad = self.n_fft / n
        try:
            win = np.asarray(get_window(window, n, fftbins=True), dtype=np.float64)
        except (ValueError, TypeError) as exc:
            raise ConfigError(f"{where}: window = {window!r} is not a scipy.signal window: {exc}") from exc
        if not np.all(np.isfinite(win)) or win.sum() <= 0:
            raise ConfigError(f"{where}: window = {window!r} has a non-positive sum")
        self.window_name = window
        self.window = win
        self._scaled_window = (win / win.sum()).astype(np.float32)
        # Interleaved (w0, w0, w1, w1, ...): the window applied to a complex64 frame viewed as
        # float32 pairs is one real multiply per component, the same products as w * (I + jQ).
        self._window_pairs = np.repeat(self._scaled_window, 2)
        self._in_order = bool(np.array_equal(self.index_map.ravel(), np.arange(self.index_map.size)))
        self.kernel = WindowKernel(win, self.n_fft)
        self.bin_m = C / (2.0 * self.n_fft * self.step_hz)
        self.range_m = np.arange(self.n_fft) * self.bin_m
        self.range_m.flags.writeable = False

    def _check_grid(self, freq: np.ndarray, where: str) -> None:
        """Refuse frequency sequences that are not a uniform increasing grid."""
        if not self.step_hz > 0:
            raise ConfigError(f"{where}: the frequency does not increase along the chirp "
                              f"(step {self.step_hz!r} Hz); down-ramps are not supported yet")
        rank = np.arange(freq.shape[1])
        fit = freq.mean(axis=1, keepdims=True) + (rank - rank.mean()) * self.step_hz
        worst = float(np.max(np.abs(freq - fit)))
        if worst > _GRID_TOLERANCE * self.step_hz:
            raise ConfigError(f"{where}: commanded frequencies deviate {worst!r} Hz from a uniform grid of "
                              f"{self.step_hz!r} Hz steps (limit {_GRID_TOLERANCE} step); the range FFT needs "
                              "uniform steps")

    @property
    def beat_hz(self) -> np.ndarray | None:
        """FMCW beat frequency of each bin, Hz (``None`` for stepped sweeps)."""
        if self.mode != "fmcw":
            return None
        return np.arange(self.n_fft) / (self.n_fft * self.sample_interval_s)

    def spectrum(self, iq: ArrayLike, *, out: np.ndarray | None = None) -> np.ndarray:
        """Complex range spectrum of each chirp/sweep.

        Parameters
        ----------
        iq : array_like of complex, shape (..., n_samples)
            Samples in acquisition order (one frame on the last axis).
        out : numpy.ndarray of complex64, shape (n_chirps, n_fft), optional
            C-contiguous buffer to compute into (one frame only, ``iq`` 1-D). The FFT runs
            in place in it and it is returned; the caller owns it and decides when it may
            be overwritten. Default: a new array.

        Returns
        -------
        numpy.ndarray of complex64, shape (..., n_chirps, n_fft)
            Windowed FFT divided by the window sum; bin ``k`` is at ``range_m[k]``.

        Raises
        ------
        InputError
            If ``iq`` is not complex (real samples would read as I with Q = 0) or its last
            axis does not hold the schedule's ``n_samples``.
        ConfigError
            If ``out`` is not a C-contiguous complex64 array of shape (n_chirps, n_fft)
            for a 1-D ``iq``.
        """
        x = np.asarray(iq)
        check_iq(x, self.n_samples)
        if x.ndim > 1:
            if out is not None:
                raise ConfigError(f"out= takes one frame; iq has shape {x.shape}")
            frames = x.astype(np.complex64, copy=False)[..., self.index_map]
            frames *= self._scaled_window
            return scipy.fft.fft(frames, n=self.n_fft, axis=-1, overwrite_x=True, workers=1)
        shape = (self.n_chirps, self.n_fft)
        if out is None:
            out = np.empty(shape, dtype=np.complex64)
        elif out.shape != shape or out.dtype != np.complex64 or not out.flags.c_contiguous:
            raise ConfigError(f"out has shape {out.shape}, dtype {out.dtype}; expected a C-contiguous complex64 "
                              f"array of shape {shape}")
        self.window_into(x, out)
        # Single precision is kept for complex64 input; threads cost more than they save here.
        result = scipy.fft.fft(out, axis=-1, overwrite_x=True, workers=1)
        if not np.may_share_memory(result, out):  # in place (a view of out) in practice; stay correct
            np.copyto(out, result)
        return out


    def window_into(self, iq: np.ndarray, out: np.ndarray) -> np.ndarray:
        """The FFT input of :meth:`spectrum`: reordered, windowed, zero-padded samples.

        ``iq`` of shape (..., n_samples) into C-contiguous complex64 ``out`` of shape
        (..., n_chirps, n_fft) (the same leading shape; several frames at once for a batch).
        """
        x = np.ascontiguousarray(iq, dtype=np.complex64)
        lead = x.shape[:-1]
        n = self.samples_per_chirp
        head = out[..., :n]
        if self._in_order:
            np.multiply(x.view(np.float32).reshape(*lead, self.n_chirps, 2 * n), self._window_pairs,
                        out=head.view(np.float32))
        else:
            np.take(x, self.index_map, axis=-1, out=head, mode="clip")  # "raise" would buffer a copy
            pairs = head.view(np.float32)
            np.multiply(pairs, self._window_pairs, out=pairs)
        if self.n_fft > n:
            out[..., n:] = 0.0
        return out


class WindowKernel:
    """Response of the scaled, zero-padded FFT to a unit tone, and what follows from it.

    ``K(nu) = |sum_n w[n] exp(-j 2 pi nu n / n_fft)| / sum(w)``: the magnitude in a bin
    ``nu`` FFT bins away from a tone of unit amplitude (``K(0) = 1``, ``K(-nu) = K(nu)``).

    Sub-bin interpolation (:meth:`sub_bin`): quadratic interpolation on the log magnitude
    of the three bins around a peak, ``p = (a - c) / (2 (a - 2 b + c))``, is biased for a
    Hann window (up to 0.016 bin without zero padding). ``p`` is tabulated as a function
    of the true offset ``delta`` in [-0.5, 0.5] from ``K`` itself, and the monotone table
    is inverted, which removes the bias exactly for a noise-free tone, for any window
    and zero padding. The scalloping loss ``K(delta)`` (1.42 dB for Hann at half a bin)
    is returned so the level can be corrected.

    Parameters
    ----------
    window : array_like
        The unscaled window (length = samples per chirp).
    n_fft : int
        FFT length.
    grid : int, optional
        Points of the offset table over [-0.5, 0.5] bin. Default 1025.
    oversample : int, optional
        Resolution of the sidelobe envelope, points per bin. Default 16.
    """

    def __init__(self, window: ArrayLike, n_fft: int, *, grid: int = 1025, oversample: int = 16) -> None:
        w = np.asarray(window, dtype=np.float64)
        self._w, self._n = w / w.sum(), np.arange(w.size)
        self.n_fft = int(n_fft)
        self.delta_grid = np.linspace(-0.5, 0.5, grid)
        a, b, c = (np.log(self.magnitude(m - self.delta_grid)) for m in (-1.0, 0.0, 1.0))
        self.p_grid = 0.5 * (a - c) / (a - 2.0 * b + c)
        if not np.all(np.diff(self.p_grid) > 0):
            raise ConfigError("the window's log-parabolic offset is not monotone over +-0.5 bin; "
                              "sub-bin interpolation is not defined for it")
        self.scallop_db_grid = 20.0 * np.log10(self.magnitude(self.delta_grid))
        fine = np.abs(scipy.fft.fft(self._w, self.n_fft * oversample))[: self.n_fft * oversample // 2 + 1]
        self._env_nu = np.arange(fine.size) / oversample
        self._env = np.maximum.accumulate(fine[::-1])[::-1]  # max of K beyond each distance

    def magnitude(self, nu: ArrayLike) -> np.ndarray:
        """``K(nu)`` at offsets ``nu`` (FFT bins, any shape)."""
        nu = np.asarray(nu, dtype=np.float64)
        phase = np.exp(-2j * np.pi * np.multiply.outer(nu, self._n) / self.n_fft)
        return np.abs(phase @ self._w)

    def sidelobe_envelope(self, distance: ArrayLike) -> np.ndarray:
        """``max K(nu)`` over ``|nu| >= distance`` (FFT bins): the most a tone can leak there."""
        # beyond the table's last point (n_fft / 2, the farthest circular distance) interp
        # holds its last value
        return _interp(np.abs(distance), self._env_nu, self._env)

    def sub_bin(self, power: np.ndarray, bins: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Offsets and scalloping losses of peaks.

        Parameters
        ----------
        power : numpy.ndarray, shape (n_fft,)
            Power profile (``|X|^2`` or its mean over chirps), circular.
        bins : numpy.ndarray of int
            Indices of local maxima.

        Returns
        -------
        delta : numpy.ndarray
            Offset of each tone from its bin, in FFT bins, in [-0.5, 0.5].
        scallop_db : numpy.ndarray
            ``20 log10 K(delta)`` (<= 0); subtract it from the bin's level.
        """
        # One gather, one log and one product for all peaks (few: per-call costs dominate).
        # Logs of power are twice the table's log magnitudes; the factor cancels in p.
        around = np.asarray(power).take(np.asarray(bins)[:, None] + _NEIGHBOURS, mode="wrap")
        logs = np.log(np.maximum(around, _TINY, dtype=np.float64))
        a, b, c = logs.T
        curvature = a - 2.0 * b + c  # elementwise, not a small matmul: common code, cheap after a sleep
        half_slope = 0.5 * (a - c)
        p = np.divide(half_slope, curvature, out=np.zeros(curvature.shape), where=curvature < 0)
        delta = _interp(p, self.p_grid, self.delta_grid)
        return delta, _interp(delta, self.delta_grid, self.scallop_db_grid)
