"""Piecewise closed-form frequency trajectory of a VCO.

The trajectory is a list of segments. Segment ``k`` starts at ``start_s[k]`` and lasts
until the next one starts (the last is open-ended). In it the commanded frequency is
``F_k`` and the actual frequency is

    f(t) = F_k + Re(c_k exp(p (t - start_s[k])))

with ``p = -sigma + j omega_d`` the VCO's pole and ``c_k`` the complex deviation state at
the segment start (see ``docs/simulation.md``). An ideal VCO has ``p = None`` and all
``c_k = 0``. Times are *local* (origin chosen by the caller, e.g. the frame's first tick),
which keeps them small so nothing loses precision at 77 GHz.

Phase is handled as the integral of the deviation from a reference frequency ``f_ref``,

    I(t) = integral_0^t (f(u) - f_ref) du        (cycles),

kept in closed form per segment; the beat phase over ``[t - tau, t]`` is then
``f_ref tau + I(t) - I(t - tau)`` and no 77 GHz * seconds product is ever formed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mocks.rf.errors import RfModelError


def _expm1_over_p(pole: complex, dt: np.ndarray) -> np.ndarray:
    """``(exp(p dt) - 1) / p``: the integral of ``exp(p u)`` over ``[0, dt]``."""
    return np.expm1(pole * dt) / pole


#: Segments shorter than this are rounding artefacts of re-basing, not ticks.
_SLIVER_S = 1e-12


@dataclass(frozen=True, eq=False)
class VcoTrajectory:
    """Frequency trajectory of a VCO as closed-form segments (see module docstring).

    Build it with :meth:`from_segments` (or :meth:`mocks.rf.vco.VcoModel.play`), which
    also computes ``cum_cycles``. Query times must not precede ``start_s[0]``.

    Attributes
    ----------
    start_s : ndarray of float64, shape (K,)
        Segment start times (local), strictly increasing, ``start_s[0] <= 0``.
    f_cmd_hz : ndarray of float64, shape (K,)
        Commanded (static-curve) frequency held during each segment, Hz.
    state : ndarray of complex128, shape (K,)
        Deviation state ``c_k`` at each segment start, after the step, Hz.
    pole : complex or None
        ``p = -sigma + j omega_d`` in 1/s; ``None`` for an ideal (instantaneous) VCO.
    f_ref_hz : float
        Reference frequency of the deviation integral, Hz.
    cum_cycles : ndarray of float64, shape (K,)
        ``I(start_s[k])``, cycles, with ``I(0) = 0``.
    """

    start_s: np.ndarray
    f_cmd_hz: np.ndarray
    state: np.ndarray
    pole: complex | None
    f_ref_hz: float
    cum_cycles: np.ndarray

    @classmethod
    def from_segments(cls, start_s: np.ndarray, f_cmd_hz: np.ndarray, state: np.ndarray,
                      pole: complex | None, f_ref_hz: float) -> VcoTrajectory:
        """Assemble a trajectory and integrate it segment by segment.

        Parameters
        ----------
        start_s, f_cmd_hz, state : array_like, shape (K,)
            Segment starts (s, strictly increasing, first <= 0), commanded frequencies (Hz)
            and deviation states (Hz, complex).
        pole : complex or None
            VCO pole, 1/s; ``None`` for an ideal VCO (states must then be zero).
        f_ref_hz : float
            Reference frequency for the deviation integral, Hz.
        """
        start = np.asarray(start_s, dtype=np.float64)
        f_cmd = np.asarray(f_cmd_hz, dtype=np.float64)
        c = np.asarray(state, dtype=np.complex128)
        if not (start.ndim == 1 and start.shape == f_cmd.shape == c.shape and start.size):
            raise RfModelError(
                f"trajectory arrays must be 1-D of one non-zero length, got start_s "
                f"{start.shape}, f_cmd_hz {f_cmd.shape}, state {c.shape}")
        if np.any(np.diff(start) <= 0.0):
            raise RfModelError("trajectory start_s must be strictly increasing")
        if start[0] > 0.0:
            raise RfModelError(f"trajectory start_s[0]={start[0]!r} must be <= 0 (the origin)")
        if pole is None and np.any(c != 0):
            raise RfModelError("an ideal trajectory (pole=None) must have zero deviation states")
        # Integral of each closed segment; cumulative sum gives I at every start.
        dur = np.diff(start)
        seg = (f_cmd[:-1] - f_ref_hz) * dur
        if pole is not None:
            seg = seg + (c[:-1] * _expm1_over_p(pole, dur)).real
        cum = np.concatenate(([0.0], np.cumsum(seg)))
        probe = cls(start, f_cmd, c, pole, float(f_ref_hz), cum)
        cum = cum - probe.integral_cycles(np.zeros(1))[0]  # move the origin of I to t = 0
        for arr in (start, f_cmd, c, cum):
            arr.setflags(write=False)
        return cls(start, f_cmd, c, pole, float(f_ref_hz), cum)

    # -- evaluation -------------------------------------------------------------------
    def _locate(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Segment index of each time and the time since that segment started."""
        t = np.asarray(t_s, dtype=np.float64)
        if t.size and float(np.min(t)) < self.start_s[0]:
            raise RfModelError(
                f"trajectory queried at t={float(np.min(t))!r} s, before its first segment "
                f"at {self.start_s[0]!r} s (delay longer than the kept VCO history?)")
        k = np.searchsorted(self.start_s, t, side="right") - 1
        return k, t - self.start_s[k]

    def frequency(self, t_s: np.ndarray) -> np.ndarray:
        """Actual VCO frequency at local times ``t_s``, Hz."""
        k, dt = self._locate(t_s)
        f = self.f_cmd_hz[k].copy()
        if self.pole is not None:
            f += (self.state[k] * np.exp(self.pole * dt)).real
        return f

    def integral_cycles(self, t_s: np.ndarray) -> np.ndarray:
        """``I(t) = integral_0^t (f(u) - f_ref) du`` at local times ``t_s``, cycles."""
        k, dt = self._locate(t_s)
        out = self.cum_cycles[k] + (self.f_cmd_hz[k] - self.f_ref_hz) * dt
        if self.pole is not None:
            out += (self.state[k] * _expm1_over_p(self.pole, dt)).real
        return out

    def beat_cycles(self, t_s: np.ndarray, tau_s: np.ndarray, *,
                    integral_at_t: np.ndarray | None = None) -> np.ndarray:
        """``integral_{t - tau}^{t} f(u) du`` in cycles, modulo an integer.

        Parameters
        ----------
        t_s : ndarray
            Local sample times, s.
        tau_s : ndarray
            Delays, s (broadcast against ``t_s``); the window may span any number of
            earlier segments, back to ``start_s[0]``.
        integral_at_t : ndarray, optional
            ``integral_cycles(t_s)`` if the caller already has it (shared by targets).
        """
        t = np.asarray(t_s, dtype=np.float64)
        tau = np.asarray(tau_s, dtype=np.float64)
        i_t = self.integral_cycles(t) if integral_at_t is None else integral_at_t
        # f_ref * tau is ~1e5 cycles: drop whole cycles before adding the small part.
        return np.mod(self.f_ref_hz * tau, 1.0) + (i_t - self.integral_cycles(t - tau))

    def state_at(self, t_s: float) -> tuple[float, complex]:
        """Commanded frequency (Hz) and deviation state (Hz, complex) at local time ``t_s``."""
        k, dt = self._locate(np.array([t_s]))
        c = complex(self.state[k[0]])
        if self.pole is not None:
            c *= complex(np.exp(self.pole * dt[0]))
        return float(self.f_cmd_hz[k[0]]), c

    # -- re-basing --------------------------------------------------------------------
    def segments_from(self, t_from_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Segments covering ``[t_from_s, inf)``, the first one advanced to ``t_from_s``.

        Returns ``(start_s, f_cmd_hz, state)`` in this trajectory's local time.
        """
        k0 = int(self._locate(np.array([t_from_s]))[0][0])
        start = self.start_s[k0:].copy()
        f_cmd = self.f_cmd_hz[k0:].copy()
        c = self.state[k0:].copy()
        _, c[0] = self.state_at(t_from_s)
        start[0] = t_from_s
        return start, f_cmd, c

    def history(self, t_end_s: float, keep_s: float) -> VcoTrajectory:
        """The last ``keep_s`` seconds before ``t_end_s``, re-based so ``t_end_s`` is 0.

        Segments starting at or after ``t_end_s`` are dropped; the last kept segment
        stays open-ended (the VCO holds its last code until told otherwise).
        """
        start, f_cmd, c = self.segments_from(t_end_s - keep_s)
        keep = start < t_end_s
        keep[0] = True
        if start.size > 1 and keep[1] and start[1] - start[0] < _SLIVER_S:
            # Rounding of t_end_s - keep_s can leave a first segment ~1e-17 s long; shifted
            # by a later gap its start would merge with the next one. The next segment
            # starts (and holds its own state) within that sliver, so it alone is kept.
            keep[0] = False
        return VcoTrajectory.from_segments(start[keep] - t_end_s, f_cmd[keep], c[keep],
                                           self.pole, self.f_ref_hz)
