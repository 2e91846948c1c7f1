"""The modulator's VCO: a DAC code drives a nonlinear V-f curve through a 2nd-order lag.

Static curve (``ideal=False``), with ``u = code / (2**dac_bits - 1)`` in ``[0, 1]`` and
``n = nonlinearity``::

    f_static(code) = f_min + (f_max - f_min) * (u + 4 n u (1 - u))

monotonic for ``0 <= n < 1/4`` (slope ``1 + 4 n (1 - 2 u) > 0``), concave like a varactor
tuned VCO, and ``n`` is the largest departure from the straight line as a fraction of the
span (at mid-code). ``ideal=True`` makes it the straight line.

Dynamics: the commanded frequency ``F(t)`` (the static curve of the code held by the DAC)
steps at every tick start; the actual frequency follows

    f'' + 2 zeta omega_n f' + omega_n**2 f = omega_n**2 F,        0 < zeta < 1,

so within a tick ``f(t) = F + Re(c exp(p t))`` with ``p = -zeta omega_n + j omega_d``,
``omega_d = omega_n sqrt(1 - zeta**2)``; a step of ``dF`` changes the complex state by
``-dF (1 - j zeta omega_n / omega_d)``. ``ideal=True`` follows ``F`` instantly. The
derivation, the per-tick integral and the counter model are in ``docs/simulation.md``.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter

from mocks.rf.errors import RfModelError
from mocks.rf.trajectory import VcoTrajectory

#: Default history the VCO keeps before a frame: covers round trips up to ~15 km.
DEFAULT_KEEP_S = 1.0e-4


class VcoModel:
    """VCO driven by a DAC: static V-f curve + second-order step response.

    Parameters
    ----------
    dac_bits : int
        DAC resolution; codes run from 0 to ``2**dac_bits - 1`` (1..16).
    f_min_hz, f_max_hz : float
        Static frequency at code 0 and at full-scale code, Hz (``f_min < f_max``).
    nonlinearity : float
        Peak departure of the static curve from the straight line, fraction of the span,
        in ``[0, 0.25)`` (monotonicity limit). Ignored when ``ideal``.
    natural_freq_hz : float
        Natural frequency ``omega_n / (2 pi)`` of the step response, Hz.
    damping : float
        Damping ratio ``zeta`` in ``(0, 1)`` (underdamped: overshoot and ringing).
    ideal : bool
        Linear V-f curve and instantaneous steps.
    counter_prescaler : int
        Division ratio ``N`` ahead of the modulator's frequency counter (see
        :meth:`counter_reading`).
    """

    def __init__(self, *, dac_bits: int = 16, f_min_hz: float = 76.0e9,
                 f_max_hz: float = 77.0e9, nonlinearity: float = 0.12,
                 natural_freq_hz: float = 3.0e6, damping: float = 0.45,
                 ideal: bool = False, counter_prescaler: int = 4096) -> None:
        if not (isinstance(dac_bits, int) and 1 <= dac_bits <= 16):
            raise RfModelError(f"VcoModel dac_bits={dac_bits!r} must be an int in 1..16")
        if not (math.isfinite(f_min_hz) and math.isfinite(f_max_hz)
                and 0.0 < f_min_hz < f_max_hz):
            raise RfModelError(
                f"VcoModel needs 0 < f_min_hz < f_max_hz, got f_min_hz={f_min_hz!r}, "
                f"f_max_hz={f_max_hz!r}")
        if not 0.0 <= nonlinearity < 0.25:
            raise RfModelError(
                f"VcoModel nonlinearity={nonlinearity!r} must lie in [0, 0.25) to keep the "
                f"V-f curve monotonic")
        if not (math.isfinite(natural_freq_hz) and natural_freq_hz > 0.0):
            raise RfModelError(f"VcoModel natural_freq_hz={natural_freq_hz!r} must be > 0 Hz")
        if not 0.0 < damping < 1.0:
            raise RfModelError(
                f"VcoModel damping={damping!r} must lie in (0, 1) (underdamped response)")
        if not (isinstance(counter_prescaler, int) and counter_prescaler >= 1):
            raise RfModelError(
                f"VcoModel counter_prescaler={counter_prescaler!r} must be an int >= 1")
        self.dac_bits = dac_bits
        self.f_min_hz = float(f_min_hz)
        self.f_max_hz = float(f_max_hz)
        self.nonlinearity = 0.0 if ideal else float(nonlinearity)
        self.natural_freq_hz = float(natural_freq_hz)
        self.damping = float(damping)
        self.ideal = bool(ideal)
        self.counter_prescaler = counter_prescaler
        omega_n = 2.0 * math.pi * self.natural_freq_hz
        self._sigma = self.damping * omega_n
        self._omega_d = omega_n * math.sqrt(1.0 - self.damping ** 2)

    def __repr__(self) -> str:
        return (f"VcoModel(dac_bits={self.dac_bits}, f_min_hz={self.f_min_hz!r}, "
                f"f_max_hz={self.f_max_hz!r}, nonlinearity={self.nonlinearity!r}, "
                f"natural_freq_hz={self.natural_freq_hz!r}, damping={self.damping!r}, "
                f"ideal={self.ideal!r}, counter_prescaler={self.counter_prescaler})")

    # -- static curve -----------------------------------------------------------------
    @property
    def max_code(self) -> int:
        """Largest DAC code, ``2**dac_bits - 1``."""
        return (1 << self.dac_bits) - 1

    @property
    def f_ref_hz(self) -> float:
        """Centre of the band; reference of the phase-deviation integral, Hz."""
        return 0.5 * (self.f_min_hz + self.f_max_hz)

    def _check_codes(self, code: np.ndarray, where: str) -> np.ndarray:
        c = np.asarray(code)
        if c.size and (not np.all(np.isfinite(c)) or c.min() < 0 or c.max() > self.max_code):
            bad = c[(~np.isfinite(c)) | (c < 0) | (c > self.max_code)].flat[0]
            raise RfModelError(
                f"{where}: DAC code {bad.item()!r} outside 0..{self.max_code} "
                f"(dac_bits={self.dac_bits})")
        return c.astype(np.float64)

    def static_frequency(self, code: np.ndarray | int | float) -> np.ndarray | float:
        """Settled VCO frequency for a held DAC code, Hz (monotonic increasing in code).

        Parameters
        ----------
        code : int or array_like
            DAC code(s) in ``0..2**dac_bits - 1`` (fractional codes are accepted: the curve
            is evaluated at that point).

        Returns
        -------
        float or ndarray
            Same shape as ``code``.
        """
        u = self._check_codes(code, "VcoModel.static_frequency") / self.max_code
        f = self.f_min_hz + (self.f_max_hz - self.f_min_hz) * (
            u + 4.0 * self.nonlinearity * u * (1.0 - u))
        return float(f) if np.ndim(f) == 0 else f

    def code_for_frequency(self, f_hz: np.ndarray | float) -> np.ndarray | float:
        """Inverse of :meth:`static_frequency`: the (unrounded) code giving ``f_hz``.

        This is the model's ground truth, for tests and for building reference tables;
        the host must learn the curve through the frequency counter instead.
        """
        f = np.asarray(f_hz, dtype=np.float64)
        if f.size and (f.min() < self.f_min_hz or f.max() > self.f_max_hz):
            raise RfModelError(
                f"VcoModel.code_for_frequency: {f_hz!r} Hz outside "
                f"[{self.f_min_hz!r}, {self.f_max_hz!r}] Hz")
        y = (f - self.f_min_hz) / (self.f_max_hz - self.f_min_hz)
        n4 = 4.0 * self.nonlinearity
        if n4 == 0.0:
            u = y
        else:  # smaller root of n4 u^2 - (1 + n4) u + y = 0, written to avoid cancellation
            u = 2.0 * y / ((1.0 + n4) + np.sqrt((1.0 + n4) ** 2 - 4.0 * n4 * y))
        code = u * self.max_code
        return float(code) if np.ndim(code) == 0 else code

    # -- dynamics ---------------------------------------------------------------------
    @property
    def pole(self) -> complex | None:
        """``p = -zeta omega_n + j omega_d`` in 1/s, or ``None`` when ideal."""
        return None if self.ideal else complex(-self._sigma, self._omega_d)

    @property
    def step_coupling(self) -> complex:
        """``kappa = 1 - j zeta omega_n / omega_d``: state change per Hz of commanded step is ``-kappa``."""
        return complex(1.0, -self._sigma / self._omega_d)

    def step_envelope(self, t_s: np.ndarray | float) -> np.ndarray | float:
        """Bound on ``|f - F| / |dF|`` a time ``t_s`` after a step from rest.

        ``exp(-zeta omega_n t) / sqrt(1 - zeta**2)``; zero for an ideal VCO.
        """
        t = np.asarray(t_s, dtype=np.float64)
        if self.ideal:
            return 0.0 * t
        return np.exp(-self._sigma * t) / math.sqrt(1.0 - self.damping ** 2)

    def settling_time_s(self, rel_tol: float = 1e-3) -> float:
        """Time after a step from rest until the envelope is below ``rel_tol`` of the step.

        A reception gate delay at least this long sees the static frequency within
        ``rel_tol * |dF|`` (for a step from a settled state).
        """
        if not 0.0 < rel_tol < 1.0:
            raise RfModelError(f"settling_time_s rel_tol={rel_tol!r} must lie in (0, 1)")
        if self.ideal:
            return 0.0
        return max(0.0, math.log(1.0 / (rel_tol * math.sqrt(1.0 - self.damping ** 2)))
                   / self._sigma)

    def play(self, codes: np.ndarray, tick_period_s: float, *,
             history: VcoTrajectory | None = None, gap_s: float = 0.0,
             keep_s: float = DEFAULT_KEEP_S) -> VcoTrajectory:
        """Frequency trajectory when ``codes[i]`` is applied at local time ``i * tick_period_s``.

        Parameters
        ----------
        codes : array_like of int, shape (n_ticks,)
            DAC code played at each tick start.
        tick_period_s : float
            Tick period, s.
        history : VcoTrajectory, optional
            What the VCO did before, re-based so that 0 is the end of the previous run
            (as returned by :meth:`VcoTrajectory.history`). Its last code is held during
            the gap. ``None``: the VCO sat settled at ``codes[0]`` forever.
        gap_s : float
            Time from the end of ``history`` to the first tick, s (>= 0).
        keep_s : float
            How far before the first tick the trajectory must reach (longest delay), s.

        Returns
        -------
        VcoTrajectory
            Local time 0 = first tick; covers ``[-keep_s, inf)``.
        """
        f_cmd = np.atleast_1d(self.static_frequency(np.asarray(codes)))
        if f_cmd.ndim != 1 or f_cmd.size == 0:
            raise RfModelError(f"VcoModel.play: codes must be a non-empty 1-D array, "
                               f"got shape {np.shape(codes)}")
        if not tick_period_s > 0.0:
            raise RfModelError(f"VcoModel.play: tick_period_s={tick_period_s!r} must be > 0 s")
        if not gap_s >= 0.0:
            raise RfModelError(f"VcoModel.play: gap_s={gap_s!r} must be >= 0 s")
        if history is None:
            h_start = np.array([-keep_s])
            h_f = f_cmd[:1].copy()
            h_c = np.zeros(1, dtype=np.complex128)
        else:
            shifted = VcoTrajectory.from_segments(history.start_s - gap_s, history.f_cmd_hz,
                                                  history.state, history.pole, self.f_ref_hz)
            # Keep what a delay of keep_s can reach; a long gap advances the held segment.
            h_start, h_f, h_c = shifted.segments_from(max(-keep_s, float(shifted.start_s[0])))
        ticks = np.arange(f_cmd.size, dtype=np.float64) * tick_period_s
        pole = self.pole
        if pole is None:
            c = np.zeros(f_cmd.size, dtype=np.complex128)
        else:
            c_before = complex(h_c[-1] * np.exp(pole * (0.0 - h_start[-1])))
            steps = np.diff(f_cmd, prepend=h_f[-1])
            # c_i = lam c_{i-1} - kappa dF_i: a first-order complex IIR over the ticks.
            lam = complex(np.exp(pole * tick_period_s))
            c, _ = lfilter([1.0], [1.0, -lam], -self.step_coupling * steps,
                           zi=np.array([c_before]))
        return VcoTrajectory.from_segments(
            np.concatenate((h_start, ticks)), np.concatenate((h_f, f_cmd)),
            np.concatenate((h_c, c)), pole, self.f_ref_hz)

    # -- frequency counter ------------------------------------------------------------
    def counter_reading(self, code: int, gate_time_s: float,
                        rng: np.random.Generator) -> float:
        """What the modulator board's frequency counter reads with ``code`` held (settled).

        The VCO output is divided by ``N = counter_prescaler`` and a counter counts the
        divided edges during a gate of ``gate_time_s`` that opens at a random phase of the
        divided signal. The count is ``floor(f T / N + phi)``, ``phi ~ U[0, 1)``, and the
        reading ``count * N / T``. So the reading is a multiple of ``N / T``, lies within
        ``N / T`` of the true static frequency (+-1 count), and is unbiased. The counter's
        timebase is taken as exact.

        Parameters
        ----------
        code : int
            Held DAC code.
        gate_time_s : float
            Counter gate time ``T``, s.
        rng : numpy.random.Generator
            Source of the gate phase.

        Returns
        -------
        float
            Reading, Hz.
        """
        if not (math.isfinite(gate_time_s) and gate_time_s > 0.0):
            raise RfModelError(
                f"VcoModel.counter_reading: gate_time_s={gate_time_s!r} must be > 0 s")
        f = float(self.static_frequency(code))
        cycles = f * gate_time_s / self.counter_prescaler
        count = math.floor(cycles + float(rng.random()))
        return count * self.counter_prescaler / gate_time_s
