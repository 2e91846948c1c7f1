"""Array DSP of the switched-array radar (US 7,928,897 B2): directional spectra, velocity
candidates and true azimuth, as plain array functions.

Angles are handled through their sines, ``u = sin(theta)``: the mode vector, the peaks
and the velocity relation are linear in ``u``, and the *apparent* direction of a moving
target seen through a switched array may lie outside ``[-1, 1]`` (US 7,928,897, FIG. 8).

Mode vector (Expression A, conventions of ``docs/conventions.md``: azimuth positive to the
left, positions positive to the left, ``s_m = s_0 exp(-j 2 pi x_m sin(theta) / lambda)``)::

    a_m(u) = exp(-j 2 pi x_m u / lambda)

Spectra of a covariance ``R`` (Beamformer and Capon), both normalised so that a single
source of power ``p`` in white noise ``sigma^2`` peaks at ``p + sigma^2 / M``::

    P_BF(u) = a^H R a / M^2,        P_Capon(u) = 1 / (a^H R^-1 a)

Velocity (Eq. 1) and true azimuth (Eq. 12) from the apparent sines ``u1``, ``u2`` of the
two measurement phases (switching intervals ``T1`` and ``T2 = T1 + dt``, spacing ``d``)::

    V = d (u1 - u2) / (2 dt) + n lambda / (2 dt)
    sin(theta) = u1 + 2 V T1 / d + n lambda / d
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from hil.errors import ConfigError

__all__ = [
    "mode_vectors",
    "sample_covariance",
    "beamformer_spectrum",
    "capon_spectrum",
    "directional_spectrum",
    "spectrum_peaks",
    "refine_peak",
    "pair_peaks",
    "velocity_candidates",
    "select_velocity",
    "true_azimuth_candidates",
    "select_true_azimuth",
    "virtual_to_real_sine",
    "SPECTRA",
]

SPECTRA = ("capon", "beamformer")
"""Names of the directional spectra :func:`directional_spectrum` computes."""


def mode_vectors(u: ArrayLike, positions_m: ArrayLike, wavelength_m: float) -> np.ndarray:
    """Mode vectors ``a(u)`` of Expression A at the sines ``u``.

    Parameters
    ----------
    u : array_like, shape (n_u,)
        Direction sines (any real values: apparent directions may exceed 1).
    positions_m : array_like, shape (M,)
        Element positions along the array axis, m (positive to the left).
    wavelength_m : float
        Wavelength, m.

    Returns
    -------
    numpy.ndarray of complex128, shape (n_u, M)
        ``exp(-j 2 pi x_m u / lambda)``.
    """
    u = np.atleast_1d(np.asarray(u, dtype=np.float64))
    x = np.asarray(positions_m, dtype=np.float64)
    return np.exp(-2j * np.pi / float(wavelength_m) * np.multiply.outer(u, x))


def sample_covariance(snapshots: ArrayLike, *, loading: float = 0.0) -> np.ndarray:
    """Sample covariance of array snapshots with diagonal loading.

    ``R = (1/K) sum_k x_k x_k^H + loading * (tr R0 / M) I``: the loading is a fraction of
    the mean eigenvalue, so ``R`` stays invertible (condition number at most
    ``1 + M / loading``) however few snapshots there are.

    Parameters
    ----------
    snapshots : array_like of complex, shape (K, M)
        One array snapshot per row.
    loading : float, optional
        Diagonal loading as a fraction of ``tr(R) / M``, >= 0. Default 0.

    Returns
    -------
    numpy.ndarray of complex128, shape (M, M)
    """
    x = np.asarray(snapshots, dtype=np.complex128)
    if x.ndim != 2 or x.shape[0] < 1:
        raise ConfigError(f"snapshots must be a (K, M) array with K >= 1, got shape {x.shape}")
    if not loading >= 0.0:
        raise ConfigError(f"loading = {loading!r} must be >= 0")
    r = x.T @ x.conj() / x.shape[0]
    if loading:
        r = r + (loading * np.trace(r).real / r.shape[0]) * np.eye(r.shape[0])
    return r


def beamformer_spectrum(cov: np.ndarray, modes: np.ndarray) -> np.ndarray:
    """Beamformer (Bartlett) spectrum ``a^H R a / M^2`` for each row ``a`` of ``modes``."""
    m = modes.shape[-1]
    return np.einsum("ui,ij,uj->u", modes.conj(), cov, modes).real / (m * m)


def capon_spectrum(cov: np.ndarray, modes: np.ndarray) -> np.ndarray:
    """Capon (MVDR) spectrum ``1 / (a^H R^-1 a)`` for each row ``a`` of ``modes``.

    ``cov`` must be well conditioned (see :func:`sample_covariance`'s loading).
    """
    inv = np.linalg.inv(cov)
    q = np.einsum("ui,ij,uj->u", modes.conj(), inv, modes).real
    return 1.0 / np.maximum(q, np.finfo(np.float64).tiny)


def directional_spectrum(kind: str, cov: np.ndarray, modes: np.ndarray) -> np.ndarray:
    """``"capon"`` or ``"beamformer"`` spectrum of ``cov`` at the mode vectors ``modes``."""
    if kind == "capon":
        return capon_spectrum(cov, modes)
    if kind == "beamformer":
        return beamformer_spectrum(cov, modes)
    raise ConfigError(f"spectrum = {kind!r} must be one of {list(SPECTRA)}")


def spectrum_peaks(spectrum: ArrayLike, *, periodic: bool, max_peaks: int | None = None,
                   min_relative: float = 0.0) -> np.ndarray:
    """Indices of the local maxima of a spectrum, strongest first.

    Parameters
    ----------
    spectrum : array_like, shape (n,)
        Spectrum on a grid.
    periodic : bool
        Whether the grid covers exactly one period (first and last points neighbours).
    max_peaks : int, optional
        Keep at most this many.
    min_relative : float, optional
        Drop peaks below this fraction of the strongest. Default 0.
    """
    p = np.asarray(spectrum, dtype=np.float64)
    edge = p[-1:] if periodic else [-np.inf]
    ring = np.concatenate((edge, p, p[:1] if periodic else [-np.inf]))
    idx = np.flatnonzero((p > ring[:-2]) & (p >= ring[2:]))
    idx = idx[np.argsort(p[idx])[::-1]]
    if idx.size and min_relative > 0.0:
        idx = idx[p[idx] >= min_relative * p[idx[0]]]
    return idx if max_peaks is None else idx[:max_peaks]


def refine_peak(fun, u0: float, step: float, *, zooms: int = 3, points: int = 9) -> tuple[float, float]:
    """Maximise a spectrum near a grid peak by repeated zooming and a final parabola.

    Each zoom evaluates ``fun`` on ``points`` sines across ``+-step`` around the current
    best and shrinks ``step`` by ``(points - 1) / 2``; the last three points around the
    best give a parabolic vertex. Vectorised (one call of ``fun`` per zoom), so cheap for
    small arrays; the residual error is far below a grid step (``step / 4^zooms``-ish
    spacing before the parabola).

    Parameters
    ----------
    fun : callable
        ``fun(u: ndarray) -> ndarray``: the spectrum at the sines ``u``.
    u0 : float
        The grid peak.
    step : float
        The grid step around ``u0``.
    zooms, points : int, optional
        Zoom stages and points per stage (odd). Defaults 3 and 9.

    Returns
    -------
    (u, level) : tuple of float
    """
    u, h = float(u0), float(step)
    for _ in range(zooms):
        grid = u + np.linspace(-h, h, points)
        vals = np.asarray(fun(grid), dtype=np.float64)
        k = int(np.argmax(vals))
        k = min(max(k, 1), points - 2)
        u = float(grid[k])
        h = 2.0 * h / (points - 1)
        a, b, c = vals[k - 1], vals[k], vals[k + 1]
    curv = a - 2.0 * b + c
    offset = 0.5 * (a - c) / curv if curv < 0 else 0.0
    offset = min(max(offset, -1.0), 1.0)
    u_best = u + offset * h
    level = b - 0.25 * (a - c) * offset
    return float(u_best), float(level)


def velocity_candidates(u1: ArrayLike, u2: ArrayLike, *, spacing_m: float, delta_t_s: float,
                        wavelength_m: float, n: ArrayLike = 0) -> np.ndarray:
    """Velocity candidates of Eq. 1, ``d (u1 - u2) / (2 dt) + n lambda / (2 dt)``, m/s.

    Parameters
    ----------
    u1, u2 : array_like
        Apparent direction sines of the first and second measurement phase.
    spacing_m : float
        Element spacing ``d`` (the greatest common divisor of the spacings), m.
    delta_t_s : float
        ``dt = T2 - T1``, s (non-zero).
    wavelength_m : float
        Wavelength, m.
    n : array_like of int, optional
        Candidate indices (broadcast against ``u1 - u2``). Default 0.
    """
    diff = np.asarray(u1, dtype=np.float64) - np.asarray(u2, dtype=np.float64)
    return spacing_m * diff / (2.0 * delta_t_s) + np.asarray(n) * wavelength_m / (2.0 * delta_t_s)


def select_velocity(u1: ArrayLike, u2: ArrayLike, *, spacing_m: float, delta_t_s: float, wavelength_m: float,
                    v_min_mps: float, v_max_mps: float) -> np.ndarray:
    """The candidate of Eq. 1 inside ``[v_min, v_max]`` (claims 3, 11).

    With ``dt < lambda / (2 |v_max - v_min|)`` (Eq. 9) there is at most one. Where there is
    none (noise at the edge of the interval) the candidate closest to the interval is
    returned.
    """
    period = wavelength_m / (2.0 * delta_t_s)
    v0 = velocity_candidates(u1, u2, spacing_m=spacing_m, delta_t_s=delta_t_s, wavelength_m=wavelength_m)
    centre = 0.5 * (v_min_mps + v_max_mps)
    return v0 + np.rint((centre - v0) / period) * period  # rint: np.round's rounding, a ufunc


def true_azimuth_candidates(u1: ArrayLike, velocity_mps: ArrayLike, *, interval_s: float, spacing_m: float,
                            wavelength_m: float, n: ArrayLike = 0) -> np.ndarray:
    """Candidates of ``sin(theta)`` of Eq. 12: ``u1 + 2 V T1 / d + n lambda / d``."""
    u1 = np.asarray(u1, dtype=np.float64)
    v = np.asarray(velocity_mps, dtype=np.float64)
    return u1 + 2.0 * v * interval_s / spacing_m + np.asarray(n) * wavelength_m / spacing_m


def select_true_azimuth(u1: ArrayLike, velocity_mps: ArrayLike, *, interval_s: float, spacing_m: float,
                        wavelength_m: float, azimuth_min_deg: float, azimuth_max_deg: float) -> np.ndarray:
    """True azimuth, degrees: the candidate of Eq. 12 inside ``[theta_min, theta_max]``.

    With ``d < lambda / |sin theta_max - sin theta_min|`` (Eq. 14) there is at most one;
    where there is none the one closest to the interval's centre (in sine) is taken.
    """
    period = wavelength_m / spacing_m
    s0 = true_azimuth_candidates(u1, velocity_mps, interval_s=interval_s, spacing_m=spacing_m,
                                 wavelength_m=wavelength_m)
    lo, hi = math.sin(math.radians(azimuth_min_deg)), math.sin(math.radians(azimuth_max_deg))
    s = s0 + np.rint((0.5 * (lo + hi) - s0) / period) * period
    return np.degrees(np.arcsin(np.minimum(np.maximum(s, -1.0), 1.0)))  # clip, without its wrappers


def virtual_to_real_sine(u_virtual: ArrayLike, *, spacing_m: float, virtual_spacing_m: float) -> np.ndarray:
    """Expression B: ``sin(theta) = (d' / d) sin(theta')`` (claims 9, 15).

    The result is the apparent sine seen by the real array; it may exceed 1 in magnitude,
    which is why the spectrum is computed with the virtual spacing ``d'`` in the first place.
    """
    return np.asarray(u_virtual, dtype=np.float64) * (virtual_spacing_m / spacing_m)


def pair_peaks(u1: ArrayLike, level1: ArrayLike, width1: ArrayLike, u2: ArrayLike, level2: ArrayLike,
               width2: ArrayLike, *, spacing_m: float, delta_t_s: float, wavelength_m: float, v_min_mps: float,
               v_max_mps: float, shape_weight_db: float = 6.0, ambiguity_db: float | None = None):
    """Pair the peaks of the two phases' spectra (5th embodiment, FIG. 13, Eq. 18).

    One target gives peaks of about the same level and shape in both phases, so the pairs
    minimise ``sum |L1 - L2| (dB) + shape_weight_db |W1 - W2| / mean(W)`` (one-to-one,
    :func:`scipy.optimize.linear_sum_assignment`). A pair is admissible only if its
    ``sin theta2`` lies in Eq. 18's window ``sin theta1 - 2 dt [v_max, v_min] / d`` (modulo
    ``lambda / d``), i.e. one of its Eq. 1 candidates is inside ``[v_min, v_max]``.

    Parameters
    ----------
    u1, level1, width1 : array_like, shape (P1,)
        Phase-1 peaks: apparent sines, levels (linear power), widths (any unit).
    u2, level2, width2 : array_like, shape (P2,)
        Phase-2 peaks.
    spacing_m, delta_t_s, wavelength_m, v_min_mps, v_max_mps :
        As for :func:`select_velocity`.
    shape_weight_db : float, optional
        Cost, in dB of level mismatch, of a 100 % width mismatch. Default 6.
    ambiguity_db : float, optional
        If given, also return whether the pairing is ambiguous: some phase-1 peak has two
        or more admissible partners whose costs are within ``ambiguity_db`` of each other
        (level and shape cannot tell them apart; a shorter ``dt`` narrows Eq. 18's window).

    Returns
    -------
    list of (i, j)
        Index pairs, phase-1 strongest first; with ``ambiguity_db``, ``(pairs, ambiguous)``.
    """
    if len(u1) == 1 and len(u2) == 1:  # the common case: nothing to assign, scalar arithmetic
        ok = _admissible(float(u1[0]), float(u2[0]), spacing_m, delta_t_s, wavelength_m, v_min_mps, v_max_mps)
        ok &= all(math.isfinite(float(x[0])) for x in (level1, level2, width1, width2))
        pairs = [(0, 0)] if ok else []
        return pairs if ambiguity_db is None else (pairs, False)
    u1, l1, w1 = (np.asarray(a, dtype=np.float64) for a in (u1, level1, width1))
    u2, l2, w2 = (np.asarray(a, dtype=np.float64) for a in (u2, level2, width2))
    if u1.size == 0 or u2.size == 0:
        return []
    db1, db2 = 10 * np.log10(np.maximum(l1, 1e-300)), 10 * np.log10(np.maximum(l2, 1e-300))
    cost = np.abs(db1[:, None] - db2[None, :])
    cost += shape_weight_db * np.abs(w1[:, None] - w2[None, :]) / (0.5 * (w1[:, None] + w2[None, :]) + 1e-300)
    v = select_velocity(u1[:, None], u2[None, :], spacing_m=spacing_m, delta_t_s=delta_t_s,
                        wavelength_m=wavelength_m, v_min_mps=v_min_mps, v_max_mps=v_max_mps)
    span = v_max_mps - v_min_mps
    ok = (v >= v_min_mps - 0.05 * span) & (v <= v_max_mps + 0.05 * span)  # Eq. 18, a little slack for noise
    ok &= np.isfinite(cost)
    from scipy.optimize import linear_sum_assignment

    big = 1e6
    rows, cols = linear_sum_assignment(np.where(ok & np.isfinite(cost), cost, big))
    pairs = sorted([(int(i), int(j)) for i, j in zip(rows, cols) if ok[i, j]], key=lambda ij: -l1[ij[0]])
    if ambiguity_db is None:
        return pairs
    ambiguous = False
    for i in range(u1.size):
        c = np.sort(cost[i][ok[i]])
        ambiguous |= bool(c.size >= 2 and c[1] - c[0] < ambiguity_db)
    return pairs, ambiguous


def _admissible(u1: float, u2: float, spacing_m: float, delta_t_s: float, wavelength_m: float,
                v_min_mps: float, v_max_mps: float) -> bool:
    """:func:`pair_peaks`' window test of one pair in scalar arithmetic (as :func:`select_velocity`)."""
    period = wavelength_m / (2.0 * delta_t_s)
    v0 = spacing_m * (u1 - u2) / (2.0 * delta_t_s)
    v = v0 + round((0.5 * (v_min_mps + v_max_mps) - v0) / period) * period
    span = v_max_mps - v_min_mps
    return v_min_mps - 0.05 * span <= v <= v_max_mps + 0.05 * span


def two_source_fit(cov: np.ndarray, u_grid: ArrayLike, *, positions_m: ArrayLike, wavelength_m: float,
                   min_separation: float, zooms: int = 3, points: int = 9) -> tuple[np.ndarray, np.ndarray]:
    """Directions and powers of two plane waves from a covariance (deterministic ML).

    Maximises ``tr(P_A R)`` over pairs ``A = [a(u), a(v)]`` (``P_A`` the projection on
    their span): with ``r_uv = a_u^H R a_v`` and ``g_uv = a_u^H a_v``,

        tr(P_A R) = (M (r_uu + r_vv) - 2 Re(g_uv r_vu)) / (M^2 - |g_uv|^2)

    first on the grid ``u_grid`` (pairs at least ``min_separation`` apart), then by
    ``zooms`` local grids of ``points`` per axis, each ``(points - 1) / 2`` times finer.
    Works for coherent sources too (no covariance rank assumption).

    Returns
    -------
    (u, power) : numpy.ndarray, shape (2,) each
        Sines (``u[0] < u[1]``) and least-squares powers of the two waves.
    """
    x = np.asarray(positions_m, dtype=np.float64)
    m = x.size

    def score(ua: np.ndarray, ub: np.ndarray) -> np.ndarray:
        a, b = mode_vectors(ua, x, wavelength_m), mode_vectors(ub, x, wavelength_m)
        raa = np.einsum("ui,ij,uj->u", a.conj(), cov, a).real
        rbb = np.einsum("ui,ij,uj->u", b.conj(), cov, b).real
        rba = b.conj() @ cov @ a.T  # (len ub, len ua): a_v^H R a_u
        g = a.conj() @ b.T  # (len ua, len ub)
        num = m * (raa[:, None] + rbb[None, :]) - 2.0 * (g * rba.T).real
        den = np.maximum(m * m - np.abs(g) ** 2, 1e-9)
        out = num / den
        out[np.abs(ua[:, None] - ub[None, :]) < min_separation] = -np.inf
        return out

    grid = np.asarray(u_grid, dtype=np.float64)
    s = score(grid, grid)
    s[np.tril_indices(grid.size)] = -np.inf
    i, j = np.unravel_index(int(np.argmax(s)), s.shape)
    ua, ub = float(grid[i]), float(grid[j])
    h = float(grid[1] - grid[0])
    offsets = np.linspace(-1.0, 1.0, points)
    for _ in range(zooms):
        ga, gb = ua + h * offsets, ub + h * offsets
        s = score(ga, gb)
        i, j = np.unravel_index(int(np.argmax(s)), s.shape)
        ua, ub = float(ga[i]), float(gb[j])
        h = 2.0 * h / (points - 1)
    pair = mode_vectors([ua, ub], x, wavelength_m).T  # (M, 2)
    pinv = np.linalg.pinv(pair)
    power = np.einsum("ij,jk,ik->i", pinv, cov, pinv.conj()).real
    return np.array([ua, ub]), power
