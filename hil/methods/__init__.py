"""Radar methods: one module per waveform ``kind``, holding the waveform and its processing.

A method is the pair that belongs together (docs/architecture.md, "Methods"):

* a **waveform** — a :class:`~hil.schedule.Waveform` subclass registered with
  :func:`~hil.schedule.register_waveform`: what the boards play, tick by tick;
* its **processing** — a plan factory registered here with :func:`register_method`:
  ``factory(schedule, **options)`` returns an object whose ``process(iq, frame_index)``
  turns one frame's I/Q into target rows of :data:`hil.processing.TARGET_DTYPE` (NaN
  where the method does not measure).

``options`` are the ``[processing]`` keys (:meth:`hil.config.ProcessingSection.plan_options`);
what only one method needs belongs to its waveform's fields, which reach the processing
through ``schedule.waveform``. Live sessions and offline reprocessing both call
:func:`processing_plan`, which looks the method up by the schedule's recorded ``kind``,
so a recording made today reprocesses with tomorrow's code. Shared DSP (FFT plans,
CFAR, sub-bin estimators, rearrangement, spectra) lives in :mod:`hil.processing` as
plain array functions; a method module adds no other module's kind.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from hil.errors import ConfigError
from hil.schedule.types import Schedule
from hil.schedule.waveforms import WAVEFORMS, Waveform

__all__ = ["FramePlan", "Method", "METHODS", "register_method", "method_of", "processing_plan"]


class FramePlan(Protocol):
    """What a method's processing factory returns."""

    def process(self, iq: Any, frame_index: int) -> np.ndarray:
        """Target rows (:data:`hil.processing.TARGET_DTYPE`) of one frame."""


@dataclass(frozen=True)
class Method:
    """A registered method: its kind, waveform class and processing factory."""

    kind: str
    waveform: type[Waveform]
    plan: Callable[..., FramePlan]


METHODS: dict[str, Method] = {}
"""Registry: ``kind`` -> :class:`Method`."""


def register_method(waveform: type[Waveform], plan: Callable[..., FramePlan]) -> Method:
    """Register ``plan`` as the processing of ``waveform`` (already a registered waveform)."""
    kind = waveform.kind
    if WAVEFORMS.get(kind) is not waveform:
        raise ConfigError(f"method {kind!r}: register its waveform with register_waveform first")
    if kind in METHODS and METHODS[kind].plan is not plan:
        raise ConfigError(f"method {kind!r} is already registered")
    METHODS[kind] = method = Method(kind, waveform, plan)
    return method


def method_of(kind: str) -> Method:
    """The method registered under ``kind``; :class:`ConfigError` naming the known kinds."""
    try:
        return METHODS[kind]
    except KeyError:
        raise ConfigError(f"waveform.kind = {kind!r} has no processing; known methods: {sorted(METHODS)}") from None


def processing_plan(schedule: Schedule, **options: Any) -> FramePlan:
    """The processing plan of ``schedule``'s method, built with the ``[processing]`` options."""
    return method_of(str(schedule.waveform.get("kind"))).plan(schedule, **options)


# Every method module registers itself on import; keep this list sorted.
from hil.methods import (  # noqa: E402,F401
    band_hop,
    bitreversed,
    dual_cw,
    dual_cw_random,
    fmcw_pattern,
    fmcw_sawtooth,
    pn_stepped,
    stepped,
    two_period,
    two_phase,
    two_phase_variable,
)
