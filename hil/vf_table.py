"""V-f table: the VCO's monotonic DAC-code <-> frequency characteristic.

The modulator drives the VCO from a DAC; the VCO's tuning curve is nonlinear, so the
host stores calibration points ``(code, frequency)`` and converts every commanded
frequency to the DAC code that best produces it (US 8,232,914, first embodiment).

Model and inversion
-------------------
Between calibration points the curve is modelled by a PCHIP interpolant (Fritsch-Carlson
monotone cubic, :class:`scipy.interpolate.PchipInterpolator`). PCHIP rather than linear
interpolation because a VCO curve is smooth and calibration points are sparse: on a
quadratic bow of 12 % over 1 GHz with 33 points, linear interpolation is off by about
2 DAC LSB mid-segment while PCHIP stays far below 1 LSB; and unlike a spline it cannot
overshoot, so strictly increasing points give a monotone model with a unique inverse.

The inverse is not a second interpolant (which would not be the exact inverse of the
first): the model is evaluated once at every DAC code of the calibrated span and
``code_for`` returns the code whose modelled frequency is nearest. Hence
``code_for(freq_for(c)) == c`` for every code, and the frequency error of ``code_for`` is
at most half the local frequency step between adjacent codes (:attr:`VfTable.max_step_hz`
/ 2).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import PchipInterpolator

from hil.errors import ConfigError

__all__ = ["VfTable"]

_MAX_DAC_BITS = 16  # codes are uint16 on the wire


def _ghz(freq_hz: float) -> str:
    """Format a frequency for messages (GHz, enough digits to see a 1 kHz step)."""
    return f"{freq_hz / 1e9:.6f} GHz"


class VfTable:
    """Monotonic V-f characteristic of the VCO: DAC code <-> frequency.

    Parameters
    ----------
    codes : array_like of int
        DAC codes of the calibration points, strictly increasing, within
        ``[0, 2**dac_bits - 1]``.
    freqs_hz : array_like of float
        Measured VCO frequency at each code, Hz, strictly increasing.
    dac_bits : int, optional
        DAC resolution, 1 to 16 bits. Default 16.

    Raises
    ------
    ConfigError
        If the points are not 1-D of equal length >= 2, a code is not an integer in
        range, or codes or frequencies are not strictly increasing (the message names
        the first offending index and its value).

    Notes
    -----
    Only the calibrated span ``[codes[0], codes[-1]]`` is usable; its frequencies
    ``[f_min_hz, f_max_hz]`` are the tuning range. See the module docstring for the model.
    """

    def __init__(self, codes: ArrayLike, freqs_hz: ArrayLike, *, dac_bits: int = 16) -> None:
        if isinstance(dac_bits, bool) or not isinstance(dac_bits, (int, np.integer)) or not (
            1 <= dac_bits <= _MAX_DAC_BITS
        ):
            raise ConfigError(f"V-f table: dac_bits = {dac_bits!r} must be an integer in 1..{_MAX_DAC_BITS}")
        code_arr = np.asarray(codes)
        freq_arr = np.asarray(freqs_hz, dtype=np.float64)
        if code_arr.ndim != 1 or freq_arr.ndim != 1 or code_arr.shape != freq_arr.shape or code_arr.size < 2:
            raise ConfigError(
                f"V-f table: codes {code_arr.shape} and freqs_hz {freq_arr.shape} must be 1-D "
                "of the same length >= 2")
        code_max = (1 << int(dac_bits)) - 1
        code_f = code_arr.astype(np.float64)
        bad = np.flatnonzero(~np.isfinite(code_f) | (code_f != np.round(code_f)) | (code_f < 0) | (code_f > code_max))
        if bad.size:
            i = int(bad[0])
            raise ConfigError(
                f"V-f table: codes[{i}] = {code_arr[i]!r} is not an integer DAC code in 0..{code_max} "
                f"({dac_bits}-bit DAC)")
        bad = np.flatnonzero(~np.isfinite(freq_arr) | (freq_arr <= 0.0))
        if bad.size:
            i = int(bad[0])
            raise ConfigError(f"V-f table: freqs_hz[{i}] = {freq_arr[i]!r} Hz must be finite and > 0")
        code_i = code_f.astype(np.int64)
        self._check_increasing("codes", code_i, "")
        self._check_increasing("freqs_hz", freq_arr, " Hz")

        self.dac_bits: int = int(dac_bits)
        self.codes: np.ndarray = code_i
        self.freqs_hz: np.ndarray = freq_arr.copy()
        self.codes.flags.writeable = False
        self.freqs_hz.flags.writeable = False
        self._model = PchipInterpolator(code_i.astype(np.float64), freq_arr, extrapolate=False)
        # The model at every code of the span: freq_for is a lookup, code_for a search.
        self._grid_codes = np.arange(code_i[0], code_i[-1] + 1, dtype=np.int64)
        self._grid_freqs = self._model(self._grid_codes.astype(np.float64))
        self._grid_freqs[0], self._grid_freqs[-1] = freq_arr[0], freq_arr[-1]  # exact ends
        steps = np.diff(self._grid_freqs)
        self._step_lo = float(steps[0])
        self._step_hi = float(steps[-1])

    @staticmethod
    def _check_increasing(name: str, values: np.ndarray, unit: str) -> None:
        bad = np.flatnonzero(np.diff(values) <= 0)
        if bad.size:
            i = int(bad[0]) + 1
            raise ConfigError(
                f"V-f table: {name}[{i}] = {values[i]!r}{unit} is not above {name}[{i - 1}] = "
                f"{values[i - 1]!r}{unit}; the V-f characteristic must be strictly increasing")

    @classmethod
    def linear(cls, f_min_hz: float, f_max_hz: float, *, dac_bits: int = 16) -> VfTable:
        """Ideal straight-line characteristic over the whole DAC range.

        Parameters
        ----------
        f_min_hz, f_max_hz : float
            Frequency at code 0 and at code ``2**dac_bits - 1``, Hz.
        dac_bits : int, optional
            DAC resolution. Default 16.
        """
        return cls([0, (1 << int(dac_bits)) - 1], [f_min_hz, f_max_hz], dac_bits=dac_bits)

    @property
    def f_min_hz(self) -> float:
        """Lowest frequency of the tuning range (at ``codes[0]``), Hz."""
        return float(self.freqs_hz[0])

    @property
    def f_max_hz(self) -> float:
        """Highest frequency of the tuning range (at ``codes[-1]``), Hz."""
        return float(self.freqs_hz[-1])

    @property
    def max_step_hz(self) -> float:
        """Largest frequency step between adjacent DAC codes in the model, Hz."""
        return float(np.max(np.diff(self._grid_freqs)))

    def contains(self, freq_hz: ArrayLike) -> np.ndarray:
        """Mask of the frequencies that :meth:`code_for` accepts.

        A frequency is accepted if it is finite and within the tuning range, widened by
        half a code step at each end (such a frequency still rounds to the end code).
        """
        f = np.asarray(freq_hz, dtype=np.float64)
        lo = self.f_min_hz - 0.5 * self._step_lo
        hi = self.f_max_hz + 0.5 * self._step_hi
        return np.isfinite(f) & (f >= lo) & (f <= hi)

    def code_for(self, freq_hz: ArrayLike, *, dither: ArrayLike | None = None) -> np.ndarray:
        """DAC code whose modelled frequency is nearest to each requested frequency.

        Parameters
        ----------
        freq_hz : array_like of float
            Requested VCO frequencies, Hz (any shape).
        dither : array_like of float in [0, 1), optional
            Same shape as ``freq_hz``: round ``floor(x + u)`` instead of to the nearest
            code, ``x`` the fractional code of the frequency on the table (interpolated
            between adjacent codes). With ``u`` uniform and independent the rounding error
            is zero-mean, within one code step and white, instead of the periodic pattern
            nearest-code rounding gives on a uniform grid (see
            :func:`hil.schedule.compile_schedule`).

        Returns
        -------
        numpy.ndarray of uint16
            Codes, same shape as ``freq_hz``.

        Raises
        ------
        ConfigError
            If a frequency is not finite or lies outside the tuning range (the message
            names the first such frequency, its index and the range).
        """
        f = np.asarray(freq_hz, dtype=np.float64)
        ok = self.contains(f)
        if not np.all(ok):
            idx = np.unravel_index(int(np.flatnonzero(~ok.ravel())[0]), f.shape) if f.ndim else ()
            value = float(f[idx])
            where = f" (at index {tuple(int(i) for i in idx)})" if f.ndim else ""
            raise ConfigError(
                f"frequency {_ghz(value)} ({value!r} Hz){where} is outside the V-f table's tuning "
                f"range [{_ghz(self.f_min_hz)}, {_ghz(self.f_max_hz)}]")
        grid = self._grid_freqs
        hi = np.clip(np.searchsorted(grid, f), 1, grid.size - 1)
        lo = hi - 1
        if dither is None:
            chosen = np.where(np.abs(f - grid[lo]) <= np.abs(grid[hi] - f), lo, hi)
        else:
            u = np.broadcast_to(np.asarray(dither, dtype=np.float64), f.shape)
            frac = np.clip((f - grid[lo]) / (grid[hi] - grid[lo]), 0.0, 1.0)
            chosen = lo + (frac + u >= 1.0)
        return np.asarray(self._grid_codes[chosen], dtype=np.uint16)

    def freq_for(self, code: ArrayLike) -> np.ndarray:
        """Modelled VCO frequency at each DAC code.

        Parameters
        ----------
        code : array_like
            DAC codes (any shape). Integer codes are looked up; fractional codes are
            evaluated on the PCHIP model.

        Returns
        -------
        numpy.ndarray of float64
            Frequencies in Hz, same shape as ``code``.

        Raises
        ------
        ConfigError
            If a code lies outside the calibrated span ``[codes[0], codes[-1]]``.
        """
        c = np.asarray(code, dtype=np.float64)
        lo, hi = int(self.codes[0]), int(self.codes[-1])
        bad = ~np.isfinite(c) | (c < lo) | (c > hi)
        if np.any(bad):
            value = c.ravel()[int(np.flatnonzero(bad.ravel())[0])]
            raise ConfigError(f"DAC code {value!r} is outside the V-f table's calibrated span {lo}..{hi}")
        rounded = np.round(c)
        if np.array_equal(rounded, c):
            return np.asarray(self._grid_freqs[rounded.astype(np.int64) - lo])
        return np.asarray(self._model(c), dtype=np.float64)

    def to_dict(self) -> dict[str, Any]:
        """The calibration points as plain lists (for the recording)."""
        return {"codes": self.codes.tolist(), "freqs_hz": self.freqs_hz.tolist(), "dac_bits": self.dac_bits}

    def __repr__(self) -> str:
        return (f"VfTable({self.codes.size} points, codes {self.codes[0]}..{self.codes[-1]}, "
                f"{_ghz(self.f_min_hz)}..{_ghz(self.f_max_hz)}, {self.dac_bits}-bit)")
