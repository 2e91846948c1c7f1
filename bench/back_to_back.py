"""Back-to-back runs of examples/fmcw.toml with nothing lost (the reliability issue's check).

Unpaced (``[mock] realtime = false``, ``bench.frame_interval_s = 0``): RUNS runs of FRAMES
frames in a row; every frame must be valid and no run may end early. Paced (the mock ADC
on the wall clock, frames back to back at 8 MB/s, more than this host keeps up with): any
frame the host could not take must be OVERFLOW (dropped in the board and announced),
never GAP (lost on the link).

    python bench/back_to_back.py [--runs 10] [--frames 400]

Prints one line per run and, last, one JSON object.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np
import tomli_w

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drivers.stream_assembly import FrameStatus  # noqa: E402
from hil.bench import Bench  # noqa: E402
from hil.config import load_config_text  # noqa: E402
from hil.recording import open_recording  # noqa: E402


def fmcw_config(*, realtime: bool):
    d = tomllib.loads((ROOT / "examples" / "fmcw.toml").read_text())
    d["bench"]["frame_interval_s"] = 0.0
    d["mock"]["realtime"] = realtime
    return load_config_text(tomli_w.dumps(d), source=f"examples/fmcw.toml (back to back, realtime={realtime})")


def run(bench: Bench, n: int, path: Path) -> dict:
    t0 = time.monotonic()
    result = bench.acquire(n, out_path=path, overwrite=True)
    with open_recording(path) as rec:
        status = np.asarray(rec.status)
        out = {"frames": int(rec.n_frames), "valid": int(np.count_nonzero(rec.valid)),
               "gap": int(np.count_nonzero(status & FrameStatus.GAP)),
               "overflow": int(np.count_nonzero(status & FrameStatus.OVERFLOW)),
               "error": result.error, "wall_s": round(time.monotonic() - t0, 2)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--frames", type=int, default=400)
    args = ap.parse_args()
    summary = {"unpaced_runs": args.runs, "frames_per_run": args.frames}
    with tempfile.TemporaryDirectory() as tmp:
        unpaced = []
        with Bench.open(fmcw_config(realtime=False)) as bench:
            for i in range(args.runs):
                r = run(bench, args.frames, Path(tmp) / f"unpaced{i}.h5")
                print(f"unpaced run {i}: {r}", flush=True)
                unpaced.append(r)
        with Bench.open(fmcw_config(realtime=True)) as bench:
            paced = run(bench, args.frames, Path(tmp) / "paced.h5")
        print(f"paced run: {paced}", flush=True)
    summary.update({
        "unpaced_frames_invalid": sum(r["frames"] - r["valid"] for r in unpaced),
        "unpaced_runs_ended_early": sum(bool(r["error"]) or r["frames"] != args.frames for r in unpaced),
        "paced_frames": paced["frames"], "paced_valid": paced["valid"],
        "paced_overflow": paced["overflow"], "paced_gap": paced["gap"],
    })
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
