"""What is out there: point targets, the antenna array, and optional interferers.

Sign conventions follow ``docs/conventions.md``: range grows for positive (receding)
velocity, azimuth is positive to the left of boresight, element positions are measured
along the array axis, positive to the left, and the TX element sits at ``x = 0`` unless
``tx_position_m`` says otherwise.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from mocks.rf.errors import RfModelError

#: Speed of light in vacuum, m/s (same value as ``hil.constants.C``; mocks do not import hil).
SPEED_OF_LIGHT = 299_792_458.0


@dataclass(frozen=True)
class PointTarget:
    """A point reflector in the far field.

    Parameters
    ----------
    range_m : float
        Range at ``t = 0`` (the first tick of frame 0), m. Must be positive.
    velocity_mps : float
        Radial velocity, m/s; positive = receding. ``R(t) = range_m + velocity_mps * t``.
    azimuth_deg : float
        Azimuth, degrees, positive to the left of boresight; strictly inside (-90, 90).
    amplitude : float
        Amplitude of the beat tone at the ADC input, as a fraction of full scale
        (a tone of amplitude 1 just reaches full scale on I and Q). No radar equation is
        applied: this is what the ADC sees.
    """

    range_m: float
    velocity_mps: float = 0.0
    azimuth_deg: float = 0.0
    amplitude: float = 0.1

    def __post_init__(self) -> None:
        for name in ("range_m", "velocity_mps", "azimuth_deg", "amplitude"):
            if not math.isfinite(getattr(self, name)):
                raise RfModelError(f"PointTarget.{name}={getattr(self, name)!r} is not finite")
        if self.range_m <= 0.0:
            raise RfModelError(f"PointTarget.range_m={self.range_m!r} must be > 0 m")
        if not -90.0 < self.azimuth_deg < 90.0:
            raise RfModelError(
                f"PointTarget.azimuth_deg={self.azimuth_deg!r} must lie in (-90, 90) degrees")
        if self.amplitude < 0.0:
            raise RfModelError(f"PointTarget.amplitude={self.amplitude!r} must be >= 0")

    @property
    def azimuth_rad(self) -> float:
        """Azimuth in radians."""
        return math.radians(self.azimuth_deg)

    def range_at(self, t_s: np.ndarray | float) -> np.ndarray | float:
        """Range ``R(t) = range_m + velocity_mps * t`` at absolute time ``t_s``, m."""
        return self.range_m + self.velocity_mps * t_s


@dataclass(frozen=True, eq=False)
class ArrayGeometry:
    """Element positions of a linear array: what the RF switch selects, on either side.

    Parameters
    ----------
    positions_m : array_like of float, shape (n_elements,)
        Receive element positions along the array axis, m, positive to the left. Element
        ``m`` of the RF switch is ``positions_m[m]``; spacing need not be equal.
    tx_position_m : float
        TX element position on the same axis, m (conventions: 0), when the TX is one fixed
        element.
    tx_positions_m : array_like of float, shape (n_elements,), optional
        Switched transmission (US 7,928,897, "the transmission antenna may be the array
        antenna"): switch element ``m`` transmits from ``tx_positions_m[m]`` and receives
        on ``positions_m[m]``. TX-side switching: ``positions_m`` all equal (one RX
        element), ``tx_positions_m`` the TX array; both sides: one entry per (TX, RX)
        combination. Replaces ``tx_position_m``.

    Notes
    -----
    Far field, plane wave: the two-way delay for switch element ``m`` is
    ``(2 R - (x_tx[m] + x_rx[m]) sin(theta)) / c``, which is the conventions' formula for
    ``x_tx = 0``: only the sum of the two positions (the phase centre) matters.
    """

    positions_m: np.ndarray
    tx_position_m: float = 0.0
    tx_positions_m: np.ndarray | None = None

    @property
    def phase_centres_m(self) -> np.ndarray:
        """``x_tx[m] + x_rx[m]`` of each switch element, m."""
        if self.tx_positions_m is None:
            return self.positions_m + self.tx_position_m
        return self.positions_m + self.tx_positions_m

    def __post_init__(self) -> None:
        if self.tx_positions_m is not None:
            tx = np.array(self.tx_positions_m, dtype=np.float64).reshape(-1)
            if tx.size != np.size(self.positions_m) or not np.all(np.isfinite(tx)):
                raise RfModelError(f"ArrayGeometry.tx_positions_m={tx!r} needs one finite position per "
                                   f"element of positions_m ({np.size(self.positions_m)})")
            tx.setflags(write=False)
            object.__setattr__(self, "tx_positions_m", tx)
        pos = np.array(self.positions_m, dtype=np.float64).reshape(-1)
        if pos.size == 0:
            raise RfModelError("ArrayGeometry.positions_m is empty; need at least one element")
        if not np.all(np.isfinite(pos)):
            raise RfModelError(f"ArrayGeometry.positions_m={pos!r} has non-finite entries")
        if not math.isfinite(self.tx_position_m):
            raise RfModelError(
                f"ArrayGeometry.tx_position_m={self.tx_position_m!r} is not finite")
        pos.setflags(write=False)  # frozen means frozen, arrays included
        object.__setattr__(self, "positions_m", pos)

    @property
    def n_elements(self) -> int:
        """Number of receive elements behind the RF switch."""
        return int(self.positions_m.size)


@runtime_checkable
class Interferer(Protocol):
    """Anything that adds a known complex signal at the ADC input."""

    def baseband(self, frame_t0_s: float, t_local_s: np.ndarray) -> np.ndarray:
        """Complex signal (fraction of full scale) at ``frame_t0_s + t_local_s``."""
        ...


@dataclass(frozen=True)
class CwInterferer:
    """A CW tone appearing at the ADC input at a fixed baseband offset.

    ``x(t) = amplitude * exp(j (2 pi offset_hz t + phase_rad))`` with ``t`` absolute time
    (``t = 0`` at the first tick of frame 0), so the tone is phase-continuous across frames.

    Parameters
    ----------
    offset_hz : float
        Baseband frequency of the tone, Hz (sign matters: complex baseband).
    amplitude : float
        Amplitude, fraction of full scale.
    phase_rad : float
        Phase at ``t = 0``, rad.
    on_s, off_s : float, optional
        The tone is present for absolute times ``on_s <= t < off_s`` (an emitter switched
        on, or off, part-way through a sweep). Default: always.
    """

    offset_hz: float
    amplitude: float
    phase_rad: float = 0.0
    on_s: float = -math.inf
    off_s: float = math.inf

    def __post_init__(self) -> None:
        for name in ("offset_hz", "amplitude", "phase_rad"):
            if not math.isfinite(getattr(self, name)):
                raise RfModelError(f"CwInterferer.{name}={getattr(self, name)!r} is not finite")
        if self.amplitude < 0.0:
            raise RfModelError(f"CwInterferer.amplitude={self.amplitude!r} must be >= 0")
        if math.isnan(self.on_s) or math.isnan(self.off_s) or not self.on_s < self.off_s:
            raise RfModelError(f"CwInterferer on_s={self.on_s!r} must be before off_s={self.off_s!r}")

    def baseband(self, frame_t0_s: float, t_local_s: np.ndarray) -> np.ndarray:
        """Tone samples at ``frame_t0_s + t_local_s`` (complex128; 0 outside ``[on_s, off_s)``)."""
        t_local = np.asarray(t_local_s, dtype=np.float64)
        # Reduce the frame-start phase to cycles mod 1 first: f * t0 grows without bound.
        cycles0 = math.fmod(self.offset_hz * frame_t0_s, 1.0)
        cycles = cycles0 + self.offset_hz * t_local
        tone = self.amplitude * np.exp(1j * (2.0 * np.pi * cycles + self.phase_rad))
        if math.isfinite(self.on_s) or math.isfinite(self.off_s):
            t = frame_t0_s + t_local
            tone[(t < self.on_s) | (t >= self.off_s)] = 0.0
        return tone
