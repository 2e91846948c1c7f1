"""Session outputs besides the recording: the ARS 408 object list on CAN (docs/can-output.md).

The session calls one :class:`SessionOutputs` per processed **valid** frame
(``outputs.frame(index, t_s, rows)``) and closes it at the end (``outputs.close()`` ->
summary dict). An invalid frame produces no output.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hil.output.ars408 import ObjectListEncoder, dbc_path, dyn_prop, load_dbc
from hil.output.can_output import CanObjectOutput, OutputError, object_cap
from hil.output.decode import Cycle, decode_log, format_cycles

__all__ = ["SessionOutputs", "open_outputs", "resolve_log_path", "CanObjectOutput", "OutputError",
           "ObjectListEncoder", "object_cap", "dbc_path", "load_dbc", "dyn_prop", "Cycle", "decode_log",
           "format_cycles"]


def resolve_log_path(log: str, recording_path: str | Path | None) -> Path | None:
    """``[output.can] log`` as a path: relative paths next to the recording; none without one."""
    if not log:
        return None
    path = Path(log)
    if path.is_absolute():
        return path
    if recording_path is None:
        return None  # no recording, no place to put a relative log
    return Path(recording_path).parent / path


class SessionOutputs:
    """The outputs of one session (today the CAN object list, when enabled)."""

    def __init__(self, can_output: CanObjectOutput | None = None) -> None:
        self.can = can_output

    def frame(self, frame_index: int, t_s: float, rows: np.ndarray) -> None:
        """One processed valid frame's target rows at time ``t_s`` (s since the session's first tick)."""
        if self.can is not None:
            self.can.frame(frame_index, t_s, rows)

    def close(self) -> dict[str, Any]:
        """Stop every output; their summaries by name (``{"can": {...}}``; empty if none ran)."""
        out: dict[str, Any] = {}
        if self.can is not None:
            out["can"] = self.can.close()
            self.can = None
        return out


def open_outputs(cfg: Any, *, frame_period_s: float, recording_path: str | Path | None) -> SessionOutputs:
    """The outputs ``cfg.output`` enables, opened (bus, log) for one session.

    Raises
    ------
    OutputError
        If the bus or the log cannot be opened, or the budget does not hold one status message.
    """
    section = cfg.output.can
    if not section.enabled:
        return SessionOutputs()
    return SessionOutputs(CanObjectOutput(section, frame_period_s=frame_period_s,
                                          log_path=resolve_log_path(section.log, recording_path)))
