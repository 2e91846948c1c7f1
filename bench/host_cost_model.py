"""Measure the host cost model of ``hil config show`` (``hil/host_cost.py``).

For every waveform kind (its example config) the script runs sessions on the mock bench as
a user runs them: paced (``mock.realtime = true``, frames back to back on the boards'
clock, ``bench.frame_interval_s = 0``), the mock boards and the RF world in their own
process (``mock.process = "separate"``, so their CPU is not counted), recording to a
temporary HDF5 file and sending the CAN object list as the example configures it; once as
shipped and once with ``MULT`` times the sweeps/chirps/pairs/cycles per frame (or ``1 /
MULT`` of them when ``MULT`` times does not fit the mock boards' tables: ``fmcw_sawtooth``,
``two_phase``). The host's CPU time per frame is that of the **whole host process**
(``time.process_time``: every thread - session, link readers, CAN sender, BLAS - and the
wake-ups of each), taken as the difference between a session of ``3 F`` frames and one of
``F`` frames divided by ``2 F``, so what a session costs once (recording created and closed,
boards armed, outputs opened) drops out; ``F`` is ``--frames`` or enough frames for three
seconds, whichever is more (``SHORT_S``). The lowest of ``--repeats`` such differences counts (other load
on a shared machine only adds). The two sizes give the line

    cost = per_frame + per_sample x samples_per_frame   (seconds of one core)

Prints one line per kind and, last, a JSON object with the constants. ``--write``
rewrites the ``MEASURED`` block of ``hil/host_cost.py`` with them (the date, the machine
and the load average at the start are stored beside them): re-measuring is

    .venv/bin/python bench/host_cost_model.py --write

Usage: ``python bench/host_cost_model.py [--frames 20] [--mult 4] [--repeats 2] [--kinds a,b] [--write]``
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHORT_S = 3.0  #: the short session lasts at least this long (the long one three times that)

#: Example config per kind and the key that scales the samples per frame.
KINDS = {
    "stepped": ("stepped.toml", "sweeps"),
    "pn_stepped": ("pn_stepped.toml", "sweeps"),
    "bitreversed": ("bitreversed.toml", "sweeps"),
    "band_hop": ("band_hop.toml", "sweeps"),
    "dual_cw": ("dual_cw.toml", "sweeps"),
    "dual_cw_random": ("dual_cw_random.toml", "sweeps"),
    "two_period": ("two_period.toml", "pairs"),
    "fmcw_pattern": ("fmcw_pattern.toml", "pairs"),
    "fmcw_sawtooth": ("fmcw.toml", "chirps"),
    "two_phase": ("two_phase.toml", "cycles"),
}


def _cost_per_frame(path: Path, knob: str, mult: float, frames: int, repeats: int) -> tuple[int, float]:
    """(samples per frame, host process CPU seconds per frame) of ``path`` with ``knob`` x ``mult``:
    the lowest of ``repeats`` differences between a session of 3 F frames and one of F frames."""
    from hil.bench import Bench
    from hil.config import load_config
    from hil.derived import frame_period_s

    base = load_config(str(path))
    value = max(1, round(getattr(base.waveform, knob) * mult))
    cfg = load_config(str(path), overrides=[f"waveform.{knob}={value}", "mock.realtime=true",
                                            'mock.process="separate"', "bench.frame_interval_s=0"])
    samples = int(cfg.waveform.tick_plan().gate.sum())
    # At least 3 s of frames: a scene's events at fixed times of a session (the default's
    # two targets cross 1.5 s in, a dozen frames refitted at ~3x the cost) then fall into
    # both sessions and cancel instead of being charged to the 2 F frames between them.
    short = max(frames, int(SHORT_S / frame_period_s(cfg)) + 1)
    costs = []
    with tempfile.TemporaryDirectory() as tmp, Bench.open(cfg) as bench:
        bench.acquire(3, out_path=Path(tmp) / "warm.h5")  # first-call costs: imports, plans, allocations
        for _ in range(repeats):
            cpu = []
            for n in (short, 3 * short):
                t0 = time.process_time()
                result = bench.acquire(n, out_path=Path(tmp) / f"r{n}.h5", overwrite=True)
                cpu.append(time.process_time() - t0)
                if not result.ok or result.frames != n or result.invalid_frames:
                    raise RuntimeError(f"{path.name}: {result.frames} of {n} frames, {result.invalid_frames} invalid "
                                       f"({result.error or 'paced: the machine may be too busy'})")
            costs.append((cpu[1] - cpu[0]) / (2 * short))
    return samples, min(costs)


def measure(kinds: list[str], *, frames: int, mult: int, repeats: int = 2) -> dict[str, tuple[float, float]]:
    """Constants ``(per_frame_s, per_sample_s)`` per kind, plus ``"default"`` (the largest of each)."""
    from hil.errors import ConfigError

    costs: dict[str, tuple[float, float]] = {}
    for kind in kinds:
        name, knob = KINDS[kind]
        path = ROOT / "examples" / name
        n1, c1 = _cost_per_frame(path, knob, 1, frames, repeats)
        try:
            n2, c2 = _cost_per_frame(path, knob, mult, frames, repeats)
        except ConfigError:  # MULT times the frame does not fit the boards' tables: 1 / MULT of it
            n2, c2 = _cost_per_frame(path, knob, 1 / mult, frames, repeats)
        per_sample = max(0.0, (c2 - c1) / (n2 - n1))
        per_frame = max(0.0, c1 - per_sample * n1)
        costs[kind] = (per_frame, per_sample)
        print(f"{kind:15s} {n1:7d} samples {c1 * 1e3:8.3f} ms   {n2:7d} samples {c2 * 1e3:8.3f} ms   "
              f"-> {per_frame * 1e3:.3f} ms + {per_sample * 1e9:.1f} ns/sample", flush=True)
    costs["default"] = (max(c[0] for c in costs.values()), max(c[1] for c in costs.values()))
    return costs


def write(costs: dict[str, tuple[float, float]], measured: str) -> Path:
    """Rewrite the MEASURED block of hil/host_cost.py."""
    path = ROOT / "hil" / "host_cost.py"
    text = path.read_text(encoding="utf-8")
    lines = [f"MEASURED = {measured!r}", "COSTS: dict[str, tuple[float, float]] = {"]
    lines += [f"    {kind!r}: ({pf:.4g}, {ps:.4g})," for kind, (pf, ps) in costs.items()]
    lines.append("}")
    block = "# BEGIN MEASURED (bench/host_cost_model.py --write)\n" + "\n".join(lines) + "\n# END MEASURED"
    new, n = re.subn(r"# BEGIN MEASURED.*?# END MEASURED", lambda _: block, text, flags=re.S)
    if n != 1:
        raise RuntimeError(f"{path}: no single MEASURED block to rewrite")
    path.write_text(new, encoding="utf-8")
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description="measure the host cost model of hil config show")
    parser.add_argument("--frames", type=int, default=20, help="frames of the short session (at least SHORT_S of them)")
    parser.add_argument("--mult", type=int, default=4, help="size factor of the second session")
    parser.add_argument("--repeats", type=int, default=2, help="session pairs per size (the lowest cost counts)")
    parser.add_argument("--kinds", default=",".join(KINDS), help="comma-separated kinds (default: all)")
    parser.add_argument("--write", action="store_true", help="store the constants in hil/host_cost.py")
    args = parser.parse_args()
    kinds = [k for k in args.kinds.split(",") if k]
    unknown = sorted(set(kinds) - set(KINDS))
    if unknown:
        parser.error(f"unknown kinds {unknown}; known: {', '.join(KINDS)}")
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    costs = measure(kinds, frames=args.frames, mult=args.mult, repeats=args.repeats)
    measured = (f"{datetime.date.today().isoformat()} on {platform.node()} ({os.cpu_count()} cores, "
                f"load average {load:.1f} at the start), whole host process CPU, paced, (3F - F frames) / 2F with F >= {args.frames} and >= {SHORT_S:g} s, "
                f"lowest of {args.repeats} per size, x1 and x{args.mult}")
    if args.write:
        print(f"wrote {write(costs, measured)}")
    print(json.dumps({"measured": measured, "seconds": round(time.perf_counter() - t0, 1),
                      "costs": {k: {"per_frame_s": pf, "per_sample_s": ps} for k, (pf, ps) in costs.items()}}))


if __name__ == "__main__":
    main()
