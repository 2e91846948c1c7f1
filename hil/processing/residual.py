"""The targets' joint least-squares fit and the search of what it leaves (shared by the
seed-003 plans that look again for targets a stronger one hid).

A plan's ML refinement (:mod:`hil.processing.ml`) estimates every detected target's range
and rate; :func:`joint_fit` gives their model signal, per coherence group the joint
least-squares amplitudes of ``exp(j (4 pi / c) f_n (R_i + v_i (t_n - t_ref)))``, and the
residual ``iq - joint_fit`` holds what the detections did not explain: a weaker target on
a stronger one's main lobe (no local maximum of its own) or under its motion sidelobes (a
scrambled Doppler phase's floor). :func:`new_targets` says which of the residual's
detections are new targets rather than what the fits leave of the found ones.

:class:`LayoutFit` is the same fit on a range plan's FFT-input layout (chirps x inputs),
compiled once per schedule and run over a batch of frames (a leading axis of every product
and of the solve), with the Gram matrices of a few targets summed pair by pair rather than
as a stack of tiny matrix products; when every chirp has the same frequencies and no rate
is fitted, one steering vector per target serves all chirps. :func:`may_hold_new_targets`
screens a batch's residual profiles for where a new target could be at all, so the
detector and :func:`new_targets` run only on the few that pass. These make the residual
search of a batch of short frames cheap (``SteppedPlan.refine_batch``).
:func:`joint_amplitudes` (and :func:`solve_gram` below it) is the one least-squares solver
of these fits and of the ML refinement's joint amplitudes; other joint fits (the Doppler
bank's CLEAN, ``fmcw_pattern``'s split of a shared peak) can call it too.
"""
from __future__ import annotations

import numpy as np
import scipy.fft
from numpy.typing import ArrayLike

__all__ = ["joint_fit", "joint_amplitudes", "solve_gram", "LayoutFit", "new_targets", "may_hold_new_targets",
           "search_residual", "NEW_TARGET_BINS", "RESIDUAL_RANGE_DB", "RIDGE"]

# A residual peak this many resolution bins from every found target is a new one; nearer,
# it is what the fit leaves of a found one.
NEW_TARGET_BINS = 1.5
# ... and at most this far below the strongest found target: the fits leave what the model
# lacks (calibration error, VCO settling, the DAC floor: 46-57 dB SFDR, docs/methods.md)
# less 6 dB.
RESIDUAL_RANGE_DB = 40.0
# Of a system's size, on the Gram matrix's diagonal: coincident models split evenly.
RIDGE = 1e-9
_PAIRWISE_TARGETS = 8  # up to this many targets the Gram matrix is summed pair by pair


def solve_gram(gram: np.ndarray, b: np.ndarray, size: ArrayLike, *, ridge: float = RIDGE) -> np.ndarray:
    """Least-squares amplitudes from normal equations: ``(G + ridge size I) a = b``.

    Parameters
    ----------
    gram : numpy.ndarray of complex, shape (..., n_t, n_t)
        ``G_ij = sum_n conj(s_i[n]) s_j[n]`` over each system's samples.
    b : numpy.ndarray of complex, shape (..., n_t, k)
        ``sum_n conj(s_i[n]) x[n]`` of ``k`` right-hand sides.
    size : array_like, broadcastable to ``gram.shape[:-2]``
        Samples summed in each system (the diagonal of ``G`` for unit-modulus models).
    ridge : float, optional
        Relative diagonal loading (default :data:`RIDGE`).

    Returns
    -------
    numpy.ndarray of complex128, shape (..., n_t, k)
        Solved in double precision (the sums may be single).
    """
    g = gram.astype(np.complex128)  # a copy: the caller's sums stay as they were
    n_t = g.shape[-1]
    g[..., np.arange(n_t), np.arange(n_t)] += ridge * np.asarray(size, dtype=np.float64)[..., None]
    return np.linalg.solve(g, b.astype(np.complex128, copy=False))


def joint_amplitudes(steer: np.ndarray, x: np.ndarray, *, ridge: float = RIDGE) -> np.ndarray:
    """Joint least-squares amplitudes ``a`` of ``x ~ a @ steer`` per system.

    Parameters
    ----------
    steer : numpy.ndarray of complex, shape (..., n_t, n)
        Each target's model over the system's ``n`` samples, of unit modulus.
    x : numpy.ndarray of complex, shape (..., k, n)
        ``k`` signals sharing the models (e.g. the chirps of a repeated sweep).
    ridge : float, optional
        As for :func:`solve_gram`.

    Returns
    -------
    numpy.ndarray of complex128, shape (..., k, n_t)
        ``a[..., j, :]`` minimises ``|x[..., j, :] - a[..., j, :] @ steer|``; the model is
        ``a @ steer``. Every system's arithmetic is the same whatever else is in the batch
        (products and sums along the sample axis, one stacked solve).
    """
    sh = np.conj(steer)
    n_t, n = steer.shape[-2:]
    if n_t <= _PAIRWISE_TARGETS:  # a few targets: pair by pair, not a stack of tiny matrix products
        gram = np.empty((*steer.shape[:-2], n_t, n_t), dtype=np.result_type(steer, np.complex64))
        gram[..., np.arange(n_t), np.arange(n_t)] = n  # unit modulus (cos^2 + sin^2 = 1 to 1e-7)
        for i in range(n_t):
            for j in range(i + 1, n_t):
                gram[..., i, j] = np.einsum("...n,...n->...", sh[..., i, :], steer[..., j, :])
                gram[..., j, i] = np.conj(gram[..., i, j])
    else:
        gram = np.matmul(sh, np.swapaxes(steer, -1, -2))
    b = np.matmul(sh, np.swapaxes(x, -1, -2))
    return np.swapaxes(solve_gram(gram, b, n, ridge=ridge), -1, -2)


def joint_fit(iq: ArrayLike, range_m: ArrayLike, velocity_mps: ArrayLike | None, *, k: np.ndarray,
              kt: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """The targets' model signal with each group's amplitudes solved jointly (least squares).

    Parameters
    ----------
    iq : array_like of complex, shape (n_samples,)
        The frame in acquisition order.
    range_m, velocity_mps : array_like, shape (n_targets,)
        Ranges (at the instant ``kt`` refers to) and rates (None or NaN: 0).
    k, kt : numpy.ndarray of float32, shape (n_samples,)
        ``4 pi (f_n - mean f) / c`` and ``4 pi f_n (t_n - t_ref) / c`` of each sample
        (the common ``4 pi mean(f) R / c`` is a constant phase per target, which its
        amplitudes take; without it ``|psi| < ~400 rad`` and single precision leaves
        < 3e-5 rad, a residual 90 dB down).
    groups : numpy.ndarray of int, shape (n_samples,)
        Coherence group ``0 .. G-1`` of each sample (one unknown amplitude per target each).

    Returns
    -------
    numpy.ndarray of complex128, shape (n_samples,)
    """
    x = np.asarray(iq)
    r = np.array(range_m, dtype=np.float64, ndmin=1)
    v = np.zeros(r.size) if velocity_mps is None else np.nan_to_num(np.array(velocity_mps, dtype=np.float64, ndmin=1))
    out = np.zeros(x.shape, dtype=np.complex128)
    if r.size == 0:
        return out
    psi = np.multiply.outer(r.astype(np.float32), k)
    psi += np.multiply.outer(v.astype(np.float32), kt)
    steer = np.empty(psi.shape, dtype=np.complex64)
    np.cos(psi, out=steer.real)
    np.sin(psi, out=steer.imag)
    counts = np.bincount(groups)
    n_groups = counts.size
    if np.all(counts == counts[0]):  # equal groups: all solved at once
        order = np.argsort(groups, kind="stable")
        s = steer[:, order].reshape(r.size, n_groups, -1).transpose(1, 0, 2)  # (groups, n_t, m)
        a = joint_amplitudes(s, x[order].astype(np.complex64).reshape(n_groups, 1, -1)).astype(np.complex64)
        out[order] = np.matmul(a, s).ravel()  # (groups, 1, m)
        return out
    for g in range(n_groups):
        idx = np.flatnonzero(groups == g)
        s = steer[:, idx]
        a = joint_amplitudes(s, x[idx].astype(np.complex64)[None, :])
        out[idx] = (a @ s)[0]
    return out


class LayoutFit:
    """:func:`joint_fit` on a range plan's FFT-input layout, compiled once per schedule.

    Parameters
    ----------
    index_map : numpy.ndarray of int, shape (n_chirps, m)
        Sample index of each FFT input (:attr:`hil.processing.range.RangePlan.index_map`).
    k, kt, groups : numpy.ndarray, shape (n_samples,)
        As for :func:`joint_fit` (acquisition order); every chirp lies in one group.

    Attributes
    ----------
    shared : bool
        Every chirp has the same ``k`` (a repeated sweep): without rates one steering
        vector per target serves all chirps.

    Raises
    ------
    ValueError
        If a chirp spans two coherence groups, the groups hold unequal numbers of chirps,
        or ``index_map`` is not a permutation of the frame's samples.
    """

    def __init__(self, index_map: np.ndarray, k: np.ndarray, kt: np.ndarray, groups: np.ndarray) -> None:
        idx = np.asarray(index_map)
        if not np.array_equal(np.sort(idx.ravel()), np.arange(idx.size)):
            # acquisition() scatters the layout back through it: every sample exactly once
            raise ValueError(f"LayoutFit: index_map is not a permutation of the frame's {idx.size} samples")
        g = np.asarray(groups)[idx]
        if np.any(g != g[:, :1]):
            raise ValueError("LayoutFit: a chirp spans two coherence groups")
        chirp_group = np.unique(g[:, 0], return_inverse=True)[1].ravel()
        per_group = np.bincount(chirp_group)
        if np.any(per_group != per_group[0]):
            raise ValueError(f"LayoutFit: the groups hold unequal numbers of chirps {per_group.tolist()}")
        self.index_map = idx
        self.n_chirps, self.m = idx.shape
        self.n_groups = per_group.size
        self._by_group = np.argsort(chirp_group, kind="stable")  # chirps, group by group
        self._singles = self.n_groups == self.n_chirps
        self.k = np.ascontiguousarray(np.asarray(k, dtype=np.float32)[idx])
        self.kt = np.ascontiguousarray(np.asarray(kt, dtype=np.float32)[idx])
        self.shared = bool(np.all(self.k == self.k[:1]))
        self._in_order = bool(np.array_equal(idx.ravel(), np.arange(idx.size)))

    def layout(self, iq: np.ndarray) -> np.ndarray:
        """Frames ``(..., n_samples)`` -> FFT inputs ``(..., n_chirps, m)`` (a view when in order)."""
        x = np.asarray(iq)
        if self._in_order:
            return x.reshape(*x.shape[:-1], self.n_chirps, self.m)
        return x[..., self.index_map]

    def acquisition(self, layout: np.ndarray) -> np.ndarray:
        """:meth:`layout` inverted: ``(..., n_chirps, m)`` -> ``(..., n_samples)``."""
        lead = layout.shape[:-2]
        if self._in_order:
            return layout.reshape(*lead, -1)
        out = np.empty((*lead, self.index_map.size), dtype=layout.dtype)
        out[..., self.index_map] = layout
        return out

    def spectra(self, range_plan, residual: np.ndarray) -> np.ndarray:
        """``range_plan.spectrum`` of a :meth:`residual` (``range_plan`` the one this fit was
        built on), windowed into the FFT's buffer, which runs in place (in acquisition order
        only as a view when the samples are in FFT order).

        Returns
        -------
        numpy.ndarray of complex64, shape (F, n_chirps, n_fft)
        """
        out = np.empty((*residual.shape[:-1], range_plan.n_fft), dtype=np.complex64)
        range_plan.window_into(self.acquisition(residual), out)
        result = scipy.fft.fft(out, axis=-1, overwrite_x=True, workers=1)
        if not np.may_share_memory(result, out):
            np.copyto(out, result)
        return out

    def _steer(self, r: np.ndarray, v: np.ndarray | None, shared: bool) -> np.ndarray:
        """``exp(j (k r + kt v))``: (F, n_t, m) when ``shared`` else (F, n_t, n_chirps, m), complex64."""
        k, kt = (self.k[0], self.kt[0]) if shared else (self.k, self.kt)
        at = (...,) + (None,) * k.ndim  # targets' values against the samples' axes
        psi = r.astype(np.float32)[at] * k
        if v is not None:
            psi += v.astype(np.float32)[at] * kt
        steer = np.empty(psi.shape, dtype=np.complex64)
        np.cos(psi, out=steer.real)
        np.sin(psi, out=steer.imag)
        return steer

    def residual(self, iq: np.ndarray, range_m: np.ndarray, velocity_mps: np.ndarray | None = None) -> np.ndarray:
        """``iq - fit`` of frames with equally many targets, on the layout.

        Parameters
        ----------
        iq : numpy.ndarray of complex, shape (F, n_samples)
            Frames in acquisition order.
        range_m : numpy.ndarray, shape (F, n_t)
            Each frame's targets' ranges.
        velocity_mps : numpy.ndarray, shape (F, n_t), optional
            Their rates (NaN: 0); None: no rate (the fit of a range-only plan).

        Returns
        -------
        numpy.ndarray of complex64, shape (F, n_chirps, m)
            The residual on the layout (:meth:`acquisition` gives it in acquisition order).
            Each frame's numbers are those it gets alone (the batch is a leading axis of
            every product and of the solve).
        """
        x = self.layout(np.asarray(iq).astype(np.complex64, copy=False))
        r = np.asarray(range_m, dtype=np.float64)
        v = None if velocity_mps is None else np.nan_to_num(np.asarray(velocity_mps, dtype=np.float64))
        if v is not None and not v.any():
            v = None
        if v is None and self.shared and self._singles:
            s = self._steer(r, None, True)  # (F, n_t, m): one vector per target, the chirps its right-hand sides
            a = joint_amplitudes(s, x).astype(np.complex64)  # (F, chirps, n_t)
            return x - np.matmul(a, s)
        s = self._steer(r, v, False).transpose(0, 2, 1, 3)  # (F, chirps, n_t, m)
        if self._singles:  # a group per chirp
            a = joint_amplitudes(s, x[:, :, None, :]).astype(np.complex64)  # (F, chirps, 1, n_t)
            return x - np.matmul(a, s)[:, :, 0, :]
        n_f, n_t = s.shape[0], s.shape[2]
        per = self.n_chirps // self.n_groups
        s = s[:, self._by_group].reshape(n_f, self.n_groups, per, n_t, self.m).transpose(0, 1, 3, 2, 4).reshape(
            n_f, self.n_groups, n_t, per * self.m)
        xg = x[:, self._by_group].reshape(n_f, self.n_groups, 1, per * self.m)
        a = joint_amplitudes(s, xg).astype(np.complex64)  # (F, groups, 1, n_t)
        res = (xg - np.matmul(a, s)).reshape(n_f, self.n_groups * per, self.m)
        out = np.empty_like(res)
        out[:, self._by_group] = res
        return out


def new_targets(found: np.ndarray, residual_rows: np.ndarray, resolution_m: float) -> np.ndarray:
    """The residual's rows that are new targets: at least ``NEW_TARGET_BINS`` resolution
    bins from every ``found`` row and at most ``RESIDUAL_RANGE_DB`` below the strongest.

    Parameters
    ----------
    found, residual_rows : numpy.ndarray of TARGET_DTYPE
    resolution_m : float
        The resolution bin ``c / (2 B)`` (not a zero-padded bin).
    """
    if found.size == 0:
        return residual_rows[:0]
    gap = np.abs(residual_rows["range_m"][:, None] - found["range_m"][None, :]).min(axis=1, initial=np.inf)
    keep = (gap > NEW_TARGET_BINS * resolution_m) & (residual_rows["power_db"] >= found["power_db"].max()
                                                     - RESIDUAL_RANGE_DB)
    return residual_rows[keep]


def may_hold_new_targets(power: np.ndarray, found: list[np.ndarray], detector, resolution_m: float, *,
                         readings: bool = True) -> np.ndarray:
    """Which residual profiles can hold a new target at all (cheaply, for a whole batch).

    A new target is a detection of :meth:`detector.peaks <hil.processing.detect.Detector.peaks>`
    that :func:`new_targets` keeps, so it is a local maximum above the CFAR floor
    (:meth:`~hil.processing.detect.Cfar.floors`, a lower bound of every cell's threshold),
    farther than ``NEW_TARGET_BINS`` resolution bins less half an FFT bin (the sub-bin
    offset) from every found row, and within ``RESIDUAL_RANGE_DB`` plus the largest
    scalloping correction of the strongest. A profile with no such cell has none (the
    usual frame: what the fits leave sits on the found targets); the others go through
    the detector and :func:`new_targets` as they are. With ``readings=False`` (a plan
    whose rows' ranges are solved from several readings, ``R + v c`` apart, not the
    profile's positions) only the floor and the level are screened.

    Parameters
    ----------
    power : numpy.ndarray, shape (B, n_fft)
        Integrated residual power profiles.
    found : list of numpy.ndarray of TARGET_DTYPE
        Each profile's found rows.
    detector : hil.processing.detect.Detector
        The plan's detector (its CFAR, its range plan's axis and window kernel).
    resolution_m : float
        As for :func:`new_targets`.
    readings : bool, optional
        The found rows' ranges are positions on the profile's axis. Default True.

    Returns
    -------
    numpy.ndarray of bool, shape (B,)
    """
    p = np.asarray(power)
    rp = detector.range_plan
    rows, bins = detector.local_maxima_many(p)
    if not rows.size:
        return np.zeros(p.shape[0], dtype=bool)
    sizes = np.array([r.size for r in found])
    width = int(sizes.max(initial=0))
    if width == 0:
        return np.zeros(p.shape[0], dtype=bool)
    # each profile's found ranges (padded with inf: no neighbour) and strongest level
    ref = np.full((p.shape[0], width), np.inf)
    ref[np.arange(width) < sizes[:, None]] = np.concatenate([r["range_m"] for r in found])
    level = np.concatenate([r["power_db"] for r in found])
    strongest = np.full(p.shape[0], np.inf)
    some = sizes > 0
    strongest[some] = np.maximum.reduceat(level, (np.cumsum(sizes) - sizes)[some])
    if readings:
        gap = np.abs(bins[:, None] * rp.bin_m - ref[rows]).min(axis=1)
        far = gap > NEW_TARGET_BINS * resolution_m - 0.5 * rp.bin_m - 1e-9
        far |= (bins == 0) | (bins == rp.n_fft - 1)  # the offset may wrap the reading round the axis
    else:
        far = np.ones(rows.size, dtype=bool)
    level_db = 10.0 * np.log10(np.maximum(p[rows, bins], np.finfo(np.float64).tiny))
    strong = level_db - float(rp.kernel.scallop_db_grid.min()) >= strongest[rows] - RESIDUAL_RANGE_DB - 1e-9
    out = np.zeros(p.shape[0], dtype=bool)
    out[rows[far & strong]] = True
    return out


def search_residual(plan, iq: np.ndarray, rows: np.ndarray, frame_index: int) -> np.ndarray:
    """``rows`` and the targets the residual holds, all refined together.

    ``plan`` is a seed-003 plan with ``ml`` (its :class:`hil.processing.ml.MlRefiner`),
    ``detector``, ``_detect(iq, frame_index)`` (rows before refinement), ``last_profile``
    and ``range_plan``. The fits of ``rows`` are subtracted (:meth:`LayoutFit.residual`,
    the refiner's :meth:`~hil.processing.ml.MlRefiner.layout_fit`) and the residual's
    profile screened (:func:`may_hold_new_targets`: a local maximum above the CFAR floor
    within reach of the strongest level); if it passes, the residual is detected as the
    frame was and what :func:`new_targets` calls new is refined with ``rows``.
    ``last_profile`` stays the frame's own (not the residual's).
    """
    if not rows.size:
        return rows
    rp = plan.range_plan
    fit = plan.ml.layout_fit(rp)
    x = np.asarray(iq)
    residual = fit.residual(x[None], rows["range_m"][None], rows["velocity_mps"][None])
    power = plan.detector.integrate(fit.spectra(rp, residual))
    resolution = rp.bin_m * rp.zero_pad
    if not may_hold_new_targets(power, [rows], plan.detector, resolution, readings=False)[0]:
        return rows
    profile = plan.last_profile
    more = plan._detect(fit.acquisition(residual)[0], frame_index)
    plan.last_profile = profile
    new = new_targets(rows, more, resolution)
    return plan.ml.refine_rows(x, np.concatenate([rows, new])) if new.size else rows
