"""The highest paced rate the whole mock bench sustains with no frame lost, found by bisection.

"The whole mock bench" is what ``hil acquire`` runs: the mock boards and the RF world in
their own process (``[mock] process = "separate"``, every board on loopback TCP), the
host reading, assembling, processing, recording and sending the CAN object list, the
mock ADC paced by the wall clock (``mock.realtime = true``). A rate passes when a run of
``--duration`` seconds (default 60) at that rate loses no frame (no gap, no overflow,
every frame delivered) and its last frame reaches the host within ``--max-behind`` seconds
(default 1) of the clock's end of the run (loopback socket buffers hold megabytes, so a
host that falls behind can lose nothing for a while; a host that keeps up is never far
behind).

Two searches, each a bisection on a log scale between a rate that passes and one that
fails (or the config's ceiling, where frames follow each other back to back):

- frames per second with 1,024-sample frames: ``examples/stepped.toml`` (8 sweeps of 128
  one-tick steps plus 2 blank ticks, 1,024 samples) at a 4 MHz sample clock (0.26 ms
  frames, ceiling 3,846 frames/s); ``bench.frame_interval_s`` = 1 / rate sets the rate;
  without the CAN object list, whose bus-load budget refuses frame periods this short;
- MB/s of samples with large frames: ``examples/fmcw.toml`` (16,384 samples = 64 KiB per
  frame) at a 10 MHz sample clock (1.65 ms frames, ceiling 39.7 MB/s), recorded without
  compression (the example's gzip costs the host ~3 ms per such frame);
  ``bench.frame_interval_s`` = frame bytes / rate.

``--set KEY=VALUE`` (repeatable) applies to both searches' configs.

Then the built-in default config, paced, for ``--duration`` seconds: host process CPU per
frame (``time.process_time`` of the whole ``hil`` process, every thread) and the real-time
factor = frame duration / that.

Prints each trial as it goes and one JSON object on its last line: ``max_frames_per_s``,
``max_sample_MBps``, ``host_ms_per_frame_default``, ``real_time_factor_default``, the
trials, and the load average at the start and end (the machine may be shared).

Usage: ``python bench/max_rate.py [--duration 60] [--steps 6] [--only frames|bytes|default]``
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from paced_run import PacedRun, load_average, run_paced  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

#: 1,024-sample frames: the stepped example at 4 MHz (1,040 ticks = 0.26 ms).
#: No CAN object list: its bus-load budget refuses frame periods this short (the 95-bit
#: Obj_0_Status alone exceeds 0.6 x 1 Mbit/s x 0.15 ms), as it would for a user.
FRAMES_CONFIG = (str(EXAMPLES / "stepped.toml"), ["timing.sample_rate_hz=4e6", "timing.gate_delay_s=0.2e-6",
                                                   "output.can.enabled=false"])
FRAMES_TICKS, FRAMES_RATE_HZ = 1040, 4e6
#: Large frames: the FMCW example at 10 MHz (16,512 ticks = 1.65 ms, 16,384 samples = 64 KiB).
#: Recorded without compression: gzip alone costs the host ~3 ms per 64 KiB frame (measured
#: 7.4 against 4.2 ms host CPU per frame at 50 frames/s, load average 7), which caps any
#: stream near 20 MB/s on one core; ``--set recording.compression=gzip`` measures it.
BYTES_CONFIG = (str(EXAMPLES / "fmcw.toml"), ["timing.sample_rate_hz=10e6", "timing.gate_delay_s=0.06e-6",
                                               "recording.compression=none"])
BYTES_TICKS, BYTES_RATE_HZ, BYTES_PER_FRAME = 16512, 10e6, 16384 * 4


EXTRA: list[str] = []  #: --set overrides for both searches


def _trial(label: str, config: tuple[str, list[str]], interval_s: float, duration_s: float, max_behind_s: float,
           trials: list[dict]) -> bool:
    n = max(20, int(round(duration_s / interval_s)))
    run: PacedRun = run_paced(config[0], n, overrides=[*config[1], *EXTRA, f"bench.frame_interval_s={interval_s!r}",
                                                        f"bench.frames={n}"])
    ok = run.frames_lost == 0 and not run.error and run.behind_s <= max_behind_s
    row = {"search": label, "interval_s": interval_s, "ok": ok, **run.as_dict()}
    trials.append({k: (round(v, 6) if isinstance(v, float) else v) for k, v in row.items()})
    print(f"  {label}: {1 / interval_s:8.1f} frames/s, {run.sample_MBps:6.2f} MB/s over {run.wall_s:5.1f} s: "
          f"lost {run.frames_lost}/{n}, behind {run.behind_s:6.3f} s, host {run.host_cpu_ms_per_frame:.3f} ms/frame, "
          f"mock {run.mock_cpu_ms_per_frame:.3f} ms/frame, load {run.load_average:.2f} -> {'pass' if ok else 'FAIL'}"
          + (f" ({run.error})" if run.error else ""), flush=True)
    return ok


def _bisect(label: str, config, rate_of, interval_of, lo: float, hi: float, steps: int, duration_s: float,
            max_behind_s: float, trials: list[dict]) -> float:
    """Largest rate in [lo, hi] that passes (0 if lo fails); log-scale bisection, ``steps`` trials after the ends."""
    if _trial(label, config, interval_of(hi), duration_s, max_behind_s, trials):
        return hi  # the config's ceiling: frames back to back
    if not _trial(label, config, interval_of(lo), duration_s, max_behind_s, trials):
        return 0.0
    for _ in range(steps):
        mid = math.sqrt(lo * hi)
        if _trial(label, config, interval_of(mid), duration_s, max_behind_s, trials):
            lo = mid
        else:
            hi = mid
    return lo


def main() -> None:
    parser = argparse.ArgumentParser(description="highest paced rate of the whole mock bench, by bisection")
    parser.add_argument("--duration", type=float, default=60.0, help="seconds per trial (default 60)")
    parser.add_argument("--steps", type=int, default=6, help="bisection steps per search after the two ends")
    parser.add_argument("--max-behind", type=float, default=1.0, help="seconds the last frame may be late")
    parser.add_argument("--only", choices=("frames", "bytes", "default"), action="append")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="for both searches")
    args = parser.parse_args()
    EXTRA[:] = args.set
    only = set(args.only or ("frames", "bytes", "default"))
    trials: list[dict] = []
    load0 = load_average()
    out: dict = {}
    if "frames" in only:
        ceiling = FRAMES_RATE_HZ / FRAMES_TICKS
        print(f"frames/s, 1,024-sample frames (ceiling {ceiling:.1f})", flush=True)
        out["max_frames_per_s"] = _bisect("frames", FRAMES_CONFIG, None, lambda r: 1.0 / r, 200.0, ceiling,
                                          args.steps, args.duration, args.max_behind, trials)
    if "bytes" in only:
        ceiling = BYTES_PER_FRAME * BYTES_RATE_HZ / BYTES_TICKS / 1e6
        print(f"MB/s of samples, {BYTES_PER_FRAME}-byte frames (ceiling {ceiling:.1f})", flush=True)
        out["max_sample_MBps"] = _bisect("bytes", BYTES_CONFIG, None, lambda r: BYTES_PER_FRAME / (r * 1e6), 2.0,
                                         ceiling, args.steps, args.duration, args.max_behind, trials)
    if "default" in only:
        print("built-in default config, paced", flush=True)
        probe = run_paced(None, 1, warmup=0)
        n = max(20, int(round(args.duration / probe.frame_period_s)))
        run = run_paced(None, n)
        trials.append({"search": "default", **{k: (round(v, 6) if isinstance(v, float) else v)
                                               for k, v in run.as_dict().items()}})
        print(f"  default: {n} frames of {run.frame_duration_s * 1e3:.2f} ms, lost {run.frames_lost}, host "
              f"{run.host_cpu_ms_per_frame:.3f} ms/frame, mock {run.mock_cpu_ms_per_frame:.3f} ms/frame, "
              f"load {run.load_average:.2f}", flush=True)
        out["host_ms_per_frame_default"] = run.host_cpu_ms_per_frame
        out["real_time_factor_default"] = run.frame_duration_s * 1e3 / run.host_cpu_ms_per_frame
        out["frames_lost_default"] = run.frames_lost
    out["duration_s"] = args.duration
    out["overrides"] = args.set
    out["load_average"] = [round(load0, 2), round(load_average(), 2)]
    out["trials"] = trials
    for key in ("max_frames_per_s", "max_sample_MBps", "host_ms_per_frame_default", "real_time_factor_default"):
        if key in out:
            print(f"{key:28s} {out[key]:10.3f}")
    print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in out.items()}))


if __name__ == "__main__":
    main()
