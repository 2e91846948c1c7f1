"""Sub-commands of ``hil`` that live in their own modules.

Each module has ``add_parser(subparsers)`` (which sets ``func``) so :mod:`hil.cli` only
wires them in; :func:`add_set_option` is the shared ``--set key=value`` option.
"""
from __future__ import annotations

import argparse

__all__ = ["add_set_option"]


def add_set_option(parser: argparse.ArgumentParser, *, what: str = "the config") -> None:
    """Add the repeatable ``--set KEY=VALUE`` option (collected in ``args.set``)."""
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE",
        help=f"override a key of {what}, e.g. --set mock.noise_rms=0.01 (dotted key, TOML value; repeatable)")
