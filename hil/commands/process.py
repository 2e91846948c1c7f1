"""``hil process RECORDING... [--set processing.KEY=VALUE] [--out DIR]``: offline and batch reprocessing."""
from __future__ import annotations

import argparse

from hil.commands import add_set_option

__all__ = ["add_parser"]


def _line(summary: dict) -> str:
    same = "identical to the recorded targets" if summary["matches_recorded"] else "differ from the recorded targets"
    return (f"{summary['recording']}: {summary['valid_frames']}/{summary['frames']} valid frames, "
            f"{summary['targets']} targets ({same}) -> {summary['targets_csv']}")


def _run(args: argparse.Namespace) -> int:
    from hil.offline import check_offline_overrides, process_recording

    overrides = check_offline_overrides(args.set)  # usage errors before any work (exit 2)
    # One recording, or --workers 0: here, in order; a cluster costs seconds to start.
    if args.scheduler is None and (args.workers == 0 or len(args.recording) == 1):
        failed = 0
        for path in args.recording:
            try:
                print(_line(process_recording(path, overrides=overrides, out_dir=args.out)))
            except Exception as exc:  # report it; the other recordings still run
                failed += 1
                print(f"{path}: FAILED: {type(exc).__name__}: {exc}")
        return 1 if failed else 0

    from tqdm import tqdm

    from hil.batch import process_many

    tqdm.monitor_interval = 0
    with tqdm(total=len(args.recording), desc="process", unit="recording") as bar:
        def done(item) -> None:
            bar.write(_line(item.summary) if item.ok else f"{item.path}: FAILED: {item.error}")
            bar.update(1)

        items = process_many(args.recording, overrides=overrides, out_dir=args.out, scheduler=args.scheduler,
                             n_workers=args.workers, on_done=done)
    failed = [i for i in items if not i.ok]
    print(f"{len(items) - len(failed)} of {len(items)} recordings processed"
          + (f"; failed: {', '.join(str(i.path) for i in failed)}" if failed else ""))
    return 1 if failed else 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``hil process``."""
    p = sub.add_parser("process", help="re-run the processing on recorded I/Q (many recordings in parallel on Dask)")
    p.add_argument("recording", nargs="+", help="recording.h5 files")
    p.add_argument("--out", help="directory for <name>.targets.csv and <name>.summary.json (default: next to each "
                                 "recording)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler of an existing cluster (tcp://host:8786); "
                                                          "default: a local cluster of processes")
    p.add_argument("--workers", type=int, default=None,
                   help="local cluster size (default: one per recording, at most the CPU count); 0 = no Dask, "
                        "one after the other in this process (the default for a single recording)")
    add_set_option(p, what="the recorded [processing] settings (processing.* keys only)")
    p.set_defaults(func=_run)
