"""Stepped sweep in a pseudo-random order (US 8,232,914, second embodiment, FIG. 6-7, claims 6-7).

Waveform: :class:`PnStepped` — the ``steps`` frequencies of a stepped sweep sent in the
order of an LFSR-generated pattern (M-sequence or Gold code, :mod:`hil.schedule.pn`).
Processing (:class:`hil.processing.permuted.PermutedSweepPlan`): the received samples are rearranged by the stored pattern
(:func:`hil.processing.rearrange.rearrangement_index`) into step order, then processed as
a stepped sweep (range FFT, integration, CFAR, sub-bin interpolation). A CW interferer
that is a tone in time is scattered over all range bins by the rearrangement.
"""
from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from hil.methods import register_method
from hil.processing.permuted import DEFAULT_MAX_SPEED_MPS, PermutedSweepPlan, check_max_speed
from hil.schedule.pn import PseudoRandomOrder
from hil.schedule.types import TickPlan
from hil.schedule.waveforms import Waveform, register_waveform, repeat_period

__all__ = ["PnStepped", "plan"]


@register_waveform
@dataclasses.dataclass(frozen=True)
class PnStepped(PseudoRandomOrder, Waveform):
    """Stepped-frequency sweep whose steps are sent in a pseudo-random order.

    Position ``p`` of each sweep sends step ``order[p]`` (frequency ``f_start_hz +
    order[p] * step_hz``): ``settle_ticks`` gated-off ticks, then one sampled tick. Jumps
    reach the whole swept band, so give the VCO time to settle (``settle_ticks`` and the
    gate delay; see docs/methods.md). Samples are labelled ``ramp = 0``,
    ``index_in_chirp = p`` (time position).

    Parameters
    ----------
    f_start_hz, step_hz, steps, sweeps, settle_ticks, elements :
        As for ``stepped``.
    code : {"m_sequence", "gold"}, optional
        Pattern generator. Default ``"m_sequence"``.
    lfsr_degree : int, optional
        Register length ``m`` (``2**m - 1 >= steps``); 0 = the smallest that fits (Gold:
        not a multiple of 4). Default 0.
    lfsr_seed : int, optional
        Initial register state (>= 1). Default 1.
    gold_shift : int, optional
        Relative shift of the Gold pair's second sequence. Default 0.
    max_speed_mps : float, optional
        Largest radial speed the processing looks for, m/s (>= 0). Beyond the velocity
        fold ``lambda / (4 T_sweep)`` the plan runs a Doppler hypothesis bank
        (:mod:`hil.processing.foldbank`; ``2 ceil(max_speed / D - 1/2) + 1`` range FFTs per
        sweep, ``D`` the fold; ~2 ms of host CPU per target of a 1,024-sample frame). Default
        0: no bank (docs/methods.md, "Beyond the velocity fold", says why).
    """

    kind: ClassVar[str] = "pn_stepped"
    code_rounding: ClassVar[str] = "dither"  # no periodic DAC error, so no DAC ghost targets

    f_start_hz: float
    step_hz: float
    steps: int
    sweeps: int = 1
    settle_ticks: int = 1
    elements: tuple[int, ...] = (0,)
    code: str = "m_sequence"
    lfsr_degree: int = 0
    lfsr_seed: int = 1
    gold_shift: int = 0
    max_speed_mps: float = DEFAULT_MAX_SPEED_MPS

    def __post_init__(self) -> None:
        self._float("f_start_hz", positive=True)
        self._float("step_hz", nonzero=True)
        self._int("steps", 2)
        self._int("sweeps", 1)
        self._int("settle_ticks", 0)
        self._elements()
        self._check_order_fields()
        self._float("max_speed_mps")
        if self.max_speed_mps < 0:
            raise self._fail("max_speed_mps", self.max_speed_mps, "must be >= 0")

    def check_bench(self, *, positions_m, sample_rate_hz: float, source: str) -> None:
        """``max_speed_mps`` against the Doppler bank's limits (:func:`hil.processing.permuted.check_max_speed`)."""
        check_max_speed(self, sample_rate_hz)

    def tick_plan(self) -> TickPlan:
        """Per-tick plan of one frame (see the class docstring for the layout)."""
        order = self.order()

        def sweep() -> dict[str, np.ndarray]:
            per_step = self.settle_ticks + 1
            step = np.repeat(order, per_step)
            gate = np.tile(np.arange(per_step) == per_step - 1, self.steps)
            position = np.repeat(np.arange(self.steps), per_step)
            return {
                "freq_hz": self.f_start_hz + step * self.step_hz,
                "gate": gate,
                "ramp": np.zeros(step.size, dtype=np.int8),
                "index_in_chirp": np.where(gate, position, -1).astype(np.int32),
            }

        return repeat_period(sweep, self.sweeps, self.elements)


def waveform_of(schedule) -> PnStepped:
    """The waveform a schedule was compiled from (its recorded description)."""
    wf = {k: tuple(v) if isinstance(v, list) else v for k, v in schedule.waveform.items() if k != "kind"}
    return PnStepped(**wf)


def plan(schedule, **options) -> PermutedSweepPlan:
    """Processing of a ``pn_stepped`` schedule: rearranged by its stored pattern (see the module docstring)."""
    return PermutedSweepPlan(schedule, waveform_of(schedule).order(), **options)


register_method(PnStepped, plan)
