"""Directional spectra of many covariances at once, for the two_phase processing
(:mod:`hil.methods.two_phase_cells`): the batched forms of :mod:`hil.processing.angle`'s
one-covariance functions (same numbers to float rounding, ``tests/test_two_phase_fast.py``).

A quadratic form ``a^H A a`` is one dot product, ``sum_ij A_ij conj(a_i) a_j``, so with a
grid's products ``conj(a_i) a_j`` computed once (:func:`mode_products`) the spectra of ``P``
covariances on ``G`` sines are one ``(P, M^2) x (M^2, G)`` product after the inverses.
"""
from __future__ import annotations

import functools

import numpy as np
from numpy.typing import ArrayLike

from hil.errors import ConfigError
from hil.processing.angle import SPECTRA, mode_vectors

__all__ = ["batch_spectra", "mode_products", "product_spectra", "batch_spectrum_peaks", "refine_peaks", "inverse"]

_THREE = np.arange(-1, 2)  # a peak's neighbours
_TINY = float(np.finfo(np.float64).tiny)  # once, not an np.finfo lookup per call


def batch_spectrum_peaks(spectra: ArrayLike, *, periodic: bool, max_peaks: int | None = None,
                         min_relative: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """:func:`spectrum_peaks` of every row of ``spectra`` at once.

    Parameters
    ----------
    spectra : array_like, shape (B, n)
        Spectra on one grid (``-inf`` where no peak may be).
    periodic, max_peaks, min_relative :
        As for :func:`spectrum_peaks`.

    Returns
    -------
    (rows, idx) : numpy.ndarray of int each
        The peaks: row ``rows[k]``, index ``idx[k]``; rows ascending, each row's peaks
        strongest first.
    """
    p = np.asarray(spectra, dtype=np.float64)
    if p.ndim != 2:
        raise ConfigError(f"spectra must be a (B, n) array, got shape {p.shape}")
    ring = np.concatenate((p[:, -1:], p, p[:, :1]), axis=1)  # circular neighbours, one copy
    if not periodic:
        ring[:, 0] = ring[:, -1] = -np.inf
    left, right = ring[:, :-2], ring[:, 2:]
    vals = np.where((p > left) & (p >= right), p, -np.inf)
    order = (-vals).argsort(axis=1, kind="stable")  # methods, not the np.* wrappers
    if max_peaks is not None:
        order = order[:, :max_peaks]
    top = vals.take(order + (vals.shape[1] * np.arange(vals.shape[0]))[:, None])  # flat: no take_along_axis
    ok = top > -np.inf
    if min_relative > 0.0:
        ok &= top >= min_relative * top[:, :1]
    rows, k = ok.nonzero()
    return rows, order[rows, k]


def batch_spectra(kind: str, covs: np.ndarray, modes: np.ndarray) -> np.ndarray:
    """Spectra of several covariances on one grid (or on one grid each).

    Parameters
    ----------
    kind : {"capon", "beamformer"}
    covs : numpy.ndarray, shape (P, M, M)
        Covariances (well conditioned for Capon).
    modes : numpy.ndarray, shape (G, M) or (P, G, M)
        Mode vectors: one grid for all, or one grid per covariance.

    Returns
    -------
    numpy.ndarray, shape (P, G)
    """
    return _quadratic_spectra(kind, _spectrum_matrices(kind, covs), modes)


def mode_products(modes: np.ndarray) -> np.ndarray:
    """Products ``conj(a_i) a_j`` of each mode vector's elements, row-major: (..., M * M).

    With them the quadratic form ``a^H A a`` of every mode vector is one dot product with
    ``A.ravel()`` (:func:`product_spectra`): compute them once per grid.
    """
    m = modes.shape[-1]
    return (modes.conj()[..., :, None] * modes[..., None, :]).reshape(*modes.shape[:-1], m * m)


def product_spectra(kind: str, covs: np.ndarray, products: np.ndarray, *, chunk: int = 8) -> np.ndarray:
    """:func:`batch_spectra` on one grid given its :func:`mode_products` (G, M * M).

    One (P, M^2) x (M^2, G) product per ``chunk`` covariances: products of this size stay
    on one OpenBLAS thread (larger ones wake its threads, which then spin; see
    :func:`hil.processing.tones._matmul`).
    """
    mats = _spectrum_matrices(kind, covs)
    flat = mats.reshape(mats.shape[0], -1)
    prod_t = products.T
    q = np.concatenate([(flat[i:i + chunk] @ prod_t).real for i in range(0, flat.shape[0], chunk)]) \
        if flat.shape[0] > chunk else (flat @ prod_t).real
    if kind == "capon":
        return 1.0 / np.maximum(q, _TINY)
    return q / (covs.shape[-1] ** 2)


def _spectrum_matrices(kind: str, covs: np.ndarray) -> np.ndarray:
    """The matrices whose quadratic forms make the spectrum: ``R^-1`` (Capon) or ``R``."""
    if kind not in SPECTRA:
        raise ConfigError(f"spectrum = {kind!r} must be one of {list(SPECTRA)}")
    return inverse(covs) if kind == "capon" else covs


def _compiled_inv():
    """numpy's compiled batched inverse (the gufunc :func:`numpy.linalg.inv` calls), if it
    is there and gives ``inv``'s numbers on a probe (not public API: otherwise ``inv``)."""
    try:
        from numpy.linalg import _umath_linalg
        probe = np.array([[[2.0, 0.5j], [-0.5j, 1.0]], [[3.0, 1.0], [1.0, 2.0 + 0j]]])
        ok = np.array_equal(_umath_linalg.inv(probe, signature="D->D"), np.linalg.inv(probe))
    except Exception:  # noqa: BLE001 - whatever a private API does, the public path stays
        return None
    return _umath_linalg.inv if ok else None


_INV = _compiled_inv()


def inverse(covs: np.ndarray) -> np.ndarray:
    """:func:`numpy.linalg.inv` of a (P, M, M) complex128 stack, without its Python layer
    (argument checks, an ``errstate`` context) when that is possible: ~65 us less on the
    frame after an idle wait (docs/architecture.md, "host path"). A singular matrix still
    raises :class:`numpy.linalg.LinAlgError` (the result is checked, and the public path
    taken for the error)."""
    if _INV is not None and covs.dtype == np.complex128 and covs.ndim == 3:
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):  # a singular one: the public path says so
            out = _INV(covs, signature="D->D")
        if np.isfinite(out).all():
            return out
    return np.linalg.inv(covs)


def _quadratic_spectra(kind: str, mats: np.ndarray, modes: np.ndarray) -> np.ndarray:
    # a^H A a for every mode vector: (conj(a) @ A) * a summed over elements (matmul, no einsum)
    left = np.matmul(modes.conj(), mats)  # (P, G, M), broadcasting one grid over P
    q = (left * modes).sum(axis=-1).real
    if kind == "capon":
        return 1.0 / np.maximum(q, _TINY)
    return q / (modes.shape[-1] ** 2)


@functools.lru_cache(maxsize=8)
def _zoom_offsets(points: int) -> np.ndarray:
    offsets = np.linspace(-1.0, 1.0, points)
    offsets.flags.writeable = False
    return offsets


@functools.lru_cache(maxsize=32)
def _zoom_products(positions: bytes, wavelength_m: float, h: float, points: int) -> np.ndarray:
    """:func:`mode_products` of the offsets ``h * linspace(-1, 1, points)``, transposed: (M^2, points)."""
    out = np.ascontiguousarray(mode_products(mode_vectors(h * _zoom_offsets(points), np.frombuffer(positions),
                                                          wavelength_m)).T)
    out.flags.writeable = False
    return out


def refine_peaks(kind: str, covs: np.ndarray, u0: ArrayLike, step: float, *, positions_m: ArrayLike,
                 wavelength_m: float, zooms: int = 3, points: int = 9) -> tuple[np.ndarray, np.ndarray]:
    """:func:`refine_peak` for several peaks at once, peak ``q`` on the spectrum of ``covs[q]``.

    Parameters
    ----------
    kind : {"capon", "beamformer"}
    covs : numpy.ndarray, shape (Q, M, M)
    u0 : array_like, shape (Q,)
        Starting sines (grid peaks).
    step : float
        Half-width of the first zoom.
    positions_m, wavelength_m :
        The array of the mode vectors.

    Returns
    -------
    (u, level) : numpy.ndarray, shape (Q,) each
    """
    u = np.array(u0, dtype=np.float64, ndmin=1)
    offsets = _zoom_offsets(points)
    h = float(step)
    mats = _spectrum_matrices(kind, covs)  # one inverse for every zoom
    x = np.ascontiguousarray(positions_m, dtype=np.float64)
    m = x.size
    for _ in range(zooms):
        # a(u + h o) = a(u) * a(h o): a^H A a = sum_ij [conj(a_i(u)) a_j(u) A_ij] conj(a_i(h o)) a_j(h o),
        # the second factor kept per zoom width (no exponentials per grid point)
        centre = mode_vectors(u, x, wavelength_m)
        scaled = (mats * (centre.conj()[:, :, None] * centre[:, None, :])).reshape(u.size, m * m)
        q = (scaled @ _zoom_products(x.tobytes(), float(wavelength_m), h, points)).real  # (Q, points)
        vals = 1.0 / np.maximum(q, _TINY) if kind == "capon" else q / (m * m)
        k = np.minimum(np.maximum(vals.argmax(axis=1), 1), points - 2)
        u = u + h * offsets[k]  # the grid point u + h o_k
        h = 2.0 * h / (points - 1)
    a, b, c = vals.take((k + points * np.arange(k.size))[:, None] + _THREE).T  # flat: no take_along_axis
    curv = a - 2.0 * b + c
    offset = np.minimum(np.maximum(np.divide(0.5 * (a - c), curv, out=np.zeros(curv.shape), where=curv < 0),
                                   -1.0), 1.0)
    return u + offset * h, b - 0.25 * (a - c) * offset
