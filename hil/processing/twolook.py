"""Range and rate from two looks at the same target whose readings couple range and rate differently.

A look ``i`` reads ``R_i = R + v c_i`` (``R`` the range at a reference instant), with a
known coefficient ``c_i``, s:

- a stepped period sampled at ``t_k`` for step ``k``: ``c_i = f_c (dt/dk) / df + (t_i - t_ref)``
  (range-Doppler coupling, :func:`hil.processing.doppler.coupling_s`, plus the motion from
  the reference instant to the look's mean time ``t_i``);
- the dual-CW phase ``c R_phi = c dphi / (4 pi f_dev)`` of two interleaved sequences ``dt``
  apart: ``c_i = f_c dt / f_dev``.

Two looks with ``c_1 != c_2`` give ``v = (R_1 - R_2) / (c_1 - c_2)`` and
``R = R_1 - v c_1`` (:func:`solve_two_looks`). This is Eqs. 14-15 (two periods), Eqs. 18-19
(descending and ascending period) and Eqs. 2 + 10 (dual CW) of US 8,232,914 in one form.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from hil.processing.doppler import peak_offset
from hil.processing.range import WindowKernel

__all__ = ["solve_two_looks", "solve_looks", "look_positions"]


def solve_two_looks(r1: ArrayLike, r2: ArrayLike, c1: float, c2: float) -> tuple[np.ndarray, np.ndarray]:
    """Range and rate from two readings ``R_i = R + v c_i``.

    Returns
    -------
    range_m, velocity_mps : numpy.ndarray
    """
    r1 = np.asarray(r1, dtype=np.float64)
    r2 = np.asarray(r2, dtype=np.float64)
    v = (r1 - r2) / (c1 - c2)
    return r1 - v * c1, v


def solve_looks(readings: ArrayLike, c: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares range and rate from ``n_looks >= 2`` readings ``R_p = R + v c_p``.

    Parameters
    ----------
    readings : array_like, shape (n_looks, n_peaks)
    c : array_like, shape (n_looks,)
        Coefficient of each look, s (not all equal).

    Returns
    -------
    range_m, velocity_mps : numpy.ndarray, shape (n_peaks,)
        With two looks, exactly :func:`solve_two_looks`.
    """
    r = np.asarray(readings, dtype=np.float64)
    cc = np.asarray(c, dtype=np.float64)
    dc = cc - cc.mean()
    v = dc @ (r - r.mean(axis=0)) / (dc @ dc)
    return r.mean(axis=0) - v * cc.mean(), v


def look_positions(near_power: np.ndarray, kernel: WindowKernel) -> np.ndarray:
    """Sub-bin peak position, relative to the centre column, from the power of 5 bins around each peak.

    Parameters
    ----------
    near_power : numpy.ndarray, shape (..., 5)
        Power at bins ``b - 2 .. b + 2`` of each peak ``b`` (any leading shape, e.g.
        looks x peaks).
    kernel : WindowKernel

    Returns
    -------
    numpy.ndarray, shape (...)
        Position in bins relative to ``b``: the local maximum among the middle three, then
        interpolated (a target that moved between looks may peak in a neighbour bin).
    """
    p = np.asarray(near_power, dtype=np.float64)
    shape = p.shape[:-1]
    p = p.reshape(-1, 5)
    k = 1 + np.argmax(p[:, 1:4], axis=1)
    around = np.take_along_axis(p, k[:, None] + np.array([-1, 0, 1]), axis=1)
    delta, _ = peak_offset(kernel, around)
    return (k - 2 + delta).reshape(shape)
