"""Dual-frequency CW with the step order pseudo-random (US 8,232,914, fifth embodiment, FIG. 12).

Waveform: :class:`DualCwRandom` — as ``dual_cw``, the pairs of frequencies sent in an LFSR
order (:mod:`hil.schedule.pn`). Processing (:class:`hil.processing.dualcw.DualCwPlan`):
the samples separated into the two sequences and rearranged into step order (the range
plan's gather), then the dual-CW phase and the peak as for ``dual_cw``. The random order
leaves almost no range-Doppler coupling in the peak, so the rate comes from the phase
reading's own coupling ``f dt / f_dev``, and with several sweeps from the sweep-to-sweep
phase (folding at ``+-c / (4 f_c PRI)``, 1.9 m/s in the example). The order scrambles a
target's Doppler phase over the sweep (3 rad at 1.8 m/s over the example's 513 us sweep),
which lowers the peak and raises a floor under it (docs/methods.md).
"""
from __future__ import annotations

import dataclasses
from typing import ClassVar


from hil.methods import register_method
from hil.methods.dual_cw import dual_tick_plan
from hil.processing.dualcw import DualCwPlan
from hil.schedule.pn import PseudoRandomOrder
from hil.schedule.types import TickPlan
from hil.schedule.waveforms import Waveform, register_waveform

__all__ = ["DualCwRandom"]


@register_waveform
@dataclasses.dataclass(frozen=True)
class DualCwRandom(PseudoRandomOrder, Waveform):
    """``dual_cw`` with the (lower, upper) pairs in a pseudo-random step order.

    Parameters
    ----------
    f_start_hz, step_hz, steps, f_dev_hz, sweeps, settle_ticks, flyback_ticks, element :
        As for ``dual_cw`` (``settle_ticks`` default 1: the order jumps across the band).
    code, lfsr_degree, lfsr_seed, gold_shift :
        The order's generator, as for ``pn_stepped``.
    """

    kind: ClassVar[str] = "dual_cw_random"
    code_rounding: ClassVar[str] = "dither"  # no periodic DAC error, so no DAC ghost targets

    f_start_hz: float
    step_hz: float
    steps: int
    f_dev_hz: float
    sweeps: int = 1
    settle_ticks: int = 1
    flyback_ticks: int = 1
    element: int = 0
    code: str = "m_sequence"
    lfsr_degree: int = 0
    lfsr_seed: int = 1
    gold_shift: int = 0

    def __post_init__(self) -> None:
        self._float("f_start_hz", positive=True)
        self._float("step_hz", positive=True)
        self._int("steps", 2)
        self._float("f_dev_hz", positive=True)
        self._int("sweeps", 1)
        self._int("settle_ticks", 0)
        self._int("flyback_ticks", 0)
        self._int("element", 0, 255)
        self._check_order_fields()

    def tick_plan(self) -> TickPlan:
        """Per-tick plan of one frame (see :func:`hil.methods.dual_cw.dual_tick_plan`)."""
        return dual_tick_plan(self, self.order())


register_method(DualCwRandom, DualCwPlan)
