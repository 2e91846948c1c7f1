"""Cramér-Rao bound of the ``two_phase`` measurement for several point targets at once.

docs/methods.md, "The bound of two targets at about one range". The model is the one of
the single-target bound ("Accuracy against the Cramer-Rao bound") written per sample of
the actual schedule (:meth:`TwoPhaseSwitched.tick_plan`) and summed over the targets:

    x_n = sum_i a_{i,g(n)} exp(j psi_i,n) + w_n,     w_n ~ CN(0, sigma^2)
    psi_i,n = omega_{i,r(n)} idx_n - (2 pi / lambda) x_{e(n)} sin(theta_i) + (4 pi / lambda) V_i tau_n

for every gated sample ``n``: ``g(n)`` its snapshot (switching phase, ramp direction,
cycle: the samples the estimator treats as one array snapshot), ``r(n)`` its ramp
direction, ``idx_n`` its index in the ramp, ``e(n)`` its element (position ``x``) and
``tau_n`` the start of its ramp (s). Unknown per target ``i``: azimuth ``theta_i``, radial
velocity ``V_i``, one beat ``omega_{i,r}`` (rad per sample) per ramp direction and one
complex amplitude ``a_{i,g}`` per snapshot (range, Doppler and the phase advance from
cycle to cycle are in it; the method does not use them, nor the Doppler part of the
beats, so neither does the bound). The complex amplitudes are eliminated by projecting
the derivatives onto the complement of the targets' signals in each snapshot:

    J = (2 / sigma^2) sum_g Re[D_g^H (I - E_g (E_g^H E_g)^-1 E_g^H) D_g]

(``E_g``: the targets' signals in snapshot ``g``, one column each; ``D_g``: the
derivatives of the mean by the real parameters, ``j a exp(j psi) dpsi``). The window the
estimator applies does not enter: the bound is the data's.

The range is a function of the beats: ``omega_up = kappa (R + k V)`` and ``omega_down =
-kappa (R - k V)`` (``kappa = 4 pi B / (c N)``, ``k = f_c N t_tick / B``), so ``R =
(omega_up - omega_down) / (2 kappa)`` with both directions and ``omega_up / kappa - k V``
with up ramps only; its bound is that function's (``G J^-1 G^T``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from hil.constants import C

__all__ = ["SampleModel", "fisher", "multi_target_crb", "sample_model"]


@dataclass(frozen=True)
class SampleModel:
    """The schedule's gated samples grouped by snapshot, shape ``(snapshots, samples)``.

    ``x_m``: element position; ``tau_s``: ramp start; ``idx``: index in the ramp; ``ramp``:
    direction (+1 up, -1 down); ``directions``: the directions present, sorted.
    """

    x_m: np.ndarray
    tau_s: np.ndarray
    idx: np.ndarray
    ramp: np.ndarray
    directions: tuple[int, ...]
    wavelength_m: float
    kappa: float  # rad per sample per metre of beat
    k_mps: float  # metres of beat per m/s (the Doppler's range equivalent)


def sample_model(waveform, positions_m: ArrayLike, tick_s: float) -> SampleModel:
    """The samples of one frame of ``waveform`` (a ``two_phase`` waveform) for the bound.

    Parameters
    ----------
    waveform : hil.methods.two_phase.TwoPhaseSwitched
        The frame's waveform (its :meth:`tick_plan`).
    positions_m : array_like
        Element positions of the array, indexed by element number.
    tick_s : float
        Tick period.
    """
    plan = waveform.tick_plan()
    pos = np.asarray(positions_m, dtype=np.float64)
    ticks = np.flatnonzero(plan.gate)
    idx = plan.index_in_chirp[ticks]
    starts = ticks - idx  # the tick of the ramp's first sample
    phase, ramp, elem = plan.phase[ticks], plan.ramp[ticks], plan.element[ticks]
    # cycle: how many ramps of the pattern's first element of this (phase, direction) began so far
    first = waveform.active_elements[0]
    is_start = idx == 0
    cycle = np.zeros(ticks.size, dtype=np.int64)
    for key in set(zip(phase.tolist(), ramp.tolist())):
        sel = (phase == key[0]) & (ramp == key[1])
        new = is_start & sel & (elem == first)
        cycle[sel] = np.cumsum(new)[sel] - 1
    groups = np.stack([phase, ramp, cycle], axis=1)
    _, inv = np.unique(groups, axis=0, return_inverse=True)
    inv = inv.ravel()
    order = np.argsort(inv, kind="stable")
    n_groups = int(inv.max()) + 1
    if ticks.size % n_groups:
        raise ValueError(f"snapshots of unequal size ({ticks.size} samples in {n_groups} snapshots)")
    shape = (n_groups, ticks.size // n_groups)

    def grouped(a):
        return np.asarray(a)[order].reshape(shape)

    lam = waveform.wavelength_m
    n = waveform.samples_per_ramp
    f_c = waveform.f_start_hz + 0.5 * waveform.bandwidth_hz
    return SampleModel(x_m=grouped(pos[elem]), tau_s=grouped(starts * tick_s), idx=grouped(idx).astype(np.float64),
                       ramp=grouped(ramp), directions=tuple(sorted(set(ramp.tolist()))), wavelength_m=lam,
                       kappa=4 * np.pi * waveform.bandwidth_hz / (C * n),
                       k_mps=f_c * n * tick_s / waveform.bandwidth_hz)


def _signals(model: SampleModel, targets: np.ndarray, offsets: np.ndarray):
    """Mean signals ``(targets, G, S)`` at unit noise and their derivatives
    ``(targets, params, G, S)`` by (theta, V, omega per direction)."""
    r, v, az, amp = targets.T
    th = np.radians(az)
    lam, kap, k = model.wavelength_m, model.kappa, model.k_mps
    omega = {1: kap * (r + k * v), -1: -kap * (r - k * v)}
    dirs = model.directions
    om = np.zeros((len(targets),) + model.idx.shape)
    for d in dirs:
        om += np.where(model.ramp == d, omega[d][:, None, None], 0.0)
    psi = (om * model.idx - (2 * np.pi / lam) * model.x_m * np.sin(th)[:, None, None]
           + (4 * np.pi / lam) * v[:, None, None] * model.tau_s + ((4 * np.pi / lam) * r + offsets)[:, None, None])
    s = amp[:, None, None] * np.exp(1j * psi)
    grads = [-(2 * np.pi / lam) * model.x_m * np.cos(th)[:, None, None] * np.ones_like(psi),
             (4 * np.pi / lam) * model.tau_s * np.ones_like(psi)]
    grads += [np.where(model.ramp == d, model.idx, 0.0) * np.ones_like(psi) for d in dirs]
    ds = 1j * s[:, None] * np.stack(grads, axis=1)
    return s, ds


def fisher(model: SampleModel, targets: ArrayLike, offsets: ArrayLike | None = None) -> np.ndarray:
    """Fisher information on ``(theta_i, V_i, omega_{i,r}...)`` per target, in that order
    (target-major), the snapshot amplitudes eliminated; unit noise variance, ``targets``
    rows ``(range_m, velocity_mps, azimuth_deg, amplitude)`` (amplitude: ``sqrt`` of the
    per-sample SNR); ``offsets``: phases (rad) added to the targets' amplitudes."""
    t = np.atleast_2d(np.asarray(targets, dtype=np.float64))
    off = np.zeros(len(t)) if offsets is None else np.asarray(offsets, dtype=np.float64)
    s, ds = _signals(model, t, off)
    n_t, n_p = ds.shape[:2]
    e = np.moveaxis(s, 0, -1)  # (G, S, targets)
    d = np.moveaxis(ds.reshape(n_t * n_p, *ds.shape[2:]), 0, -1)  # (G, S, P)
    eh_e = np.einsum("gsi,gsk->gik", e.conj(), e)
    eh_d = np.einsum("gsi,gsp->gip", e.conj(), d)
    coef = np.linalg.solve(eh_e, eh_d)  # (G, targets, P)
    resid = d - np.einsum("gsi,gip->gsp", e, coef)
    return 2.0 * np.real(np.einsum("gsp,gsq->pq", d.conj(), resid))


def multi_target_crb(model: SampleModel, targets: ArrayLike, noise_var: float = 1.0, *,
                     phases: int = 0, offsets: np.ndarray | None = None) -> np.ndarray:
    """Cramér-Rao bounds (standard deviations) of every target's range, velocity and azimuth.

    Parameters
    ----------
    model : SampleModel
        From :func:`sample_model`.
    targets : array_like, shape (n_targets, 4)
        ``(range_m, velocity_mps, azimuth_deg, amplitude)`` of each target.
    noise_var : float, optional
        Complex noise power ``sigma^2`` (``2 noise_rms^2`` on the mock bench); per-sample SNR
        ``amplitude^2 / noise_var``.

    Returns
    -------
    ndarray, shape (n_targets, 3)
        ``(sigma_range_m, sigma_velocity_mps, sigma_azimuth_deg)`` per target; ``inf``
        where the Fisher matrix is singular (targets not separable by the model).
    """
    t = np.atleast_2d(np.asarray(targets, dtype=np.float64))
    if t.shape[1] != 4 or not np.all(t[:, 3] > 0):
        raise ValueError(f"targets must be rows (range, velocity, azimuth, amplitude > 0), got {t.tolist()}")
    if phases:
        k = np.arange(len(t))
        return np.max([multi_target_crb(model, t, noise_var, phases=0, offsets=2 * np.pi * k * q / phases)
                       for q in range(phases)], axis=0)
    j = fisher(model, t, offsets) / noise_var
    n_t, n_p = len(t), 2 + len(model.directions)
    # scale to unit diagonal before inverting: the parameters differ by orders of magnitude
    scale = np.sqrt(np.diag(j))
    jn = j / np.outer(scale, scale)
    if np.linalg.cond(jn) > 1e12:
        return np.full((n_t, 3), np.inf)
    cov = np.linalg.inv(jn) / np.outer(scale, scale)
    out = np.empty((n_t, 3))
    both = len(model.directions) == 2
    for i in range(n_t):
        b = i * n_p
        g = np.zeros(j.shape[0])  # range as a function of the beats (and V, up ramps only)
        if both:
            g[b + 2], g[b + 3] = -0.5 / model.kappa, 0.5 / model.kappa  # directions sorted (-1, +1)
        else:
            sign = float(model.directions[0])  # up: R = omega / kappa - k V; down: -omega / kappa + k V
            g[b + 2], g[b + 1] = sign / model.kappa, -sign * model.k_mps
        out[i] = (np.sqrt(g @ cov @ g), np.sqrt(cov[b + 1, b + 1]), np.degrees(np.sqrt(cov[b, b])))
    return out
