"""One self-contained HTML file per session, to attach to a test ticket (``hil report``).

Everything is inside the file: the plots are base64 PNGs in ``data:`` URIs, the style is
inline, and nothing refers to the network, so it opens the same on an offline PC. It
shows the config (resolved TOML), the derived quantities, each board's HELLO and
capabilities, the summary counters, the fault and problem events the recording holds
(invalid frames with their status bits and dropped samples, the session's end error),
the last frame's targets and the plots of :mod:`hil.plots`.
"""
from __future__ import annotations

import base64
import html
import io
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from hil import plots
from hil.config import load_config_text
from hil.derived import derive
from hil.errors import ConfigError
from hil.recording import FrameStatus, Recording, open_recording

__all__ = ["render_report", "write_report"]

_STYLE = """
body { font-family: sans-serif; margin: 1.5em auto; max-width: 1000px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; border-bottom: 1px solid #ccc; margin-top: 1.6em; }
table { border-collapse: collapse; margin: 0.5em 0; } td, th { border: 1px solid #ccc; padding: 2px 8px; }
th { background: #f0f0f0; text-align: left; } td.num { text-align: right; font-family: monospace; }
pre { background: #f7f7f7; padding: 0.6em; overflow-x: auto; font-size: 0.85em; }
.bad { color: #b00; font-weight: bold; } .ok { color: #070; } img { max-width: 100%; }
"""

_MAX_EVENTS = 200  # invalid frames listed; the count says how many more


def _e(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _table(rows: list[tuple[Any, ...]], header: tuple[str, ...] | None = None, num_cols: tuple[int, ...] = ()) -> str:
    out = ["<table>"]
    if header:
        out.append("<tr>" + "".join(f"<th>{_e(h)}</th>" for h in header) + "</tr>")
    for row in rows:
        cells = [f'<td class="num">{_e(c)}</td>' if i in num_cols else f"<td>{_e(c)}</td>" for i, c in enumerate(row)]
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _png_data_uri(fig: Any) -> str:
    buf = io.BytesIO()
    plots.save_figure(fig, buf)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _flags(status: int) -> str:
    names = [f.name for f in FrameStatus if f.value and status & f.value]
    return ", ".join(n for n in names if n) or "none"


def _num(value: float, spec: str) -> str:
    return "-" if not math.isfinite(value) else format(value, spec)


def _sections(rec: Recording, frame: int) -> list[str]:
    parts: list[str] = []
    name = plots.config_name(rec)
    session = rec.session
    valid = np.asarray(rec.valid, dtype=bool)
    status = np.asarray(rec.status)
    dropped = np.asarray(rec.dropped_samples)
    ok = rec.closed_cleanly and not session.get("end_error")
    verdict = ('<span class="ok">closed cleanly</span>' if ok else
               f'<span class="bad">{"ended early: " + _e(session.get("end_error")) if session.get("end_error") else "not closed cleanly (writer killed or still running)"}</span>')
    parts.append(f"<h1>Session report: {_e(name)} ({_e(rec.path.name)})</h1>")
    parts.append(f"<p>{_e(rec.path)} &mdash; {verdict}</p>")

    counters = [
        ("frames committed", rec.n_frames), ("valid frames", int(valid.sum())), ("invalid frames", int((~valid).sum())),
        ("dropped samples", int(dropped.sum())), ("target rows", int(rec.targets.size)),
        *[(f"frames flagged {f.name}", int(np.count_nonzero(status & f.value))) for f in FrameStatus if f.value],
        ("samples per frame", rec.n_samples), ("file size (bytes)", rec.file_size),
        ("closed (UTC)", session.get("closed_utc") or "-"),
    ]
    parts.append("<h2>Summary</h2>" + _table(counters, num_cols=(1,)))

    events = [(int(k), f"{float(rec.t0_s[k]):.6f}", _flags(int(status[k])), int(dropped[k]))
              for k in np.flatnonzero(~valid | (status != 0))[:_MAX_EVENTS]]
    parts.append("<h2>Fault and problem events</h2>")
    if session.get("end_error"):
        parts.append(f'<p class="bad">Session ended early: {_e(session["end_error"])}</p>')
    if events:
        parts.append(_table(events, ("frame", "start (s)", "status", "dropped samples"), num_cols=(0, 1, 3)))
        more = int(np.count_nonzero(~valid | (status != 0))) - len(events)
        if more > 0:
            parts.append(f"<p>... and {more} more flagged frames</p>")
    elif not session.get("end_error"):
        parts.append("<p>None recorded: every frame valid, no status bits set.</p>")

    try:
        cfg = load_config_text(rec.config_toml, source=str(rec.path))
        rows = [(q.label, q.shown(), q.formula) for q in derive(cfg)]
        parts.append("<h2>Derived quantities</h2>" + _table(rows, ("quantity", "value", "formula"), num_cols=(1,)))
    except ConfigError as exc:  # a recording from an older config schema still gets a report
        parts.append(f"<h2>Derived quantities</h2><p class='bad'>config does not load here: {_e(exc)}</p>")

    parts.append("<h2>Boards (HELLO and capabilities)</h2>")
    for board, reply in rec.hello.items():
        parts.append(f"<h3>{_e(board)}</h3>" + _table(sorted((k, v) for k, v in reply.items())))
    parts.append("<h2>Provenance</h2>" + _table(sorted(rec.provenance.items())))

    if rec.n_frames:
        k = frame % rec.n_frames
        rows = [(i, _num(t["range_m"], ".3f"), _num(t["velocity_mps"], ".2f"), _num(t["azimuth_deg"], ".1f"),
                 _num(t["power_db"], ".1f")) for i, t in enumerate(rec.targets_of(k))]
        parts.append(f"<h2>Targets of frame {k}</h2>")
        parts.append(_table(rows, ("#", "range (m)", "velocity (m/s)", "azimuth (deg)", "power (dBFS)"),
                            num_cols=(0, 1, 2, 3, 4)) if rows else "<p>no targets</p>")

    parts.append("<h2>Plots</h2>")
    figs = plots.figures(rec, frame)
    for fig_name, fig in figs.items():
        parts.append(f'<figure><img alt="{_e(fig_name)}" src="{_png_data_uri(fig)}"></figure>')
    if not figs:
        parts.append("<p>no committed frames to plot</p>")
    parts.append("<h2>Configuration (resolved)</h2><pre>" + _e(rec.config_toml) + "</pre>")
    return parts


def render_report(path: str | os.PathLike[str], *, frame: int = -1) -> str:
    """The HTML text of the report of one recording (``frame``: the one shown in detail)."""
    with open_recording(path) as rec:
        body = "\n".join(_sections(rec, frame))
        title = f"{plots.config_name(rec)} ({rec.path.name})"
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>radar-hil session report: {_e(title)}</title><style>{_STYLE}</style></head>\n"
            f"<body>\n{body}\n</body></html>\n")


def write_report(path: str | os.PathLike[str], out: str | os.PathLike[str] | None = None, *,
                 frame: int = -1) -> Path:
    """Write the report of ``path`` to ``out`` (default ``<stem>_report.html`` next to it); returns the file."""
    src = Path(path)
    target = Path(out) if out is not None else src.with_name(f"{src.stem}_report.html")
    text = render_report(src, frame=frame)
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(text, encoding="utf-8")
    return target
