"""The targets' joint least-squares fit and the search of what it leaves (shared by the
seed-003 plans that look again for targets a stronger one hid).

A plan's ML refinement (:mod:`hil.processing.ml`) estimates every detected target's range
and rate; :func:`joint_fit` gives their model signal, per coherence group the joint
least-squares amplitudes of ``exp(j (4 pi / c) f_n (R_i + v_i (t_n - t_ref)))``, and the
residual ``iq - joint_fit`` holds what the detections did not explain: a weaker target on
a stronger one's main lobe (no local maximum of its own) or under its motion sidelobes (a
scrambled Doppler phase's floor). :func:`new_targets` says which of the residual's
detections are new targets rather than what the fits leave of the found ones.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["joint_fit", "joint_fit_many", "new_targets", "search_residual", "NEW_TARGET_BINS", "RESIDUAL_RANGE_DB"]

# A residual peak this many resolution bins from every found target is a new one; nearer,
# it is what the fit leaves of a found one.
NEW_TARGET_BINS = 1.5
# ... and at most this far below the strongest found target: the fits leave what the model
# lacks (calibration error, VCO settling, the DAC floor: 46-57 dB SFDR, docs/methods.md)
# less 6 dB.
RESIDUAL_RANGE_DB = 40.0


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
        sh = np.conj(s)
        gram = np.matmul(sh, s.transpose(0, 2, 1)).astype(np.complex128)  # (groups, n_t, n_t)
        b = np.matmul(sh, x[order].astype(np.complex64).reshape(n_groups, -1, 1)).astype(np.complex128)
        gram += 1e-9 * counts[:, None, None] * np.eye(r.size)  # coincident models: split evenly
        a = np.linalg.solve(gram, b).astype(np.complex64)  # (groups, n_t, 1)
        out[order] = np.matmul(a.transpose(0, 2, 1), s).ravel()
        return out
    steer = steer.astype(np.complex128)
    for g in range(n_groups):
        idx = np.flatnonzero(groups == g)
        s = steer[:, idx]
        a = np.linalg.lstsq(np.conj(s) @ s.T, np.conj(s) @ x[idx], rcond=1e-9)[0]
        out[idx] = a @ s
    return out


def joint_fit_many(iq: np.ndarray, ranges: list[np.ndarray], *, k: np.ndarray, kt: np.ndarray,
                   groups: np.ndarray) -> np.ndarray:
    """:func:`joint_fit` of several frames (no rates): ``iq`` (n_frames, n_samples), ``ranges[f]``
    frame ``f``'s targets; returns (n_frames, n_samples) complex128, zero for a frame with none.

    Frames with the same number of targets are solved together when every group has the same
    size (one steering stack, one batched solve): the arithmetic of each frame is
    :func:`joint_fit`'s, run over a leading frame axis; other layouts go frame by frame.
    """
    x = np.asarray(iq)
    out = np.zeros(x.shape, dtype=np.complex128)
    counts = np.bincount(groups)
    n_groups = counts.size
    by_size: dict[int, list[int]] = {}
    for f, r in enumerate(ranges):
        if len(r):
            by_size.setdefault(len(r), []).append(f)
    if not np.all(counts == counts[0]):
        for frames in by_size.values():
            for f in frames:
                out[f] = joint_fit(x[f], ranges[f], None, k=k, kt=kt, groups=groups)
        return out
    order = np.argsort(groups, kind="stable")
    eye = 1e-9 * counts[:, None, None]
    for n_t, frames in by_size.items():
        r = np.array([np.asarray(ranges[f], dtype=np.float64) for f in frames]).astype(np.float32)  # (F, n_t)
        psi = r[:, :, None] * k[None, None, :]
        steer = np.empty(psi.shape, dtype=np.complex64)
        np.cos(psi, out=steer.real)
        np.sin(psi, out=steer.imag)
        s = steer[:, :, order].reshape(len(frames), n_t, n_groups, -1).transpose(0, 2, 1, 3)  # (F, G, n_t, m)
        sh = np.conj(s)
        gram = np.matmul(sh, s.transpose(0, 1, 3, 2)).astype(np.complex128)
        xs = x[frames][:, order].astype(np.complex64).reshape(len(frames), n_groups, -1, 1)
        b = np.matmul(sh, xs).astype(np.complex128)
        gram += eye * np.eye(n_t)
        a = np.linalg.solve(gram, b).astype(np.complex64)  # (F, G, n_t, 1)
        fit = np.matmul(a.transpose(0, 1, 3, 2), s).reshape(len(frames), -1)
        rows = np.asarray(frames)
        out[rows[:, None], order[None, :]] = fit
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


def search_residual(plan, iq: np.ndarray, rows: np.ndarray, frame_index: int) -> np.ndarray:
    """``rows`` and the targets the residual holds, all refined together.

    ``plan`` is a seed-003 plan with ``ml`` (its :class:`hil.processing.ml.MlRefiner`),
    ``_detect(iq, frame_index)`` (rows before refinement), ``last_profile`` and
    ``range_plan``. The fits of ``rows`` are subtracted, the residual detected once more,
    and what :func:`new_targets` calls new is refined with ``rows``; ``last_profile``
    stays the frame's own (not the residual's).
    """
    if not rows.size:
        return rows
    profile = plan.last_profile
    residual = (iq - plan.ml.fitted(iq, rows["range_m"], rows["velocity_mps"])).astype(np.complex64)
    more = plan._detect(residual, frame_index)
    plan.last_profile = profile
    new = new_targets(rows, more, plan.range_plan.bin_m * plan.range_plan.zero_pad)
    return plan.ml.refine_rows(iq, np.concatenate([rows, new])) if new.size else rows
