"""Processing of the ``two_phase`` kind (US 7,928,897 B2): frame I/Q -> range, velocity,
true azimuth, power.

Per frame:

1. **Range spectra** of every ramp (Hann window by default, divided by its sum). Down
   ramps have a negative beat, so their bin axis is reversed (bin ``k`` <- ``-k``): a
   stationary target then sits in the same bin on both.
2. **Detection** on the up ramps' non-coherent integration (CFAR of :mod:`hil.processing.detect`).
3. **Snapshots** at each detected (sub-bin) beat: the windowed DTFT of every ramp at that
   frequency, arranged per phase as ``(cycles, M)`` array snapshots.
4. **Directional spectra** per phase (Beamformer or Capon, ``waveform.spectrum``) from the
   loaded sample covariance (``waveform.diagonal_loading`` of ``tr R / M``), over the
   computing array's sines ``|u'| <= sin(theta_cal)`` (or the virtual array's, Expression B
   back to the real apparent sine), peaks refined by zooming.
5. **Pairing** of phase-1 and phase-2 peaks by level (5th embodiment), **velocity** from
   Eq. 1 (the candidate in ``[v_min, v_max]``).
6. **Down ramp**: the same target sits ``2 f_D / df_bin`` bins lower (``f_D = 2 V / lambda``);
   its peak is looked up there, its snapshots join the covariance (second pass), and
   the range is the mean of the up and down positions (the Doppler cancels). Without a
   down peak the range is the up beat corrected with ``f_D`` from Eq. 1.
7. **True azimuth** from Eq. 12 (the candidate in ``[theta_min, theta_max]``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.fft
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import ArrayLike
from scipy.signal import get_window

from hil.constants import C
from hil.errors import ConfigError
from hil.methods.two_phase_cells import _DOWN_MIN_LEVEL, _DOWN_SEARCH_BINS, PhasePeak, TwoPhaseCells, _Ramps
from hil.methods import two_phase_shape
from hil.methods.two_phase_close import separate_close
from hil.methods.two_phase_wrap import WrapMemory
from hil.processing import angle, angle_batch
from hil.processing.detect import Detector
from hil.processing.range import WindowKernel, check_iq, fft_rows
from hil.processing.targets import RangeProfile, make_targets
from hil.schedule.types import Schedule
from hil.schedule.waveforms import waveform_from_dict

__all__ = ["TwoPhasePlan", "PhasePeak"]

_PRECISION = {"single": np.complex64, "double": np.complex128}  # the per-ramp stages' dtype
_AMBIGUITY_DB = 3.0  # pairings whose level/shape costs differ by less are ambiguous (Eq. 18, 5th embodiment)


@dataclass(frozen=True)
class _RampAxis:
    """What :class:`~hil.processing.detect.Detector` reads of a range plan."""

    n_fft: int
    n_chirps: int
    zero_pad: float
    kernel: WindowKernel
    bin_m: float


def _integrate(spectra: np.ndarray) -> np.ndarray:
    """Non-coherent integration, ``mean |X|^2`` over the ramps (axis 1) of spectrum stacks
    (B, J, K) -> (B, K) float64: magnitudes, squares and their sum in the spectrum's
    precision (complex64: |X| to an ulp, the sum of J squares to at most J ulps, ~4e-6
    relative for 60 ramps, typically ~3e-7), then float64. Fewer and more common array
    operations than :meth:`hil.processing.detect.Detector.integrate` (no einsum, no casting
    reduction): the frame's first pass after the thread slept pays for every distinct code
    path afresh (docs/architecture.md, "host path")."""
    mag = np.abs(spectra)
    np.multiply(mag, mag, out=mag)
    power = mag.sum(axis=1).astype(np.float64)
    power *= 1.0 / spectra.shape[1]
    return power


class TwoPhasePlan(TwoPhaseCells):
    """Frame I/Q -> target rows for a ``two_phase`` schedule.

    Parameters
    ----------
    schedule : Schedule
        Compiled from a :class:`~hil.methods.two_phase.TwoPhaseSwitched` waveform.
    window : str or tuple, optional
        Range window (scipy.signal name). Default ``"hann"``.
    n_fft : int, optional
        Range FFT length (zero padding). Default: twice the samples per ramp.
    precision : {"single", "double"}, optional
        Arithmetic of the per-ramp stages (window, range FFT, the second pass's DTFT):
        ``"single"`` (default) in complex64, ``"double"`` in complex128 (the float64
        reference the single-precision rows are held to, ``tests/test_two_phase_precision.py``).
        The array stages (covariances, spectra, refinement) are float64 in both. Single
        precision's rounding (~6e-8 relative per sample, at most ~4e-6 in a sum of 60 ramps' squares) is some 70 dB below a 12-bit ADC's
        quantisation; it halves the bytes of the frame's largest arrays, which the frame
        after an idle wait reads from memory afresh.
    **detector_options :
        Passed to :class:`~hil.processing.detect.Detector`.

    Attributes
    ----------
    last_profile : RangeProfile
        The up ramps' range processing of the last frame (plots).
    last_spectra : list of dict
        Per target of the last frame: the grid sines and the two phases' spectra.
    last_ambiguous : bool
        Whether a range cell of the last frame had peaks that level and shape could not
        pair (two admissible partners within 3 dB of cost): a shorter ``dt`` would narrow
        Eq. 18's window (:mod:`hil.methods.two_phase_variable`).
    """

    def __init__(self, schedule: Schedule, *, window: str | tuple = "hann", n_fft: int | None = None,
                 precision: str = "single", **detector_options: Any) -> None:
        self.schedule = schedule
        self.waveform = w = waveform_from_dict(schedule.waveform)
        where = f"processing of waveform {w.kind!r}"
        if precision not in _PRECISION:
            raise ConfigError(f"{where}: precision = {precision!r} must be one of {list(_PRECISION)}")
        self.precision = precision
        self._complex = _PRECISION[precision]
        n = w.samples_per_ramp
        order = np.lexsort((schedule.index_in_chirp, schedule.chirp))
        if order.size % n:
            raise ConfigError(f"{where}: {order.size} samples are not whole ramps of {n}")
        idx = order.reshape(-1, n)
        first = idx[:, 0]
        ramp, phase = schedule.ramp[first], schedule.phase[first]
        self.n_elements = m = len(w.active_elements)
        self._up, self._dn = idx[ramp == 1], idx[ramp == -1]
        self._phase_up, self._phase_dn = phase[ramp == 1], phase[ramp == -1]
        # FIG. 17: phase 1 on the up ramps, phase 2 on the down ramps
        self.split = w.shape == "triangle_gap"
        for p in (1, 2):
            ramps, phases = (self._dn, self._phase_dn) if self.split and p == 2 else (self._up, self._phase_up)
            elems = schedule.sample_element[ramps[phases == p, 0]]
            if elems.size != w.cycles * m or np.any(elems.reshape(w.cycles, m) != np.asarray(w.active_elements)):
                raise ConfigError(f"{where}: phase {p} does not switch the pattern {list(w.active_elements)} "
                                  f"{w.cycles} times")
        self.tick_s = schedule.tick_period_s
        self.interval_s = w.interval_ticks * self.tick_s
        self.delta_t_s = w.delta_ticks * self.tick_s
        self.wavelength_m = w.wavelength_m
        t = schedule.t_s[self._up]
        f = schedule.freq_hz[self._up]
        tc = t - t.mean(axis=1, keepdims=True)
        self.slope_hz_per_s = float(np.mean(np.sum(tc * (f - f.mean(axis=1, keepdims=True)), axis=1)
                                            / np.sum(tc * tc, axis=1)))
        self.n_fft = int(2 * n if n_fft is None else n_fft)
        if self.n_fft < n:
            raise ConfigError(f"{where}: n_fft = {n_fft!r} must be >= samples_per_ramp ({n})")
        win = np.asarray(get_window(window, n, fftbins=True), dtype=np.float64)
        self._window = (win / win.sum()).astype(np.float32 if precision == "single" else np.float64)
        self.bin_hz = 1.0 / (self.n_fft * self.tick_s)  # ramps sample every tick
        self.bin_m = C * self.bin_hz / (2.0 * self.slope_hz_per_s)
        self.range_m = np.arange(self.n_fft) * self.bin_m
        self.kernel = WindowKernel(win, self.n_fft)
        axis = _RampAxis(self.n_fft, int(self._up.shape[0]), self.n_fft / n, self.kernel, self.bin_m)
        self.detector = Detector(axis, **detector_options)  # type: ignore[arg-type]
        # ramps whose samples follow each other in the frame: gathered as rows of a strided view
        self._idx_all = np.vstack([self._up, self._dn])
        contiguous = np.array_equal(self._idx_all, self._idx_all[:, :1] + np.arange(n))
        self._starts_all = self._idx_all[:, 0] if contiguous else None
        # the frame is nothing but up and down ramps in turn from its first sample
        n_total = schedule.n_samples
        self._alternating = bool(n_total % (2 * n) == 0 and self._idx_all.size == n_total and np.array_equal(
            self._idx_all, np.arange(n_total).reshape(-1, 2, n).transpose(1, 0, 2).reshape(-1, n)))
        self._signs_both = np.repeat([1.0, -1.0], [self._up.shape[0], self._dn.shape[0]])
        self._reverse = -np.arange(self.n_fft) % self.n_fft  # bin k <- -k
        self._powers = np.zeros((0, self.n_fft))
        self._t_up = schedule.t_s[self._up[:, 0]]
        self._t_dn = schedule.t_s[self._dn[:, 0]] if self._dn.size else np.zeros(0)
        self._t_ref = float(self._t_up.mean())  # the detection's centroid in time
        self._migration_bins_per_mps_s = 2.0 * self.slope_hz_per_s / C / self.bin_hz
        self._same_bins = _DOWN_SEARCH_BINS * self.n_fft / n  # a down beat this close is already explained
        # computing array (real or virtual spacing), relative to the first pattern entry
        self.calc_positions_m = np.asarray(w.active_slots, dtype=np.float64) * w.calc_spacing_m
        self.search_sine = w.search_sine()
        period = self.wavelength_m / w.calc_spacing_m
        self.periodic = bool(abs(2 * self.search_sine - period) < 1e-9 * period)
        g = w.grid_points
        if self.periodic:
            self.grid = -self.search_sine + 2 * self.search_sine * np.arange(g) / g
        else:
            self.grid = np.linspace(-self.search_sine, self.search_sine, g)
        self.grid_step = float(self.grid[1] - self.grid[0])
        self._modes = angle.mode_vectors(self.grid, self.calc_positions_m, self.wavelength_m)
        self._mode_products = angle_batch.mode_products(self._modes)
        # the ramps of phase 1 then phase 2, each in time order (_Ramps.pick)
        self._pick_up = np.concatenate([np.flatnonzero(self._phase_up == p) for p in (1, 2)])
        self._pick_dn = np.concatenate([np.flatnonzero(self._phase_dn == p) for p in (1, 2)])
        # the DTFT kernel exp(-j 2 pi f (n - N/2)) as a product of a coarse and a fine factor,
        # n - N/2 = block offset + b, b < block: 2 sqrt(N) exponentials per ramp instead of N
        block = next((b for b in range(int(np.ceil(np.sqrt(n))), n + 1) if n % b == 0), n)
        self._dtft_block = block
        self._dtft_coarse = np.arange(n // block) * block - n / 2
        self._dtft_fine = np.arange(block, dtype=np.float64)
        self._dtft_offsets = np.concatenate([self._dtft_coarse, self._dtft_fine])
        two_phase_shape.kernel_tables(self)  # built now, not in the first frame (~50 ms)
        self.last_profile: RangeProfile | None = None
        self.last_spectra: list[dict[str, np.ndarray]] = []
        self.last_ambiguous = False
        # the previous frame's rows: a target at an end of the span kept on its side (two_phase_wrap)
        self.wrap = WrapMemory(period_sine=self.wavelength_m / w.element_spacing_m, azimuth_min_deg=w.azimuth_min_deg,
                               azimuth_max_deg=w.azimuth_max_deg)

    # -- array DSP of one range cell ---------------------------------------------------
    def _to_real(self, u_calc: np.ndarray) -> np.ndarray:
        """Apparent sines of the real array from the computing array's (Expression B)."""
        w = self.waveform
        return angle.virtual_to_real_sine(u_calc, spacing_m=w.element_spacing_m, virtual_spacing_m=w.calc_spacing_m)

    def _fold(self, u: np.ndarray) -> np.ndarray:
        if not self.periodic:
            return u
        return (u + self.search_sine) % (2 * self.search_sine) - self.search_sine

    def _pair(self, peaks1: list, peaks2: list, window: tuple[float, float]) -> tuple[list, bool]:
        """Pair the two phases' peaks by level and shape within the velocity ``window``
        (FIG. 13, :func:`hil.processing.angle.pair_peaks`); an ambiguous pairing is noted
        in :attr:`last_ambiguous` (a narrower dt is then asked for)."""
        pairs, ambiguous = angle.pair_peaks(
            [p.u for p in peaks1], [p.level for p in peaks1], [p.width for p in peaks1],
            [p.u for p in peaks2], [p.level for p in peaks2], [p.width for p in peaks2],
            spacing_m=self.waveform.element_spacing_m, delta_t_s=self.delta_t_s, wavelength_m=self.wavelength_m,
            v_min_mps=window[0], v_max_mps=window[1], ambiguity_db=_AMBIGUITY_DB)
        self.last_ambiguous |= ambiguous
        return pairs, ambiguous

    def velocity(self, u1: float, u2: float, window: tuple[float, float] | None = None) -> float:
        """Eq. 1: the candidate in ``window`` (default ``[v_min, v_max]``), m/s."""
        w = self.waveform
        lo, hi = (w.v_min_mps, w.v_max_mps) if window is None else window
        return float(angle.select_velocity(u1, u2, spacing_m=w.element_spacing_m, delta_t_s=self.delta_t_s,
                                           wavelength_m=self.wavelength_m, v_min_mps=lo, v_max_mps=hi))

    def true_azimuth_deg(self, u1: float, v: float) -> float:
        """Eq. 12: the candidate in ``[theta_min, theta_max]``, degrees."""
        w = self.waveform
        return float(angle.select_true_azimuth(u1, v, interval_s=self.interval_s, spacing_m=w.element_spacing_m,
                                               wavelength_m=self.wavelength_m, azimuth_min_deg=w.azimuth_min_deg,
                                               azimuth_max_deg=w.azimuth_max_deg))

    # -- one frame -----------------------------------------------------------------------
    def process(self, iq: ArrayLike, frame_index: int, *, velocity_window=None) -> np.ndarray:
        """Target rows (:data:`~hil.processing.TARGET_DTYPE`) of one frame: range, velocity,
        true azimuth, power (the phase-1 spectrum peak, dB full scale).

        Parameters
        ----------
        iq : array_like, shape (n_samples,)
        frame_index : int
        velocity_window : callable, optional
            ``velocity_window(range_m) -> (v_lo, v_hi)`` or ``None``: the velocity interval
            of the Eq. 1 candidate for a target near ``range_m`` (claims 4, 12: from a
            track, ``[V_prv - beta tau, V_prv + alpha tau]``), ``None`` where there is no
            such prior, which leaves the velocity (and true azimuth) of that detection NaN.
            Default: ``[v_min, v_max]`` of the waveform for every detection.
        """
        x = np.asarray(iq)
        check_iq(x, self.schedule.n_samples, where=f"frame {frame_index}: iq", one_frame=True)
        x = x.astype(self._complex, copy=False)
        up, dn = self._sides(x)
        self.last_profile = RangeProfile(int(frame_index), self.range_m, up.spectrum, up.power,
                                         self.detector.cfar.threshold)
        self.last_spectra = []
        self.last_ambiguous = False
        rows: list[tuple[float, float, float, float]] = []
        used: list[tuple[float, float]] = []  # (up position, down position) of each target
        # up ramps first; then down-ramp beats no up-ramp target explains (two targets whose
        # up beats merge have separate down beats, their Doppler shifts being opposite)
        passes = ((up, dn), (dn, up)) if dn is not None and not self.split else ((up, dn),)
        # both directions' CFAR in one screen (the down pass's detections do not depend on the up pass's)
        detections = self.detector.peaks_many(self._powers[:len(passes)])
        for (primary, other), found in zip(passes, detections):
            bins, delta = found.bin, found.delta
            if self.waveform.dynamic_range_db and bins.size:
                keep = found.power_db >= found.power_db.max() - self.waveform.dynamic_range_db
                bins, delta = bins[keep], delta[keep]
            # Python numbers from here on (a handful per pass)
            cells = list(zip((bins + delta).tolist(), primary.power[bins].tolist()))
            if primary is dn:  # a down beat an up-ramp target explains is no new target
                cells = [c for c in cells if not any(abs(c[0] - d) < self._same_bins for _, d in used if d is not None)]
            windows = [self._window_at(velocity_window, pos) for pos, _ in cells]
            if self.split:
                done = [self._cell_split(primary, other, *c, wd) for c, wd in zip(cells, windows)]
            else:  # all cells of the pass at once (vectorised array DSP)
                done = self._cells(primary, other, [(*c, wd) for c, wd in zip(cells, windows)])
            for (pos, _), out in zip(cells, done):
                # ... nor one an earlier down beat of this pass explains
                if primary is dn and any(abs(pos - d) < self._same_bins for _, d in used if d is not None):
                    continue
                for row, positions in out:
                    if primary is dn and self._duplicate(row, rows):
                        continue
                    rows.append(row)
                    used.append(positions if primary is up else positions[::-1])
        # beats of two targets within a main lobe: fitted jointly (FIG. 17: across the directions)
        rows, used = separate_close(self, up, dn, rows, used, velocity_window)
        rows = self.wrap.resolve(rows, int(frame_index))
        if not rows:
            return make_targets(int(frame_index), np.zeros(0), np.zeros(0))
        table = np.array(rows)  # (n, 4): range, velocity, azimuth, power
        table = table[np.argsort(table[:, 0], kind="stable")]
        return make_targets(int(frame_index), table[:, 0], table[:, 3], velocity_mps=table[:, 1],
                            azimuth_deg=table[:, 2])

    def _sides(self, x: np.ndarray) -> tuple[_Ramps, _Ramps | None]:
        """Both ramp directions of a frame, from one window product (a gather where the ramps do
        not simply alternate), one FFT and one integration; sets the CFAR stack ``_powers``."""
        if self._alternating:  # up, down, up, ...: the window product reads them in place (one pass)
            windowed = np.multiply(x.reshape(-1, 2, self._window.size).transpose(1, 0, 2), self._window,
                                   out=np.empty((2, x.size // (2 * self._window.size), self._window.size),
                                                dtype=self._complex)).reshape(-1, self._window.size)
        else:
            starts = self._starts_all
            rows = x[self._idx_all] if starts is None else sliding_window_view(x, self._idx_all.shape[1])[starts]
            windowed = np.multiply(rows, self._window, out=rows)
        spectrum = fft_rows(windowed) if self.n_fft == windowed.shape[-1] else \
            scipy.fft.fft(windowed, n=self.n_fft, axis=-1, workers=1)  # zero padding
        j = self._up.shape[0]
        if not self._dn.size:
            self._powers = _integrate(spectrum[None])
            return _Ramps(windowed, spectrum, self._powers[0], self._phase_up, self._t_up, 1.0, self._pick_up,
                          windowed), None
        # both directions integrated at once (as many ramps each; the power of a bin does
        # not depend on the bin order), the down ramps' then put on the reversed axis
        powers = _integrate(spectrum.reshape(2, j, -1)) if 2 * j == spectrum.shape[0] else \
            np.concatenate([_integrate(spectrum[None, :j]), _integrate(spectrum[None, j:])])
        powers[1] = powers[1, self._reverse]
        self._powers = powers  # (up, down) rows: the CFAR's stack (process)
        up = _Ramps(windowed[:j], spectrum[:j], powers[0], self._phase_up, self._t_up, 1.0, self._pick_up, windowed)
        return up, _Ramps(windowed[j:], spectrum[j:], powers[1], self._phase_dn, self._t_dn, -1.0, self._pick_dn,
                          windowed)

    @staticmethod
    def _duplicate(row: tuple[float, float, float, float], rows: list) -> bool:
        # row[1] != row[1]: NaN, no velocity
        return any(abs(row[0] - r[0]) < 0.5 and (abs(row[1] - r[1]) < 0.5 or row[1] != row[1]) for r in rows)

    def _window_at(self, velocity_window, pos: float) -> tuple[float, float] | None:
        """The velocity interval of a detection at ``pos`` FFT bins (:meth:`process`)."""
        if velocity_window is None:
            return (self.waveform.v_min_mps, self.waveform.v_max_mps)
        return velocity_window(pos * self.bin_m)

    def _cell_split(self, up: _Ramps, dn: _Ramps, pos: float, level: float,
                    window: tuple[float, float] | None) -> list[tuple[tuple[float, float, float, float], tuple]]:
        """FIG. 17: phase 1 on the up ramps at ``pos``, phase 2 on the down ramps at a
        position the velocity decides. Every down peak within the velocity range's Doppler
        span is tried; a pair is kept when its Eq. 1 velocity puts the down beat where it was
        taken (``pos - 2 f_D / df_bin``)."""
        nothing = [((pos * self.bin_m, float("nan"), float("nan"), 10.0 * np.log10(level)), (pos, None))]
        if window is None:
            return nothing
        w = self.waveform
        s1 = self._per_phase(up.columns(int(round(pos))), up.phases, 1)
        to_bins = 2.0 / self.wavelength_m / self.bin_hz
        lo, hi = pos - 2.0 * window[1] * to_bins, pos - 2.0 * window[0] * to_bins
        cells = np.arange(int(np.floor(lo)) - 1, int(np.ceil(hi)) + 2)
        vals = dn.power[cells % self.n_fft]
        peak = (vals[1:-1] > vals[:-2]) & (vals[1:-1] >= vals[2:]) & (vals[1:-1] >= _DOWN_MIN_LEVEL * level)
        tolerance = _DOWN_SEARCH_BINS * self.n_fft / w.samples_per_ramp
        out = []
        for c in cells[1:-1][peak]:
            delta, _ = self.kernel.sub_bin(dn.power, np.array([int(c % self.n_fft)]))
            pos_dn = float(c + delta[0])
            s2 = self._per_phase(dn.columns(int(round(pos_dn))), dn.phases, 2)
            (peaks1, peaks2), spectra = self.phase_peaks(s1, s2)
            self.last_spectra.append({"sine": self.grid, "phase1": spectra[0], "phase2": spectra[1]})
            pairs, ambiguous = self._pair(peaks1, peaks2, window)
            for i, j in pairs:
                u1, u2 = peaks1[i].u, peaks2[j].u
                v = self.velocity(u1, u2, window)
                if abs(pos - 2.0 * v * to_bins - pos_dn) > tolerance:
                    continue  # this down peak belongs to another velocity
                m1 = self._per_phase(self._snapshots(up.windowed, pos, 1.0, up.times, v), up.phases, 1)
                m2 = self._per_phase(self._snapshots(dn.windowed, pos_dn, -1.0, dn.times, v), dn.phases, 2)
                u1, u2, lv = self.refine_pair(m1, m2, u1, u2)
                v = self.velocity(u1, u2, window)
                row = (float(0.5 * (pos + pos_dn) * self.bin_m), v, self.true_azimuth_deg(u1, v),
                       10.0 * np.log10(max(lv, 1e-30)))
                out.append((row, (pos, pos_dn)))
        return out or nothing
