"""Rearrangement of received samples by the transmitted pattern (US 8,232,914, claim 6).

The pattern ``order[p]`` is the step (frequency rank) sent at time position ``p``. Before
the range FFT the samples are put back in step order: ``y[..., order[p]] = x[..., p]``,
i.e. ``y = x[..., argsort(order)]`` — one gather with a precomputed index.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from hil.errors import ConfigError

__all__ = ["rearrangement_index", "rearrange"]


def rearrangement_index(order: ArrayLike) -> np.ndarray:
    """Gather index ``g`` with ``x[..., g]`` in step order, for a permutation ``order``.

    Raises
    ------
    ConfigError
        If ``order`` is not a permutation of ``0 .. n-1``.
    """
    o = np.asarray(order)
    if o.ndim != 1 or not np.array_equal(np.sort(o), np.arange(o.size)):
        raise ConfigError(f"order of shape {o.shape} is not a permutation of 0..{o.size - 1}")
    g = np.empty(o.size, dtype=np.int64)
    g[o] = np.arange(o.size)
    return g


def rearrange(x: ArrayLike, order: ArrayLike, *, axis: int = -1) -> np.ndarray:
    """Samples of ``x`` along ``axis`` put in step order (``y[order[p]] = x[p]``).

    Parameters
    ----------
    x : array_like
        Samples in transmit (time) order along ``axis``.
    order : array_like of int, shape (n,)
        Step index sent at each position; a permutation of ``0 .. n-1``.
    axis : int, optional
        Axis of the positions. Default -1.
    """
    a = np.asarray(x)
    if a.shape[axis] != np.size(order):
        raise ConfigError(f"x has {a.shape[axis]} samples on axis {axis}, order has {np.size(order)}")
    return np.take(a, rearrangement_index(order), axis=axis)
