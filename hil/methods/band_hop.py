"""Band-restricted frequency hopping (US 8,232,914, eighth embodiment, FIG. 16, claim 9).

Waveform: :class:`BandHop` — the FFT period is split into sub-periods; in each the
frequency hops, in a pseudo-random order, only within its own sub-band of consecutive
steps, and the sub-bands follow each other upwards. Either the number of sub-periods is
given, or the largest allowed hop (``max_hop_hz``), from which the sub-band width follows:
with sub-bands of ``b`` steps a hop spans at most ``2 b - 1`` steps (within a sub-band
``b - 1``, into the next one ``2 b - 1``), so ``b = floor((D + 1) / 2)`` for a limit of
``D`` steps. Short hops settle faster (the seed: "a frequency stability after the
transition can be enhanced"). Processing: rearranged by the stored pattern, then as a
stepped sweep (:class:`hil.processing.permuted.PermutedSweepPlan`).
"""
from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import numpy as np

from hil.methods import register_method
from hil.processing.permuted import DEFAULT_MAX_SPEED_MPS, PermutedSweepPlan, check_max_speed
from hil.schedule.pn import pn_order
from hil.schedule.types import TickPlan
from hil.schedule.waveforms import Waveform, register_waveform, repeat_period

__all__ = ["BandHop", "plan"]


@register_waveform
@dataclasses.dataclass(frozen=True)
class BandHop(Waveform):
    """Stepped sweep hopping pseudo-randomly within sub-bands, or with every hop limited.

    Parameters
    ----------
    f_start_hz, step_hz, steps, sweeps, settle_ticks, elements :
        As for ``stepped`` (``settle_ticks`` default 0: hops are short).
    sub_periods : int, optional
        Sub-periods (and sub-bands) per sweep; must divide ``steps``. 0: derived from
        ``max_hop_hz``. Default 0.
    max_hop_hz : float, optional
        Largest frequency change between consecutive steps within a sweep, Hz (>= one
        step). 0: no limit (then ``sub_periods`` is required). Default 0.
    flyback_ticks : int, optional
        Blank ticks at each sweep start, for the return from the top sub-band to the bottom
        one (a jump outside the restriction, never sampled). Default 1.
    lfsr_seed : int, optional
        Seed of the M-sequence order within each sub-band. Default 1.
    max_speed_mps : float, optional
        Largest radial speed the processing looks for, m/s (>= 0). Beyond the velocity
        fold ``lambda / (4 T_sweep)`` the plan runs a Doppler hypothesis bank
        (:mod:`hil.processing.foldbank`; ``2 ceil(max_speed / D - 1/2) + 1`` range FFTs per
        sweep, ``D`` the fold; ~2 ms of host CPU per target of a 1,024-sample frame). Default
        0: no bank (docs/methods.md, "Beyond the velocity fold", says why).
    """

    kind: ClassVar[str] = "band_hop"
    code_rounding: ClassVar[str] = "dither"  # no periodic DAC error, so no DAC ghost targets

    f_start_hz: float
    step_hz: float
    steps: int
    sub_periods: int = 0
    max_hop_hz: float = 0.0
    sweeps: int = 1
    settle_ticks: int = 0
    flyback_ticks: int = 1
    elements: tuple[int, ...] = (0,)
    lfsr_seed: int = 1
    max_speed_mps: float = DEFAULT_MAX_SPEED_MPS

    def __post_init__(self) -> None:
        self._float("f_start_hz", positive=True)
        self._float("step_hz", nonzero=True)
        self._int("steps", 2)
        self._int("sub_periods", 0)
        self._float("max_hop_hz")
        self._int("sweeps", 1)
        self._int("settle_ticks", 0)
        self._int("flyback_ticks", 0)
        self._elements()
        self._int("lfsr_seed", 1)
        self._float("max_speed_mps")
        if self.max_speed_mps < 0:
            raise self._fail("max_speed_mps", self.max_speed_mps, "must be >= 0")
        if self.max_hop_hz < 0:
            raise self._fail("max_hop_hz", self.max_hop_hz, "must be >= 0 (0: no limit)")
        if self.sub_periods == 0 and self.max_hop_hz == 0:
            raise self._fail("sub_periods", self.sub_periods, "give sub_periods >= 1 or max_hop_hz > 0")
        if self.sub_periods and self.steps % self.sub_periods:
            raise self._fail("sub_periods", self.sub_periods, f"must divide steps = {self.steps}")
        if self.max_hop_hz:
            limit = self._limit_steps()
            if limit < 1:
                raise self._fail("max_hop_hz", self.max_hop_hz,
                                 f"is less than one step (|step_hz| = {abs(self.step_hz)!r} Hz): no hop can meet it")
            worst = int(np.max(np.abs(np.diff(self.order()))))
            if worst > limit:
                raise self._fail("max_hop_hz", self.max_hop_hz,
                                 f"cannot be met with sub_periods = {self.sub_periods}: sub-bands of "
                                 f"{self.block_steps()} steps hop up to {worst} steps = {worst * abs(self.step_hz)!r} "
                                 f"Hz; use sub_periods >= {math.ceil(self.steps / ((limit + 1) // 2))} "
                                 "or sub_periods = 0")

    def _limit_steps(self) -> int:
        return int(math.floor(self.max_hop_hz / abs(self.step_hz) * (1 + 1e-12)))

    def block_steps(self) -> int:
        """Steps per sub-band: ``steps / sub_periods``, or the widest whose hops meet ``max_hop_hz``.

        ``floor((D + 1) / 2)`` always meets a limit of ``D`` steps; wider sub-bands are
        tried first (up to ``D + 1``), as the actual pattern's hops are often shorter.
        """
        if self.sub_periods:
            return self.steps // self.sub_periods
        limit = self._limit_steps()
        for b in range(min(limit + 1, self.steps), (limit + 1) // 2, -1):
            if int(np.max(np.abs(np.diff(self._order(b))))) <= limit:
                return b
        return max(1, (limit + 1) // 2)

    def _order(self, b: int) -> np.ndarray:
        # A new register seed per sub-band: one repeated sub-band order would make any
        # per-hop error (the VCO's settling residue) periodic over the sweep, i.e. spurs.
        parts = []
        for j, start in enumerate(range(0, self.steps, b)):
            m = min(b, self.steps - start)
            if m < 2:
                parts.append(np.array([start], dtype=np.int64))
                continue
            period = 2 ** max(2, math.ceil(math.log2(m + 1))) - 1  # register states of pn_order's degree
            parts.append(start + pn_order(m, seed=1 + (self.lfsr_seed - 1 + j) % period))
        return np.concatenate(parts)

    def order(self) -> np.ndarray:
        """Step index sent at each position of a sweep (the stored pattern)."""
        return self._order(self.block_steps())

    def check_bench(self, *, positions_m, sample_rate_hz: float, source: str) -> None:
        """``max_speed_mps`` against the Doppler bank's limits (:func:`hil.processing.permuted.check_max_speed`)."""
        check_max_speed(self, sample_rate_hz)

    def tick_plan(self) -> TickPlan:
        """Per-tick plan of one frame: flyback ticks, then per position settle ticks and a sample."""
        order = self.order()

        def sweep() -> dict[str, np.ndarray]:
            per_step = self.settle_ticks + 1
            step = np.concatenate([np.full(self.flyback_ticks, order[0]), np.repeat(order, per_step)])
            gate = np.concatenate([np.zeros(self.flyback_ticks, dtype=bool),
                                   np.tile(np.arange(per_step) == per_step - 1, self.steps)])
            position = np.concatenate([np.full(self.flyback_ticks, -1), np.repeat(np.arange(self.steps), per_step)])
            return {
                "freq_hz": self.f_start_hz + step * self.step_hz,
                "gate": gate,
                "ramp": np.zeros(gate.size, dtype=np.int8),
                "index_in_chirp": np.where(gate, position, -1).astype(np.int32),
            }

        return repeat_period(sweep, self.sweeps, self.elements)


def plan(schedule, **options) -> PermutedSweepPlan:
    """Processing of a ``band_hop`` schedule: rearranged by its stored pattern."""
    wf = {k: tuple(v) if isinstance(v, list) else v for k, v in schedule.waveform.items() if k != "kind"}
    return PermutedSweepPlan(schedule, BandHop(**wf).order(), **options)


register_method(BandHop, plan)
