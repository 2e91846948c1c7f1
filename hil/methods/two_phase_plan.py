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
from typing import Any, NamedTuple

import numpy as np
import scipy.fft
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import ArrayLike
from scipy.signal import get_window

from hil.constants import C
from hil.errors import ConfigError
from hil.methods.two_phase_close import separate_close
from hil.processing import angle
from hil.processing.detect import Detector
from hil.processing.range import WindowKernel, check_iq
from hil.processing.targets import RangeProfile, make_targets
from hil.schedule.types import Schedule
from hil.schedule.waveforms import waveform_from_dict

__all__ = ["TwoPhasePlan", "PhasePeak"]

# Spectrum peaks below this fraction of a phase's strongest are not targets. Capon's side
# maxima are deep (~ -25 dB) but it depresses a weak source next to a strong one (a 0.4
# amplitude ratio reads -11 dB); the beamformer's sidelobes are at -12 dB (5-element ULA).
_MIN_RELATIVE = {"capon": 0.03, "beamformer": 0.1}
_DOWN_SEARCH_BINS = 1.5  # half-width of the down-ramp peak search, unpadded bins
_DOWN_MIN_LEVEL = 0.1  # a down peak must reach this fraction of the up peak's power
_AMBIGUITY_DB = 3.0  # pairings whose level/shape costs differ by less are ambiguous (Eq. 18, 5th embodiment)


def _cis32(cycles: np.ndarray) -> np.ndarray:
    """``exp(-j 2 pi cycles)`` in complex64: whole cycles removed in float64, then float32
    cos and sin (vectorised; numpy's complex exp is ~20 times slower)."""
    phi = (2.0 * np.pi) * (cycles - np.rint(cycles)).astype(np.float32)
    out = np.empty(phi.shape, dtype=np.complex64)
    np.cos(phi, out=out.real)
    np.sin(phi, out=out.imag)
    np.negative(out.imag, out=out.imag)
    return out


@dataclass(frozen=True)
class _RampAxis:
    """What :class:`~hil.processing.detect.Detector` reads of a range plan."""

    n_fft: int
    n_chirps: int
    zero_pad: float
    kernel: WindowKernel
    bin_m: float


@dataclass(frozen=True)
class _Ramps:
    """One ramp direction of a frame: windowed samples, range spectra (down ramps on the
    reversed axis), their non-coherent power, phase labels, start times, beat sign, and
    the ramps of phase 1 and of phase 2 (indices, in time order)."""

    windowed: np.ndarray
    spectrum: np.ndarray
    power: np.ndarray
    phases: np.ndarray
    times: np.ndarray
    sign: float
    pick: tuple[np.ndarray, np.ndarray]


class PhasePeak(NamedTuple):
    """One peak of a phase's directional spectrum: apparent sine (real array), level and
    width (``sqrt(level / |curvature|)`` on the computing array's sine axis: its shape).
    A named tuple: made by the dozen per frame, four times cheaper than a dataclass."""

    u: float
    level: float
    width: float = float("nan")


class TwoPhasePlan:
    """Frame I/Q -> target rows for a ``two_phase`` schedule.

    Parameters
    ----------
    schedule : Schedule
        Compiled from a :class:`~hil.methods.two_phase.TwoPhaseSwitched` waveform.
    window : str or tuple, optional
        Range window (scipy.signal name). Default ``"hann"``.
    n_fft : int, optional
        Range FFT length (zero padding). Default: twice the samples per ramp.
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
                 **detector_options: Any) -> None:
        self.schedule = schedule
        self.waveform = w = waveform_from_dict(schedule.waveform)
        where = f"processing of waveform {w.kind!r}"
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
        self._window = (win / win.sum()).astype(np.float32)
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
        self._signs_both = np.repeat([1.0, -1.0], [self._up.shape[0], self._dn.shape[0]])
        self._windowed_both = np.zeros((0, n), dtype=np.complex64)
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
        self._mode_products = angle.mode_products(self._modes)
        self._pick_up = tuple(np.flatnonzero(self._phase_up == p) for p in (1, 2))
        self._pick_dn = tuple(np.flatnonzero(self._phase_dn == p) for p in (1, 2))
        # the DTFT kernel exp(-j 2 pi f (n - N/2)) as a product of a coarse and a fine factor,
        # n - N/2 = block offset + b, b < block: 2 sqrt(N) exponentials per ramp instead of N
        block = next((b for b in range(int(np.ceil(np.sqrt(n))), n + 1) if n % b == 0), n)
        self._dtft_block = block
        self._dtft_coarse = np.arange(n // block) * block - n / 2
        self._dtft_fine = np.arange(block, dtype=np.float64)
        self._dtft_offsets = np.concatenate([self._dtft_coarse, self._dtft_fine])
        self.last_profile: RangeProfile | None = None
        self.last_spectra: list[dict[str, np.ndarray]] = []
        self.last_ambiguous = False

    # -- array DSP of one range cell ---------------------------------------------------
    def _covs(self, *phase_snapshots: np.ndarray) -> np.ndarray:
        """Loaded sample covariances (:func:`hil.processing.angle.sample_covariance`), stacked."""
        return self._cov_stack(np.stack(phase_snapshots))  # (P, K, M), same K in both phases

    def _cov_stack(self, x: np.ndarray) -> np.ndarray:
        """Loaded sample covariances of snapshot stacks ``x``, shape (B, K, M) -> (B, M, M)."""
        x = x.astype(np.complex128)
        # sum over snapshots of the outer products: a few hundred products, no BLAS call per matrix
        r = (x[:, :, :, None] * x.conj()[:, :, None, :]).sum(axis=1)
        r /= x.shape[1]
        loading = self.waveform.diagonal_loading
        if loading:
            m = r.shape[1]
            diag = r.reshape(r.shape[0], m * m)[:, ::m + 1]  # a view of the diagonals
            diag += loading * diag.real.sum(axis=1, keepdims=True) / m
        return r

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

    def phase_peaks(self, s1: np.ndarray, s2: np.ndarray) -> tuple[list[list[PhasePeak]], np.ndarray]:
        """Peaks of both phases' directional spectra, strongest first.

        Parameters
        ----------
        s1, s2 : numpy.ndarray, shape (K, M)
            Array snapshots of phase 1 and phase 2 at one beat frequency.

        Returns
        -------
        peaks : [list of PhasePeak, list of PhasePeak]
            Per phase; sines are apparent sines of the real array (Expression B applied
            for a virtual spacing). A peak at the end of a bounded grid is no peak (the
            lost peak of FIG. 8(B)).
        spectra : numpy.ndarray, shape (2, grid_points)
            The spectra on :attr:`grid`.
        """
        spectra = angle.product_spectra(self.waveform.spectrum, self._covs(s1, s2), self._mode_products)
        return self._grid_peaks(spectra), spectra

    def _grid_peaks(self, spectra: np.ndarray) -> list[list[PhasePeak]]:
        """Peaks of each row of ``spectra`` (B, grid_points), strongest first: parabolic
        vertex on the grid (enough to pair and to seed pass 2), its level and width."""
        w = self.waveform
        g, step = self.grid.size, self.grid_step
        spec = spectra
        if not self.periodic:  # a peak at the end of a bounded grid is no peak (FIG. 8(B))
            spec = spectra.copy()
            spec[:, [0, -1]] = -np.inf
        rows, i = angle.batch_spectrum_peaks(spec, periodic=self.periodic, max_peaks=w.max_peaks,
                                             min_relative=_MIN_RELATIVE[w.spectrum])
        a, b, c = np.take(spectra, rows * g + (i + np.array([[-1], [0], [1]])) % g)  # one gather
        curv = a - 2.0 * b + c
        sharp = curv < 0
        off = np.clip(np.divide(0.5 * (a - c), curv, out=np.zeros_like(curv), where=sharp), -0.5, 0.5)
        level = b - 0.25 * (a - c) * off
        width = np.divide(np.maximum(level, 0.0), -curv, out=np.zeros_like(curv), where=sharp)
        width = np.where(sharp, step * np.sqrt(width), 10 * step)
        u = self._to_real(self._fold(self.grid[i] + off * step))
        peaks: list[list[PhasePeak]] = [[] for _ in range(spectra.shape[0])]
        for r, uu, lv, wd in zip(rows.tolist(), u.tolist(), level.tolist(), width.tolist()):
            peaks[r].append(PhasePeak(uu, lv, wd))
        return peaks

    def refine_pair(self, m1: np.ndarray, m2: np.ndarray, u1: float, u2: float) -> tuple[float, float, float]:
        """Second pass: both phases' peaks refined near ``u1``, ``u2`` on new snapshots.

        Returns the refined apparent sines and the phase-1 level.
        """
        u1r, u2r, level = self._refine_batch(self._covs(m1, m2)[None], np.array([u1]), np.array([u2]))
        return float(u1r[0]), float(u2r[0]), float(level[0])

    def _refine_batch(self, covs: np.ndarray, u1: np.ndarray, u2: np.ndarray):
        """:meth:`refine_pair` of ``T`` targets at once: ``covs`` (T, 2, M, M) of the two
        phases, starting sines (T,) each -> refined sines (T,) each, phase-1 levels (T,)."""
        w = self.waveform
        to_calc = w.element_spacing_m / w.calc_spacing_m
        m = covs.shape[-1]
        # two zooms of 9 points end at 1/16 of a grid step: the parabola there is exact to
        # ~1e-6 in sine even for a sharp Capon peak (bench/accuracy_000.py: at the bound)
        u, level = angle.refine_peaks(w.spectrum, covs.reshape(-1, m, m), np.stack([u1, u2], axis=1).ravel() * to_calc,
                                      self.grid_step, positions_m=self.calc_positions_m,
                                      wavelength_m=self.wavelength_m, zooms=2)
        ur = self._to_real(self._fold(u)).reshape(-1, 2)
        return ur[:, 0], ur[:, 1], level.reshape(-1, 2)[:, 0]

    def _snapshots(self, windowed: np.ndarray, position: float, sign: float, ramp_t: np.ndarray,
                   velocity: float = 0.0) -> np.ndarray:
        """Windowed DTFT of each ramp at ``sign * position`` FFT bins (position at ``t_ref``).

        With ``velocity`` the position follows the target's range over the frame (range
        migration: the beat moves ``2 v S / c`` Hz/s, both ramps the same way on the reversed
        down axis). The phase is referred to the window's centre, so a small frequency
        error leaves the element phases alone.
        """
        pos = position + velocity * self._migration_bins_per_mps_s * (ramp_t - self._t_ref)
        return self._dtft(windowed, pos[None, :], sign)[0]

    def _dtft(self, windowed: np.ndarray, pos: np.ndarray, sign) -> np.ndarray:
        """Windowed DTFT of each ramp ``j`` (rows of ``windowed``, (J, N)) at ``sign *
        pos[t, j]`` FFT bins (``sign`` one for all rows or one per row), phase referred to
        the window's centre: (T, J) complex64.

        ``exp(-j 2 pi f (n - N/2))`` is the product of a coarse factor (one per block of
        samples) and a fine one (within a block), each from float32 cos and sin of phases
        reduced to whole cycles in float64: the kernel agrees with the direct one to float32
        rounding (~2e-7 relative), at 2 sqrt(N) instead of N cos/sin pairs per ramp.
        """
        f = (np.asarray(sign) / self.n_fft) * pos
        both = _cis32(np.multiply.outer(f, self._dtft_offsets))  # (T, J, A + B)
        a = self._dtft_coarse.size
        coarse, fine = both[..., :a], both[..., a:]
        blocks = windowed.reshape(windowed.shape[0], -1, self._dtft_block)  # (J, A, B)
        # tiny batched products (J x T of A x B by B): numpy's matmul loop, 4 times einsum's speed
        return np.matmul(coarse[:, :, None, :], np.matmul(blocks, fine[..., None]))[..., 0, 0]

    def _per_phase(self, snaps: np.ndarray, phases: np.ndarray, p: int) -> np.ndarray:
        return snaps[phases == p].reshape(self.waveform.cycles, self.n_elements)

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
        x = x.astype(np.complex64, copy=False)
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
        for primary, other in passes:
            found = self.detector.peaks(primary.power)
            keep = np.ones(found.bin.size, dtype=bool)
            if self.waveform.dynamic_range_db and found.bin.size:
                keep = found.power_db >= found.power_db.max() - self.waveform.dynamic_range_db
            cells = [(float(b + delta), float(primary.power[b])) for b, delta in zip(found.bin[keep], found.delta[keep])]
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
        if not self.split:  # beats of two targets within a main lobe: fitted jointly
            rows, used = separate_close(self, up, dn, rows, used, velocity_window)
        if not rows:
            return make_targets(int(frame_index), np.zeros(0), np.zeros(0))
        r, v, az, pw = (np.array(c) for c in zip(*rows))
        order = np.argsort(r, kind="stable")
        return make_targets(int(frame_index), r[order], pw[order], velocity_mps=v[order], azimuth_deg=az[order])

    def _sides(self, x: np.ndarray) -> tuple[_Ramps, _Ramps | None]:
        """Both ramp directions of a frame, from one gather, one window product and one FFT."""
        starts = self._starts_all
        rows = x[self._idx_all] if starts is None else sliding_window_view(x, self._idx_all.shape[1])[starts]
        windowed = np.multiply(rows, self._window, out=rows)
        spectrum = scipy.fft.fft(windowed, n=self.n_fft, axis=-1, workers=1)
        self._windowed_both = windowed  # (up ramps, down ramps): the second pass's joint DTFT
        j = self._up.shape[0]
        up = _Ramps(windowed[:j], spectrum[:j], self.detector.integrate(spectrum[:j]), self._phase_up, self._t_up,
                    1.0, self._pick_up)
        if not self._dn.size:
            return up, None
        down = np.empty_like(spectrum[j:])  # negative beat, bin k <- -k (0 stays, the rest reversed)
        down[:, 0] = spectrum[j:, 0]
        down[:, 1:] = spectrum[j:, :0:-1]
        dn = _Ramps(windowed[j:], down, self.detector.integrate(down), self._phase_dn, self._t_dn, -1.0, self._pick_dn)
        return up, dn

    @staticmethod
    def _duplicate(row: tuple[float, float, float, float], rows: list) -> bool:
        return any(abs(row[0] - r[0]) < 0.5 and (abs(row[1] - r[1]) < 0.5 or np.isnan(row[1])) for r in rows)

    def _other_position(self, other: _Ramps, predicted: float, level: float) -> float | None:
        """Sub-bin position of the other ramps' peak near ``predicted`` (FFT bins), or None."""
        return self._other_positions(other, np.array([predicted]), np.array([level]))[0]

    def _other_positions(self, other: _Ramps, predicted: np.ndarray, level: np.ndarray) -> list[float | None]:
        """:meth:`_other_position` of several predictions at once."""
        reach = _DOWN_SEARCH_BINS * self.n_fft / self.waveform.samples_per_ramp
        lo, hi = np.floor(predicted - reach).astype(int), np.ceil(predicted + reach).astype(int)
        cells = lo[:, None] + np.arange(int(np.max(hi - lo)) + 1)
        vals = np.where(cells <= hi[:, None], other.power[cells % self.n_fft], -np.inf)
        k = np.argmax(vals, axis=1)
        rows = np.arange(k.size)
        found = (k > 0) & (k < hi - lo) & (vals[rows, k] >= _DOWN_MIN_LEVEL * level)
        out: list[float | None] = [None] * k.size
        if found.any():
            at = cells[rows[found], k[found]]
            delta, _ = self.kernel.sub_bin(other.power, at % self.n_fft)
            for t, p in zip(np.flatnonzero(found).tolist(), (at + delta).tolist()):
                out[t] = p
        return out

    def _window_at(self, velocity_window, pos: float) -> tuple[float, float] | None:
        """The velocity interval of a detection at ``pos`` FFT bins (:meth:`process`)."""
        if velocity_window is None:
            return (self.waveform.v_min_mps, self.waveform.v_max_mps)
        return velocity_window(pos * self.bin_m)

    def _cells(self, primary: _Ramps, other: _Ramps | None,
               cells: list[tuple[float, float, tuple[float, float] | None]]) -> list[list]:
        """Targets of detected beats ``(pos, level, window)`` of the ``primary`` ramps, all
        cells at once: per cell a list of (row, (primary, other) positions in FFT bins),
        several when several targets share the range cell."""
        if not cells:
            return []
        m, cycles = self.n_elements, self.waveform.cycles
        # first pass: the FFT bin nearest each beat (its offset is common to all ramps)
        snaps = primary.spectrum[:, [int(round(pos)) % self.n_fft for pos, _, _ in cells]]  # (J, D)
        x = np.stack([snaps[sel].T.reshape(-1, cycles, m) for sel in primary.pick], axis=1)  # (D, 2, K, M)
        spectra = angle.product_spectra(self.waveform.spectrum, self._cov_stack(x.reshape(-1, cycles, m)),
                                        self._mode_products)
        peaks = self._grid_peaks(spectra)
        spectra = spectra.reshape(len(cells), 2, -1)
        out: list[list] = []
        jobs: list[tuple[int, float, float]] = []  # (cell, u1, u2) of each pair
        for c, (pos, level, window) in enumerate(cells):
            self.last_spectra.append({"sine": self.grid, "phase1": spectra[c, 0], "phase2": spectra[c, 1]})
            peaks1, peaks2 = peaks[2 * c], peaks[2 * c + 1]
            out.append([((pos * self.bin_m, float("nan"), float("nan"), 10.0 * np.log10(level)), (pos, None))])
            if not peaks1 or not peaks2 or window is None:  # no direction (e.g. FIG. 8(B)) or no velocity prior
                continue
            pairs, ambiguous = self._pair(peaks1, peaks2, window)
            if not pairs or ambiguous:  # level and shape cannot pair them: claim no velocity (narrow dt)
                continue
            out[c] = []
            jobs += [(c, peaks1[i].u, peaks2[j].u) for i, j in pairs]  # pairing by level and shape within Eq. 18's window
        if jobs:
            self._second_pass(primary, other, cells, jobs, out)
        return out

    def _second_pass(self, primary: _Ramps, other: _Ramps | None, cells: list, jobs: list, out: list) -> None:
        """Refine every paired target of :meth:`_cells` at once on snapshots that follow
        its range migration at its velocity, the other ramps' joined where they have its
        peak; append its row to ``out[cell]``."""
        m, cycles, w = self.n_elements, self.waveform.cycles, self.waveform
        c = np.array([job[0] for job in jobs])
        pos_c, level_c = np.array([cells[k][0] for k in c]), np.array([cells[k][1] for k in c])
        lo, hi = np.array([cells[k][2] for k in c]).T
        v = angle.select_velocity(np.array([job[1] for job in jobs]), np.array([job[2] for job in jobs]),
                                  spacing_m=w.element_spacing_m, delta_t_s=self.delta_t_s,
                                  wavelength_m=self.wavelength_m, v_min_mps=lo, v_max_mps=hi)
        # up beat S tau + f_D, reversed down beat S tau - f_D
        doppler_bins = 2.0 * v / self.wavelength_m / self.bin_hz * primary.sign
        range_alone = (pos_c - doppler_bins) * self.bin_m
        others = [None] * len(jobs) if other is None else self._other_positions(other, pos_c - 2.0 * doppler_bins, level_c)
        mig = self._migration_bins_per_mps_s * v[:, None]
        pos = pos_c[:, None] + mig * (primary.times - self._t_ref)
        joined = [t for t, p in enumerate(others) if p is not None]
        if joined:  # one DTFT call for both ramp directions (rows of the other unused where not joined)
            at = np.array([pos_c[t] if p is None else p for t, p in enumerate(others)])
            pos_o = at[:, None] + mig * (other.times - self._t_ref)
            j = self._up.shape[0]
            snaps = self._dtft(self._windowed_both, np.concatenate([pos, pos_o] if primary.sign > 0 else [pos_o, pos],
                                                                   axis=1), self._signs_both)
            snaps, snaps_o = (snaps[:, :j], snaps[joined, j:]) if primary.sign > 0 else (snaps[:, j:], snaps[joined, :j])
        else:
            snaps = self._dtft(primary.windowed, pos, primary.sign)  # (T, J)
        x = [np.stack([snaps[:, sel].reshape(-1, cycles, m) for sel in primary.pick], axis=1)]  # (T, 2, K, M)
        if joined:
            x.append(np.stack([snaps_o[:, sel].reshape(-1, cycles, m) for sel in other.pick], axis=1))
        covs = np.empty((len(jobs), 2, m, m), dtype=np.complex128)
        alone = [t for t, p in enumerate(others) if p is None]
        if alone:
            covs[alone] = self._cov_stack(x[0][alone].reshape(-1, cycles, m)).reshape(-1, 2, m, m)
        if joined:
            both = np.concatenate([x[0][joined], x[1]], axis=2)  # (T', 2, 2K, M): up and down snapshots
            covs[joined] = self._cov_stack(both.reshape(-1, 2 * cycles, m)).reshape(-1, 2, m, m)
        u1, u2, level = self._refine_batch(covs, np.array([job[1] for job in jobs]), np.array([job[2] for job in jobs]))
        vel = angle.select_velocity(u1, u2, spacing_m=w.element_spacing_m, delta_t_s=self.delta_t_s,
                                    wavelength_m=self.wavelength_m, v_min_mps=lo, v_max_mps=hi)
        az = angle.select_true_azimuth(u1, vel, interval_s=self.interval_s, spacing_m=w.element_spacing_m,
                                       wavelength_m=self.wavelength_m, azimuth_min_deg=w.azimuth_min_deg,
                                       azimuth_max_deg=w.azimuth_max_deg)
        for t, (k, pos_other) in enumerate(zip(c.tolist(), others)):
            range_m = range_alone[t] if pos_other is None else 0.5 * (pos_c[t] + pos_other) * self.bin_m
            row = (float(range_m), float(vel[t]), float(az[t]), 10.0 * np.log10(max(float(level[t]), 1e-30)))
            out[k].append((row, (float(pos_c[t]), pos_other)))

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
        s1 = self._per_phase(up.spectrum[:, int(round(pos)) % self.n_fft], up.phases, 1)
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
            s2 = self._per_phase(dn.spectrum[:, int(round(pos_dn)) % self.n_fft], dn.phases, 2)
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
