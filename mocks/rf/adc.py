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


def ci16_to_complex(codes: np.ndarray) -> np.ndarray:
    """Host view of ``ci16`` codes: ``(I + j Q) / 32768`` as complex64, shape ``codes.shape[:-1]``."""
    c = np.asarray(codes)
    if c.shape[-1:] != (2,):
        raise RfModelError(f"ci16 codes need a last axis of length 2 (I, Q), got shape {c.shape}")
    out = np.empty(c.shape[:-1], dtype=np.complex64)
    out.real = c[..., 0] / np.float32(CI16_FULL_SCALE)
    out.imag = c[..., 1] / np.float32(CI16_FULL_SCALE)
    return out
