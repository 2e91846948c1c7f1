"""The ``hil`` command line: acquire, selftest, devices, info, recover, plot, can-decode, config, process, report, calibrate, mock."""
from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import NoReturn

from drivers.errors import DeviceError
from hil.commands import add_set_option
from hil.commands import config as config_command
from hil.commands import mock as mock_command
from hil.commands import process as process_command
from hil.commands import report as report_command
from hil.errors import HilError, RecordingError


def _cmd_selftest(args: argparse.Namespace) -> int:
    from hil.selftest import format_results, greet, run_mock_selftest

    results = [greet(f"board {i}", url) for i, url in enumerate(args.url)] if args.url else run_mock_selftest()
    print(format_results(results))
    failed = [r for r in results if r.hello is None or not r.ping_ok]
    print(f"\n{len(results) - len(failed)} of {len(results)} boards answered")
    return 1 if failed else 0


def _warn_loads(cfg) -> None:
    """Say before the run when the config cannot keep up (hil.derived.warnings; hil config show)."""
    from hil.derived import derive, is_paced, warnings

    for line in warnings(derive(cfg), paced=is_paced(cfg)):
        print(f"hil acquire: {line}", file=sys.stderr, flush=True)


def _cmd_acquire(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    tqdm.monitor_interval = 0  # no monitor thread: bars here are updated from one loop

    from hil.bench import Bench, preflight
    from hil.config import load_config
    from hil.report import format_session

    # Every check runs before any board is started and before the output is touched.
    cfg = load_config(args.config, overrides=args.set)
    preflight(cfg)
    n_frames = args.frames if args.frames is not None else cfg.bench.frames
    out_dir = Path(args.out if args.out is not None else cfg.recording.out_dir)
    where = "--out" if args.out is not None else f"recording.out_dir (in {cfg.source})"
    if out_dir.exists() and not out_dir.is_dir():
        raise RecordingError(f"{where} = {str(out_dir)!r} is a file, not a directory")
    out_path = out_dir / "recording.h5"
    if out_path.exists() and not args.overwrite:
        # Refuse before touching any board: nothing is lost, nothing half-done.
        raise RecordingError(f"{out_path} already exists; pass --overwrite to replace it or --out for another directory")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RecordingError(f"{where} = {str(out_dir)!r}: cannot create the directory: {exc.strerror or exc}") from exc
    print(f"config: {cfg.source}  mode: {cfg.bench.mode}  frames: {n_frames}")
    _warn_loads(cfg)
    bars: dict[str, tqdm] = {}

    def setup_progress(stage: str, done: int, total: int) -> None:
        bar = bars.get(stage) or bars.setdefault(stage, tqdm(total=total, desc=f"{stage:11s}", unit="step"))
        bar.update(done - bar.n)
        if done >= total:
            bar.close()

    with Bench.open(cfg, progress=setup_progress) as bench:
        for name, board in bench.boards.items():
            h = board.hello
            print(f"  {name:9s} {board.url}  {h.board_name} serial {h.serial} fw {h.fw_major}.{h.fw_minor}.{h.fw_patch}")
        with tqdm(total=n_frames, desc="acquire    ", unit="frame") as bar:
            result = bench.acquire(n_frames, out_path=out_path, overwrite=args.overwrite,
                                   on_frame=lambda frame, targets: bar.update(1))
    print(format_session(result))
    if args.plot and out_path.exists():
        from hil.plots import plot_recording

        for png in plot_recording(out_path, out_dir=out_dir):
            print(f"plot            {png}")
    return 0 if result.ok else 1


def _cmd_devices(args: argparse.Namespace) -> int:
    from hil.devices import format_devices

    print(format_devices())
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    from hil.recording import summarize

    print(summarize(args.recording))
    return 0


def _cmd_recover(args: argparse.Namespace) -> int:
    from hil.recording import needs_recovery, recover_recording

    if not needs_recovery(args.recording):
        print(f"{args.recording}: opens in every HDF5 reader already; nothing to recover")
        return 0
    dest = recover_recording(args.recording, args.out, in_place=args.in_place, overwrite=args.overwrite)
    print(f"{dest}: recovered from {args.recording}; opens in every HDF5 reader (h5py, h5dump, HDFView, MATLAB)")
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from hil.plots import plot_recording

    paths = plot_recording(args.recording, frame=args.frame, out_dir=args.out)
    for p in paths:
        print(p)
    if not paths:
        print(f"{args.recording}: no committed frames to plot")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line usage error (exit status 2), like every other refusal of ``hil``."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _frame_count(text: str) -> int:
    """``--frames``: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer (frames to acquire, >= 1)") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be >= 1 (frames to acquire)")
    return value


# -- hil can-decode (CAN object-list output, docs/can-output.md) -------------------------
def _cmd_can_decode(args: argparse.Namespace) -> int:
    from hil.output import decode_log, format_cycles

    if not Path(args.log).is_file():
        raise RecordingError(f"{args.log}: no such CAN log file")
    print(format_cycles(decode_log(args.log)))
    return 0


def _add_can_decode(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("can-decode", help="print the object-list cycles of a CAN log (BLF or ASC) with the ARS 408 DBC")
    p.add_argument("log", help="path of a .blf or .asc log written by the CAN output")
    p.set_defaults(func=_cmd_can_decode)


# --- hil calibrate (issue 6, seed 003 claims 3 and 12) -------------------------------------
def _cmd_calibrate(args: argparse.Namespace) -> int:
    from hil.bench import Bench
    from hil.calibration import calibrate_vf
    from hil.vf_file import save_vf_file

    with Bench.connect(args.config) as bench:
        cal, mod = bench.config.calibration, bench.modulator
        table = calibrate_vf(mod, points=cal.points, gate_time_s=cal.gate_time_s)
        h = mod.hello
        doc = save_vf_file(args.out, table, serial=h.serial, board_name=h.board_name,
                           firmware=f"{h.fw_major}.{h.fw_minor}.{h.fw_patch}", gate_time_s=cal.gate_time_s)
    fit = doc["fit"]
    print(f"{args.out}: {len(table.codes)} points from {mod.url} (board {h.serial}), "
          f"{fit['f_min_hz'] / 1e9:.6f}..{fit['f_max_hz'] / 1e9:.6f} GHz, "
          f"{fit['straight_line_max_dev_hz'] / 1e6:.1f} MHz from a straight line")
    return 0


def _add_calibrate(sub) -> None:
    p = sub.add_parser("calibrate", help="measure the VCO's V-f curve through the modulator's counter and store it")
    p.add_argument("config", nargs="?", help="bench config (TOML); [calibration] points and gate_time_s are used")
    p.add_argument("--out", default="vf_calibration.json", help="file to write (default: vf_calibration.json)")
    p.set_defaults(func=_cmd_calibrate)
# --- end hil calibrate -----------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="hil", description="radar-hil bench driver and acquisition")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("acquire", help="run an acquisition session and record it")
    p.add_argument("config", nargs="?", help="bench config (TOML); default: the built-in mock bench")
    p.add_argument("--frames", type=_frame_count, help="number of frames, >= 1 (default: bench.frames of the config)")
    p.add_argument("--out", help="output directory for recording.h5 (default: recording.out_dir)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing recording.h5")
    p.add_argument("--plot", action="store_true", help="write the recording's PNG plots (hil plot) at the end of the run")
    add_set_option(p)
    p.set_defaults(func=_cmd_acquire)

    p = sub.add_parser("selftest", help="start the mock boards (or open --url) and print each board's HELLO")
    p.add_argument("--url", action="append", help="greet a real board at this link URL instead (repeatable)")
    p.set_defaults(func=_cmd_selftest)

    p = sub.add_parser("devices", help="list serial ports, USB devices and CAN interfaces")
    p.set_defaults(func=_cmd_devices)

    p = sub.add_parser("info", help="summarise a recording")
    p.add_argument("recording", help="path of a recording.h5")
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser("recover", help="make a crashed session's recording open in every HDF5 reader")
    p.add_argument("recording", help="path of a recording.h5 left by a killed session")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--out", help="write the recovered file here (default: <name>.recovered.h5 beside it)")
    where.add_argument("--in-place", action="store_true", help="replace the original once the copy is complete")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.set_defaults(func=_cmd_recover)

    p = sub.add_parser("plot", help="write PNG plots of a recording (range profile, targets, I/Q, V-f calibration)")
    p.add_argument("recording", help="path of a recording.h5")
    p.add_argument("--frame", type=int, default=-1, help="frame to show (default: the last)")
    p.add_argument("--out", help="directory for the PNGs (default: next to the recording)")
    p.set_defaults(func=_cmd_plot)

    _add_can_decode(sub)
    # Commands in their own modules (hil/commands/): one line each here.
    config_command.add_parser(sub)
    mock_command.add_parser(sub)
    process_command.add_parser(sub)
    report_command.add_parser(sub)
    _add_calibrate(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    level = [logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except KeyboardInterrupt:
        # The session has already closed its recording (marked as interrupted).
        print(f"hil {args.command}: interrupted", file=sys.stderr)
        return 130
    except (HilError, DeviceError) as exc:
        # Typed errors carry a message made for the user; a traceback would only hide it.
        print(f"hil {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
