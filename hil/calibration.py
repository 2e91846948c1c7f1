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


def calibrate_vf(
    modulator: Modulator,
    *,
    points: int = 33,
    gate_time_s: float = 1e-2,
    progress: Callable[[int, int], None] | None = None,
) -> VfTable:
    """Measure the V-f characteristic at ``points`` DAC codes spread over the full range.

    Returns
    -------
    VfTable
        Built from the measured points (monotonicity is checked by :class:`VfTable`; a
        non-monotonic measurement raises :class:`ConfigError` naming the point).
    """
    if points < 2:
        raise ConfigError(f"calibration.points = {points} must be >= 2")
    codes = np.unique(np.round(np.linspace(0, modulator.max_code, points)).astype(np.int64))
    freqs = np.empty(codes.size)
    for i, code in enumerate(codes):
        freqs[i] = modulator.read_counter(int(code), gate_time_s).freq_hz
        if progress is not None:
            progress(i + 1, codes.size)
    try:
        return VfTable(codes, freqs, dac_bits=modulator.info.dac_bits)
    except ConfigError as exc:
        raise ConfigError(f"V-f calibration through {modulator.url} failed: {exc}") from exc


def calibration_record(table: VfTable) -> dict[str, np.ndarray]:
    """The calibration points as stored in a recording."""
    return {"codes": np.asarray(table.codes, dtype=np.int64), "freqs_hz": np.asarray(table.freqs_hz, dtype=float)}
