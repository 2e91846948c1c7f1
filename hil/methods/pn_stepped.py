"""Stepped sweep in a pseudo-random order (US 8,232,914, second embodiment, FIG. 6-7, claims 6-7).

Waveform: :class:`PnStepped` — the ``steps`` frequencies of a stepped sweep sent in the
order of an LFSR-generated pattern (M-sequence or Gold code, :mod:`hil.schedule.pn`).
Processing (:class:`PnPlan`): the received samples are rearranged by the stored pattern
(:func:`hil.processing.rearrange.rearrangement_index`) into step order, then processed as
a stepped sweep (range FFT, integration, CFAR, sub-bin interpolation). A CW interferer
that is a tone in time is scattered over all range bins by the rearrangement.
"""
from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from hil.errors import ConfigError
from hil.methods import register_method
from hil.processing import ProcessingPlan, RangeProfile, make_targets
from hil.processing.doppler import element_doppler
from hil.processing.spurs import velocity_and_motion_sidelobes
from hil.processing.rearrange import rearrangement_index
from hil.schedule.pn import pn_order
from hil.schedule.types import TickPlan
from hil.schedule.waveforms import Waveform, register_waveform, repeat_period

__all__ = ["PnStepped", "PnPlan"]


@register_waveform
@dataclasses.dataclass(frozen=True)
class PnStepped(Waveform):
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
    """

    kind: ClassVar[str] = "pn_stepped"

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

    def __post_init__(self) -> None:
        self._float("f_start_hz", positive=True)
        self._float("step_hz", nonzero=True)
        self._int("steps", 2)
        self._int("sweeps", 1)
        self._int("settle_ticks", 0)
        self._elements()
        self._choice("code", ("m_sequence", "gold"))
        self._int("lfsr_degree", 0, 20)
        self._int("lfsr_seed", 1)
        self._int("gold_shift", 0)
        try:
            self.order()
        except ConfigError as exc:
            raise self._fail("lfsr_degree", self.lfsr_degree, str(exc)) from None

    def order(self) -> np.ndarray:
        """The stored pattern: step index sent at each position of a sweep."""
        return pn_order(self.steps, code=self.code, degree=self.lfsr_degree, seed=self.lfsr_seed,
                        shift=self.gold_shift)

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


class PnPlan(ProcessingPlan):
    """Stepped-sweep processing after rearranging each sweep by the stored pattern.

    The gather index of every sweep comes from the waveform's pattern
    (:func:`~hil.processing.rearrange.rearrangement_index`); it is checked against the
    schedule's frequency labels (a recording whose pattern does not match its labels is
    refused) and becomes the range plan's index map, so rearrangement and window are one
    pass per frame.
    """

    def __init__(self, schedule, **options) -> None:
        super().__init__(schedule, **options)
        wf = dict(schedule.waveform)
        wf.pop("kind", None)
        pattern = PnStepped(**{k: tuple(v) if isinstance(v, list) else v for k, v in wf.items()}).order()
        if np.sign(schedule.waveform["step_hz"]) < 0:
            pattern = pattern.size - 1 - pattern  # frequency rank ascending = step index descending
        gather = rearrangement_index(pattern)
        rp = self.range_plan
        starts = np.searchsorted(schedule.chirp, np.arange(rp.n_chirps))
        expected = starts[:, None] + gather[None, :]
        if not np.array_equal(expected, rp.index_map):
            raise ConfigError(f"pn_stepped: the recorded frequencies do not follow the waveform's "
                              f"{wf.get('code')} pattern; cannot rearrange")
        self.pattern = pattern
        self._t_in_order = schedule.t_s[rp.index_map[0]]
        self.doppler = element_doppler(rp, schedule.t_s[rp.index_map[:, 0]])

    def process(self, iq, frame_index: int) -> np.ndarray:
        """Process one frame; ``velocity_mps`` from the sweep-to-sweep phase (NaN with one sweep per element).

        A moving target's phase ramp over the sweep is scrambled by the permuted order into
        sidelobes of known shape (:func:`~hil.processing.spurs.motion_spur_spectrum`); peaks
        those explain are dropped like window sidelobes.
        """
        x = np.asarray(iq)
        if x.ndim != 1:
            raise ConfigError(f"frame {frame_index}: iq has shape {x.shape}, expected ({self.schedule.n_samples},)")
        rp = self.range_plan
        spectrum = rp.spectrum(x, out=self._spectrum)
        power = self.detector.integrate(spectrum)
        found = self.detector.peaks(power)
        self.last_profile = RangeProfile(int(frame_index), rp.range_m, spectrum, power, self.detector.cfar.threshold)
        found, velocity = velocity_and_motion_sidelobes(found, spectrum, power, rp, self.doppler, self._t_in_order)
        return make_targets(int(frame_index), found.range_m, found.power_db, velocity_mps=velocity)


register_method(PnStepped, PnPlan)
