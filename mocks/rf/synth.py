"""The RF world: VCO + targets + array + noise + ADC -> the samples of one frame.

For every sampled tick the beat signal of each target is the exact phase difference of
the transmitted and the delayed signal (``docs/conventions.md``, I/Q convention),

    s(t) = A exp(j 2 pi integral_{t - tau}^{t} f(u) du),
    tau(t) = (2 R(t) - (x_tx + x_m) sin(theta)) / c,

with ``f`` the VCO's actual trajectory (:mod:`mocks.rf.vco`), ``x_m`` the element the RF
switch selects at that tick (``x_tx`` the TX element, switched too when the geometry has
``tx_positions_m``) and ``R(t) = R0 + v t`` at the sample instant. Thermal noise,
an optional IF low-pass (each tone times ``H`` at its instantaneous frequency,
:mod:`mocks.rf.iffilter`), an optional interferer, quantisation and clipping follow. The VCO state and the noise
stream carry over from frame to frame. Formulas: ``docs/simulation.md``.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mocks.rf.adc import ci16_to_complex, quantize_ci16_batch
from mocks.rf.beat import beat_batch
from mocks.rf.errors import RfModelError
from mocks.rf.iffilter import IfFilter
from mocks.rf.scene import SPEED_OF_LIGHT, ArrayGeometry, Interferer, PointTarget
from mocks.rf.plan import History, TablePlan
from mocks.rf.trajectory import VcoTrajectory
from mocks.rf.vco import VcoModel

#: Longest two-way delay simulated, s (~15 km); also the VCO history kept between frames.
MAX_DELAY_S = 1.0e-4
#: ADCs of at most this many bits get float32 sines and sums (error far below their LSB).
FAST_ADC_BITS = 12
#: Samples per pass of the batch arithmetic (larger batches are done in passes of this).
_BATCH_SAMPLES = 32768
#: Tick tables whose precomputation is kept (a bench may alternate a few schedules).
_PLANS_KEPT = 4


@dataclass(frozen=True, eq=False)
class TickTables:
    """What the three boards play on the shared tick during one frame.

    Attributes
    ----------
    tick_period_s : float
        One tick of the ADC sample clock, s.
    dac_code : ndarray of uint16, shape (n_ticks,)
        Modulator DAC code applied at each tick start.
    element : ndarray of uint8, shape (n_ticks,)
        Receive element selected by the RF switch during each tick.
    sample_mask : ndarray of bool, shape (n_ticks,)
        Reception gate: a sample is taken during this tick.
    gate_delay_s : float
        Sample instant after the tick start, ``0 <= gate_delay_s < tick_period_s``.
    """

    tick_period_s: float
    dac_code: np.ndarray
    element: np.ndarray
    sample_mask: np.ndarray
    gate_delay_s: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tick_period_s) and self.tick_period_s > 0.0):
            raise RfModelError(
                f"TickTables.tick_period_s={self.tick_period_s!r} must be > 0 s")
        if not 0.0 <= self.gate_delay_s < self.tick_period_s:
            raise RfModelError(
                f"TickTables.gate_delay_s={self.gate_delay_s!r} must lie in "
                f"[0, tick_period_s={self.tick_period_s!r}) s")
        n = np.shape(self.dac_code)
        if len(n) != 1 or n[0] == 0:
            raise RfModelError(f"TickTables.dac_code must be non-empty 1-D, got shape {n}")
        for name, dtype in (("dac_code", np.uint16), ("element", np.uint8),
                            ("sample_mask", np.bool_)):
            raw = np.asarray(getattr(self, name))
            if raw.shape != n:
                raise RfModelError(
                    f"TickTables.{name} has shape {raw.shape}, dac_code has {n}")
            # Already of the board's type: in range by construction (no scan needed).
            if dtype is not np.bool_ and raw.dtype != dtype and raw.size and (
                    raw.min() < 0 or raw.max() > np.iinfo(dtype).max
                    or not np.array_equal(raw, np.round(raw))):
                raise RfModelError(
                    f"TickTables.{name} values must be integers in 0..{np.iinfo(dtype).max}, "
                    f"got range {raw.min()!r}..{raw.max()!r}")
            arr = raw.astype(dtype)  # copy: the tables may not change under the world
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def n_ticks(self) -> int:
        """Number of ticks in the frame."""
        return int(self.dac_code.size)

    @property
    def duration_s(self) -> float:
        """Frame length, ``n_ticks * tick_period_s``, s."""
        return self.n_ticks * self.tick_period_s

    @property
    def sample_ticks(self) -> np.ndarray:
        """Indices of the ticks that take a sample, in sample order."""
        return np.flatnonzero(self.sample_mask)

    def sample_times_s(self) -> np.ndarray:
        """Sample instants relative to the frame's first tick, s."""
        return self.sample_ticks * self.tick_period_s + self.gate_delay_s


@dataclass
class FrameSamples:
    """The ADC output of one frame.

    Attributes
    ----------
    iq : ndarray of complex64, shape (n_samples,)
        Host view of the samples (``codes / 32768``): quantised, clipped, full scale = 1.
    codes : ndarray of int16, shape (n_samples, 2)
        I, Q wire codes (``ci16``, left-aligned).
    clipped : bool
        Whether any sample of the frame clipped.
    """

    iq: np.ndarray
    codes: np.ndarray
    clipped: bool


class RfWorld:
    """The simulated radar scene as seen by the ADC board.

    Parameters
    ----------
    targets : sequence of PointTarget
        Reflectors (may be empty: noise only).
    array : ArrayGeometry
        Element positions; ``TickTables.element`` indexes ``array.positions_m``.
    vco : VcoModel
        The modulator's VCO.
    noise_rms : float
        RMS of the thermal noise on each of I and Q separately, fraction of full scale
        (complex noise power ``2 * noise_rms**2``).
    adc_bits : int
        ADC resolution, 1..16.
    seed : int
        Seed of the noise (and any other randomness); the same seed and the same calls
        give bit-identical frames.
    interferer : Interferer, optional
        Extra signal added at the ADC input (e.g. :class:`~mocks.rf.scene.CwInterferer`).
    if_filter : IfFilter, optional
        The ADC board's anti-alias low-pass, applied to the target tones quasi-statically
        (None: no filter, the tones at full amplitude at any frequency).

    Notes
    -----
    Frames must be synthesised in time order. Between frames the modulator holds its last
    code and the VCO keeps evolving; before the first frame it sits settled at the first
    frame's first code. Frame ``k`` (counting frames from 0, one by one also within a
    batch) draws its noise from ``SeedSequence(seed, spawn_key=(k,))``.

    What a tick table fixes is computed once and kept for the last few tables seen
    (compared by content); :meth:`synthesize_frames` makes several frames per call. How,
    and the error bounds: ``docs/simulation.md``, "How it is computed fast".
    """

    def __init__(self, *, targets: Sequence[PointTarget], array: ArrayGeometry,
                 vco: VcoModel, noise_rms: float = 1e-3, adc_bits: int = 12, seed: int = 1,
                 interferer: Interferer | None = None, if_filter: IfFilter | None = None) -> None:
        self.targets = tuple(targets)
        for i, tgt in enumerate(self.targets):
            if not isinstance(tgt, PointTarget):
                raise RfModelError(f"RfWorld targets[{i}] is {type(tgt).__name__}, "
                                   f"not PointTarget")
        for i, tgt in enumerate(self.targets):
            if 2.0 * tgt.range_m / SPEED_OF_LIGHT > MAX_DELAY_S:
                raise RfModelError(
                    f"RfWorld targets[{i}] at {tgt.range_m!r} m has a two-way delay beyond the simulated "
                    f"{MAX_DELAY_S!r} s ({MAX_DELAY_S * SPEED_OF_LIGHT / 2:.0f} m)")
        if not (math.isfinite(noise_rms) and noise_rms >= 0.0):
            raise RfModelError(f"RfWorld noise_rms={noise_rms!r} must be >= 0 (full scale)")
        if not (isinstance(adc_bits, int) and 1 <= adc_bits <= 16):
            raise RfModelError(f"RfWorld adc_bits={adc_bits!r} must be an int in 1..16")
        if interferer is not None and not isinstance(interferer, Interferer):
            raise RfModelError(f"RfWorld interferer {interferer!r} has no baseband() method")
        if if_filter is not None and not isinstance(if_filter, IfFilter):
            raise RfModelError(f"RfWorld if_filter {if_filter!r} is not an IfFilter")
        self.if_filter = if_filter
        self.array = array
        self.vco = vco
        self.noise_rms = float(noise_rms)
        self.adc_bits = adc_bits
        self.seed = int(seed)
        self.interferer = interferer
        self._history: History | None = None
        self._plans: list[TablePlan] = []
        self._prev_end_s: float | None = None
        self._frame_index = 0
        #: Time at which the targets stand where ``targets`` puts them (range_m at t = epoch).
        self.scene_epoch_s = 0.0

    def restart_scene(self, t_s: float) -> None:
        """Put every target back at its configured range at time ``t_s``.

        The mock bench calls this when the ADC board is armed, so each acquisition session
        starts with the scene as configured (``t = 0`` at its first frame), while the VCO
        and the noise stream carry on as they physically would.
        """
        self.scene_epoch_s = float(t_s)

    @property
    def frames_synthesized(self) -> int:
        """How many frames this world has produced."""
        return self._frame_index

    def synthesize_frame(self, tables: TickTables, frame_t0_s: float) -> FrameSamples:
        """Play one frame and return what the ADC delivers.

        Parameters
        ----------
        tables : TickTables
            Per-tick DAC code, element and reception gate.
        frame_t0_s : float
            Absolute time of the frame's first tick, s (``t = 0`` is the first tick of
            frame 0); not earlier than the end of the previous frame.

        Returns
        -------
        FrameSamples
            One sample per tick with ``sample_mask`` set, in tick order.
        """
        return self.synthesize_frames(tables, [frame_t0_s])[0]

    def synthesize_frames(self, tables: TickTables,
                          frame_t0s_s: Sequence[float]) -> list[FrameSamples]:
        """Play consecutive frames with the same tick tables, vectorised over the batch.

        The result is identical (the ``ci16`` codes bit for bit) to calling
        :meth:`synthesize_frame` for each ``t0`` in order: the VCO state and the noise
        stream advance frame by frame as they would. The times are checked first; a bad
        one raises :class:`RfModelError` before any frame of the batch is made.

        Parameters
        ----------
        tables : TickTables
        frame_t0s_s : sequence of float
            Absolute start time of each frame, s, in time order, each not earlier than
            the end of the frame before it.

        Returns
        -------
        list of FrameSamples
            One per ``t0``; their arrays are views of one array per batch.
        """
        t0s = [float(t) for t in frame_t0s_s]
        if not t0s:
            return []
        plan = self._plan_for(tables)
        gaps = self._gaps(plan, t0s)
        chunk = max(1, _BATCH_SAMPLES // max(plan.idx.size, 1))
        if len(t0s) > chunk:  # keep the working arrays cache-sized; the times are checked
            return [fr for i in range(0, len(t0s), chunk)
                    for fr in self.synthesize_frames(tables, t0s[i:i + chunk])]
        hist = self._history
        states = []
        for gap in gaps:
            st = plan.frame_state(hist, gap, MAX_DELAY_S)
            states.append(st)
            hist = plan.history_after(st, MAX_DELAY_S)
        precise = self.adc_bits > FAST_ADC_BITS
        re, im = beat_batch(plan, self.targets, t0s, states, self.scene_epoch_s, MAX_DELAY_S,
                            precise, self.if_filter)
        if self.interferer is not None:
            for b, t0 in enumerate(t0s):
                tone = self.interferer.baseband(t0, plan.t_s)
                re[b] += tone.real
                im[b] += tone.imag
        noise = None
        if self.noise_rms > 0.0:
            # float64 draws (float32 ones are only ~10 % faster here and would change every
            # seeded realisation), held in the working precision.
            noise = np.empty(re.shape + (2,), re.dtype)
            for b in range(len(t0s)):
                rng = np.random.default_rng(np.random.SeedSequence(
                    self.seed, spawn_key=(self._frame_index + b,)))
                noise[b] = rng.standard_normal(noise.shape[1:])
        codes, clipped = quantize_ci16_batch(re, im, noise, self.noise_rms, self.adc_bits)
        iq = ci16_to_complex(codes)
        # Commit the state only once the batch is complete.
        self._history = hist
        self._prev_end_s = t0s[-1] + tables.duration_s
        self._frame_index += len(t0s)
        return [FrameSamples(iq=iq[b], codes=codes[b], clipped=bool(clipped[b]))
                for b in range(len(t0s))]

    def _plan_for(self, tables: TickTables) -> TablePlan:
        """The precomputation for these tables (checked against the VCO and the array once)."""
        for i, plan in enumerate(self._plans):
            if plan.same_as(tables):
                if i:
                    self._plans.insert(0, self._plans.pop(i))
                return plan
        if tables.dac_code.max() > self.vco.max_code:
            raise RfModelError(
                f"TickTables.dac_code {int(tables.dac_code.max())} exceeds the VCO DAC's "
                f"max code {self.vco.max_code} (dac_bits={self.vco.dac_bits})")
        if tables.element.max() >= self.array.n_elements:
            raise RfModelError(
                f"TickTables.element {int(tables.element.max())} out of range: the array "
                f"has {self.array.n_elements} elements")
        plan = TablePlan(tables, self.vco, self.array.phase_centres_m)
        self._plans.insert(0, plan)
        del self._plans[_PLANS_KEPT:]
        return plan

    def _gaps(self, plan: TablePlan, t0s: list[float]) -> list[float]:
        """Time from the end of the frame before to each frame's start (checked, >= 0), s."""
        gaps = []
        prev_end = self._prev_end_s
        for t0 in t0s:
            if not math.isfinite(t0):
                raise RfModelError(f"frame_t0_s={t0!r} is not finite")
            gap = 0.0
            if prev_end is not None:
                gap = t0 - prev_end
                # Contiguous frames whose t0 was computed another way may differ by rounding.
                slack = 1e-9 * plan.T + 4.0 * math.ulp(abs(t0))
                if gap < -slack:
                    raise RfModelError(
                        f"frame_t0_s={t0!r} s precedes the end of the previous frame "
                        f"({prev_end!r} s); frames must be synthesised in time order")
                gap = max(gap, 0.0)
            gaps.append(gap)
            prev_end = t0 + plan.duration
        return gaps

    def beat_signal(self, traj: VcoTrajectory, tables: TickTables,
                    frame_t0_s: float) -> np.ndarray:
        """Noise-free sum of the target beat tones at the sample instants (complex128).

        Parameters
        ----------
        traj : VcoTrajectory
            The frame's VCO trajectory in frame-local time (0 = first tick).
        tables : TickTables
            The frame's tables.
        frame_t0_s : float
            Absolute time of the first tick, s (for the target motion).
        """
        ticks = tables.sample_ticks
        t_loc = tables.sample_times_s()
        x_sum = self.array.phase_centres_m[tables.element[ticks]]
        out = np.zeros(t_loc.size, dtype=np.complex128)
        if not self.targets or t_loc.size == 0:
            return out
        i_t = traj.integral_cycles(t_loc)
        f_t = traj.frequency(t_loc) if self.if_filter is not None else None
        for k, tgt in enumerate(self.targets):
            # R0 + v t0 first: the small local time then keeps its precision.
            r = (tgt.range_m + tgt.velocity_mps * (frame_t0_s - self.scene_epoch_s)) + tgt.velocity_mps * t_loc
            tau = (2.0 * r - x_sum * math.sin(tgt.azimuth_rad)) / SPEED_OF_LIGHT
            # A target that has passed the radar (delay <= 0) or is beyond the simulated
            # range returns no echo at those instants; the others are unaffected.
            seen = (tau > 0.0) & (tau <= MAX_DELAY_S)
            if not seen.any():
                continue
            cyc = traj.beat_cycles(t_loc[seen], tau[seen], integral_at_t=i_t[seen])
            tone = tgt.amplitude * np.exp(2j * np.pi * cyc)
            if f_t is not None:  # d/dt of the beat phase: f(t) - (1 - 2 v / c) f(t - tau)
                keep = 1.0 - 2.0 * tgt.velocity_mps / SPEED_OF_LIGHT
                tone *= self.if_filter.response(f_t[seen] - keep * traj.frequency(t_loc[seen] - tau[seen]))
            out[seen] += tone
        return out
