"""FMCW sawtooth: up-chirps as a staircase of one frequency step per tick.

Waveform: :class:`FmcwSawtooth`. Processing: per-chirp range FFT, non-coherent
integration over chirps, CFAR, sub-bin interpolation (:class:`hil.processing.ProcessingPlan`).
"""
from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from hil.methods import register_method
from hil.processing import ProcessingPlan
from hil.schedule.types import TickPlan
from hil.schedule.waveforms import Waveform, register_waveform, repeat_period

__all__ = ["FmcwSawtooth"]


@register_waveform
@dataclasses.dataclass(frozen=True)
class FmcwSawtooth(Waveform):
    """Sawtooth FMCW: up-chirps as a staircase of one frequency step per tick.

    Each chirp is ``flyback_ticks`` gated-off ticks at ``f_start_hz`` (the VCO returns
    from the previous chirp's top and settles; the element switch settles too), then
    ``samples_per_chirp`` gated ticks at ``f_start_hz + n * bandwidth_hz /
    samples_per_chirp``. The ``N`` steps of ``B / N`` span the bandwidth ``B``, so the
    range bin is ``c / (2 B)``.

    Parameters
    ----------
    f_start_hz : float
        Frequency of the first sample of a chirp, Hz.
    bandwidth_hz : float
        Swept bandwidth, Hz (> 0; up-chirp).
    samples_per_chirp : int
        Samples (gated ticks) per chirp, >= 2.
    chirps : int
        Chirps per frame, >= 1.
    flyback_ticks : int, optional
        Gated-off ticks at each chirp start. Default 4.
    elements : sequence of int, optional
        Receive elements selected in turn, one per chirp. Default ``(0,)``.
    element_per : {"chirp"}, optional
        What an element is held for. Only ``"chirp"`` so far.
    """

    kind: ClassVar[str] = "fmcw_sawtooth"

    f_start_hz: float
    bandwidth_hz: float
    samples_per_chirp: int
    chirps: int
    flyback_ticks: int = 4
    elements: tuple[int, ...] = (0,)
    element_per: str = "chirp"

    def __post_init__(self) -> None:
        self._float("f_start_hz", positive=True)
        self._float("bandwidth_hz", positive=True)
        self._int("samples_per_chirp", 2)
        self._int("chirps", 1)
        self._int("flyback_ticks", 0)
        self._elements()
        self._choice("element_per", ("chirp",))

    def tick_plan(self) -> TickPlan:
        """Per-tick plan of one frame (see the class docstring for the layout)."""

        def chirp() -> dict[str, np.ndarray]:
            n_fly, n = self.flyback_ticks, self.samples_per_chirp
            index = np.concatenate([np.full(n_fly, -1), np.arange(n)]).astype(np.int32)
            step_hz = self.bandwidth_hz / n
            return {
                "freq_hz": self.f_start_hz + np.maximum(index, 0) * step_hz,
                "gate": index >= 0,
                "ramp": np.ones(index.size, dtype=np.int8),
                "index_in_chirp": index,
            }

        return repeat_period(chirp, self.chirps, self.elements)



register_method(FmcwSawtooth, ProcessingPlan)
