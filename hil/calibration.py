"""V-f calibration of the VCO through the modulator board's frequency counter.

The seed patent (US 8,232,914, FIG. 5) stores the VCO's V-f characteristic and derives the
control voltage for each wanted frequency from it; here the characteristic is measured at
session start by holding a set of DAC codes and reading the board's counter.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from drivers.boards.modulator import Modulator
from hil.errors import ConfigError
from hil.vf_table import VfTable


_MAX_DEGREE = 9


def smooth_counter_readings(codes: np.ndarray, readings_hz: np.ndarray, resolution_hz: float) -> tuple[np.ndarray, int]:
    """Least-squares smooth curve through counter readings, evaluated at their codes.

    A counter reading is a whole number of counts, ``N / T`` apart (prescaler ``N``, gate
    ``T``; 41 kHz at 4096 / 0.1 s), off the true frequency by up to one count (variance
    ``(N / T)^2 / 6`` for a random gate phase). Interpolating the readings exactly (the
    table's PCHIP model) turns those errors into a frequency error with a kink at every
    point, repeating every point spacing across a sweep: its spurs are ghost targets
    30-40 dB below a strong one, a few metres from it. The VCO's curve is smooth, so the
    lowest-degree Chebyshev polynomial (degree 1 .. 9) whose residual RMS is within 1.5x
    of the counter's quantisation noise is fitted instead, and its values at the codes
    are the table's points: the error becomes smooth (no spurs) and ~``sqrt(degree /
    points)`` of a count.

    Parameters
    ----------
    codes : numpy.ndarray, shape (n,)
    readings_hz : numpy.ndarray, shape (n,)
    resolution_hz : float
        One count, ``N / T``; 0 (an exact counter) keeps the readings.

    Returns
    -------
    freqs_hz : numpy.ndarray
        The fitted frequencies (the readings if no smoothing applies or the fit would not
        increase strictly).
    degree : int
        The polynomial degree used (0: readings kept).
    """
    n = codes.size
    sigma = resolution_hz / np.sqrt(6.0)
    if not sigma > 0 or n < 4:
        return readings_hz, 0
    u = 2.0 * (codes - codes[0]) / float(codes[-1] - codes[0]) - 1.0
    cheb = np.polynomial.chebyshev
    for degree in range(1, min(_MAX_DEGREE, n - 2) + 1):
        coef = cheb.chebfit(u, readings_hz, degree)
        fitted = cheb.chebval(u, coef)
        rms = float(np.sqrt(np.sum((readings_hz - fitted) ** 2) / (n - degree - 1)))
        if rms <= 1.5 * sigma:
            break
    if np.any(np.diff(fitted) <= 0):
        return readings_hz, 0
    return fitted, degree


def calibrate_vf(
    modulator: Modulator,
    *,
    points: int = 33,
    gate_time_s: float = 1e-2,
    progress: Callable[[int, int], None] | None = None,
) -> VfTable:
    """Measure the V-f characteristic at ``points`` DAC codes spread over the full range.

    The readings are smoothed by :func:`smooth_counter_readings` (a least-squares curve
    within the counter's resolution) before they become the table's points.

    Returns
    -------
    VfTable
        Built from the measured points (monotonicity is checked by :class:`VfTable`; a
        non-monotonic measurement raises :class:`ConfigError` naming the point).
    """
    if points < 2:
        raise ConfigError(f"calibration.points = {points} must be >= 2")
    codes = np.unique(np.round(np.linspace(0, modulator.max_code, points)).astype(np.int64))
    readings = np.empty(codes.size)
    for i, code in enumerate(codes):
        readings[i] = modulator.read_counter(int(code), gate_time_s).freq_hz
        if progress is not None:
            progress(i + 1, codes.size)
    resolution_hz = float(getattr(modulator.info, "counter_prescaler", 0)) / gate_time_s
    freqs, _ = smooth_counter_readings(codes, readings, resolution_hz)
    try:
        return VfTable(codes, freqs, dac_bits=modulator.info.dac_bits)
    except ConfigError as exc:
        raise ConfigError(f"V-f calibration through {modulator.url} failed: {exc}") from exc


def calibration_record(table: VfTable) -> dict[str, np.ndarray]:
    """The calibration points as stored in a recording."""
    return {"codes": np.asarray(table.codes, dtype=np.int64), "freqs_hz": np.asarray(table.freqs_hz, dtype=float)}
