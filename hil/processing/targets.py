"""Target list rows and the per-schedule processing plan (frame I/Q -> target list)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.fft
from numpy.typing import ArrayLike

from hil.errors import InputError

from hil.processing.detect import Detector
from hil.processing.range import RangePlan, check_iq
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


class RangeProfile:
    """The range processing of one frame, kept for plotting.

    Parameters
    ----------
    frame, range_m, spectrum, power :
        See the attributes.
    threshold : numpy.ndarray or callable
        The CFAR threshold, or a function computing it from ``power`` on first access of
        :attr:`threshold` (the plan defers the full CFAR, which detection does not need).

    Attributes
    ----------
    frame : int
        Frame index.
    range_m : numpy.ndarray, shape (n_bins,)
        Range axis, m.
    spectrum : numpy.ndarray of complex64, shape (n_chirps, n_bins)
        Per chirp/sweep range spectrum (convention scaling). In the profiles of a
        :class:`ProcessingPlan` this is the plan's own buffer, overwritten by the next
        :meth:`ProcessingPlan.process`: copy it to keep it.
    power : numpy.ndarray, shape (n_bins,)
        Non-coherently integrated power, mean ``|X|^2`` over chirps (owned by the profile).
    """

    __slots__ = ("frame", "range_m", "spectrum", "power", "_threshold")

    def __init__(self, frame: int, range_m: np.ndarray, spectrum: np.ndarray, power: np.ndarray,
                 threshold: np.ndarray | Callable[[np.ndarray], np.ndarray]) -> None:
        self.frame = frame
        self.range_m = range_m
        self.spectrum = spectrum
        self.power = power
        self._threshold = threshold

    @property
    def threshold(self) -> np.ndarray:
        """CFAR threshold on ``power``, shape (n_bins,) (computed on first access if deferred)."""
        if callable(self._threshold):
            self._threshold = self._threshold(self.power)
        return self._threshold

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

    The plan owns the spectrum buffer that :meth:`process` computes into (no per-frame
    allocation of the largest array), so one plan serves one thread, and
    ``last_profile.spectrum`` is overwritten by the next frame. The returned target rows
    and ``last_profile.power`` are new arrays every frame.

    :meth:`process_batch` processes several consecutive frames at once: vectorised over the
    batch (one FFT call, one integration, one CFAR screen) for a plan whose ``process`` is
    this range stage, a loop over :meth:`process` for a subclass that overrides it. Its rows
    equal those of :meth:`process` frame by frame (tests/test_processing_batch.py).
    """

    def __init__(self, schedule: Schedule, *, window: str | tuple = "hann", n_fft: int | None = None,
                 **detector_options: Any) -> None:
        self.schedule = schedule
        self.range_plan = RangePlan(schedule, window=window, n_fft=n_fft)
        self.detector = Detector(self.range_plan, **detector_options)
        self.last_profile: RangeProfile | None = None
        self._spectrum = np.zeros((self.range_plan.n_chirps, self.range_plan.n_fft), dtype=np.complex64)
        self._batch_spectrum = np.zeros((0, self.range_plan.n_chirps, self.range_plan.n_fft), dtype=np.complex64)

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
            Detected targets, range ascending. :attr:`last_profile` holds the profile (its
            spectrum until the next call, its CFAR threshold computed on first access).

        Raises
        ------
        InputError
            If ``iq`` is not complex or not of shape ``(n_samples,)``.
        """
        spectrum, power, found = self._range_stage(iq, frame_index)
        rows = self.detected_rows(spectrum[None], power[None], [found], int(frame_index))[0]
        return self.refine(np.asarray(iq), rows)

    def detected_rows(self, spectra: np.ndarray, power: np.ndarray, found: list,
                      first_index: int) -> list[np.ndarray]:
        """Target rows of consecutive frames' detections (the stage between detection and
        :meth:`refine`).

        Parameters
        ----------
        spectra : numpy.ndarray of complex64, shape (n_frames, n_chirps, n_fft)
            The frames' range spectra.
        power : numpy.ndarray, shape (n_frames, n_fft)
            Their integrated power profiles.
        found : list of Detections
            Each frame's detections (``range_m``, ``power_db``, ``bin``).
        first_index : int
            Frame index of the first.

        The base plan gives range and level; a method that measures more from the spectra
        (e.g. the FMCW Doppler stage) overrides this, vectorised over the frames, so
        :meth:`process_batch` keeps its vectorised range stage.
        """
        return [make_targets(first_index + k, f.range_m, f.power_db) for k, f in enumerate(found)]

    def refine(self, iq: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """The per-frame stage after detection (the frame's samples, its detected rows).

        The base plan returns ``rows`` as they are; a method that refines its estimates
        (e.g. the ML range refinement of the stepped sweep) overrides this, not
        :meth:`process`, so :meth:`process_batch` keeps its vectorised range stage.
        """
        return rows

    def refine_batch(self, iq: np.ndarray, rows: list[np.ndarray]) -> list[np.ndarray]:
        """:meth:`refine` of the frames of a batch (``rows[k]`` detected in ``iq[k]``).

        :meth:`process_batch` calls this once per batch. The base plan loops over
        :meth:`refine`; a method whose refinement vectorises over frames overrides both,
        giving per frame what :meth:`refine` gives.
        """
        return [self.refine(iq[k], r) for k, r in enumerate(rows)]

    def _range_stage(self, iq: ArrayLike, frame_index: int):
        """Check ``iq``, range FFT, integrate, detect; keep :attr:`last_profile`.

        The first stage of every method built on this plan. Returns ``(spectrum, power,
        detections)``; raises :class:`~hil.errors.InputError` for real or mis-shaped I/Q.
        """
        x = np.asarray(iq)
        check_iq(x, self.schedule.n_samples, where=f"frame {frame_index}: iq", one_frame=True)
        spectrum = self.range_plan.spectrum(x, out=self._spectrum)
        power = self.detector.integrate(spectrum)
        found = self._peaks(power, 0)
        self.last_profile = RangeProfile(int(frame_index), self.range_plan.range_m, spectrum, power,
                                         self.detector.cfar.threshold)
        return spectrum, power, found

    def _peaks(self, power: np.ndarray, k: int):
        """Detections in frame ``k``'s integrated ``power`` of the last range stage (the
        detector's; a plan whose spectra carry more than the power, e.g. a Doppler bank, overrides it)."""
        return self.detector.peaks(power)

    def process_batch(self, iq: ArrayLike, first_index: int) -> list[np.ndarray]:
        """Process consecutive frames ``first_index, first_index + 1, ...`` at once.

        Parameters
        ----------
        iq : array_like of complex, shape (n_frames, n_samples)
            One frame per row, in acquisition order.
        first_index : int
            Frame index of the first row; row ``k`` is frame ``first_index + k``.

        Returns
        -------
        list of numpy.ndarray of TARGET_DTYPE
            One row array per frame, each equal to what :meth:`process` returns for it.
            :attr:`last_profile` is the last frame's.

        Raises
        ------
        InputError
            If ``iq`` is not complex or not of shape ``(n_frames, n_samples)``.
        """
        x = np.asarray(iq)
        if not np.issubdtype(x.dtype, np.complexfloating) or x.ndim != 2:
            check_iq(x, self.schedule.n_samples, where=f"frames {first_index}..: iq")
            raise InputError(f"frames {first_index}..: iq has shape {x.shape}, expected "
                             f"(n_frames, {self.schedule.n_samples}) (one frame per row)")
        check_iq(x, self.schedule.n_samples, where=f"frames {first_index}..: iq")
        first = int(first_index)
        if type(self).process is not ProcessingPlan.process:  # a method of its own: frame by frame
            return [self.process(row, first + k) for k, row in enumerate(x)]
        if x.shape[0] == 0:
            return []
        spectra = self._spectra(x)
        power = self.detector.integrate(spectra)
        if type(self)._peaks is ProcessingPlan._peaks:  # the detector's: one screen for the batch (same detections)
            found = self.detector.peaks_many(power)
        else:
            found = [self._peaks(power[k], k) for k in range(x.shape[0])]
        out = self.refine_batch(x, self.detected_rows(spectra, power, found, first))
        self.last_profile = RangeProfile(first + x.shape[0] - 1, self.range_plan.range_m, spectra[-1],
                                         power[-1].copy(), self.detector.cfar.threshold)
        return out

    def _spectra(self, x: np.ndarray) -> np.ndarray:
        """Range spectra of the frames ``x`` (n_frames, n_samples) into the plan's batch buffer,
        with the same operations as :meth:`RangePlan.spectrum` on one frame."""
        rp, n_frames = self.range_plan, x.shape[0]
        if self._batch_spectrum.shape[0] < n_frames:
            self._batch_spectrum = np.zeros((n_frames, rp.n_chirps, rp.n_fft), dtype=np.complex64)
        out = self._batch_spectrum[:n_frames]
        rp.window_into(x, out)
        result = scipy.fft.fft(out, axis=-1, overwrite_x=True, workers=1)
        if not np.may_share_memory(result, out):
            np.copyto(out, result)
        return out
