"""Two tones closer than the window's main lobe: joint least-squares fit across ramps.

Each ramp ``j`` (samples ``x_j[n]``, ``n = 0..N-1``) is modelled as two complex tones of
free amplitudes ``alpha_aj``, ``alpha_bj`` at beat positions ``p_a[j]``, ``p_b[j]`` (FFT bins
of an ``n_fft``-point transform, per ramp so that range migration can be followed) plus
white noise. With the normalised window ``w`` (``sum w = 1``) as weights, the weighted
least-squares amplitudes for given positions are

    alpha_j = G_j^-1 d_j,   d_j = [D_j(p_a), D_j(p_b)],   D_j(p) = sum_n w_n x_j[n] e^{-i 2 pi s p (n - N/2) / n_fft}
    G_j = [[1, k_j], [conj(k_j), 1]],   k_j = W(p_b[j] - p_a[j]),   W(v) = sum_n w_n e^{-i 2 pi s v (n - N/2) / n_fft}

(``D`` is the windowed DTFT the single-target processing uses, so for one tone the fit
reduces to it), and the positions maximise the explained power ``sum_j d_j^H G_j^-1 d_j``.
They are found by a grid search of common offsets of both positions followed by finer
ones and a parabolic vertex. The fitted ``alpha`` are each tone's per-ramp amplitudes with the other removed: the
clean array snapshots of two targets whose beats merge (US 7,928,897 B2, 5th embodiment).
"""
from __future__ import annotations

import functools

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["windowed_dtft", "window_kernel", "fit_two_tones"]


def windowed_dtft(windowed: np.ndarray, positions: ArrayLike, *, n_fft: int, sign: float = 1.0) -> np.ndarray:
    """``D_j(p_j)`` for every ramp ``j`` and every row of ``positions``.

    Parameters
    ----------
    windowed : numpy.ndarray, shape (J, N)
        Ramps multiplied by the normalised window.
    positions : array_like, shape (..., J)
        Beat positions per ramp, FFT bins.
    n_fft : int
    sign : float
        ``-1`` for ramps whose beat is negative (read on the reversed axis).

    Returns
    -------
    numpy.ndarray of complex, shape (..., J)
    """
    p = np.asarray(positions, dtype=np.float64)
    n = windowed.shape[-1]
    centred = np.arange(n) - n / 2.0
    cycles = np.multiply.outer(sign * p / n_fft, centred)
    cycles -= np.round(cycles)
    return np.einsum("...jn,jn->...j", np.exp(-2j * np.pi * cycles), windowed)


def window_kernel(window: np.ndarray, offsets: ArrayLike, *, n_fft: int, sign: float = 1.0) -> np.ndarray:
    """``W(v) = sum_n w_n exp(-i 2 pi s v (n - N/2) / n_fft)`` at the offsets ``v`` (bins)."""
    v = np.asarray(offsets, dtype=np.float64)
    n = window.size
    centred = np.arange(n) - n / 2.0
    return np.einsum("...n,n->...", np.exp(-2j * np.pi * np.multiply.outer(sign * v / n_fft, centred)), window)


def _cis(cycles: np.ndarray) -> np.ndarray:
    """``exp(-i 2 pi cycles)`` (whole cycles removed first). Double precision: in single
    precision the fit's explained power is too coarse at its finest grid (measured: 12
    instead of 7 of 30 close pairs failed in bench/close_targets_000.py). From float64 cos
    and sin: numpy's complex exp is several times slower, for the same values."""
    phi = (2.0 * np.pi) * (cycles - np.rint(cycles))
    out = np.empty(phi.shape, dtype=np.complex128)
    np.cos(phi, out=out.real)
    np.sin(phi, out=out.imag)
    np.negative(out.imag, out=out.imag)
    return out


def _cis_ramps(f: np.ndarray, n: int) -> np.ndarray:
    """``exp(-i 2 pi f_j (n - N/2))`` for each row ``j``: shape (J, N). As the product of a
    factor per block of samples and one within a block (``n - N/2 = block offset + b``):
    2 sqrt(N) exponentials per row instead of N, equal to ~1e-16."""
    block = next((b for b in range(int(np.ceil(np.sqrt(n))), n + 1) if n % b == 0), n)
    coarse = _cis(np.multiply.outer(f, np.arange(n // block) * block - n / 2.0))  # (J, A)
    fine = _cis(np.multiply.outer(f, np.arange(block, dtype=np.float64)))  # (J, B)
    return (coarse[:, :, None] * fine[:, None, :]).reshape(f.shape[0], n)


def _shifts(offsets: np.ndarray, n: int, n_fft: int, sign: float) -> np.ndarray:
    """``exp(-i 2 pi s o (n - N/2) / n_fft)`` for each offset ``o``: shape (N, n_offsets)."""
    return _cis(np.multiply.outer(np.arange(n) - n / 2.0, sign * offsets / n_fft))


def _demodulated(rows: np.ndarray, positions: np.ndarray, n_fft: int, sign: float) -> np.ndarray:
    """Each row ``j`` times ``exp(-i 2 pi s p_j (n - N/2) / n_fft)``."""
    return rows * _cis_ramps(sign * positions / n_fft, rows.shape[-1])


@functools.lru_cache(maxsize=32)
def _grid_shifts(n: int, n_fft: int, sign: float, offsets: bytes) -> np.ndarray:
    """:func:`_shifts` of a grid of offsets (float64 bytes), kept: the fit's stages reuse
    the same grids around moving centres."""
    out = _cis(np.multiply.outer(np.arange(n) - n / 2.0, sign * np.frombuffer(offsets) / n_fft))
    out.flags.writeable = False
    return out


def _matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b``. BLAS threading is the caller's: a session runs BLAS on one thread
    (:mod:`hil.acquisition`), where OpenBLAS would otherwise wake (and spin) its threads even
    for these small complex products (measured: 21 x 256 x 11 multiply-adds woke them, and on
    the loaded 2-core host that made this fit 6-10 times slower). A library function does not
    change the process's BLAS threads itself: another thread's BLAS calls would see them.
    """
    return a @ b


class _Demodulated:
    """The ramps demodulated once by each tone's starting positions, and the window by
    their difference: ``D_j(p0_j + o)`` and ``W(dp0_j + o)`` for any common offset ``o``
    are then one product with the shared offset phases (no per-stage exponentials)."""

    def __init__(self, windowed, window, pa, pb, n_fft, sign):
        self.n, self.n_fft, self.sign = windowed.shape[-1], n_fft, sign
        self.centred = np.arange(self.n) - self.n / 2.0
        self.a = _demodulated(windowed, pa, n_fft, sign)
        apart = _cis_ramps(sign * (pb - pa) / n_fft, self.n)  # b's demodulation from a's (to ~1e-16)
        self.b = self.a * apart
        self.w = window * apart
        self.split0 = float(np.mean(pb - pa))

    def shifts(self, offsets):
        return _shifts(offsets, self.n, self.n_fft, self.sign)

    def grid_shifts(self, centre: float, offsets: np.ndarray) -> np.ndarray:
        """``shifts(centre + offsets)`` as ``shifts(centre)`` times the kept grid's."""
        grid = _grid_shifts(self.n, self.n_fft, float(self.sign), np.ascontiguousarray(offsets, dtype=np.float64).tobytes())
        if centre == 0.0:
            return grid
        return _cis(self.centred * (self.sign * centre / self.n_fft))[:, None] * grid


def _search(dm: _Demodulated, at_a: float, at_b: float, offsets, min_split):
    """Best (offset_a, offset_b, explained power) of both tones around their current
    offsets ``at_a``, ``at_b`` (from the starting positions) over the grid ``offsets``."""
    g = offsets.size
    da = _matmul(dm.a, dm.grid_shifts(at_a, offsets)).T  # (g, J)
    db = _matmul(dm.b, dm.grid_shifts(at_b, offsets)).T
    step = offsets[1] - offsets[0]
    diffs = (np.arange(2 * g - 1) - (g - 1)) * step  # offset_b - offset_a
    k = _matmul(dm.w, dm.grid_shifts(at_b - at_a, diffs)).T  # (2g-1, J): W(pb - pa + diff)
    idx = np.arange(g)[None, :] - np.arange(g)[:, None] + g - 1  # [ia, ib] -> diff index
    kk = k[idx]  # (g, g, J)
    det = np.maximum(1.0 - np.abs(kk) ** 2, 1e-12)
    pa2, pb2 = np.abs(da) ** 2, np.abs(db) ** 2
    cross = (kk * np.conj(da)[:, None, :] * db[None, :, :]).real
    power = ((pa2[:, None, :] + pb2[None, :, :] - 2.0 * cross) / det).sum(axis=-1)
    # two nearly equal tones explain any one tone's neighbourhood (a tone and its
    # derivative): keep them min_split apart, and in their order (tone a stays the one it
    # was, with its target's migration)
    order = 1.0 if dm.split0 >= 0 else -1.0
    split = order * (dm.split0 + (at_b + offsets[None, :]) - (at_a + offsets[:, None]))
    power[split < min_split] = -np.inf
    ia, ib = np.unravel_index(int(np.argmax(power)), power.shape)
    return (at_a + float(offsets[ia] + step * _vertex(power[:, ib], ia)),
            at_b + float(offsets[ib] + step * _vertex(power[ia], ib)), float(power[ia, ib]))


def _vertex(values: np.ndarray, k: int) -> float:
    """Parabolic vertex offset (grid steps, within +-0.5) of ``values`` around its maximum ``k``."""
    if not 0 < k < values.size - 1:
        return 0.0
    a, b, c = values[k - 1], values[k], values[k + 1]
    curv = a - 2.0 * b + c
    if not (np.isfinite(curv) and curv < 0):
        return 0.0
    return float(min(max(0.5 * (a - c) / curv, -0.5), 0.5))


def fit_two_tones(windowed: np.ndarray, window: np.ndarray, pa: ArrayLike, pb: ArrayLike, *, n_fft: int,
                  sign: float = 1.0, reach: float = 1.0,
                  min_split: float = 0.35) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint fit of two tones in every ramp (module docstring).

    Parameters
    ----------
    windowed : numpy.ndarray, shape (J, N)
        Ramps times the normalised window.
    window : numpy.ndarray, shape (N,)
        The normalised window (``sum = 1``).
    pa, pb : array_like, shape (J,)
        Starting positions of the two tones per ramp, FFT bins.
    n_fft : int
    sign : float
        ``-1`` for ramps read on the reversed axis.
    reach : float
        Half-width of the search of each position's common offset, bins. Default 1.
    min_split : float
        Least distance of the two positions, bins (two nearly equal tones fit any single
        tone's neighbourhood, a tone and its derivative). Default 0.35. The tones keep
        their order (``pb - pa`` its sign).

    Returns
    -------
    (pa, pb, alpha) : positions per ramp (J,) each, and amplitudes (2, J)
    """
    return _fit(windowed, window, np.asarray(pa, dtype=np.float64), np.asarray(pb, dtype=np.float64),
                n_fft, sign, reach, min_split)


def _fit(windowed, window, pa, pb, n_fft, sign, reach, min_split):
    """The body of :func:`fit_two_tones`."""
    dm = _Demodulated(windowed, window, pa, pb, n_fft, sign)
    coarse = np.linspace(-reach, reach, 2 * max(1, int(round(5 * reach))) + 1)  # 0.2-bin steps
    oa, ob, _ = _search(dm, 0.0, 0.0, coarse, min_split)
    step = coarse[1] - coarse[0]
    for _ in range(2):  # to 0.04, 0.008 bin and a parabola: leakage left ~ W'(dp) * position error
        oa, ob, _ = _search(dm, oa, ob, np.linspace(-step, step, 11), min_split)
        step /= 5.0
    pa, pb = pa + oa, pb + ob
    # D_j and W_j at the fitted positions from the demodulated ramps (no new exponentials)
    d = np.stack([_matmul(dm.a, dm.shifts(np.array([oa])))[:, 0], _matmul(dm.b, dm.shifts(np.array([ob])))[:, 0]])
    k = _matmul(dm.w, dm.shifts(np.array([ob - oa])))[:, 0]  # (J,)
    det = 1.0 - np.abs(k) ** 2
    alpha = np.stack([(d[0] - k * d[1]) / det, (d[1] - np.conj(k) * d[0]) / det])
    return pa, pb, alpha
