"""Several schedules preloaded on the boards and one chosen per frame during a run.

A waveform may describe several tables (:meth:`hil.schedule.Waveform.table_variants`;
today the variable ``dt`` of ``two_phase``, claims 4 and 12). The bench compiles each into
a schedule, pads them to one length (gate closed, DAC code and element held, so every
frame keeps one interval and one number of samples), uploads schedule ``k`` as table ``k``
to the modulator, the switch and the ADC board before the run, and selects the first one.
During the run the host sends ADC_TABLE_NEXT to the ADC board (the clock master), which
applies it at its next frame boundary and drives the id on the shared tick line for the
followers; no upload and no re-arm in the loop (docs/protocol.md 8.1). Every frame's
stream blocks say which table it was played from, so the processing (live and offline)
uses that frame's schedule and the recording stores it (``frames/table``, ``tables/<k>``).

:class:`TableSelection` is the session's side: it hands each frame to the method's
selector (registered per waveform kind with :func:`register_selector`) with the table the
frame was played from, and asks the ADC board for the selector's next choice.
"""
from __future__ import annotations

import logging
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from drivers.errors import NakError
from firmware_protocol.messages import NakCode
from hil.errors import ConfigError
from hil.schedule import Schedule, compile_schedule
from hil.schedule.waveforms import Waveform

__all__ = ["compile_tables", "pad_schedule", "register_selector", "TableSelection", "table_selection",
           "table_records"]

log = logging.getLogger(__name__)


class Selector(Protocol):
    """What a method's per-frame table chooser offers (e.g. ``VariableDeltaT``)."""

    current: int  #: the table it wants the next frame played from

    def process(self, iq: Any, frame_index: int, t_s: float, *, table: int | None = None) -> Any:
        """Process a frame played from ``table`` (centre time ``t_s``); result has ``.rows``."""


_SELECTORS: dict[str, Callable[..., Selector]] = {}


def register_selector(kind: str, factory: Callable[..., Selector]) -> None:
    """Register ``factory(schedules, base, *, frame_interval_s, **plan_options) -> Selector``
    for the waveform ``kind`` (called by the method's module on import)."""
    _SELECTORS[kind] = factory


def pad_schedule(schedule: Schedule, n_ticks: int) -> Schedule:
    """``schedule`` lengthened to ``n_ticks`` ticks: the last tick's DAC code and element
    held, the gate closed (the samples and their labels are unchanged)."""
    extra = int(n_ticks) - schedule.n_ticks
    if extra < 0:
        raise ConfigError(f"cannot pad a schedule of {schedule.n_ticks} ticks to {n_ticks}")
    if extra == 0:
        return schedule
    ticks = {
        "dac_code": np.concatenate([schedule.dac_code, np.full(extra, schedule.dac_code[-1])]),
        "freq_hz": np.concatenate([schedule.tick_freq_hz, np.full(extra, schedule.tick_freq_hz[-1])]),
        "element": np.concatenate([schedule.element, np.full(extra, schedule.element[-1])]),
        "sample_mask": np.concatenate([schedule.sample_mask, np.zeros(extra, dtype=bool)]),
    }
    return Schedule.from_tables(ticks, schedule.labels(), tick_period_s=schedule.tick_period_s,
                                gate_delay_s=schedule.gate_delay_s, waveform=schedule.waveform)


def compile_tables(waveform: Waveform, *, vf_table: Any, sample_rate_hz: float,
                   gate_delay_s: float) -> tuple[list[Schedule], int]:
    """Every table of ``waveform`` compiled and padded to one length, and the first's index.

    Raises
    ------
    ConfigError
        If the tables take different numbers of samples per frame (the host assembles
        frames of one size).
    """
    variants, base = waveform.table_variants()
    schedules = [compile_schedule(w, vf_table=vf_table, sample_rate_hz=sample_rate_hz, gate_delay_s=gate_delay_s)
                 for w in variants]
    if len(schedules) == 1:
        return schedules, 0
    counts = sorted({s.n_samples for s in schedules})
    if len(counts) != 1:
        raise ConfigError(f"waveform ({waveform.kind}): its tables take {counts} samples per frame; "
                          "per-frame table selection needs one count")
    n = max(s.n_ticks for s in schedules)
    return [pad_schedule(s, n) for s in schedules], base


class TableSelection:
    """The session's per-frame table selection.

    Parameters
    ----------
    schedules : sequence of Schedule
        The tables on the boards (id = index), padded to one length.
    base : int
        The table every run starts with (selected before ARM).
    selector : Selector
        The method's chooser.
    adc : ADCBoard driver
        Where ADC_TABLE_NEXT goes (:meth:`drivers.boards.ADCBoard.select_next`).
    """

    def __init__(self, schedules: Sequence[Schedule], base: int, selector: Selector, adc: Any) -> None:
        self.schedules = list(schedules)
        self.base = int(base)
        self.selector = selector
        self.adc = adc
        self.requested = self.base
        self.requests = 0  #: ADC_TABLE_NEXT requests sent
        self.frames_per_table = [0] * len(self.schedules)

    def armed(self, adc: Any) -> None:
        """A run (re)started: the boards play the base table again (``adc``: the driver now in use)."""
        self.adc = adc
        self.requested = self.base

    def process(self, iq: np.ndarray, index: int, t0_s: float, table: int) -> np.ndarray:
        """Target rows of session frame ``index`` (first tick at ``t0_s``), played from ``table``."""
        if not 0 <= table < len(self.schedules):
            raise ConfigError(f"frame {index}: played from table {table}, the session preloaded "
                              f"{len(self.schedules)} (0..{len(self.schedules) - 1})")
        self.frames_per_table[table] += 1
        t_mid = t0_s + float(self.schedules[table].t_s.mean())
        return self.selector.process(iq, index, t_mid, table=table).rows

    def request_next(self) -> None:
        """Ask the ADC board for the selector's choice if it differs from the last request."""
        want = int(self.selector.current)
        if want == self.requested:
            return
        try:
            first = self.adc.select_next(want)
        except NakError as exc:
            if exc.code != NakCode.BAD_STATE:
                raise
            # the board has played every frame of its run already (the host is behind)
            log.debug("table %d not requested: %s", want, exc)
            self.requested = want
            return
        log.debug("table %d requested, from frame %d of the run", want, first)
        self.requested = want
        self.requests += 1

    def summary(self) -> dict[str, Any]:
        """Frames processed per table and requests sent (for the session result)."""
        return {"frames_per_table": list(self.frames_per_table), "requests": self.requests}


def table_selection(bench: Any, frame_interval_s: float, **plan_options: Any) -> TableSelection | None:
    """The selection of an open bench with several tables, or None (one table)."""
    schedules = getattr(bench, "tables", None) or []
    if len(schedules) < 2:
        return None
    kind = str(schedules[0].waveform.get("kind"))
    import hil.methods  # noqa: F401  (registers the selectors)

    factory = _SELECTORS.get(kind)
    if factory is None:
        raise ConfigError(f"waveform kind {kind!r} has several tables but no per-frame selector")
    selector = factory(schedules, bench.base_table, frame_interval_s=frame_interval_s, **plan_options)
    return TableSelection(schedules, bench.base_table, selector, bench.adc)


def table_records(bench: Any) -> list[tuple[dict, dict, dict]]:
    """``(labels, ticks, attrs)`` of every preloaded table for the recording (empty for one)."""
    schedules = getattr(bench, "tables", None) or []
    if len(schedules) < 2:
        return []
    return [(s.labels(), s.ticks(), {"tick_period_s": s.tick_period_s, "gate_delay_s": s.gate_delay_s,
                                     "waveform": dict(s.waveform)}) for s in schedules]
