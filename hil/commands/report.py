"""``hil report RECORDING [--out FILE]``: one self-contained HTML file of a session."""
from __future__ import annotations

import argparse

__all__ = ["add_parser"]


def _run(args: argparse.Namespace) -> int:
    from hil.html_report import write_report

    print(write_report(args.recording, args.out, frame=args.frame))
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``hil report``."""
    p = sub.add_parser("report", help="write a self-contained HTML session report (config, boards, counters, "
                                      "events, plots)")
    p.add_argument("recording", help="path of a recording.h5")
    p.add_argument("--out", help="HTML file to write (default: <stem>_report.html next to the recording)")
    p.add_argument("--frame", type=int, default=-1, help="frame shown in detail (default: the last)")
    p.set_defaults(func=_run)
