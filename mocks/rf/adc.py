"""The ADC: quantisation to ``bits``, clipping at full scale, ``ci16`` wire codes.

Per ``docs/conventions.md``: each of I and Q is converted as
``q = clip(round(x * 2**(bits-1)), -2**(bits-1), 2**(bits-1) - 1)`` (round half to even)
and sent left-aligned in int16, ``code = q * 2**(16 - bits)``, so full scale is 32768 on
the wire whatever the ADC's resolution; the host's value is ``code / 32768``.
"""
from __future__ import annotations

import numpy as np

from mocks.rf.errors import RfModelError

#: Wire full scale of the ``ci16`` sample format.
CI16_FULL_SCALE = 32768


def quantize_ci16(x: np.ndarray, bits: int) -> tuple[np.ndarray, bool]:
    """Quantise complex samples (fraction of full scale) to ``ci16`` wire codes.

    Parameters
    ----------
    x : array_like of complex, shape (n,)
        ADC input, full scale = 1 on each of I and Q.
    bits : int
        ADC resolution, 1..16.

    Returns
    -------
    codes : ndarray of int16, shape (n, 2)
        Left-aligned I, Q codes.
    clipped : bool
        Whether any I or Q value fell outside the ADC's range ``[-1, 1 - 2**(1-bits)]``
        after rounding (and was saturated).
    """
    if not (isinstance(bits, int) and 1 <= bits <= 16):
        raise RfModelError(f"ADC bits={bits!r} must be an int in 1..16 (ci16 wire format)")
    z = np.asarray(x)
    scale = float(1 << (bits - 1))
    q = np.rint(np.stack((z.real, z.imag), axis=-1) * scale)
    lo, hi = -scale, scale - 1.0
    clipped = bool(np.any((q < lo) | (q > hi)))
    q = np.clip(q, lo, hi)
    codes = (q * float(1 << (16 - bits))).astype(np.int16)
    return codes, clipped


def quantize_ci16_batch(re: np.ndarray, im: np.ndarray, noise: np.ndarray | None,
                        noise_rms: float, bits: int) -> tuple[np.ndarray, np.ndarray]:
    """Add noise and quantise a batch of frames; same rule as :func:`quantize_ci16`.

    Parameters
    ----------
    re, im : ndarray of float32 or float64, shape (n_frames, n)
        I and Q of the ADC input without noise, full scale 1 (overwritten).
    noise : ndarray of float32, shape (n_frames, n, 2), or None
        Standard normal I, Q draws (overwritten), scaled by ``noise_rms``.
    noise_rms : float
    bits : int

    Returns
    -------
    codes : ndarray of int16, shape (n_frames, n, 2)
    clipped : ndarray of bool, shape (n_frames,)
        Per frame, whether any I or Q value was saturated.

    Notes
    -----
    The arithmetic runs in the dtype of ``re`` (float32 for ADCs of up to 12 bits: the
    sum is then off by a few 1e-8 of full scale, 1e-4 of a 12-bit LSB).
    """
    if not (isinstance(bits, int) and 1 <= bits <= 16):
        raise RfModelError(f"ADC bits={bits!r} must be an int in 1..16 (ci16 wire format)")
    ftype = re.dtype.type
    scale = ftype(1 << (bits - 1))
    if noise is None:
        buf = np.zeros(re.shape + (2,), ftype)
    else:
        buf = noise if noise.dtype == ftype else noise.astype(ftype)
        buf *= ftype(noise_rms * float(scale))
    re *= scale
    im *= scale
    buf[..., 0] += re
    buf[..., 1] += im
    np.rint(buf, out=buf)
    lo, hi = -scale, scale - ftype(1.0)
    flat = buf.reshape(buf.shape[0], -1)
    clipped = (flat.min(axis=1, initial=0.0) < lo) | (flat.max(axis=1, initial=0.0) > hi)
    np.clip(buf, lo, hi, out=buf)
    buf *= ftype(1 << (16 - bits))
    return buf.astype(np.int16), clipped


def ci16_to_complex(codes: np.ndarray) -> np.ndarray:
    """Host view of ``ci16`` codes: ``(I + j Q) / 32768`` as complex64, shape ``codes.shape[:-1]``."""
    c = np.asarray(codes)
    if c.shape[-1:] != (2,):
        raise RfModelError(f"ci16 codes need a last axis of length 2 (I, Q), got shape {c.shape}")
    out = c.astype(np.float32)  # a new C-contiguous (..., 2) array: I, Q adjacent
    out *= np.float32(1.0 / CI16_FULL_SCALE)  # a power of two: exact, same as dividing
    return out.view(np.complex64)[..., 0]
