"""Target list rows and the per-schedule processing plan (frame I/Q -> target list)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from hil.errors import ConfigError
from hil.processing.detect import Detector
from hil.processing.range import RangePlan
from hil.schedule.types import Schedule

__all__ = ["TARGET_DTYPE", "make_targets", "RangeProfile", "ProcessingPlan"]

TARGET_DTYPE = np.dtype([
    ("frame", "<i8"),
    ("range_m", "<f8"),
    ("velocity_mps", "<f8"),
    ("azimuth_deg", "<f8"),
    ("power_db", "<f8"),
])
"""One detected target: frame index, range (m), radial velocity (m/s, + receding),
azimuth (deg, + left), level (dB full scale). NaN where the method does not measure."""


def make_targets(frame: int, range_m: ArrayLike, power_db: ArrayLike, *, velocity_mps: ArrayLike | None = None,
                 azimuth_deg: ArrayLike | None = None) -> np.ndarray:
    """Build target rows of :data:`TARGET_DTYPE` (missing quantities are NaN)."""
    r = np.atleast_1d(np.asarray(range_m, dtype=np.float64))
    rows = np.zeros(r.size, dtype=TARGET_DTYPE)
    rows["frame"] = frame
    rows["range_m"] = r
    rows["power_db"] = power_db
    rows["velocity_mps"] = np.nan if velocity_mps is None else velocity_mps
    rows["azimuth_deg"] = np.nan if azimuth_deg is None else azimuth_deg
    return rows


@dataclass(frozen=True, eq=False)
class RangeProfile:
    """The range processing of one frame, kept for plotting.

    Attributes
    ----------
    frame : int
        Frame index.
    range_m : numpy.ndarray, shape (n_bins,)
        Range axis, m.
    spectrum : numpy.ndarray of complex64, shape (n_chirps, n_bins)
        Per chirp/sweep range spectrum (convention scaling).
    power : numpy.ndarray, shape (n_bins,)
        Non-coherently integrated power, mean ``|X|^2`` over chirps.
    threshold : numpy.ndarray, shape (n_bins,)
        CFAR threshold on ``power``.
    """

    frame: int
    range_m: np.ndarray
    spectrum: np.ndarray
    power: np.ndarray
    threshold: np.ndarray

    @property
    def power_db(self) -> np.ndarray:
        """``10 log10 power`` (dB full scale, not corrected for scalloping)."""
        return 10.0 * np.log10(np.maximum(self.power, np.finfo(np.float64).tiny))

    @property
    def threshold_db(self) -> np.ndarray:
        """``10 log10 threshold``."""
        return 10.0 * np.log10(np.maximum(self.threshold, np.finfo(np.float64).tiny))


class ProcessingPlan:
    """Frame I/Q -> target list for one schedule (first stage: range only).

    Parameters
    ----------
    schedule : Schedule
        The schedule the frames were acquired with.
    window, n_fft :
        Passed to :class:`~hil.processing.range.RangePlan`.
    **detector_options :
        Passed to :class:`~hil.processing.detect.Detector` (``pfa``, ``cfar``,
        ``guard_cells``, ``train_cells``, ``train_spacing``, ``os_rank``,
        ``sidelobe_margin_db``, ``min_range_m``, ``max_range_m``, ``max_targets``).

    Notes
    -----
    Velocity and azimuth are NaN in this stage. ``power_db`` is scalloping-corrected
    (see :mod:`hil.processing.detect`).
    """

    def __init__(self, schedule: Schedule, *, window: str | tuple = "hann", n_fft: int | None = None,
                 **detector_options: Any) -> None:
        self.schedule = schedule
        self.range_plan = RangePlan(schedule, window=window, n_fft=n_fft)
        self.detector = Detector(self.range_plan, **detector_options)
        self.last_profile: RangeProfile | None = None

    def process(self, iq: ArrayLike, frame_index: int) -> np.ndarray:
        """Process one frame.

        Parameters
        ----------
        iq : array_like of complex, shape (n_samples,)
            The frame's samples in acquisition order (complex64 full-scale units).
        frame_index : int
            Written to the rows' ``frame`` field.

        Returns
        -------
        numpy.ndarray of TARGET_DTYPE
            Detected targets, range ascending. :attr:`last_profile` holds the profile.
        """
        x = np.asarray(iq)
        if x.ndim != 1:
            raise ConfigError(f"frame {frame_index}: iq has shape {x.shape}, expected ({self.schedule.n_samples},)")
        spectrum = self.range_plan.spectrum(x)
        power = self.detector.integrate(spectrum)
        found, threshold = self.detector.detect(power)
        self.last_profile = RangeProfile(int(frame_index), self.range_plan.range_m, spectrum, power, threshold)
        return make_targets(int(frame_index), found.range_m, found.power_db)
