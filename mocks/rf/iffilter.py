"""The ADC board's analog anti-alias low-pass, applied quasi-statically to each beat tone.

A Butterworth low-pass of order ``N`` and -3 dB cutoff ``f_c`` sits in front of the ADC
on each of I and Q. The same real filter on both channels passes a complex tone
``e^{j 2 pi f t}`` as ``H(f) e^{j 2 pi f t}`` with

    H(f) = 1 / B(j f / f_c),    |H(f)| = 1 / sqrt(1 + (f / f_c)^(2N)),

``B`` the normalised Butterworth polynomial (real coefficients, so ``H(-f) = conj H(f)``:
the magnitude depends on ``|f|``, the phase is odd). The RF world multiplies each target's
beat sample by ``H`` at the tone's instantaneous frequency (quasi-static: the frequency
must change slowly against the filter's bandwidth; the transients at steps are left
out). ``docs/simulation.md``, "IF filter".
"""
from __future__ import annotations

import math

import numpy as np

from mocks.rf.errors import RfModelError

#: Highest filter order accepted (a board's anti-alias filter is rarely above 8).
MAX_ORDER = 12
#: ``|H|`` below which the response is evaluated at the edge of that band instead (no overflow).
_FLOOR = 1e-8


class IfFilter:
    """Butterworth low-pass of ``order`` poles and -3 dB cutoff ``cutoff_hz``.

    Parameters
    ----------
    order : int
        Number of poles, 1..``MAX_ORDER``.
    cutoff_hz : float
        -3 dB frequency, Hz (> 0).
    """

    def __init__(self, order: int, cutoff_hz: float) -> None:
        if not (isinstance(order, int) and 1 <= order <= MAX_ORDER):
            raise RfModelError(f"IfFilter order={order!r} must be an int in 1..{MAX_ORDER}")
        if not (math.isfinite(cutoff_hz) and cutoff_hz > 0.0):
            raise RfModelError(f"IfFilter cutoff_hz={cutoff_hz!r} must be > 0 Hz")
        self.order = order
        self.cutoff_hz = float(cutoff_hz)
        # Poles e^{j pi (2k + N - 1) / (2N)}, k = 1..N, on the left half of the unit circle.
        k = np.arange(1, order + 1)
        poles = np.exp(1j * np.pi * (2 * k + order - 1) / (2 * order))
        b = np.poly(poles).real[::-1]  # b[n]: coefficient of s^n, b[0] = b[N] = 1
        # B(jx) = sum b_n j^n x^n: the real part in even powers, the imaginary in odd ones.
        self._even = [b[n] * (-1) ** (n // 2) for n in range(0, order + 1, 2)]
        self._odd = [b[n] * (-1) ** (n // 2) for n in range(1, order + 1, 2)]
        # Beyond |f / f_c| = x_max, |H| < _FLOOR: clipping there keeps |B|^2 finite in float32.
        self._x_max = _FLOOR ** (-1.0 / order)

    def magnitude(self, f_hz: np.ndarray) -> np.ndarray:
        """``|H(f)|`` in closed form (float64)."""
        x = np.asarray(f_hz, dtype=np.float64) / self.cutoff_hz
        return 1.0 / np.sqrt(1.0 + x ** (2 * self.order))

    def response(self, f_hz: np.ndarray) -> np.ndarray:
        """Complex ``H(f)`` at signed frequencies ``f_hz`` (complex128)."""
        br, bi = self.denominator(np.asarray(f_hz, dtype=np.float64))
        return 1.0 / (br + 1j * bi)

    def denominator(self, f_hz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Real and imaginary part of ``B(j f / f_c)`` in the dtype of ``f_hz``.

        ``H = conj(B) / |B|^2``. Frequencies where ``|H| < 1e-8`` are taken at the edge of
        that band (a response below any ADC's LSB either way; no overflow in float32).
        """
        t = f_hz.dtype.type
        x = f_hz * t(1.0 / self.cutoff_hz)
        np.clip(x, t(-self._x_max), t(self._x_max), out=x)
        x2 = x * x
        br = _horner(self._even, x2)
        bi = _horner(self._odd, x2)
        bi *= x
        return br, bi


def _horner(coef: list[float], x2: np.ndarray) -> np.ndarray:
    """``sum coef[n] x2^n`` (in the dtype of ``x2``)."""
    t = x2.dtype.type
    out = np.full_like(x2, t(coef[-1]))
    for c in coef[-2::-1]:
        out *= x2
        out += t(c)
    return out
