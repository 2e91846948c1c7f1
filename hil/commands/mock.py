"""``hil mock serve [CONFIG]``: the mock boards and the RF world as a server other programs reach."""
from __future__ import annotations

import argparse

from hil.commands import add_set_option

__all__ = ["add_parser"]


def _serve(args: argparse.Namespace) -> int:
    from hil.config import load_config
    from hil.mockserver import run_server

    cfg = load_config(args.config, overrides=args.set)
    return run_server(cfg, port_base=args.port, exit_on_eof=args.exit_on_eof, socketcand_port=args.socketcand)


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``hil mock`` and its sub-command ``serve``."""
    p = sub.add_parser("mock", help="run the mock bench as a server other programs reach")
    actions = p.add_subparsers(dest="mock_command", required=True)
    serve = actions.add_parser(
        "serve", help="serve the three mock boards on 127.0.0.1 (socket:// URLs) until Ctrl-C",
        description="Runs the mock boards and the RF world of CONFIG's [mock] section and serves each board "
                    "on a TCP port of 127.0.0.1, printing one line per board: NAME socket://127.0.0.1:PORT. "
                    "Put those URLs in [links] of a bench.mode = \"hardware\" config to acquire from them.")
    serve.add_argument("config", nargs="?", help="bench config (TOML); default: the built-in mock bench")
    serve.add_argument("--port", type=int, default=0, metavar="BASE",
                       help="modulator on BASE, RF switch on BASE+1, ADC board on BASE+2 (default: free ports)")
    serve.add_argument("--exit-on-eof", action="store_true",
                       help="also stop when standard input reaches end of file (for a parent holding a pipe)")
    serve.add_argument("--socketcand", type=int, nargs="?", const=0, default=None, metavar="PORT",
                       help="put the RF switch on a classic CAN bus served through the socketcand protocol on "
                            "127.0.0.1:PORT (default: a free port); prints 'switch can://socketcand/...' and "
                            "'can-bus can://socketcand/bench?host=..&port=..' for python-can clients")
    add_set_option(serve)
    serve.set_defaults(func=_serve)
