"""Dual-frequency CW over a stepped sweep (US 8,232,914, fourth embodiment, FIG. 9-11, Eqs. 2 and 10).

Waveform: :class:`DualCw` — per step a lower and an upper frequency ``f_dev_hz`` apart,
alternated tick by tick, both stepped by ``step_hz``. Processing
(:class:`hil.processing.dualcw.DualCwPlan`): the samples separated into the two sequences
after the ADC, both range-FFT'd; range from the phase difference of their peaks (Eq. 2),
rate from the peak frequency (Eq. 10).
"""
from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from hil.methods import register_method
from hil.processing.dualcw import DualCwPlan
from hil.schedule.types import TickPlan
from hil.schedule.waveforms import Waveform, register_waveform

__all__ = ["DualCw", "dual_tick_plan"]


def dual_tick_plan(wf, order: np.ndarray) -> TickPlan:
    """Ticks of interleaved lower/upper sequences sending steps in ``order`` (shared with ``dual_cw_random``).

    Per sweep: ``flyback_ticks`` blank ticks at the first lower frequency, then per position
    ``p``: ``settle_ticks`` blank ticks and a sample at ``f_start + order[p] df`` (chirp
    ``2 s``, phase 0), then the same at ``+ f_dev`` (chirp ``2 s + 1``, phase 1).
    """
    per = wf.settle_ticks + 1
    pos = np.arange(wf.steps)
    sampled = np.arange(per) == per - 1
    lo_hi = np.repeat([0, 1], per)  # within a position: lower ticks, then upper ticks
    step = np.repeat(order, 2 * per)
    upper = np.tile(lo_hi, wf.steps)
    gate = np.tile(np.tile(sampled, 2), wf.steps)
    position = np.repeat(pos, 2 * per)
    fly = wf.flyback_ticks
    freq = np.concatenate([np.full(fly, wf.f_start_hz + order[0] * wf.step_hz),
                           wf.f_start_hz + step * wf.step_hz + upper * wf.f_dev_hz])
    gate = np.concatenate([np.zeros(fly, dtype=bool), gate])
    upper = np.concatenate([np.zeros(fly, dtype=np.int64), upper])
    position = np.concatenate([np.full(fly, -1), position])
    n = freq.size
    sweeps = wf.sweeps
    return TickPlan(
        freq_hz=np.tile(freq, sweeps),
        element=np.full(n * sweeps, wf.element, dtype=np.uint8),
        gate=np.tile(gate, sweeps),
        phase=np.tile(upper, sweeps).astype(np.uint8),
        chirp=(2 * np.repeat(np.arange(sweeps), n) + np.tile(upper, sweeps)).astype(np.int32),
        ramp=np.zeros(n * sweeps, dtype=np.int8),
        index_in_chirp=np.tile(np.where(gate, position, -1), sweeps).astype(np.int32),
    )


@register_waveform
@dataclasses.dataclass(frozen=True)
class DualCw(Waveform):
    """Two interleaved stepped sequences ``f_dev_hz`` apart (lower, upper, lower, ...).

    Parameters
    ----------
    f_start_hz, step_hz, steps :
        The lower sequence: ``f_start_hz + k step_hz``, ``k = 0 .. steps-1``.
    f_dev_hz : float
        Upper minus lower frequency, Hz (> 0). Unambiguous range ``c / (2 f_dev)``; the
        range precision from the phase is ``c / (4 pi f_dev)`` per radian.
    sweeps : int, optional
        Sweeps per frame (the phase is summed over them). Default 1.
    settle_ticks : int, optional
        Blank ticks before every sample. Default 0.
    flyback_ticks : int, optional
        Blank ticks at each sweep start. Default 1.
    element : int, optional
        Receive element. Default 0.
    """

    kind: ClassVar[str] = "dual_cw"
    code_rounding: ClassVar[str] = "dither"  # no periodic DAC error, so no DAC ghost targets

    f_start_hz: float
    step_hz: float
    steps: int
    f_dev_hz: float
    sweeps: int = 1
    settle_ticks: int = 0
    flyback_ticks: int = 1
    element: int = 0

    def __post_init__(self) -> None:
        self._float("f_start_hz", positive=True)
        self._float("step_hz", positive=True)
        self._int("steps", 2)
        self._float("f_dev_hz", positive=True)
        self._int("sweeps", 1)
        self._int("settle_ticks", 0)
        self._int("flyback_ticks", 0)
        self._int("element", 0, 255)

    def tick_plan(self) -> TickPlan:
        """Per-tick plan of one frame (see :func:`dual_tick_plan`)."""
        return dual_tick_plan(self, np.arange(self.steps))


register_method(DualCw, DualCwPlan)
