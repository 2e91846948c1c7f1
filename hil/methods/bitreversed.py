"""Stepped sweep in bit-reversed order for an FFT without rearrangement (US 8,232,914,
seventh embodiment, FIG. 15, claim 5).

Waveform: :class:`BitReversed` — ``steps = 2**m`` frequencies sent in the order
``bitrev(p)`` (8 steps: f0, f4, f2, f6, f1, f5, f3, f7). Processing
(:class:`BitReversedPlan`): the samples of each sweep, as they arrive, are exactly the
input order of a radix-2 decimation-in-time FFT (:func:`hil.processing.radix2.fft_bitreversed_input`),
which produces the range spectrum in natural order; the window is applied in arrival
order (a permuted copy of the window), so no sample is moved before the FFT.
"""
from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np
import scipy.fft

from hil.errors import ConfigError
from hil.methods import register_method
from hil.processing.ml import MlRefinedPlan
from hil.processing.permuted import DEFAULT_MAX_SPEED_MPS, SweepDopplerRows, check_max_speed
from hil.processing import ProcessingPlan
from hil.processing.radix2 import bit_reverse_permutation, fft_bitreversed_input
from hil.schedule.types import TickPlan
from hil.schedule.waveforms import Waveform, register_waveform, repeat_period

__all__ = ["BitReversed", "BitReversedPlan"]


@register_waveform
@dataclasses.dataclass(frozen=True)
class BitReversed(Waveform):
    """Stepped sweep whose ``2**m`` steps are sent in bit-reversed order.

    Position ``p`` sends step ``bitrev(p)``: ``settle_ticks`` gated-off ticks, then one
    sample, at ``f_start_hz + bitrev(p) * step_hz``. Consecutive steps jump by half the
    band and more, so the VCO needs settling time (``settle_ticks``, gate delay).

    Parameters
    ----------
    f_start_hz, step_hz : float
        Lowest step's frequency and the increment, Hz.
    steps : int
        Steps per sweep, a power of two >= 2.
    sweeps : int, optional
        Sweeps per frame. Default 1.
    settle_ticks : int, optional
        Blank ticks before each step's sample. Default 1.
    elements : sequence of int, optional
        Receive elements, one per sweep in turn. Default ``(0,)``.
    max_speed_mps : float, optional
        Largest radial speed the processing looks for, m/s (>= 0). Beyond the velocity
        fold ``lambda / (4 T_sweep)`` the plan runs a Doppler hypothesis bank
        (:mod:`hil.processing.foldbank`; ``2 ceil(max_speed / D - 1/2) + 1`` range FFTs per
        sweep, ``D`` the fold; ~2 ms of host CPU per target of a 1,024-sample frame). Default
        0: no bank (docs/methods.md, "Beyond the velocity fold", says why).
    """

    kind: ClassVar[str] = "bitreversed"
    code_rounding: ClassVar[str] = "dither"  # no periodic DAC error, so no DAC ghost targets

    f_start_hz: float
    step_hz: float
    steps: int
    sweeps: int = 1
    settle_ticks: int = 1
    elements: tuple[int, ...] = (0,)
    max_speed_mps: float = DEFAULT_MAX_SPEED_MPS

    def __post_init__(self) -> None:
        self._float("f_start_hz", positive=True)
        self._float("step_hz", nonzero=True)
        self._int("steps", 2)
        if self.steps & (self.steps - 1):
            raise self._fail("steps", self.steps, "must be a power of two (radix-2 FFT)")
        self._int("sweeps", 1)
        self._int("settle_ticks", 0)
        self._elements()
        self._float("max_speed_mps")
        if self.max_speed_mps < 0:
            raise self._fail("max_speed_mps", self.max_speed_mps, "must be >= 0")

    def check_bench(self, *, positions_m, sample_rate_hz: float, source: str) -> None:
        """``max_speed_mps`` against the Doppler bank's limits (:func:`hil.processing.permuted.check_max_speed`)."""
        check_max_speed(self, sample_rate_hz)

    def tick_plan(self) -> TickPlan:
        """Per-tick plan of one frame (see the class docstring for the layout)."""
        order = bit_reverse_permutation(self.steps)

        def sweep() -> dict[str, np.ndarray]:
            per_step = self.settle_ticks + 1
            gate = np.tile(np.arange(per_step) == per_step - 1, self.steps)
            position = np.repeat(np.arange(self.steps), per_step)
            return {
                "freq_hz": self.f_start_hz + np.repeat(order, per_step) * self.step_hz,
                "gate": gate,
                "ramp": np.zeros(gate.size, dtype=np.int8),
                "index_in_chirp": np.where(gate, position, -1).astype(np.int32),
            }

        return repeat_period(sweep, self.sweeps, self.elements)


class BitReversedPlan(SweepDopplerRows, MlRefinedPlan, ProcessingPlan):
    """Range spectra by an in-place radix-2 DIT FFT on the samples as they arrive.

    Parameters are those of :class:`~hil.processing.ProcessingPlan`; ``n_fft`` must be
    the number of steps (zero padding would need a different input order).
    """

    def __init__(self, schedule, **options) -> None:
        n = int(schedule.waveform["steps"])
        if options.get("n_fft") not in (None, n):
            raise ConfigError(f"processing.n_fft = {options['n_fft']!r}: the bitreversed kind's radix-2 FFT "
                              f"runs on the {n} samples of a sweep as they arrive (no zero padding)")
        super().__init__(schedule, **options)
        rp = self.range_plan
        bitrev = bit_reverse_permutation(n)
        if np.sign(schedule.waveform["step_hz"]) < 0:
            raise ConfigError("waveform.step_hz < 0: the bitreversed kind sends ascending step indices")
        starts = np.searchsorted(schedule.chirp, np.arange(rp.n_chirps))
        if not np.array_equal(rp.index_map, starts[:, None] + bitrev[None, :]) or np.any(np.diff(starts) != n):
            raise ConfigError("bitreversed: the recorded frequencies are not in bit-reversed order")
        # Step bitrev(p) arrives at position p: its window weight is w[bitrev(p)].
        self._arrival_window = (rp.window / rp.window.sum())[bitrev].astype(np.complex64)
        self._setup_sweep_doppler(schedule)

    def _fft_into(self, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Window and radix-2 FFT of frames ``x`` (n_frames, n_samples) in ``out`` (n_frames,
        n_chirps, n_fft), returned (one butterfly pass over the whole batch, element-wise,
        so each frame's spectrum does not depend on the others)."""
        np.multiply(x.reshape(out.shape), self._arrival_window, out=out)
        return fft_bitreversed_input(out, overwrite_x=True)

    def _bank_fft_into(self, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        """The Doppler bank's compensated hypotheses: rearranged, windowed, scipy's FFT (equal to
        the radix-2 on the arrival order within 2e-6, tests/test_seed003_bitreversed.py, and
        5-7x faster here; the frame as received keeps the patent's FFT without rearrangement)."""
        self.range_plan.window_into(x, out)
        result = scipy.fft.fft(out, axis=-1, overwrite_x=True, workers=1)
        if not np.may_share_memory(result, out):
            np.copyto(out, result)
        return out


register_method(BitReversed, BitReversedPlan)
