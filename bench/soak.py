"""Soak: a long unpaced run with a fault mix on every link; nothing intact lost, nothing
damaged taken, memory flat.

    python bench/soak.py [--frames 20000]

The mock bench runs the built-in default scene with 8 chirps per frame (so 20,000 frames
take minutes, not hours), unpaced, with faults on all three links and one unplug/replug
of the ADC board part-way. Counted against what the mock injectors did:

* ``corrupted_injected`` / ``corrupted_detected``: frames sent with flipped bits or garbage
  runs, and the decoder errors the host counted for them (every board, host side);
* ``intact_lost``: frames none of whose blocks was damaged that the host marked invalid
  (frames of the unplug outage are not in the run: the session resumes for the frames
  still owed; the one frame in progress when the cable was pulled is counted apart, as
  ``frames_cut_by_outage``);
* ``targets_from_damaged_frames``: target rows of frames with a damaged block;
* ``rss_start_mb`` / ``rss_end_mb``: resident memory after the first tenth and at the end.

Prints a progress line now and then and, last, one JSON object.
"""
from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import tomli_w

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from benchutil import default_config_dict  # noqa: E402
from hil.bench import Bench  # noqa: E402
from hil.config import load_config_text  # noqa: E402
from hil.constants import C  # noqa: E402
from hil.recording import open_recording  # noqa: E402

ADC_FAULTS = {"bit_error_rate": 1e-6, "drop_prob": 0.005, "duplicate_prob": 0.005, "reorder_prob": 0.005,
              "garbage_prob": 0.005, "stall_prob": 0.0005, "stall_s": 0.05}
FOLLOWER_FAULTS = {"bit_error_rate": 1e-6, "drop_prob": 0.01, "garbage_prob": 0.01}


def rss_mb() -> float:
    """Resident set size now (Linux /proc), MB."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * resource.getpagesize() / 2**20


TARGET = {"range_m": 18.0, "velocity_mps": 0.0, "azimuth_deg": 10.0, "amplitude": 0.2}


def soak_config(n_frames: int):
    # Noise-free, ideal VCO, one stationary target: every frame must equal the closed form,
    # so a damaged frame taken as valid cannot hide.
    d = default_config_dict()
    d["waveform"]["chirps"] = 8
    d["calibration"] = {"mode": "linear", "f_min_hz": 76.0e9, "f_max_hz": 77.0e9}
    d["timing"]["block_samples"] = 512
    d["bench"].update({"stall_timeout_s": 0.5, "reconnect_s": 10.0})
    d["mock"].update({"process": "inline", "realtime": False, "noise_rms": 0.0, "ideal_vco": True, "targets": [TARGET], "faults": {
        "adc": {**ADC_FAULTS, "unplug_after_frames": max(1, n_frames // 2), "replug_after_s": 0.3},
        "modulator": FOLLOWER_FAULTS, "switch": FOLLOWER_FAULTS}})
    return load_config_text(tomli_w.dumps(d), source="bench/soak.py")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20_000)
    args = ap.parse_args()
    n = args.frames
    rss = {}
    t0 = time.monotonic()

    def progress(frame, targets):
        k = frame.index + 1
        if k == max(1, n // 10):
            rss["start"] = rss_mb()
        if k % max(1, n // 20) == 0:
            print(f"  {k}/{n} frames, {time.monotonic() - t0:.0f} s, rss {rss_mb():.1f} MB", flush=True)

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "soak.h5"
        with Bench.open(soak_config(n)) as bench:
            result = bench.acquire(n, out_path=path, on_frame=progress)
            rss["end"] = rss_mb()
            injectors = bench.mock.injectors
            blocks_per_frame = -(-bench.schedule.n_samples // bench.adc.config.block_samples)
            injected = sum(i.counters.tx_corrupted + i.counters.garbage for i in injectors.values())
            detected = sum(c["corrupted_detected"] for c in result.fault_counts.values())
            damaged_seqs = {tag[1] for tag in injectors["adc"].damaged if tag is not None}
            reconnects = result.reconnects
            per_board = {name: (i.counters.tx_corrupted + i.counters.garbage, result.fault_counts[name])
                         for name, i in injectors.items()}
            print(f"  per board (injected, host counts): {per_board}", flush=True)
        with open_recording(path) as rec:
            valid = np.asarray(rec.valid)
            n_targets = np.asarray(rec.n_targets)
            events = rec.events
            lab = rec.schedule.labels
            x = rec.positions_m[lab["element"].astype(int)]
            ref = np.exp(2j * np.pi * lab["freq_hz"] * (2 * TARGET["range_m"] - x * np.sin(np.radians(
                TARGET["azimuth_deg"]))) / C)
            wrong = np.zeros(valid.size, dtype=bool)  # valid but not the signal: damage taken
            for k in np.flatnonzero(valid):
                iq = np.asarray(rec.iq[int(k)])
                wrong[k] = abs(np.vdot(ref, iq)) / (np.linalg.norm(ref) * np.linalg.norm(iq) + 1e-30) < 0.9999
    # Stream seq = block counter & 0xFFFF, which restarts at each ARM: map the damaged
    # blocks to session frames segment by segment (the resume starts a new segment;
    # with 4 blocks a frame a segment is unambiguous up to 16,384 frames).
    resumed_at = [int(e["frame"]) for e in events if e["kind"] == b"reconnected"]
    starts = [0, *resumed_at]
    damaged = np.zeros(valid.size, dtype=bool)
    for seg, start in enumerate(starts):
        stop = starts[seg + 1] if seg + 1 < len(starts) else valid.size
        span = stop - start
        for seq in damaged_seqs:
            # A seq is ambiguous across 65536-block wraps and segments: mark every frame it
            # may name (conservative for intact_lost, strict for damaged frames with targets).
            for k in range(seq // blocks_per_frame, span, 65536 // blocks_per_frame):
                damaged[start + k] = True
    # The frame in progress when a link was lost is cut short by the outage, not by a fault.
    outage = np.zeros(valid.size, dtype=bool)
    for e in events:
        if e["kind"] == b"link_lost" and 0 < int(e["frame"]) <= valid.size:
            outage[int(e["frame"]) - 1] = True
    intact_lost = int(np.count_nonzero(~valid & ~damaged & ~outage))
    summary = {
        "frames": int(valid.size), "frames_valid": int(valid.sum()), "frames_invalid": int((~valid).sum()),
        "corrupted_injected": int(injected), "corrupted_detected": int(detected),
        "intact_lost": intact_lost,
        "targets_from_damaged_frames": int(n_targets[~valid].sum() + n_targets[wrong].sum()),
        "damaged_frames_taken_as_valid": int(wrong.sum()),
        "frames_cut_by_outage": int(np.count_nonzero(~valid & outage)),
        "reconnects": int(reconnects), "rss_start_mb": round(rss.get("start", float("nan")), 1),
        "rss_end_mb": round(rss["end"], 1), "wall_s": round(time.monotonic() - t0, 1),
        "session_error": result.error,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
