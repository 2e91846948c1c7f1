"""Array DSP of the ``two_phase`` processing (:mod:`hil.methods.two_phase_plan`), vectorised
over the detections of a pass.

:class:`TwoPhaseCells` is the plan's mixin for the per-cell stages of
:meth:`TwoPhasePlan.process <hil.methods.two_phase_plan.TwoPhasePlan.process>`: the first
pass (snapshots at the FFT bin of every detection, one covariance stack, one batch of
spectra and peaks), the pairing per cell, and the second pass (snapshots along every paired
target's range migration on both ramp directions in one DTFT, one refine batch). The
results are those of one target at a time to float rounding (``tests/test_two_phase_fast.py``);
doing them together keeps the number of numpy calls per frame near constant in the number
of targets (the cost of a frame is mostly per-call overhead: 5 x 5 covariances).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from hil.processing import angle, angle_batch

__all__ = ["TwoPhaseCells", "PhasePeak"]

# Spectrum peaks below this fraction of a phase's strongest are not targets. Capon's side
# maxima are deep (~ -25 dB) but it depresses a weak source next to a strong one (a 0.4
# amplitude ratio reads -11 dB); the beamformer's sidelobes are at -12 dB (5-element ULA).
_MIN_RELATIVE = {"capon": 0.03, "beamformer": 0.1}
_DOWN_SEARCH_BINS = 1.5  # half-width of the down-ramp peak search, unpadded bins
_DOWN_MIN_LEVEL = 0.1  # a down peak must reach this fraction of the up peak's power
_THREE = np.array([[-1], [0], [1]])  # a grid peak's neighbours


def _db(power: float) -> float:
    """``10 log10(power)`` of a Python float (``-inf`` at zero), without a numpy scalar."""
    return 10.0 * math.log10(power) if power > 0 else -math.inf


def _cis(cycles: np.ndarray, dtype=np.complex64) -> np.ndarray:
    """``exp(-j 2 pi cycles)`` in ``dtype`` (complex64 or complex128): whole cycles removed
    in float64, then cos and sin in the matching real precision (vectorised; numpy's complex
    exp is ~20 times slower)."""
    out = np.empty(cycles.shape, dtype=dtype)
    phi = (2.0 * np.pi) * (cycles - np.rint(cycles)).astype(out.real.dtype)
    np.cos(phi, out=out.real)
    np.sin(phi, out=out.imag)
    np.negative(out.imag, out=out.imag)
    return out


@dataclass(frozen=True)
class _Ramps:
    """One ramp direction of a frame: windowed samples, range spectra (on the FFT's own
    axis: :meth:`columns` reads them on the direction's axis), their non-coherent power (on
    the direction's axis: down ramps' reversed), phase labels, start times, beat sign, and
    and the ramps of phase 1 then those of phase 2 (indices, each phase in time order:
    ``snaps[..., pick].reshape(..., 2, K, M)`` are the two phases' array snapshots), and
    both directions' windowed ramps as one array (carried with the ramps, not kept on the
    plan: the second pass reads the frame it is given)."""

    windowed: np.ndarray
    spectrum: np.ndarray
    power: np.ndarray
    phases: np.ndarray
    times: np.ndarray
    sign: float
    pick: np.ndarray
    both: np.ndarray | None = None  #: the frame's windowed up then down ramps (the second pass's joint DTFT)

    def columns(self, bins) -> np.ndarray:
        """Spectrum columns (J, len(bins)) at ``bins`` of the direction's axis (down ramps:
        bin ``k`` is the FFT's ``-k``; no reversed copy of the whole spectrum is made)."""
        k = np.asarray(bins) % self.spectrum.shape[-1]
        return self.spectrum[:, k if self.sign > 0 else -k % self.spectrum.shape[-1]]


class PhasePeak(NamedTuple):
    """One peak of a phase's directional spectrum: apparent sine (real array), level and
    width (``sqrt(level / |curvature|)`` on the computing array's sine axis: its shape).
    A named tuple: made by the dozen per frame, four times cheaper than a dataclass."""

    u: float
    level: float
    width: float = float("nan")


class TwoPhaseCells:
    """The per-cell array DSP of :class:`~hil.methods.two_phase_plan.TwoPhasePlan` (a mixin:
    it reads the plan's schedule-derived attributes, set in the plan's ``__init__``)."""

    def _covs(self, *phase_snapshots: np.ndarray) -> np.ndarray:
        """Loaded sample covariances (:func:`hil.processing.angle.sample_covariance`), stacked."""
        return self._cov_stack(np.stack(phase_snapshots))  # (P, K, M), same K in both phases

    def _cov_stack(self, x: np.ndarray) -> np.ndarray:
        """Loaded sample covariances of snapshot stacks ``x``, shape (B, K, M) -> (B, M, M)."""
        x = x.astype(np.complex128)
        # sum over snapshots of the outer products x_k x_k^H, one batched product (the same
        # matmul code the spectra use: fewer distinct code paths for the frame after a sleep)
        r = np.matmul(x.transpose(0, 2, 1), x.conj())
        r *= 1.0 / x.shape[1]
        loading = self.waveform.diagonal_loading
        if loading:
            m = r.shape[1]
            diag = r.reshape(r.shape[0], m * m)[:, ::m + 1]  # a view of the diagonals
            diag += loading * diag.real.sum(axis=1, keepdims=True) / m
        return r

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
        spectra = angle_batch.product_spectra(self.waveform.spectrum, self._covs(s1, s2), self._mode_products)
        return self._grid_peaks(spectra), spectra

    def strongest_sines(self, snaps: np.ndarray, phases: np.ndarray) -> list[tuple[float, float] | None]:
        """:meth:`phase_peaks` then :meth:`refine_pair` of the strongest peak of each phase,
        for several ramp-snapshot vectors at once (rows of ``snaps``, (T, J) with the
        ``phases`` labels of the ramps): the apparent sines ``(u1, u2)`` of each, or None
        where a phase has no peak."""
        m, cycles = self.n_elements, self.waveform.cycles
        picks = [np.flatnonzero(phases == p) for p in (1, 2)]
        x = np.stack([snaps[:, sel].reshape(-1, cycles, m) for sel in picks], axis=1)  # (T, 2, K, M)
        covs = self._cov_stack(x.reshape(-1, cycles, m))
        peaks = self._grid_peaks(angle_batch.product_spectra(self.waveform.spectrum, covs, self._mode_products))
        found = [t for t in range(snaps.shape[0]) if peaks[2 * t] and peaks[2 * t + 1]]
        out: list[tuple[float, float] | None] = [None] * snaps.shape[0]
        if found:
            u1, u2, _ = self._refine_batch(covs.reshape(-1, 2, m, m)[found], np.array([peaks[2 * t][0].u for t in found]),
                                           np.array([peaks[2 * t + 1][0].u for t in found]))
            for t, a, b in zip(found, u1.tolist(), u2.tolist()):
                out[t] = (a, b)
        return out

    def _grid_peaks(self, spectra: np.ndarray) -> list[list[PhasePeak]]:
        """Peaks of each row of ``spectra`` (B, grid_points), strongest first: parabolic
        vertex on the grid (enough to pair and to seed pass 2), its level and width."""
        w = self.waveform
        g, step = self.grid.size, self.grid_step
        spec = spectra
        if not self.periodic:  # a peak at the end of a bounded grid is no peak (FIG. 8(B))
            spec = spectra.copy()
            spec[:, [0, -1]] = -np.inf
        rows, i = angle_batch.batch_spectrum_peaks(spec, periodic=self.periodic, max_peaks=w.max_peaks,
                                             min_relative=_MIN_RELATIVE[w.spectrum])
        a, b, c = spectra.take(rows * g + (i + _THREE) % g)  # one gather (methods, not np.* wrappers)
        curv = a - 2.0 * b + c
        sharp = curv < 0
        off = np.divide(0.5 * (a - c), curv, out=np.zeros(curv.shape), where=sharp)
        np.minimum(np.maximum(off, -0.5, out=off), 0.5, out=off)  # a clip without np.clip's wrappers
        level = b - 0.25 * (a - c) * off
        width = np.divide(np.maximum(level, 0.0), -curv, out=np.zeros(curv.shape), where=sharp)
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
        u, level = angle_batch.refine_peaks(w.spectrum, covs.reshape(-1, m, m), np.array([u1, u2]).T.ravel() * to_calc,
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
        the window's centre: (T, J), of ``windowed``'s dtype (complex64; complex128 with the
        plan's ``precision="double"``).

        ``exp(-j 2 pi f (n - N/2))`` is the product of a coarse factor (one per block of
        samples) and a fine one (within a block), each from cos and sin (in ``windowed``'s
        precision) of phases reduced to whole cycles in float64: the kernel agrees with the
        direct one to that precision's rounding (complex64: ~2e-7 relative), at 2 sqrt(N)
        instead of N cos/sin pairs per ramp.
        """
        f = (np.asarray(sign) / self.n_fft) * pos
        both = _cis(np.multiply.outer(f, self._dtft_offsets), windowed.dtype)  # (T, J, A + B)
        a = self._dtft_coarse.size
        coarse, fine = both[..., :a], both[..., a:]
        blocks = windowed.reshape(windowed.shape[0], -1, self._dtft_block)  # (J, A, B)
        # tiny batched products (J x T of A x B by B): numpy's matmul loop, 4 times einsum's speed
        return np.matmul(coarse[:, :, None, :], np.matmul(blocks, fine[..., None]))[..., 0, 0]

    def _per_phase(self, snaps: np.ndarray, phases: np.ndarray, p: int) -> np.ndarray:
        return snaps[phases == p].reshape(self.waveform.cycles, self.n_elements)

    def _other_position(self, other: _Ramps, predicted: float, level: float) -> float | None:
        """Sub-bin position of the other ramps' peak near ``predicted`` (FFT bins), or None."""
        return self._other_positions(other, np.array([predicted]), np.array([level]))[0]

    def _other_positions(self, other: _Ramps, predicted: np.ndarray, level: np.ndarray) -> list[float | None]:
        """:meth:`_other_position` of several predictions at once."""
        reach = _DOWN_SEARCH_BINS * self.n_fft / self.waveform.samples_per_ramp
        lo, hi = np.floor(predicted - reach).astype(int), np.ceil(predicted + reach).astype(int)
        cells = lo[:, None] + np.arange(int((hi - lo).max()) + 1)
        vals = np.where(cells <= hi[:, None], other.power[cells % self.n_fft], -np.inf)
        k = vals.argmax(axis=1)
        rows = np.arange(k.size)
        found = (k > 0) & (k < hi - lo) & (vals[rows, k] >= _DOWN_MIN_LEVEL * level)
        out: list[float | None] = [None] * k.size
        if found.any():
            at = cells[rows[found], k[found]]
            delta, _ = self.kernel.sub_bin(other.power, at % self.n_fft)
            for t, p in zip(np.flatnonzero(found).tolist(), (at + delta).tolist()):
                out[t] = p
        return out

    def _cells(self, primary: _Ramps, other: _Ramps | None,
               cells: list[tuple[float, float, tuple[float, float] | None]]) -> list[list]:
        """Targets of detected beats ``(pos, level, window)`` of the ``primary`` ramps, all
        cells at once: per cell a list of (row, (primary, other) positions in FFT bins),
        several when several targets share the range cell."""
        if not cells:
            return []
        m, cycles = self.n_elements, self.waveform.cycles
        # first pass: the FFT bin nearest each beat (its offset is common to all ramps)
        snaps = primary.columns([int(round(pos)) for pos, _, _ in cells])  # (J, D)
        x = snaps[primary.pick].T.reshape(-1, cycles, m)  # (D * 2, K, M): cell by cell, phase 1 then 2
        spectra = angle_batch.product_spectra(self.waveform.spectrum, self._cov_stack(x), self._mode_products)
        peaks = self._grid_peaks(spectra)
        spectra = spectra.reshape(len(cells), 2, -1)
        out: list[list] = []
        jobs: list[tuple[int, float, float]] = []  # (cell, u1, u2) of each pair
        for c, (pos, level, window) in enumerate(cells):
            self.last_spectra.append({"sine": self.grid, "phase1": spectra[c, 0], "phase2": spectra[c, 1]})
            peaks1, peaks2 = peaks[2 * c], peaks[2 * c + 1]
            out.append([((pos * self.bin_m, math.nan, math.nan, _db(level)), (pos, None))])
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
        c = [job[0] for job in jobs]
        pos_c, level_c, lo, hi, u1_0, u2_0 = np.array([(*cells[k][:2], *cells[k][2], u1, u2)
                                                       for k, u1, u2 in jobs]).T  # one array, its columns
        v = angle.select_velocity(u1_0, u2_0, spacing_m=w.element_spacing_m, delta_t_s=self.delta_t_s,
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
            snaps = self._dtft(primary.both, np.concatenate([pos, pos_o] if primary.sign > 0 else [pos_o, pos],
                                                                   axis=1), self._signs_both)
            snaps, snaps_o = (snaps[:, :j], snaps[joined, j:]) if primary.sign > 0 else (snaps[:, j:], snaps[joined, :j])
        else:
            snaps = self._dtft(primary.windowed, pos, primary.sign)  # (T, J)
        x = snaps[:, primary.pick].reshape(-1, 2, cycles, m)  # (T, 2, K, M)
        alone = [t for t, p in enumerate(others) if p is None]
        if joined:  # (T', 2, 2K, M): up and down snapshots
            both = np.concatenate([x if not alone else x[joined],
                                   snaps_o[:, other.pick].reshape(-1, 2, cycles, m)], axis=2)
            covs_joined = self._cov_stack(both.reshape(-1, 2 * cycles, m)).reshape(-1, 2, m, m)
        if not alone:  # the usual case: every target has its other-ramp peak
            covs = covs_joined
        else:
            covs = np.empty((len(jobs), 2, m, m), dtype=np.complex128)
            covs[alone] = self._cov_stack(x[alone].reshape(-1, cycles, m)).reshape(-1, 2, m, m)
            if joined:
                covs[joined] = covs_joined
        u1, u2, level = self._refine_batch(covs, u1_0, u2_0)
        vel = angle.select_velocity(u1, u2, spacing_m=w.element_spacing_m, delta_t_s=self.delta_t_s,
                                    wavelength_m=self.wavelength_m, v_min_mps=lo, v_max_mps=hi)
        az = angle.select_true_azimuth(u1, vel, interval_s=self.interval_s, spacing_m=w.element_spacing_m,
                                       wavelength_m=self.wavelength_m, azimuth_min_deg=w.azimuth_min_deg,
                                       azimuth_max_deg=w.azimuth_max_deg)
        # Python numbers from here on (math, not numpy scalars: fewer code paths per frame)
        for k, pos_other, p, r_alone, vt, at, lv in zip(c, others, pos_c.tolist(), range_alone.tolist(), vel.tolist(),
                                                      az.tolist(), level.tolist()):
            range_m = r_alone if pos_other is None else 0.5 * (p + pos_other) * self.bin_m
            out[k].append(((range_m, vt, at, 10.0 * math.log10(max(lv, 1e-30))), (p, pos_other)))
