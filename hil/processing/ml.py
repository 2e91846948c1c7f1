"""Maximum-likelihood refinement of range (and rate) that reaches the Cramér-Rao bound.

For a target ``A_g exp(j (4 pi / c) f_n (R + v (t_n - t_ref)))`` in white noise, with one
unknown complex amplitude per coherence group ``g`` (a chirp, a period, an element), the
likelihood is maximised by

    L(R, v) = sum_g | sum_{n in g} x_n exp(-j (4 pi / c) f_n (R + v (t_n - t_ref))) |^2,

the periodogram matched to the schedule's actual frequencies and instants (DAC steps and a
permuted order included; no window, so no window loss: the estimate is efficient, unlike
a windowed 3-bin interpolator, which loses 1.4-2x in RMSE on a Hann window). Started from
a detector's estimate (within the main lobe), :class:`MlRefiner` maximises ``L`` locally by
Newton steps on its exact gradient and Hessian, each step at most a quarter bin (and a
quarter of the rate that moves the target a bin over the frame). With several targets the
others' fitted signals are subtracted first and the fits alternate (``iterations``; the
RELAX scheme), so a neighbour's leakage does not bias the estimate, whatever window the
detector used.

Derivatives, with ``phi_n = k_n (R + v t_n)``, ``k_n = 4 pi f_n / c``, ``u_n = (k_n,
k_n t_n)`` the phase's gradient, ``a_g = sum x_n e^{-j phi_n}``, ``b_{i,g} = sum -j u_{i,n}
x_n e^{-j phi_n}``, ``c_{ij,g} = sum -u_{i,n} u_{j,n} x_n e^{-j phi_n}``:

    dL/dp_i = 2 Re sum_g conj(a_g) b_{i,g},
    d2L/dp_i dp_j = 2 Re sum_g (conj(b_{i,g}) b_{j,g} + conj(a_g) c_{ij,g}).

Cost. Each pass (``iterations`` with several targets, one alone) demodulates the frame at
every target's current estimate (the others' fits subtracted), which leaves the target
with a residual phase ``k_n dR + k_n t_n dv`` that varies slowly over the samples of a
chirp in frequency order; sums of ``D`` consecutive such samples (``D`` up to 1/32 of a
chirp) keep all of it (their phase moves < 0.05 rad across a block for a residual of a
quarter bin) and the Newton steps run on the ``D`` times shorter sums, with the blocks'
mean frequencies and instants. So a frame costs one cosine/sine pass per target and pass.
:meth:`MlRefiner.refine_batch` runs the targets of several frames through the same passes
at once (each frame's sums and convergence its own, so each gets what :meth:`refine`
gives it), which is what a batch of short frames needs: one set of Python calls per batch.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from hil.constants import C
from hil.processing.residual import LayoutFit, joint_fit, solve_gram

__all__ = ["MlRefiner", "refine", "plan_refiner"]

_MAX_STEP = 0.25  # bins (and rate scales) per Newton step
_TOL = 1e-4  # bins (rate scales): converged
_NEWTON = 5  # steps per pass (quadratic convergence from ~0.1 bin)
_MIN_BLOCKS = 32  # blocks per chirp at least (phase across a block small)
_CHUNK_SAMPLES = 1 << 16  # targets x samples refined at once (work arrays of 0.5 MB)
_RIDGE = 1e-3  # of a group's size, on the Gram matrix's diagonal (joint amplitudes)


class _Grid:
    """Phase derivatives and weighted group sums on one set of samples (full or block sums).

    Samples are in runs of ``m`` (one run: one chirp, in frequency order), runs added into
    groups by a 0/1 matrix.
    """

    def __init__(self, dk: np.ndarray, kt: np.ndarray, m: int, run_group: np.ndarray, n_groups: int,
                 with_rate: bool) -> None:
        self.dk, self.kt, self.m = dk, kt, int(m)
        self.dk32, self.kt32 = dk.astype(np.float32), kt.astype(np.float32)
        self.with_rate = with_rate
        # Runs are contiguous per group (the refiner's sample order): group sums add
        # consecutive runs (a reduction row by row, so a target's sums do not depend on
        # the other targets refined with it, which a matrix product's blocking would).
        self.group_starts = None if np.array_equal(run_group, np.arange(n_groups)) else (
            np.flatnonzero(np.r_[True, run_group[1:] != run_group[:-1]]))
        per_group = np.bincount(run_group, minlength=n_groups)
        self.runs_per_group = int(per_group[0]) if np.all(per_group == per_group[0]) else 0
        u = [dk, kt] if with_rate else [dk]
        self.n_par = len(u)
        pairs = [(i, j) for i in range(self.n_par) for j in range(i, self.n_par)]
        self.pair_index = (np.array([i for i, _ in pairs]), np.array([j for _, j in pairs]))
        weights = [np.ones_like(dk)] + u + [u[i] * u[j] for i, j in pairs]
        self.w = np.stack(weights, axis=-1).reshape(-1, self.m, len(weights)).astype(np.complex64)  # (runs, m, q)

    def _add_groups(self, runs: np.ndarray) -> np.ndarray:
        """Runs' sums ``(n_t, n_runs, ...)`` added into groups ``(n_t, n_groups, ...)``."""
        if self.group_starts is None:
            return runs
        if self.runs_per_group:  # equal groups: a reshape (reduceat is slow across an inner axis)
            return runs.reshape(runs.shape[0], -1, self.runs_per_group, *runs.shape[2:]).sum(axis=2)
        return np.add.reduceat(runs, self.group_starts, axis=1)

    def steer(self, r: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``exp(j psi)``, ``psi = dk r + kt v`` per target and sample, (n_t, n), complex64.

        ``r`` and ``v`` are taken in single precision (the refiner rounds its estimates so
        before demodulating, so no bias comes of it); ``exp(-j psi)`` is ``steer(-r, -v)``
        exactly.
        """
        # Single precision throughout (10x faster than forming psi in double): |psi| <
        # ~2000 rad (the band's half-span over the range, and the Doppler over the frame),
        # so the rounding of dk, kt and the products is < 1.2e-4 rad, a phase noise 89 dB
        # below the signal (a reduction modulo 2 pi would cost 10x the cosine).
        psi = np.multiply.outer(np.asarray(r, dtype=np.float32), self.dk32)
        if self.with_rate or np.any(v):
            psi += np.multiply.outer(np.asarray(v, dtype=np.float32), self.kt32)
        out = np.empty(psi.shape, dtype=np.complex64)
        np.cos(psi, out=out.real)
        np.sin(psi, out=out.imag)
        return out

    def group_sums(self, y: np.ndarray) -> np.ndarray:
        """Plain group sums ``(n_t, n) -> (n_t, n_groups)``."""
        return self._add_groups(y.reshape(y.shape[0], -1, self.m).sum(axis=-1).astype(np.complex128))

    def sums(self, y: np.ndarray) -> np.ndarray:
        """Weighted group sums ``sum_{n in g} w_q[n] y[t, n]``: (n_t, n) -> (n_t, n_groups, q)."""
        # One (1, m) @ (m, q) product per target and run: each target's sums are the same
        # whatever else is in the batch (bit for bit), at the speed of one batched product.
        return self._add_groups(np.matmul(y.reshape(y.shape[0], -1, 1, self.m), self.w)[:, :, 0, :].astype(np.complex128))


class MlRefiner:
    """Local maximisation of the matched periodogram for one schedule (precomputed once).

    Parameters
    ----------
    freq_hz, t_s : array_like, shape (n_samples,)
        Commanded frequency and instant of each sample (the schedule's labels), in
        acquisition order.
    groups : array_like of int, shape (n_samples,)
        Coherence group of each sample (one unknown amplitude each).
    bin_m : float
        Range bin ``c / (2 B)``: the search scale.
    with_rate : bool
        Refine rate as well as range (else rate is held at the value given, 0 by default).
    iterations : int, optional
        Alternating passes over several targets (each fitted with the others subtracted).
    joint_amplitudes : bool, optional
        Subtract the others' joint least-squares fits in those passes (per frame and
        group, ``G a = b``), not their matched sums: right for targets whose models overlap
        within a group (a reading shared in one period), at ``n_targets^2`` products per
        sample and pass. Default False.
    chirps : array_like of int, shape (n_samples,), optional
        Chirp/sweep of each sample, each within one group and all equally long (the
        schedule's ``chirp`` labels). Default: the groups.

    Attributes
    ----------
    groups : numpy.ndarray
        As given (the coherence groups of the Cramér-Rao bound this estimator reaches).
    block : int
        Samples summed per block for the Newton steps (1: none).

    Notes
    -----
    Ranges refer to ``t_ref_s``, the mean of ``t_s``. Phases are formed in double
    precision without the constant ``4 pi mean(f) R / c`` (which no group's magnitude
    sees), then cosine, sine and the weighted sums run in single precision.
    """

    def __init__(self, freq_hz: ArrayLike, t_s: ArrayLike, groups: ArrayLike, *, bin_m: float,
                 with_rate: bool, iterations: int = 2, chirps: ArrayLike | None = None,
                 joint_amplitudes: bool = False) -> None:
        f = np.asarray(freq_hz, dtype=np.float64)
        t = np.asarray(t_s, dtype=np.float64)
        self.t_ref_s = float(t.mean())
        t = t - self.t_ref_s
        self.groups = np.asarray(groups)
        _, inv = np.unique(self.groups, return_inverse=True)
        inv = inv.ravel()
        self.n_groups = int(inv.max()) + 1
        runs = inv if chirps is None else np.unique(np.asarray(chirps), return_inverse=True)[1].ravel()
        self.with_rate = bool(with_rate)
        self.bin_m = float(bin_m)
        span_s = float(t.max() - t.min()) or 1.0
        self.v_scale = self.bin_m / span_s  # a rate that moves the target a bin over the frame
        self.iterations = max(1, int(iterations))
        self.joint_amplitudes = bool(joint_amplitudes)
        self.k = 4 * np.pi * f / C
        self.t = t
        self._inv = inv
        self._counts = np.bincount(inv).astype(np.float64)
        self._dk32 = (self.k - self.k.mean()).astype(np.float32)
        self._kt32 = (self.k * self.t).astype(np.float32)
        self._layout_fits: dict[bytes, LayoutFit] = {}
        # Samples in (group, chirp, frequency) order: chirps contiguous, slowly varying phase.
        self._perm = np.lexsort((t, f, runs, inv))
        lengths = np.bincount(runs)
        m = int(lengths[0])
        if np.any(lengths != m):  # unequal chirps: one run per group
            self._perm = np.argsort(inv, kind="stable")
            counts = np.bincount(inv)
            if np.any(counts != counts[0]):
                raise ValueError("MlRefiner needs equally long chirps or equally large groups")
            m = int(counts[0])
        dk = (4 * np.pi * (f - f.mean()) / C)[self._perm]  # d phase / d R, without the common part
        kt = (self.k * t)[self._perm]  # d phase / d v
        run_group = inv[self._perm][::m]
        self._run_group = run_group  # group of each run (chirp)
        d = max((q for q in range(1, m // _MIN_BLOCKS + 1) if m % q == 0), default=1)
        self.block = d
        self._block_group = inv[self._perm][::d]  # group of each block
        self._blocks = None if d == 1 else _Grid(dk.reshape(-1, d).mean(axis=1), kt.reshape(-1, d).mean(axis=1),
                                                  m // d, run_group, self.n_groups, self.with_rate)
        if d > 1:  # within each run, the j-th sample of every block in turn: block sums add
            # contiguous rows (a reduction over an outer axis; 6x faster than one over 16-sample rows)
            within = np.arange(dk.size).reshape(-1, m // d, d).transpose(0, 2, 1).ravel()
            self._perm, dk, kt = self._perm[within], dk[within], kt[within]
        self._full = _Grid(dk, kt, m, run_group, self.n_groups, self.with_rate)
        self._blocks = self._blocks or self._full
        scale = np.array([self.bin_m, self.v_scale][: self._full.n_par])
        self._scale = scale
        self._pair_scale = scale[self._full.pair_index[0]] * scale[self._full.pair_index[1]]

    def _newton(self, z: np.ndarray, dr: np.ndarray, dv: np.ndarray, live: np.ndarray, starts: np.ndarray,
                counts: np.ndarray) -> None:
        """Newton steps on each target's demodulated block sums ``z`` (n_t, n_blocks), in place.

        Only ``live`` targets step (updated in place); a frame's targets (``starts``,
        ``counts``: each frame's first target and number) stop together once every one of
        them moved less than the tolerance.
        """
        grid = self._blocks
        n_par = grid.n_par
        first, second = grid.pair_index
        for _ in range(_NEWTON):
            if not live.any():
                break
            y = grid.steer(-dr, -dv)  # conj(steer(dr, dv))
            y *= z
            sums = grid.sums(y)  # (n_t, n_groups, 1 + n_par + n_pairs)
            conj_a = np.conj(sums[..., :1])
            b = sums[..., 1:1 + n_par]  # b / (-j): Re(conj(a) b) = Im(conj(a) sums), conj(b_i) b_j unchanged
            g = 2.0 * (conj_a * b).imag.sum(axis=1) * self._scale  # scaled gradient (n_t, n_par)
            h = 2.0 * (np.conj(b[..., first]) * b[..., second] - conj_a * sums[..., 1 + n_par:]).real.sum(axis=1)
            h *= self._pair_scale  # scaled Hessian entries (n_t, n_pairs): (0,0) [, (0,1), (1,1)]
            # Newton where the Hessian is negative definite (a maximum's basin), else a
            # gradient step; either at most a quarter bin (rate scale). No division by zero:
            # the divisors are replaced where they could be.
            if n_par == 1:
                definite = h[:, 0] < 0
                newton_step = -g / np.where(definite, h[:, 0], -1.0)[:, None]
                trace = np.abs(h[:, 0])
            else:
                h00, h01, h11 = h[:, 0], h[:, 1], h[:, 2]
                det = h00 * h11 - h01 * h01
                definite = (h00 < 0) & (det > 0)
                det = np.where(definite, det, 1.0)
                newton_step = -np.stack([h11 * g[:, 0] - h01 * g[:, 1], h00 * g[:, 1] - h01 * g[:, 0]],
                                        axis=1) / det[:, None]
                trace = np.abs(h00 + h11)
            step = np.where(definite[:, None], newton_step, g / np.maximum(trace, 1e-300)[:, None])
            step *= np.minimum(1.0, _MAX_STEP / np.maximum(np.abs(step).max(axis=1), 1e-300))[:, None]
            step = np.where(live[:, None], step, 0.0)
            dr += step[:, 0] * self.bin_m
            if self.with_rate:
                dv += step[:, 1] * self.v_scale
            moving = np.maximum.reduceat(np.abs(step).max(axis=1), starts) >= _TOL  # per frame
            live &= np.repeat(moving, counts)

    def _joint_amplitudes(self, b: np.ndarray, cs: np.ndarray, starts: np.ndarray, counts: np.ndarray) -> None:
        """Matched sums ``b`` (n_t, groups) -> each frame's least-squares amplitudes, in place.

        Per frame and group, ``G a = b`` with ``G_ij = sum_{n in g} s_i^* s_j``: close
        targets' models overlap, and a matched sum holds the neighbour's share too, which
        subtracting it would take from the target (RELAX then converges to a biased pair).
        """
        grid = self._full
        n_runs = cs.shape[1] // grid.m
        for a, n in zip(starts, counts):
            if n < 2:
                b[a] /= self._counts
                continue
            c = cs[a:a + n].reshape(n, n_runs, grid.m).transpose(1, 0, 2)  # (runs, n, m)
            gram_runs = np.matmul(c, np.conj(c).transpose(0, 2, 1)).astype(np.complex128)  # (runs, n, n)
            gram = np.zeros((self.n_groups, n, n), dtype=np.complex128)
            np.add.at(gram, self._run_group, gram_runs)
            # coincident models: split evenly (the residual fits' solver, with the refiner's ridge)
            b[a:a + n] = solve_gram(gram, b[a:a + n].T[:, :, None], self._counts, ridge=_RIDGE)[:, :, 0].T

    def _pass(self, x: np.ndarray, fid: np.ndarray, starts: np.ndarray, counts: np.ndarray, r: np.ndarray,
              v: np.ndarray, relax: np.ndarray, live: np.ndarray) -> None:
        """Demodulate at the current estimates (others' fits subtracted where ``relax``),
        block-sum, Newton; ``r``, ``v`` of the ``live`` targets updated in place.

        ``x`` (n_frames, n) in the refiner's order, ``fid`` each target's frame (sorted).
        """
        r[live] = r[live].astype(np.float32)  # the demodulation's own values (see _Grid.steer)
        v[live] = v[live].astype(np.float32)
        cs = self._full.steer(-r, -v)  # conj(s_i)
        n_t, grid = r.size, self._full
        fitted = bool(relax.any())
        if fitted:  # z_i = (x - sum_{j != i} fit_j) conj(s_i) = (x - sum_j fit_j) conj(s_i) + a_i
            xs = x[0][None, :] if x.shape[0] == 1 else x[fid]
            amp = grid.group_sums(xs * cs)  # matched sums b_i (n_t, groups)
            if self.joint_amplitudes:
                self._joint_amplitudes(amp, cs, starts, counts)
            else:
                amp /= self._counts
            amp = amp.astype(np.complex64)
            amp[~relax] = 0.0  # a target alone in its frame: no fit to subtract
            # conj(sum_j a_j s_j) over each frame's targets, run by run: one product per
            # frame over its targets' steering (no gather; per frame, so batch = single)
            weights = np.conj(amp[:, self._run_group]).T[:, None, :]  # (runs, 1, n_t)
            runs = cs.reshape(n_t, -1, grid.m).transpose(1, 0, 2)  # (runs, n_t, m)
            n_f, c = counts.size, int(counts[0])
            if c > 1 and np.all(counts == c):  # frames of equally many targets: one stacked product
                total = np.matmul(weights.reshape(-1, 1, n_f, c).transpose(0, 2, 1, 3),
                                  runs.reshape(-1, n_f, c, grid.m))[:, :, 0, :]  # (runs, frames, m)
                cs.reshape(n_f, c, -1)[...] *= (x - np.conj(total.transpose(1, 0, 2).reshape(n_f, -1)))[:, None, :]
            else:
                for f, (a, n) in enumerate(zip(starts, counts)):
                    if n > 1:
                        total = np.matmul(weights[:, :, a:a + n], runs[:, a:a + n])[:, 0, :].ravel()  # (n,)
                        cs[a:a + n] *= (x[f] - np.conj(total))[None, :]
                    else:
                        cs[a] *= x[f]
        else:
            cs *= x[0][None, :] if x.shape[0] == 1 else x[fid]
        z = cs
        if self.block > 1:  # (targets, runs, sample in block, block) -> block sums
            z = z.reshape(n_t, -1, self.block, grid.m // self.block).sum(axis=2).reshape(n_t, -1)
        if fitted:  # + a_i on every sample of its group: block sums of it are block * a_i
            z += self.block * amp[:, self._block_group]
        dr = np.zeros(n_t)
        dv = np.zeros(n_t)
        self._newton(z, dr, dv, live.copy(), starts, counts)
        dr[~live] = 0.0
        r += dr
        if self.with_rate:
            dv[~live] = 0.0
            v += dv

    def refine(self, iq: ArrayLike, range_m: ArrayLike,
               velocity_mps: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Refine detected targets' range (and rate) to the maximum of the likelihood.

        Parameters
        ----------
        iq : array_like of complex, shape (n_samples,)
            The frame in acquisition order.
        range_m : array_like, shape (n_targets,)
            Starting ranges (e.g. the detector's), m, within the main lobe (< ~0.5 bin off).
        velocity_mps : array_like, optional
            Starting rates (NaN taken as 0); with ``with_rate = False`` held fixed.

        Returns
        -------
        range_m, velocity_mps : numpy.ndarray
            Refined (``velocity_mps`` as given, or zeros, when rate is not refined).
            Ranges refer to ``t_ref_s``.
        """
        r = np.array(range_m, dtype=np.float64, ndmin=1)
        return self.refine_batch(np.asarray(iq)[None, :], r, np.zeros(r.size, dtype=np.intp), velocity_mps)

    def refine_batch(self, iq: ArrayLike, range_m: ArrayLike, frame: ArrayLike,
                     velocity_mps: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`refine` of the targets of several frames at once (vectorised over all).

        Parameters
        ----------
        iq : array_like of complex, shape (n_frames, n_samples)
            The frames in acquisition order, one per row.
        range_m : array_like, shape (n_targets,)
            Starting ranges of every frame's targets.
        frame : array_like of int, shape (n_targets,)
            Row of ``iq`` each target was detected in.
        velocity_mps : array_like, optional
            As in :meth:`refine`.

        Returns
        -------
        range_m, velocity_mps : numpy.ndarray
            As :meth:`refine` gives for each frame's targets alone (bit for bit: no sum
            mixes frames, and a frame's Newton steps stop on its own targets' convergence).
        """
        r = np.array(range_m, dtype=np.float64, ndmin=1)
        v = np.zeros(r.size) if velocity_mps is None else np.nan_to_num(
            np.array(velocity_mps, dtype=np.float64, ndmin=1))
        if r.size == 0:
            return r, v
        frame = np.asarray(frame, dtype=np.intp).ravel()
        if frame.shape != r.shape or v.shape != r.shape:
            raise ValueError(f"range_m, frame and velocity_mps differ in shape: {r.shape}, {frame.shape}, {v.shape}")
        order = None if np.all(frame[1:] >= frame[:-1]) else np.argsort(frame, kind="stable")
        if order is not None:
            r, v, frame = r[order], v[order], frame[order]
        rows, counts = np.unique(frame, return_counts=True)
        x = np.asarray(iq)
        # Chunks of whole frames of at most _CHUNK_SAMPLES target-samples: the (targets,
        # samples) work arrays stay in cache (one 16,384-sample frame alone is a chunk).
        ends = np.cumsum(counts)
        first_frame, first_target = 0, 0
        while first_frame < rows.size:
            stop = int(np.searchsorted(ends, first_target + max(1, _CHUNK_SAMPLES // self._full.dk.size), "right"))
            stop = max(stop, first_frame + 1)
            last_target = int(ends[stop - 1])
            part = slice(first_target, last_target)
            rr, vv = r[part], v[part]  # views: refined in place
            self._refine_sorted(x[rows[first_frame:stop]], counts[first_frame:stop], rr, vv)
            first_frame, first_target = stop, last_target
        if order is not None:
            r[order], v[order] = r.copy(), v.copy()
        return r, v

    def _refine_sorted(self, x: np.ndarray, counts: np.ndarray, r: np.ndarray, v: np.ndarray) -> None:
        """Refine in place the targets of frames ``x`` (``counts[k]`` consecutive targets each)."""
        x = x.astype(np.complex64, copy=False)[:, self._perm]
        fid = np.repeat(np.arange(counts.size), counts)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        multi = np.repeat(counts > 1, counts)
        # Several targets: alternating passes with the others' fits subtracted; one alone:
        # one pass, re-centred once (the block sums' approximation is second order).
        passes = np.where(multi, self.iterations, 1 + (self.block > 1))
        for p in range(int(passes.max())):
            self._pass(x, fid, starts, counts, r, v, relax=multi, live=passes > p)

    def group_sums(self, iq: ArrayLike, range_m: ArrayLike, velocity_mps: ArrayLike) -> np.ndarray:
        """Matched sums ``sum_{n in g} x_n exp(-j phi_n(R, v))`` of each hypothesis and group.

        Up to a factor ``exp(-j 4 pi mean(f) R / c)`` common to a hypothesis' groups, so their
        phase differences (coherence across groups) are exact.

        Returns
        -------
        numpy.ndarray of complex128, shape (n_hypotheses, n_groups)
            Groups in the order of ``numpy.unique(groups)``.
        """
        x = np.asarray(iq).astype(np.complex64, copy=False)[self._perm]
        r = np.array(range_m, dtype=np.float64, ndmin=1)
        v = np.array(velocity_mps, dtype=np.float64, ndmin=1)
        steer = self._full.steer(r, v)
        np.conjugate(steer, out=steer)
        return self._full.group_sums(x[None, :] * steer)

    def fitted(self, iq: ArrayLike, range_m: ArrayLike, velocity_mps: ArrayLike | None = None) -> np.ndarray:
        """The targets' model signal with each group's amplitudes solved jointly, in
        acquisition order (:func:`hil.processing.residual.joint_fit`; ranges at ``t_ref_s``)."""
        return joint_fit(iq, range_m, velocity_mps, k=self._dk32, kt=self._kt32, groups=self._inv)

    def layout_fit(self, range_plan) -> LayoutFit:
        """The targets' joint fit on ``range_plan``'s FFT-input layout (:class:`hil.processing.residual.LayoutFit`,
        the refiner's phases and groups; built once per index map and kept)."""
        key = range_plan.index_map.tobytes()
        if key not in self._layout_fits:
            self._layout_fits[key] = LayoutFit(range_plan.index_map, self._dk32, self._kt32, self._inv)
        return self._layout_fits[key]

    def refine_rows(self, iq: ArrayLike, rows: np.ndarray) -> np.ndarray:
        """Refine target rows in place (``range_m``; ``velocity_mps`` where finite, if refining rate).

        Rows whose velocity is NaN while the refiner refines rate keep their values.
        """
        return self.refine_rows_batch(np.asarray(iq)[None, :], [rows])[0]

    def refine_rows_batch(self, iq: ArrayLike, rows: list[np.ndarray]) -> list[np.ndarray]:
        """:meth:`refine_rows` of several frames at once: ``rows[k]`` are frame ``iq[k]``'s.

        Each frame's rows come out as :meth:`refine_rows` gives them (bit for bit), all
        refined in one vectorised :meth:`refine_batch`; the arrays are updated in place.
        """
        sizes = [r.size for r in rows]
        if sum(sizes) == 0:
            return rows
        # fields concatenated, not the rows (structured concatenation costs ~0.3 ms in dtype promotion)
        range_m = np.concatenate([r["range_m"] for r in rows])
        velocity = np.concatenate([r["velocity_mps"] for r in rows])
        frame = np.repeat(np.arange(len(rows)), sizes)
        ok = np.isfinite(velocity) if self.with_rate else np.ones(range_m.size, dtype=bool)
        if not ok.any():
            return rows
        r, v = self.refine_batch(iq, range_m[ok], frame[ok], velocity[ok] if self.with_rate else None)
        range_m[ok] = r
        velocity[ok] = v
        stop = np.cumsum(sizes)
        for k, target in enumerate(rows):
            part = slice(stop[k] - sizes[k], stop[k])
            target["range_m"] = range_m[part]
            if self.with_rate:
                target["velocity_mps"] = velocity[part]
        return rows


def refine(iq: ArrayLike, freq_hz: ArrayLike, t_s: ArrayLike, groups: ArrayLike, range_m: ArrayLike,
           velocity_mps: ArrayLike | None = None, *, bin_m: float, iterations: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """One-off :meth:`MlRefiner.refine` (rate refined iff ``velocity_mps`` is given).

    Parameters are those of :class:`MlRefiner` and :meth:`MlRefiner.refine`. Build an
    :class:`MlRefiner` once per schedule to refine many frames.
    """
    refiner = MlRefiner(freq_hz, t_s, groups, bin_m=bin_m, with_rate=velocity_mps is not None, iterations=iterations)
    return refiner.refine(iq, range_m, velocity_mps)


def plan_refiner(schedule, range_plan, *, coherent: str, with_rate: bool, iterations: int = 2,
                 joint_amplitudes: bool = False) -> MlRefiner:
    """The :class:`MlRefiner` of a method's plan.

    Parameters
    ----------
    schedule : Schedule
    range_plan : RangePlan
        Gives the range bin (the search scale).
    coherent : {"chirp", "pair", "element"}
        What shares one unknown amplitude: each chirp/sweep/period (``"chirp"``: no phase
        relation between them is used), each pair of chirps ``2 j, 2 j + 1`` (the dual-CW
        lower and upper sequences of one sweep), or all chirps of a receive element (the
        sweep-to-sweep Doppler phase is used).
    with_rate : bool
        Refine rate too.
    iterations, joint_amplitudes :
        As for :class:`MlRefiner`.
    """
    groups = {"chirp": lambda: schedule.chirp, "pair": lambda: schedule.chirp // 2,
              "element": lambda: schedule.sample_element}[coherent]()
    return MlRefiner(schedule.freq_hz, schedule.t_s, groups, bin_m=range_plan.bin_m, with_rate=with_rate,
                     iterations=iterations, chirps=schedule.chirp, joint_amplitudes=joint_amplitudes)


class MlRefinedPlan:
    """Mixin of a :class:`~hil.processing.ProcessingPlan` whose per-frame stage is the ML
    refinement: ``self.ml`` (an :class:`MlRefiner`, from :func:`plan_refiner`) refines each
    frame's rows, and a batch's rows in one vectorised pass."""

    ml: "MlRefiner"

    def refine(self, iq: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Each target's range (and rate, where the plan measures it) refined from the
        detector's estimate to the likelihood's maximum."""
        return self.ml.refine_rows(iq, rows)

    def refine_batch(self, iq: np.ndarray, rows: list[np.ndarray]) -> list[np.ndarray]:
        """:meth:`refine` of every frame of a batch in one vectorised ML refinement."""
        return self.ml.refine_rows_batch(iq, rows)
