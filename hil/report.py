"""Text a person reads at the bench: target tables and session summaries."""
from __future__ import annotations

import numpy as np


def _cell(value: float, fmt: str) -> str:
    width = int(fmt.split(".")[0])
    return "-".rjust(width) if not np.isfinite(value) else format(value, fmt)


def format_targets(targets: np.ndarray, *, title: str = "") -> str:
    """A fixed-width table of target rows (range, velocity, azimuth, power)."""
    lines = [title] if title else []
    lines.append(f"{'#':>3} {'range m':>9} {'v m/s':>8} {'az deg':>7} {'power dB':>9}")
    for i, row in enumerate(targets):
        lines.append(
            f"{i:>3} {_cell(row['range_m'], '9.3f')} {_cell(row['velocity_mps'], '8.2f')} "
            f"{_cell(row['azimuth_deg'], '7.1f')} {_cell(row['power_db'], '9.1f')}"
        )
    if len(targets) == 0:
        lines.append("    (no targets)")
    return "\n".join(lines)


def format_session(result) -> str:
    """Summary lines of a :class:`~hil.acquisition.SessionResult`."""
    lines = [
        format_targets(result.targets_last_frame, title="Targets of the last valid frame:"),
        "",
        f"frames          {result.frames}",
        f"invalid frames  {result.invalid_frames}",
        "link errors     " + (", ".join(f"{k} {v}" for k, v in result.link_errors.items()) or "none"),
    ]
    lat = getattr(result, "latency_s", {})
    if lat and lat.get("n"):
        lines.append(f"latency         median {lat['median'] * 1e3:.2f} ms, p99 {lat['p99'] * 1e3:.2f} ms, "
                     f"max {lat['max'] * 1e3:.2f} ms (last block in -> targets recorded and output; "
                     f"{result.frames / max(1, result.batches):.1f} frames per batch, at most {result.max_batch})")
    if result.reconnects:
        lines.append(f"reconnects      {result.reconnects}")
    if result.events:
        lines.append("fault events    " + event_counts([(e["board"], e["kind"]) for e in result.events]))
    if result.path is not None:
        lines.append(f"recording       {result.path}")
    can = getattr(result, "outputs", {}).get("can")
    if can:
        lines.append(format_can_output(can))
    if result.error:
        lines.append(f"ENDED EARLY     {result.error}")
    for p in result.problems[:10]:
        lines.append(f"  problem: {p}")
    if len(result.problems) > 10:
        lines.append(f"  ... and {len(result.problems) - 10} more problems")
    return "\n".join(lines)


def event_counts(pairs) -> str:
    """``board kind xN, ...`` from (board, kind) pairs, in order of first appearance."""
    counts: dict[tuple[str, str], int] = {}
    for board, kind in pairs:
        counts[(board, kind)] = counts.get((board, kind), 0) + 1
    return ", ".join(f"{b} {k} x{n}" for (b, k), n in counts.items()) or "none"


def format_can_output(can: dict) -> str:
    """One line of the CAN object-list output summary (``SessionResult.outputs["can"]``)."""
    dropped = can["dropped_queue_full"] + can["dropped_bus_error"]
    text = (f"CAN output      {can['cycles_sent']} of {can['cycles']} cycles sent on {can['interface']} "
            f"{can['channel']!s} ({can['frames_sent']} frames, bus load {can['bus_load']:.1%} measured, "
            f"{can['worst_case_bus_load']:.1%} worst case at <= {can['max_objects']} objects)")
    if dropped or can["truncated_bus_error"]:
        text += (f"; DROPPED {can['dropped_queue_full']} (queue full) + {can['dropped_bus_error']} (bus error), "
                 f"{can['truncated_bus_error']} truncated")
    if can["objects_capped"]:
        text += f"; {can['objects_capped']} objects over the bus-load cap left out"
    if can["clipped"]:
        text += "; clipped " + ", ".join(f"{k} {v}" for k, v in sorted(can["clipped"].items()))
    if can["log"]:
        text += f"\nCAN log         {can['log']}"
    return text
