"""Cramér-Rao bounds on range and rate for the actual schedule (docs/methods.md, "Accuracy").

Model: sample ``n`` of a target is ``A exp(j (phi_g + (4 pi / c) f_n (R + v (t_n - t_ref))))``
plus complex white noise of variance ``sigma^2`` (per-sample SNR ``A^2 / sigma^2``), where
``phi_g`` is an unknown phase per *coherence group* ``g`` (the samples the estimator treats
as one coherent record: a chirp, a period, an element). With ``u_n = (4 pi / c) (f_n,
f_n (t_n - t_ref))`` the Fisher information on ``(R, v)`` after eliminating the phases is

    J = 2 SNR sum_g sum_{n in g} (u_n - mean_g u)(u_n - mean_g u)^T,

and the bound is ``J^-1``. For one group and ``v`` known this is the issue's stepped-sweep
bound ``sigma_R = c / (4 pi sqrt(2 SNR sum (f - f_bar)^2))``.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from hil.constants import C

__all__ = ["range_rate_crb"]


def range_rate_crb(freq_hz: ArrayLike, t_s: ArrayLike, groups: ArrayLike, snr: float, *,
                   rate: bool = True) -> tuple[float, float]:
    """Cramér-Rao bounds (standard deviations) on range and rate.

    Parameters
    ----------
    freq_hz, t_s : array_like, shape (n_samples,)
        Commanded frequency and instant of every sample of the frame.
    groups : array_like of int, shape (n_samples,)
        Coherence group of each sample (one unknown phase per group).
    snr : float
        Per-sample SNR ``A^2 / sigma^2`` (linear).
    rate : bool, optional
        Rate unknown too (default); False: rate known, range bound only.

    Returns
    -------
    sigma_range_m, sigma_rate_mps : float
        ``sigma_rate_mps`` is NaN with ``rate=False``.
    """
    f = np.asarray(freq_hz, dtype=np.float64)
    t = np.asarray(t_s, dtype=np.float64)
    g = np.asarray(groups)
    u = (4 * np.pi / C) * np.stack([f - f.mean(), f * (t - t.mean())], axis=1)
    _, inv = np.unique(g, return_inverse=True)
    counts = np.bincount(inv)
    means = np.stack([np.bincount(inv, weights=u[:, k]) / counts for k in range(2)], axis=1)
    d = u - means[inv]
    fisher = 2.0 * snr * (d.T @ d)
    if not rate:
        return float(1.0 / np.sqrt(fisher[0, 0])), float("nan")
    cov = np.linalg.inv(fisher)
    return float(np.sqrt(cov[0, 0])), float(np.sqrt(cov[1, 1]))
