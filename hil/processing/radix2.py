"""In-place radix-2 decimation-in-time FFT on bit-reversed input (US 8,232,914, claim 5).

A radix-2 DIT FFT consumes its input in bit-reversed order ``x[bitrev(p)]`` and produces
the spectrum in natural order. When the transmitter sends its frequencies in that order
(``bitreversed`` kind) the samples arrive as the butterflies want them, so the FFT runs on
the frame as received: no rearrangement step. Each of the ``log2 n`` stages is one
vectorised butterfly over all groups (and all leading axes), in place.
"""
from __future__ import annotations

import functools

import numpy as np
from numpy.typing import ArrayLike

from hil.errors import ConfigError

__all__ = ["bit_reverse_permutation", "fft_bitreversed_input"]


def _log2(n: int) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1 or n & (n - 1):
        raise ConfigError(f"radix-2 FFT length {n!r} must be a power of two")
    return int(n).bit_length() - 1


@functools.lru_cache(maxsize=32)
def bit_reverse_permutation(n: int) -> np.ndarray:
    """``p -> bitrev(p)`` over ``log2 n`` bits, for ``n`` a power of two (read-only int64)."""
    bits = _log2(n)
    p = np.arange(n, dtype=np.int64)
    r = np.zeros(n, dtype=np.int64)
    for b in range(bits):
        r |= ((p >> b) & 1) << (bits - 1 - b)
    r.flags.writeable = False
    return r


@functools.lru_cache(maxsize=64)
def _twiddles(half: int, dtype: str) -> np.ndarray:
    return np.exp(-2j * np.pi * np.arange(half) / (2 * half)).astype(dtype)


def fft_bitreversed_input(x: ArrayLike, *, overwrite_x: bool = False) -> np.ndarray:
    """DFT along the last axis of samples given in bit-reversed order.

    Parameters
    ----------
    x : array_like of complex, shape (..., n)
        ``x[..., p] = s[..., bitrev(p)]`` for the sequence ``s`` to transform; ``n`` a power
        of two.
    overwrite_x : bool, optional
        Compute in ``x``'s own memory (it must be a C-contiguous complex array). Default False.

    Returns
    -------
    numpy.ndarray, shape (..., n)
        ``numpy.fft.fft(s, axis=-1)`` (natural order), complex64 for complex64 input,
        else complex128.
    """
    a = np.asarray(x)
    dtype = np.complex64 if a.dtype == np.complex64 else np.complex128
    if overwrite_x and a.dtype == dtype and a.flags.c_contiguous:
        out = a
    else:
        out = np.array(a, dtype=dtype, order="C")
    n = out.shape[-1]
    _log2(n)
    lead = out.shape[:-1]
    scratch = np.empty(out.size // 2, dtype=dtype)  # one product buffer for every stage
    half = 1
    while half < n:
        groups = out.reshape(*lead, n // (2 * half), 2, half)
        top = groups[..., 0, :]
        bottom = groups[..., 1, :]
        if half == 1:  # twiddle 1: the product is the bottom half itself
            t = scratch.reshape(bottom.shape)
            np.copyto(t, bottom)
        else:
            t = np.multiply(bottom, _twiddles(half, np.dtype(dtype).str), out=scratch.reshape(bottom.shape))
        np.subtract(top, t, out=bottom)
        np.add(top, t, out=top)
        half *= 2
    return out
