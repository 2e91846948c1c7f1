"""Waveform descriptions and their compilation into per-tick schedules.

``compile_schedule(waveform, vf_table=..., sample_rate_hz=..., gate_delay_s=...)`` turns a
waveform (or its ``{"kind": ...}`` description) into a :class:`Schedule`: the tables the
boards play on the shared tick and the per-sample labels the processing uses.
"""

from hil.schedule.compiler import compile_schedule
from hil.schedule.types import SAMPLE_FIELDS, TICK_FIELDS, Schedule, TickPlan
from hil.schedule.waveforms import (
    WAVEFORMS,
    FmcwSawtooth,
    SteppedSweep,
    Waveform,
    register_waveform,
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
    "register_waveform",
    "waveform_from_dict",
    "compile_schedule",
]
