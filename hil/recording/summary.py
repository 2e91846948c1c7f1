"""Human-readable summary of a recording, for ``hil info RECORDING``."""

from __future__ import annotations

import json
import math
import os

import numpy as np

from hil.report import event_counts

from hil.recording.format import FrameStatus
from hil.recording.reader import Recording, open_recording

_MAX_TARGET_ROWS = 10  # of the last frame; a summary, not a dump


def _size(n_bytes: int) -> str:
    value = float(n_bytes)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if value < 1024.0 or unit == "GiB":
            return f"{value:.0f} {unit}" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1024.0
    raise AssertionError("unreachable")


def _num(value: float, spec: str) -> str:
    # spec is "<width>.<digits>f"; an unmeasured (NaN) field shows as a right-aligned "-"
    return f"{'-':>{spec.split('.')[0]}}" if math.isnan(value) else format(value, spec)


def _boards(rec: Recording) -> list[str]:
    lines = []
    for board, reply in rec.hello.items():
        # Fields of drivers.boards.Board.describe(): the HELLO reply plus info_* capabilities.
        name = reply.get("board_name", "?")
        serial = reply.get("serial", "?")
        firmware = ".".join(str(reply.get(k, "?")) for k in ("fw_major", "fw_minor", "fw_patch"))
        url = reply.get("url", "")
        lines.append(f"  {board}: {name}, serial {serial}, firmware {firmware}" + (f", link {url}" if url else ""))
    return lines or ["  (none)"]


def _status_counts(status: np.ndarray) -> str:
    parts = [f"{flag.name.lower()}={int(np.count_nonzero(status & flag.value))}" for flag in FrameStatus]
    return ", ".join(parts)


def _target_table(rec: Recording) -> list[str]:
    if rec.n_frames == 0:
        return []
    rows = rec.targets_of(rec.n_frames - 1)
    lines = [f"Last frame ({rec.n_frames - 1}) targets: {rows.size}"]
    if rows.size:
        lines.append(f"  {'range_m':>10} {'vel_mps':>9} {'az_deg':>8} {'power_db':>9}")
        for row in rows[:_MAX_TARGET_ROWS]:
            lines.append(
                f"  {_num(row['range_m'], '10.2f')} {_num(row['velocity_mps'], '9.2f')} "
                f"{_num(row['azimuth_deg'], '8.2f')} {_num(row['power_db'], '9.1f')}")
        if rows.size > _MAX_TARGET_ROWS:
            lines.append(f"  ... {rows.size - _MAX_TARGET_ROWS} more")
    return lines


def summarize(path: str | os.PathLike[str]) -> str:
    """Describe a recording in a few lines of text.

    Parameters
    ----------
    path : str or os.PathLike
        The recording.

    Returns
    -------
    str
        Format and version, provenance, boards (kind/serial/firmware), schedule size,
        frame counts (total, invalid, flagged), target count and the last frame's
        targets, file size and whether the writer closed the file cleanly.

    Raises
    ------
    RecordingError
        As :func:`open_recording`.
    """
    with open_recording(path) as rec:
        schedule = rec.schedule
        n_ticks = next(iter(schedule.ticks.values())).shape[0] if schedule.ticks else 0
        session = rec.session
        lines = [
            f"Recording {rec.path}",
            f"Format: {rec.attrs['format']} v{rec.format_version}",
            "Provenance: " + ", ".join(f"{k}={v}" for k, v in rec.provenance.items()),
            "Boards:",
            *_boards(rec),
            f"Schedule: {rec.n_samples} samples/frame, {n_ticks} ticks, "
            f"{rec.positions_m.size} elements, labels {sorted(schedule.labels)}",
            f"Frames: {rec.n_frames} committed, {int(np.count_nonzero(~rec.valid))} invalid, "
            f"{int(np.sum(rec.dropped_samples))} dropped samples ({_status_counts(rec.status)})",
            *_tables(rec),
            f"Targets: {rec.targets.size} rows",
            "Fault events: " + event_counts((e["board"].decode(), e["kind"].decode()) for e in rec.events),
            *(f"  {e['board'].decode()} link: {e['detail'].decode()}" for e in rec.events if e["kind"] == b"link_counts"),
            *_target_table(rec),
            f"File size: {_size(rec.file_size)}",
        ]
        if rec.closed_cleanly:
            lines.append(f"Closed cleanly: yes ({session['closed_utc']})")
        elif session["closed_utc"]:
            lines.append(f"Closed cleanly: no, session aborted ({session['end_error']})")
        else:
            lines.append("Closed cleanly: no (writer killed or still running)")
        lines.extend(_outputs(session.get("outputs", "")))
    return "\n".join(lines)


def _tables(rec) -> list[str]:
    """Frames per preloaded table, when the session chose one per frame."""
    recorded = rec.table_schedules
    if not recorded:
        return []
    counts = np.bincount(np.asarray(rec.table, dtype=np.int64)[np.asarray(rec.table) >= 0], minlength=len(recorded))
    return [f"Tables: {len(recorded)} preloaded, frames per table {[int(c) for c in counts]}"]


def _outputs(text: str) -> list[str]:
    """The session outputs' summaries (``session/outputs``, e.g. the CAN object list)."""
    if not text:
        return []
    from hil.report import format_can_output

    try:
        summaries = json.loads(text)
        return [format_can_output(summaries["can"])] if "can" in summaries else []
    except (ValueError, KeyError, TypeError) as exc:
        return [f"Outputs: unreadable summary ({exc})"]
