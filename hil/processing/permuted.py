"""Processing of a stepped sweep sent in a known permuted order (US 8,232,914, claim 6).

:class:`PermutedSweepPlan` rearranges every sweep by the stored pattern before the range
FFT and then processes it as a stepped sweep; with several sweeps per element it measures
velocity from the sweep-to-sweep phase and drops the sidelobes a moving target's
scrambled Doppler ramp makes (:mod:`hil.processing.spurs`). Used by the ``pn_stepped`` and
``band_hop`` kinds (their waveform gives the pattern).
"""
from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from hil.errors import ConfigError
from hil.processing.doppler import coupling_s, element_doppler
from hil.processing.ml import MlRefinedPlan, plan_refiner
from hil.processing.rearrange import rearrangement_index
from hil.processing.spurs import velocity_and_motion_sidelobes
from hil.processing.targets import ProcessingPlan, make_targets
from hil.schedule.types import Schedule

__all__ = ["PermutedSweepPlan"]


class SweepDopplerRows:
    """Mixin of a plan whose sweeps repeat per element: ``detected_rows`` gives each
    frame's detections ``velocity_mps`` from the sweep-to-sweep phase (NaN with one sweep
    per element), drops motion sidelobes and corrects range for range-Doppler coupling.
    Needs ``range_plan``, ``doppler``, ``_t_in_order`` and ``coupling_s``."""

    def detected_rows(self, spectra: np.ndarray, power: np.ndarray, found: list,
                      first_index: int) -> list[np.ndarray]:
        """Each frame's detections with ``velocity_mps`` from the sweep-to-sweep phase (NaN
        with one sweep per element), motion sidelobes dropped, range coupling-corrected."""
        rp, out = self.range_plan, []
        for k, detections in enumerate(found):
            detections, velocity = velocity_and_motion_sidelobes(detections, spectra[k], power[k], rp, self.doppler,
                                                                 self._t_in_order)
            range_m = detections.range_m - np.nan_to_num(velocity) * self.coupling_s
            out.append(make_targets(first_index + k, range_m, detections.power_db, velocity_mps=velocity))
        return out


class PermutedSweepPlan(SweepDopplerRows, MlRefinedPlan, ProcessingPlan):
    """Stepped-sweep processing after rearranging each sweep by ``pattern``; range corrected for coupling.

    Parameters
    ----------
    schedule : Schedule
    pattern : array_like of int, shape (steps,)
        Step index sent at each position of a sweep (the same for every sweep).
    **options :
        As for :class:`~hil.processing.ProcessingPlan`.

    Notes
    -----
    The gather index of every sweep is :func:`~hil.processing.rearrange.rearrangement_index`
    of the pattern; it is checked against the schedule's frequency labels (a recording
    whose pattern does not match its labels is refused) and is the range plan's index
    map, so rearrangement and window are one pass per frame.
    """

    def __init__(self, schedule: Schedule, pattern: ArrayLike, **options: Any) -> None:
        super().__init__(schedule, **options)
        kind = schedule.waveform.get("kind")
        pattern = np.asarray(pattern, dtype=np.int64)
        if float(schedule.waveform.get("step_hz", 1.0)) < 0:
            pattern = pattern.size - 1 - pattern  # frequency rank ascending = step index descending
        gather = rearrangement_index(pattern)
        rp = self.range_plan
        starts = np.searchsorted(schedule.chirp, np.arange(rp.n_chirps))
        if gather.size != rp.samples_per_chirp or not np.array_equal(starts[:, None] + gather[None, :], rp.index_map):
            raise ConfigError(f"{kind}: the recorded frequencies do not follow the waveform's pattern; "
                              "cannot rearrange")
        self.pattern = pattern
        self._t_in_order = schedule.t_s[rp.index_map[0]]
        self.doppler = element_doppler(rp, schedule.t_s[rp.index_map[:, 0]])
        # Range-Doppler coupling: the part of the Doppler phase 2 pi f_D t_k that is linear in
        # the step index k shifts the peak by v f_c (dt/dk) / df (stepped: v f_c T / B; a
        # pseudo-random order: ~0); removed once v is measured.
        self.coupling_s = coupling_s(self._t_in_order, rp.center_freq_hz, rp.step_hz)
        # ML refinement: with a velocity, over each element's sweeps coherently (the phase
        # from sweep to sweep is what measures it); without, sweep by sweep.
        self.ml = plan_refiner(schedule, rp, coherent="chirp" if self.doppler is None else "element",
                               with_rate=self.doppler is not None)


