"""Every shipped example, paced (mock real time on), for N frames: how many frames are lost.

Runs each ``examples/*.toml`` as ``hil acquire`` would (mock boards and RF world in their
own process unless the example says otherwise, recording, processing and the CAN object
list), with ``mock.realtime = true``, for ``--frames`` frames (default 500), plus
``examples/fmcw.toml`` with ``bench.frame_interval_s = 0`` (back to back). Prints a table
(frames lost, frame period, achieved frames/s against the clock's, host and mock process
CPU per frame, how far behind the clock the last frame arrived, load average at the start
of each run) and one JSON object on its last line:
``{"frames": N, "runs": [...], "all_kept": bool, "load_average": [start, end]}``.

The machine's load matters (the mock child and the host share its cores): read the load
average with the figures.

Usage: ``python bench/examples_paced.py [--frames 500] [--only NAME ...] [--set KEY=VALUE ...]``
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from paced_run import load_average, run_paced  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def main() -> None:
    parser = argparse.ArgumentParser(description="every shipped example, paced, frames lost")
    parser.add_argument("--frames", type=int, default=500)
    parser.add_argument("--only", nargs="*", default=None, help="example names (stem), default: all")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="applied to every run")
    args = parser.parse_args()
    runs = [(p.stem, p, []) for p in sorted(EXAMPLES.glob("*.toml"))]
    runs.append(("fmcw back to back", EXAMPLES / "fmcw.toml", ["bench.frame_interval_s=0"]))
    if args.only is not None:
        runs = [r for r in runs if r[0] in args.only or r[0].split()[0] in args.only]
    load0 = load_average()
    rows = []
    print(f"{'example':24s} {'lost':>9s} {'period ms':>9s} {'fps':>8s} {'clock fps':>9s} {'MB/s':>6s} "
          f"{'host ms':>8s} {'mock ms':>8s} {'behind s':>8s} {'load':>5s}")
    for name, path, extra in runs:
        r = run_paced(str(path), args.frames, overrides=[*args.set, *extra])
        row = {"example": name, **r.as_dict()}
        rows.append(row)
        print(f"{name:24s} {r.frames_lost:4d}/{args.frames:<4d} {r.frame_period_s * 1e3:9.3f} {r.frames_per_s:8.1f} "
              f"{1 / r.frame_period_s:9.1f} {r.sample_MBps:6.2f} {r.host_cpu_ms_per_frame:8.3f} "
              f"{r.mock_cpu_ms_per_frame:8.3f} {r.behind_s:8.3f} {r.load_average:5.2f}" + (f"  error: {r.error}" if r.error else ""),
              flush=True)
    out = {"frames": args.frames, "all_kept": all(r["frames_lost"] == 0 and not r["error"] for r in rows),
           "load_average": [round(load0, 2), round(load_average(), 2)],
           "runs": [{k: (round(v, 4) if isinstance(v, float) else v) for k, v in r.items()} for r in rows]}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
