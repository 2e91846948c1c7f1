"""Stepped-frequency sweep (US 8,232,914 B2, claims 1-2): one frequency step per sample.

Waveform: :class:`SteppedSweep`. Processing (:class:`SteppedPlan`): range FFT over the
steps of each sweep, non-coherent integration over sweeps, CFAR, sub-bin interpolation
(:class:`hil.processing.ProcessingPlan`), plus the seed's beat-frequency axis (Eq. 9).
"""
from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from hil.constants import C
from hil.methods import register_method
from hil.processing import ProcessingPlan, make_targets
from hil.processing.ml import MlRefinedPlan, plan_refiner
from hil.processing.residual import may_hold_new_targets, new_targets
from hil.schedule.types import TickPlan
from hil.schedule.waveforms import Waveform, register_waveform, repeat_period

__all__ = ["SteppedSweep", "SteppedPlan"]


@register_waveform
@dataclasses.dataclass(frozen=True)
class SteppedSweep(Waveform):
    """Stepped-frequency sweep with a reception gate after every step.

    Each sweep is ``flyback_ticks`` gated-off ticks at the first step's frequency, then
    per step ``n = 0 .. steps-1``: ``settle_ticks`` gated-off ticks and one gated tick,
    all at ``f_start_hz + n * step_hz`` (US 8,232,914, ninth embodiment: the gate blanks
    the VCO's overshoot after each step; the gate delay within the sampled tick blanks
    the rest). Range bin spacing ``c / (2 steps |step_hz|)``. Samples are labelled
    ``ramp = 0`` (stepped), ``index_in_chirp = n``.

    Parameters
    ----------
    f_start_hz : float
        First step's frequency, Hz.
    step_hz : float
        Frequency increment per step, Hz (non-zero; negative sweeps down).
    steps : int
        Steps (samples) per sweep, >= 2.
    sweeps : int, optional
        Sweeps per frame. Default 1.
    settle_ticks : int, optional
        Gated-off ticks before each step's sample. Default 1.
    elements : sequence of int, optional
        Receive elements selected in turn, one per sweep. Default ``(0,)``.
    flyback_ticks : int, optional
        Extra gated-off ticks at each sweep start (the jump back to ``f_start_hz``).
        Default 0.
    """

    kind: ClassVar[str] = "stepped"
    code_rounding: ClassVar[str] = "dither"  # no periodic DAC error, so no DAC ghost targets

    f_start_hz: float
    step_hz: float
    steps: int
    sweeps: int = 1
    settle_ticks: int = 1
    elements: tuple[int, ...] = (0,)
    flyback_ticks: int = 0

    def __post_init__(self) -> None:
        self._float("f_start_hz", positive=True)
        self._float("step_hz", nonzero=True)
        self._int("steps", 2)
        self._int("sweeps", 1)
        self._int("settle_ticks", 0)
        self._elements()
        self._int("flyback_ticks", 0)

    def tick_plan(self) -> TickPlan:
        """Per-tick plan of one frame (see the class docstring for the layout)."""

        def sweep() -> dict[str, np.ndarray]:
            per_step = self.settle_ticks + 1
            step = np.concatenate([np.zeros(self.flyback_ticks, dtype=np.int64),
                                   np.repeat(np.arange(self.steps), per_step)])
            gate = np.concatenate([np.zeros(self.flyback_ticks, dtype=bool),
                                   np.tile(np.arange(per_step) == per_step - 1, self.steps)])
            return {
                "freq_hz": self.f_start_hz + step * self.step_hz,
                "gate": gate,
                "ramp": np.zeros(step.size, dtype=np.int8),
                "index_in_chirp": np.where(gate, step, -1).astype(np.int32),
            }

        return repeat_period(sweep, self.sweeps, self.elements)



class SteppedPlan(MlRefinedPlan, ProcessingPlan):
    """:class:`~hil.processing.ProcessingPlan` of a stepped sweep, with the Eq. 9 beat axis.

    With one step per sample the received tone ``exp(j 2 pi f_n tau)`` advances by
    ``2 pi df tau`` per sample period ``dt``: a beat frequency ``fp = (df / dt) tau`` in
    time (FIG. 3-4), and Eq. 9 ``Range = (c / 2) (T / (n df)) fp`` turns it back into range
    (``n df / T = df / dt`` is the sweep rate).

    Attributes
    ----------
    sweep_rate_hz_per_s : float
        ``df / dt`` when the FFT inputs are equally spaced in time (NaN otherwise, e.g. a
        permuted order, where the samples carry no beat tone in time).
    """

    def __init__(self, schedule, **options) -> None:
        super().__init__(schedule, **options)
        t = schedule.t_s[self.range_plan.index_map]
        dt = np.diff(t, axis=1)
        uniform = dt.size > 0 and np.allclose(dt, dt.flat[0], rtol=1e-9, atol=0.0) and dt.flat[0] > 0
        self.sweep_rate_hz_per_s = self.range_plan.step_hz / float(dt.flat[0]) if uniform else float("nan")
        self.ml = plan_refiner(schedule, self.range_plan, coherent="chirp", with_rate=False)


    def refine(self, iq: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """ML refinement, then the residual searched once (see :meth:`refine_batch`)."""
        return self.refine_batch(np.asarray(iq)[None, :], [rows])[0]

    def refine_batch(self, iq: np.ndarray, rows: list[np.ndarray]) -> list[np.ndarray]:
        """ML refinement of a batch's rows; then in each frame with targets the residual
        (their fits subtracted) is searched once: a weaker target on a stronger one's
        window main lobe (a shoulder 2-3 bins away, no local maximum of its own) is a
        peak there; the new ones (:func:`hil.processing.residual.new_targets`) are added
        and the frame refined again.

        The search runs over the batch at once: the fits of frames with equally many
        targets in one :meth:`~hil.processing.residual.LayoutFit.residual`, one FFT and
        integration of every residual, one screen of where a new target could be
        (:func:`~hil.processing.residual.may_hold_new_targets`); only a frame that passes
        it is detected and compared with its rows, and only one with a new target refined
        again. Each frame gets what it gets alone.
        """
        rows = self.ml.refine_rows_batch(iq, rows)
        rp = self.range_plan
        x = np.asarray(iq)
        by_size: dict[int, list[int]] = {}
        for k, r in enumerate(rows):
            if r.size:
                by_size.setdefault(r.size, []).append(k)
        if not by_size:
            return rows
        fit = self.ml.layout_fit(rp)
        busy = [k for frames in by_size.values() for k in frames]
        spectra = [fit.spectra(rp, fit.residual(x[frames], np.stack([rows[k]["range_m"] for k in frames])))
                   for frames in by_size.values()]
        power = self.detector.integrate(spectra[0] if len(spectra) == 1 else np.concatenate(spectra))
        resolution = rp.bin_m * rp.zero_pad
        may = may_hold_new_targets(power, [rows[k] for k in busy], self.detector, resolution)
        for j in np.flatnonzero(may):
            k = busy[j]
            d = self.detector.peaks(power[j])
            more = new_targets(rows[k], make_targets(int(rows[k]["frame"][0]), d.range_m, d.power_db), resolution)
            if more.size:
                rows[k] = self.ml.refine_rows(x[k], np.concatenate([rows[k], more]))
                rows[k] = rows[k][np.argsort(rows[k]["range_m"], kind="stable")]
        return rows

    @property
    def beat_hz(self) -> np.ndarray | None:
        """Beat frequency of each range bin, ``fp = 2 R (n df / T) / c`` (Eq. 9), Hz, or None."""
        if not np.isfinite(self.sweep_rate_hz_per_s):
            return None
        return 2.0 * self.range_plan.range_m * self.sweep_rate_hz_per_s / C


register_method(SteppedSweep, SteppedPlan)
