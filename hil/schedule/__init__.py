"""Waveform descriptions and their compilation into per-tick schedules.

``compile_schedule(waveform, vf_table=..., sample_rate_hz=..., gate_delay_s=...)`` turns a
waveform (or its ``{"kind": ...}`` description) into a :class:`Schedule`: the tables the
boards play on the shared tick and the per-sample labels the processing uses. The kinds
themselves live in :mod:`hil.methods` (one module per kind, waveform and processing).
"""

from hil.schedule.compiler import compile_schedule
from hil.schedule.types import SAMPLE_FIELDS, TICK_FIELDS, Schedule, TickPlan
from hil.schedule.waveforms import (
    WAVEFORMS,
    Waveform,
    known_kinds,
    register_waveform,
    waveform_class,
    waveform_from_dict,
)

__all__ = [
    "Schedule",
    "TickPlan",
    "TICK_FIELDS",
    "SAMPLE_FIELDS",
    "Waveform",
    "FmcwSawtooth",
    "SteppedSweep",
    "WAVEFORMS",
    "known_kinds",
    "register_waveform",
    "waveform_class",
    "waveform_from_dict",
    "compile_schedule",
]

_MOVED = {"FmcwSawtooth": "hil.methods.fmcw_sawtooth", "SteppedSweep": "hil.methods.stepped"}


def __getattr__(name: str):
    # The kinds moved to hil.methods; import lazily (hil.methods imports this package).
    if name in _MOVED:
        import importlib

        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
