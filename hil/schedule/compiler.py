"""Compile a waveform description into a :class:`Schedule`.

Generic over waveform kinds: the waveform yields a :class:`TickPlan` (wanted frequency,
element, gate and labels per tick); the compiler checks the plan, maps frequencies to DAC
codes through the V-f table, records the frequency each code actually commands (so the
labels carry the DAC quantisation), and derives the per-sample arrays from the gated
ticks.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from hil.errors import ConfigError
from hil.schedule.types import Schedule, TickPlan
from hil.schedule.waveforms import Waveform, waveform_from_dict
from hil.vf_table import VfTable

__all__ = ["compile_schedule"]


def _check_plan(plan: TickPlan, kind: str) -> None:
    """Reject plans the boards or the processing cannot use (waveform-class bugs)."""
    where = f"waveform {kind!r} tick plan"
    if plan.n_ticks == 0:
        raise ConfigError(f"{where}: the frame has no ticks")
    gated = np.flatnonzero(plan.gate)
    if gated.size == 0:
        raise ConfigError(f"{where}: the reception gate never opens ({plan.n_ticks} ticks, no sample)")
    for name in ("chirp", "index_in_chirp"):
        values = getattr(plan, name)[gated]
        if values.min() < 0:
            k = int(gated[np.argmin(values)])
            raise ConfigError(f"{where}: sampled tick {k} has {name} = {getattr(plan, name)[k]} (must be >= 0)")
    bad = np.flatnonzero(np.abs(plan.ramp[gated].astype(np.int16)) > 1)
    if bad.size:
        k = int(gated[bad[0]])
        raise ConfigError(f"{where}: tick {k} has ramp = {plan.ramp[k]} (must be -1, 0 or +1)")
    key = plan.chirp[gated].astype(np.int64) * (1 << 32) + plan.index_in_chirp[gated]
    if np.unique(key).size != key.size:
        raise ConfigError(f"{where}: two samples share the same (chirp, index_in_chirp)")


_DITHER_SEED = 0x003D  # fixed: a waveform compiles to the same codes every time


def _dither(freq_hz: np.ndarray, waveform: Waveform) -> np.ndarray | None:
    """Rounding offsets of the waveform's codes, or None for nearest-code rounding.

    Nearest-code rounding of a uniform frequency grid leaves a periodic error (76.8 codes
    a step rounds 77, 77, 77, 77, 76, ...), whose spurs a strong target shows as ghost
    targets 40-55 dB down (hil.processing.spurs). Waveforms with ``code_rounding =
    "dither"`` round ``floor(x + u)`` with ``u`` uniform: the error is white and differs
    from sweep to sweep, so it integrates like noise. One ``u`` per run of ticks wanting
    the same frequency (a step's settle ticks and its sample share a code).
    """
    if getattr(waveform, "code_rounding", "nearest") != "dither":
        return None
    run = np.concatenate(([0], np.cumsum(freq_hz[1:] != freq_hz[:-1])))
    return np.random.default_rng(_DITHER_SEED).random(int(run[-1]) + 1)[run]


def _spur_peak(freq_hz: np.ndarray, chirp: np.ndarray) -> float:
    """Largest spur of a frame's commanded grid: max over offsets of the RMS over chirps of
    ``|FFT(w e)| / sum(w)``, ``e`` each chirp's frequencies (ascending) less their straight
    line, ``w`` Hann (inf if the chirps are not equally long)."""
    order = np.lexsort((freq_hz, chirp))
    counts = np.bincount(chirp - chirp.min())
    counts = counts[counts > 0]
    if np.any(counts != counts[0]) or counts[0] < 4:
        return float("inf")
    f = freq_hz[order].reshape(counts.size, counts[0])
    n = np.arange(f.shape[1]) - (f.shape[1] - 1) / 2
    e = f - f.mean(axis=1, keepdims=True) - np.outer((f - f.mean(axis=1, keepdims=True)) @ n / (n @ n), n)
    w = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(f.shape[1]) / f.shape[1])
    spec = np.abs(np.fft.fft(e * w, axis=1)) / w.sum()
    return float(np.sqrt(np.mean(spec ** 2, axis=0))[1:].max())


def _round_codes(plan: TickPlan, waveform: Waveform, vf_table: VfTable) -> np.ndarray:
    """DAC codes of the plan: nearest, or dithered if the waveform asks for it and that
    leaves smaller spurs (nearest rounding of steps of a whole number of codes, or of a
    slowly drifting fraction of one, is kept)."""
    nearest = vf_table.code_for(plan.freq_hz)
    u = _dither(plan.freq_hz, waveform)
    if u is None:
        return nearest
    dithered = vf_table.code_for(plan.freq_hz, dither=u)
    gated = plan.gate
    chirp = plan.chirp[gated].astype(np.int64)
    peaks = [_spur_peak(vf_table.freq_for(c[gated]), chirp) for c in (nearest, dithered)]
    return dithered if peaks[1] < peaks[0] else nearest


def compile_schedule(
    waveform: Waveform | Mapping[str, Any],
    *,
    vf_table: VfTable,
    sample_rate_hz: float,
    gate_delay_s: float,
) -> Schedule:
    """Compile one frame of a waveform into per-tick tables and per-sample labels.

    Parameters
    ----------
    waveform : Waveform or Mapping
        The waveform, or its description (``{"kind": ..., ...}``, see
        :func:`~hil.schedule.waveform_from_dict`).
    vf_table : VfTable
        The VCO's V-f characteristic used to turn frequencies into DAC codes.
    sample_rate_hz : float
        ADC sample clock, Hz; the tick period is ``1 / sample_rate_hz``.
    gate_delay_s : float
        Delay from tick start to the sampling instant, s, ``0 <= gate_delay_s <
        1 / sample_rate_hz``.

    Returns
    -------
    Schedule
        ``dac_code = vf_table.code_for(wanted)`` (nearest code; with the waveform's
        ``code_rounding = "dither"`` one of the two codes either side, see
        :func:`_dither`); ``tick_freq_hz`` and the samples' ``freq_hz`` are
        ``vf_table.freq_for(dac_code)`` (the commanded frequency, within half a DAC step
        of the wanted one, one step when dithered); ``t_s = tick * T + gate_delay_s``.

    Raises
    ------
    ConfigError
        For a bad description, clock or gate delay (naming the parameter), or a wanted
        frequency outside the V-f table's tuning range (naming the frequency, its tick
        and chirp, and the range).
    """
    if isinstance(waveform, Mapping):
        waveform = waveform_from_dict(waveform)
    if not isinstance(waveform, Waveform):
        raise ConfigError(f"waveform must be a Waveform or a description mapping, got {type(waveform).__name__}")
    if isinstance(sample_rate_hz, bool) or not isinstance(sample_rate_hz, (int, float, np.number)) or not (
        math.isfinite(sample_rate_hz) and sample_rate_hz > 0
    ):
        raise ConfigError(f"sample_rate_hz = {sample_rate_hz!r} must be a finite number > 0")
    period = 1.0 / float(sample_rate_hz)
    if isinstance(gate_delay_s, bool) or not isinstance(gate_delay_s, (int, float, np.number)) or not (
        math.isfinite(gate_delay_s) and 0.0 <= gate_delay_s < period
    ):
        raise ConfigError(
            f"gate_delay_s = {gate_delay_s!r} s must be in [0, {period!r}) s (the tick period at "
            f"sample_rate_hz = {sample_rate_hz!r})")

    plan = waveform.tick_plan()
    _check_plan(plan, waveform.kind)
    inside = vf_table.contains(plan.freq_hz)
    if not np.all(inside):
        k = int(np.flatnonzero(~inside)[0])
        f = float(plan.freq_hz[k])
        raise ConfigError(
            f"waveform {waveform.kind!r}: tick {k} (chirp {plan.chirp[k]}, index {plan.index_in_chirp[k]}) "
            f"wants {f / 1e9:.6f} GHz ({f!r} Hz), outside the V-f table's tuning range "
            f"[{vf_table.f_min_hz / 1e9:.6f} GHz, {vf_table.f_max_hz / 1e9:.6f} GHz]")
    dac_code = _round_codes(plan, waveform, vf_table)
    tick_freq_hz = vf_table.freq_for(dac_code)

    sampled = np.flatnonzero(plan.gate)
    return Schedule(
        tick_period_s=period,
        gate_delay_s=float(gate_delay_s),
        dac_code=dac_code,
        tick_freq_hz=tick_freq_hz,
        element=plan.element,
        sample_mask=plan.gate,
        t_s=sampled * period + float(gate_delay_s),
        freq_hz=tick_freq_hz[sampled],
        sample_element=plan.element[sampled],
        phase=plan.phase[sampled],
        chirp=plan.chirp[sampled],
        ramp=plan.ramp[sampled],
        index_in_chirp=plan.index_in_chirp[sampled],
        waveform=waveform.to_dict(),
    )
