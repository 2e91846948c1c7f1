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
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from hil.constants import C

__all__ = ["MlRefiner", "refine", "plan_refiner"]

_MAX_STEP = 0.25  # bins (and rate scales) per Newton step
_TOL = 1e-4  # bins (rate scales): converged
_NEWTON = 5  # steps per pass (quadratic convergence from ~0.1 bin)
_MIN_BLOCKS = 32  # blocks per chirp at least (phase across a block small)


class _Grid:
    """Phase derivatives and weighted group sums on one set of samples (full or block sums).

    Samples are in runs of ``m`` (one run: one chirp, in frequency order), runs added into
    groups by a 0/1 matrix.
    """

    def __init__(self, dk: np.ndarray, kt: np.ndarray, m: int, run_group: np.ndarray, n_groups: int,
                 with_rate: bool) -> None:
        self.dk, self.kt, self.m = dk, kt, int(m)
        self.with_rate = with_rate
        self.run_to_group = None if np.array_equal(run_group, np.arange(n_groups)) else (
            run_group[:, None] == np.arange(n_groups)[None, :]).astype(np.float64)
        u = [dk, kt] if with_rate else [dk]
        self.n_par = len(u)
        pairs = [(i, j) for i in range(self.n_par) for j in range(i, self.n_par)]
        self.pair_index = (np.array([i for i, _ in pairs]), np.array([j for _, j in pairs]))
        weights = [np.ones_like(dk)] + u + [u[i] * u[j] for i, j in pairs]
        self.w = np.stack(weights, axis=-1).reshape(-1, self.m, len(weights)).astype(np.complex64)  # (runs, m, q)

    def steer(self, r: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``exp(j psi)``, ``psi = dk r + kt v`` per target and sample, (n_t, n), complex64."""
        psi = np.multiply.outer(r, self.dk)
        if self.with_rate or np.any(v):
            psi += np.multiply.outer(v, self.kt)
        # Single precision: |psi| < ~2000 rad (the band's half-span over the range, and the
        # Doppler over the frame), so the rounding is < 1.2e-4 rad, a phase noise 89 dB
        # below the signal (a reduction modulo 2 pi would cost 10x the cosine).
        psi = psi.astype(np.float32)
        out = np.empty(psi.shape, dtype=np.complex64)
        np.cos(psi, out=out.real)
        np.sin(psi, out=out.imag)
        return out

    def group_sums(self, y: np.ndarray) -> np.ndarray:
        """Plain group sums ``(n_t, n) -> (n_t, n_groups)``."""
        runs = y.reshape(y.shape[0], -1, self.m).sum(axis=-1).astype(np.complex128)
        return runs if self.run_to_group is None else runs @ self.run_to_group

    def sums(self, y: np.ndarray) -> np.ndarray:
        """Weighted group sums ``sum_{n in g} w_q[n] y[t, n]``: (n_t, n) -> (n_t, n_groups, q)."""
        runs = np.matmul(y.reshape(y.shape[0], -1, self.m).transpose(1, 0, 2), self.w)  # (runs, n_t, q)
        runs = runs.astype(np.complex128).transpose(1, 0, 2)
        return runs if self.run_to_group is None else np.einsum("trq,rg->tgq", runs, self.run_to_group)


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
                 with_rate: bool, iterations: int = 2, chirps: ArrayLike | None = None) -> None:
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
        self.k = 4 * np.pi * f / C
        self.t = t
        self._inv = inv
        self._counts = np.bincount(inv).astype(np.float64)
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
        self._full = _Grid(dk, kt, m, run_group, self.n_groups, self.with_rate)
        self._full_group = inv[self._perm]
        self._run_group = self._full_group[::m]  # group of each run (chirp)
        d = max((q for q in range(1, m // _MIN_BLOCKS + 1) if m % q == 0), default=1)
        self.block = d
        self._block_group = self._full_group[::d]  # group of each block
        self._blocks = self._full if d == 1 else _Grid(dk.reshape(-1, d).mean(axis=1), kt.reshape(-1, d).mean(axis=1),
                                                          m // d, run_group, self.n_groups, self.with_rate)
        scale = np.array([self.bin_m, self.v_scale][: self._full.n_par])
        self._scale = scale
        self._pair_scale = scale[self._full.pair_index[0]] * scale[self._full.pair_index[1]]

    def _newton(self, z: np.ndarray, dr: np.ndarray, dv: np.ndarray) -> None:
        """Newton steps on each target's demodulated block sums ``z`` (n_t, n_blocks), in place."""
        grid = self._blocks
        n_par = grid.n_par
        first, second = grid.pair_index
        for _ in range(_NEWTON):
            y = z * np.conj(grid.steer(dr, dv))
            sums = grid.sums(y)  # (n_t, n_groups, 1 + n_par + n_pairs)
            conj_a = np.conj(sums[..., :1])
            b = -1j * sums[..., 1:1 + n_par]
            g = 2.0 * (conj_a * b).real.sum(axis=1) * self._scale  # scaled gradient (n_t, n_par)
            h = 2.0 * (np.conj(b[..., first]) * b[..., second] - conj_a * sums[..., 1 + n_par:]).real.sum(axis=1)
            h *= self._pair_scale  # scaled Hessian entries (n_t, n_pairs): (0,0) [, (0,1), (1,1)]
            # Newton where the Hessian is negative definite (a maximum's basin), else a
            # gradient step; either at most a quarter bin (rate scale).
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
            dr += step[:, 0] * self.bin_m
            if self.with_rate:
                dv += step[:, 1] * self.v_scale
            if np.abs(step).max() < _TOL:
                break

    def _pass(self, x: np.ndarray, r: np.ndarray, v: np.ndarray, relax: bool) -> None:
        """Demodulate at the current estimates (others' fits subtracted), block-sum, Newton; in place."""
        cs = self._full.steer(r, v)
        np.conjugate(cs, out=cs)  # conj(s_i)
        n_t, grid = r.size, self._full
        if relax:  # z_i = (x - sum_{j != i} fit_j) conj(s_i) = (x - sum_j fit_j) conj(s_i) + a_i
            amp = (grid.group_sums(x[None, :] * cs) / self._counts).astype(np.complex64)  # (n_t, groups)
            # conj(sum_j a_j s_j), run by run: one pass over the targets' steering, no gather
            runs = cs.reshape(n_t, -1, grid.m).transpose(1, 0, 2)  # (runs, n_t, m)
            total = np.matmul(np.conj(amp[:, self._run_group]).T[:, None, :], runs)[:, 0, :]  # (runs, m)
            cs *= (x - np.conj(total.ravel()))[None, :]
            z = cs
        else:
            cs *= x[None, :]
            z = cs
        if self.block > 1:
            z = z.reshape(n_t, -1, self.block).sum(axis=-1)
        if relax:  # + a_i on every sample of its group: block sums of it are block * a_i
            z += self.block * amp[:, self._block_group]
        dr = np.zeros(r.size)
        dv = np.zeros(r.size)
        self._newton(z, dr, dv)
        r += dr
        if self.with_rate:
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
        x = np.asarray(iq).astype(np.complex64, copy=False)[self._perm]
        r = np.array(range_m, dtype=np.float64, ndmin=1)
        v = np.zeros(r.size) if velocity_mps is None else np.nan_to_num(
            np.array(velocity_mps, dtype=np.float64, ndmin=1))
        if r.size == 0:
            return r, v
        for _ in range(self.iterations if r.size > 1 else 1):
            self._pass(x, r, v, relax=r.size > 1)
        if r.size == 1 and self.block > 1:  # re-centred: the block sums' approximation is second order
            self._pass(x, r, v, relax=False)
        return r, v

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

    def refine_rows(self, iq: ArrayLike, rows: np.ndarray) -> np.ndarray:
        """Refine target rows in place (``range_m``; ``velocity_mps`` where finite, if refining rate).

        Rows whose velocity is NaN while the refiner refines rate keep their values.
        """
        if rows.size == 0:
            return rows
        if not self.with_rate:
            rows["range_m"], _ = self.refine(iq, rows["range_m"])
            return rows
        ok = np.isfinite(rows["velocity_mps"])
        if ok.any():
            r, v = self.refine(iq, rows["range_m"][ok], rows["velocity_mps"][ok])
            rows["range_m"][ok] = r
            rows["velocity_mps"][ok] = v
        return rows


def refine(iq: ArrayLike, freq_hz: ArrayLike, t_s: ArrayLike, groups: ArrayLike, range_m: ArrayLike,
           velocity_mps: ArrayLike | None = None, *, bin_m: float, iterations: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """One-off :meth:`MlRefiner.refine` (rate refined iff ``velocity_mps`` is given).

    Parameters are those of :class:`MlRefiner` and :meth:`MlRefiner.refine`. Build an
    :class:`MlRefiner` once per schedule to refine many frames.
    """
    refiner = MlRefiner(freq_hz, t_s, groups, bin_m=bin_m, with_rate=velocity_mps is not None, iterations=iterations)
    return refiner.refine(iq, range_m, velocity_mps)


def plan_refiner(schedule, range_plan, *, coherent: str, with_rate: bool, iterations: int = 2) -> MlRefiner:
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
    """
    groups = {"chirp": lambda: schedule.chirp, "pair": lambda: schedule.chirp // 2,
              "element": lambda: schedule.sample_element}[coherent]()
    return MlRefiner(schedule.freq_hz, schedule.t_s, groups, bin_m=range_plan.bin_m, with_rate=with_rate,
                     iterations=iterations, chirps=schedule.chirp)
