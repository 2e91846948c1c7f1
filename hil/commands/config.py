"""``hil config show [CONFIG]`` and ``hil config validate CONFIG``."""
from __future__ import annotations

import argparse

from hil.commands import add_set_option

__all__ = ["add_parser"]


def _show(args: argparse.Namespace) -> int:
    import sys

    from hil.config import load_config
    from hil.derived import derive, format_derived, is_paced, warnings

    cfg = load_config(args.config, overrides=args.set)
    quantities = derive(cfg)
    print(cfg.to_toml().rstrip("\n"))
    # As TOML comments, so the output still loads: `hil config show > resolved.toml`.
    print("\n# Derived quantities (hil.derived; docs/configuration.md)")
    paced = is_paced(cfg)
    print(format_derived(quantities, prefix="# ", paced=paced))
    for line in warnings(quantities, paced=paced):  # also where a redirected stdout does not hide it
        print(f"hil config show: {line}", file=sys.stderr)
    return 0


def _validate(args: argparse.Namespace) -> int:
    from hil.config import load_config

    cfg = load_config(args.config, overrides=args.set)
    plan = cfg.waveform.tick_plan()
    print(f"{cfg.source}: valid ({cfg.bench.mode} bench, waveform {cfg.waveform.kind!r}, "
          f"{plan.n_ticks} ticks per frame, {cfg.bench.frames} frames)")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``hil config`` and its two sub-commands."""
    p = sub.add_parser("config", help="show or validate a bench config")
    actions = p.add_subparsers(dest="config_command", required=True)
    show = actions.add_parser("show", help="print the resolved config (defaults filled in) and derived quantities")
    show.add_argument("config", nargs="?", help="bench config (TOML); default: the built-in mock bench")
    add_set_option(show)
    show.set_defaults(func=_show)
    validate = actions.add_parser("validate", help="check a config; exit 0 if valid, 2 with the error if not")
    validate.add_argument("config", help="bench config (TOML)")
    add_set_option(validate)
    validate.set_defaults(func=_validate)
