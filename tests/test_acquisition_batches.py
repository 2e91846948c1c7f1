"""A session takes frames in batches: frames queued behind a slow consumer come as one batch,
are processed vectorised with the same targets as frame by frame, recorded and output, and
every frame's latency is reported."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from hil.acquisition import MAX_BATCH_FRAMES, batch_cap, latency_summary
from hil.bench import Bench
from hil.config import load_config
from hil.offline import reprocess_recording
from hil.output import decode_log
from hil.report import format_session

ROOT = Path(__file__).resolve().parents[1]


def test_frames_queued_behind_a_slow_consumer_come_in_batches_with_per_frame_targets(tmp_path):
    # 1.04 ms stepped frames, unpaced, inline: content does not depend on the machine's speed
    cfg = load_config(ROOT / "examples" / "stepped.toml", overrides=["mock.realtime=false", "mock.process=inline"])
    stalled = []

    def on_frame(frame, targets):
        if not stalled:  # the consumer stalls once: the frames streamed meanwhile queue up
            stalled.append(frame.index)
            time.sleep(1.0)

    out = tmp_path / "r.h5"
    with Bench.open(cfg) as bench:
        result = bench.acquire(150, out_path=out, on_frame=on_frame)
    assert result.ok and result.frames == 150 and result.invalid_frames == 0
    assert result.max_batch == batch_cap(bench.schedule.n_samples) == MAX_BATCH_FRAMES
    assert result.batches < result.frames  # some batches held several frames
    lat = result.latency_s
    assert lat["n"] == 150 and 0.0 <= lat["median"] <= lat["p99"] <= lat["max"]
    assert "latency         median" in format_session(result)
    # the live, batched processing gave exactly the rows of frame-by-frame reprocessing
    offline = reprocess_recording(out)
    assert offline.targets.size >= 3 * 150  # the scene's three targets in every frame
    assert offline.targets.tobytes() == offline.recorded_targets.tobytes()
    # the CAN output saw every frame (tracker) and sent one cycle per 5 ms slot of frame time:
    # frames at k x 1.04 ms, k < 150, fill slots 0..floor(149 x 1.04 / 5) = 0..30
    can = result.outputs["can"]
    slots = len({int(k * 1.04 // 5) for k in range(150)})
    assert slots == 31 and can["frames"] == 150 and can["cycles"] == slots
    assert len(decode_log(tmp_path / "can.blf")) == can["cycles_sent"] == slots - can["dropped_queue_full"]


def test_batch_cap_and_latency_summary():
    assert batch_cap(1024) == 64 and batch_cap(30720) == 34 and batch_cap(2**20) == 1 and batch_cap(2**22) == 1
    s = latency_summary(np.array([0.003, 0.001, np.nan, 0.002]))
    assert s == {"n": 3, "median": 0.002, "p99": np.percentile([0.001, 0.002, 0.003], 99), "max": 0.003}
    assert latency_summary(np.zeros(0))["n"] == 0
