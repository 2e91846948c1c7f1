"""The ``hil`` command line."""
from __future__ import annotations

import argparse
import logging
import sys


def _cmd_selftest(args: argparse.Namespace) -> int:
    from hil.selftest import format_results, greet, run_mock_selftest

    if args.url:
        results = [greet(f"board {i}", url) for i, url in enumerate(args.url)]
    else:
        results = run_mock_selftest()
    print(format_results(results))
    failed = [r for r in results if r.hello is None or not r.ping_ok]
    print(f"\n{len(results) - len(failed)} of {len(results)} boards answered")
    return 1 if failed else 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hil", description="radar-hil bench driver and acquisition")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("selftest", help="start the mock boards (or open --url) and print each board's HELLO")
    p.add_argument("--url", action="append", help="greet a real board at this link URL instead (repeatable)")
    p.set_defaults(func=_cmd_selftest)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    level = [logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
