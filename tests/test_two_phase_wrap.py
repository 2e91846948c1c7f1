"""A target at an end of the unambiguous span kept on its side across frames
(hil.methods.two_phase_wrap; US 7,928,897 B2 Eq. 12 with d = 1.46 lambda at Eq. 14's limit)."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from hil.methods.two_phase_wrap import WrapMemory
from mocks.rf import ArrayGeometry, PointTarget, RfWorld

ROOT = Path(__file__).resolve().parents[1]
FRAMES = 16


def _setup():
    spec = importlib.util.spec_from_file_location("close_targets_000", ROOT / "bench" / "close_targets_000.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.run_targets([(30.0, 1.0, 0.0, 0.05)], 1)  # builds the seed's schedule and plan
    return mod._SETUP


@pytest.fixture(scope="module")
def frames():
    """Frames of one target at 19.98 deg receding at 8 m/s, back to back from t = 0, at a
    noise (2e-3, amplitude 0.05) whose sine error (~5e-4) spans the 6e-4 between the
    target and the span's end (+-20.03 deg)."""
    s = _setup()
    world = RfWorld(targets=[PointTarget(25.0, 8.0, 19.98, 0.05)], array=ArrayGeometry(s.positions), vco=s.vco,
                    noise_rms=2e-3, adc_bits=12, seed=5)
    duration = s.tables.element.size * s.tables.tick_period_s
    return s.plan, [world.synthesize_frame(s.tables, k * duration).iq for k in range(FRAMES)]


def _run(plan, iqs, *, memory: bool) -> list[np.ndarray]:
    plan.wrap.clear()
    out = []
    for k, iq in enumerate(iqs):
        if not memory:
            plan.wrap.clear()  # each frame alone: what the processing did before the memory
        out.append(plan.process(iq, k))
    return out


def test_a_target_at_the_spans_end_stays_on_its_side(frames):
    """Each frame alone reports the target at the other end in some frames (the scene is
    ambiguous: the reference the fix is judged against); with the previous frames' targets
    every frame from the fourth on reports it on its side, within 0.3 deg."""
    plan, iqs = frames
    alone = _run(plan, iqs, memory=False)
    assert all(r.size == 1 for r in alone)
    wrong_alone = sum(float(r["azimuth_deg"][0]) < 0 for r in alone)
    assert wrong_alone >= 2
    kept = _run(plan, iqs, memory=True)
    az = np.array([float(r["azimuth_deg"][0]) for r in kept])
    assert np.all(np.abs(az[3:] - 19.98) < 0.3), az
    # range and velocity are the frame's own: the memory changes only the azimuth
    for a, b in zip(alone, kept):
        np.testing.assert_array_equal(a["range_m"], b["range_m"])
        np.testing.assert_array_equal(a["velocity_mps"], b["velocity_mps"])


def test_reprocessing_in_order_is_bit_for_bit(frames):
    """The state comes from the frames in order: a second run through the same frames
    (``hil process``) gives the same rows bit for bit; a frame index that does not
    increase starts afresh (the first frame's rows again)."""
    plan, iqs = frames
    first = _run(plan, iqs, memory=True)
    again = _run(plan, iqs, memory=True)
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)
    plan.process(iqs[5], 5)
    np.testing.assert_array_equal(plan.process(iqs[0], 0), first[0])


def test_only_ambiguous_rows_near_the_ends_move():
    """Closed form on rows: a row at 0 deg or one whose match is far in range is left as
    it is; a row at -20.02 deg matched to a target kept at +19.99 deg is moved to the
    candidate one period (lambda / d) up."""
    lam_over_d = 1 / 1.46
    mem = WrapMemory(period_sine=lam_over_d, azimuth_min_deg=-20.0, azimuth_max_deg=20.0)
    mem.resolve([(30.0, 5.0, 19.99, -20.0), (50.0, 1.0, 0.0, -20.0)], 0)
    got = mem.resolve([(30.3, 5.1, -20.02, -20.0), (50.2, 1.0, 0.5, -20.0), (70.0, 5.0, -20.02, -20.0)], 1)
    want = np.degrees(np.arcsin(np.sin(np.radians(-20.02)) + lam_over_d))
    assert got[0][2] == pytest.approx(want, abs=1e-9) and got[0][:2] == (30.3, 5.1)
    assert got[1] == (50.2, 1.0, 0.5, -20.0) and got[2] == (70.0, 5.0, -20.02, -20.0)


def test_a_session_keeps_the_side_and_reprocesses_bit_for_bit(tmp_path):
    """The real session (mock boards inline, unpaced) of ``examples/two_phase.toml`` with one
    target at 19.98 deg at noise 2e-3, 10 frames recorded: from the fourth frame on the
    recorded azimuth is on its side, and ``hil process`` (reprocess_recording, frames in
    order) reproduces the recorded rows exactly."""
    import tomllib

    import tomli_w

    from hil.bench import Bench
    from hil.config import load_config_text
    from hil.offline import reprocess_recording

    d = tomllib.loads((ROOT / "examples" / "two_phase.toml").read_text())
    d["mock"].update({"realtime": False, "process": "inline", "noise_rms": 2e-3, "seed": 5,
                      "targets": [{"range_m": 25.0, "velocity_mps": 8.0, "azimuth_deg": 19.98, "amplitude": 0.05}]})
    d.get("output", {}).pop("can", None)
    cfg = load_config_text(tomli_w.dumps(d), source="<wrap session>")
    out = tmp_path / "rec.h5"
    with Bench.open(cfg) as bench:
        result = bench.acquire(10, out_path=out)
    assert result.ok and not result.invalid_frames
    again = reprocess_recording(out)
    assert again.matches_recorded
    assert again.targets.tobytes() == again.recorded_targets.tobytes()
    rows = again.recorded_targets
    late = rows[(rows["frame"] >= 3) & (np.abs(rows["range_m"] - 25.0) < 5.0)]
    assert late.size >= 7 and np.all(np.abs(late["azimuth_deg"] - 19.98) < 0.3), late["azimuth_deg"]


def test_reprocessing_skips_clipped_frames_as_the_session_does(tmp_path):
    """A session records a clipped frame (ADC at full scale) with no targets and does not
    feed it to the plan; ``hil process`` must do the same, or a plan's state across frames
    (and the frame's own rows) would differ from the session's. One target at amplitude 3
    (full scale 1) clips every frame: recorded and reprocessed targets are both none."""
    from benchutil import config_with

    from hil.bench import Bench
    from hil.offline import reprocess_recording
    from hil.recording import open_recording

    cfg = config_with(mock={"targets": [{"range_m": 15.0, "velocity_mps": 0.0, "azimuth_deg": 0.0, "amplitude": 3.0}]})
    out = tmp_path / "clipped.h5"
    with Bench.open(cfg) as bench:
        result = bench.acquire(2, out_path=out)
    assert result.clipped_frames == 2
    with open_recording(out) as rec:
        assert np.all(np.asarray(rec.valid)) and np.asarray(rec.targets).size == 0
    again = reprocess_recording(out)
    assert again.targets.size == 0 and again.matches_recorded


def test_a_pair_at_opposite_ends_within_one_gate_is_no_worse_than_each_frame_alone():
    """Review 8, 4.1: two targets 0.5 m and 0.2 m/s apart, at the two ends of the span
    (+19.98 and -19.97 deg), fall in one another's gate (2 m, 1 m/s). A history shared
    between them kept one row at the wrong end for the whole run (21 of 60 rows wrong
    against 7 of 60 with each frame alone, through a session). Only a one-to-one match
    carries a history, so the memory may not do worse than no memory here."""
    s = _setup()
    targets = [(25.0, 8.0, 19.98), (25.5, 8.2, -19.97)]
    world = RfWorld(targets=[PointTarget(r, v, az, 0.05) for r, v, az in targets], array=ArrayGeometry(s.positions),
                    vco=s.vco, noise_rms=2e-3, adc_bits=12, seed=7)
    duration = s.tables.element.size * s.tables.tick_period_s
    iqs = [world.synthesize_frame(s.tables, k * duration).iq for k in range(FRAMES)]

    def wrong(rows_per_frame) -> int:
        n = 0
        for k, rows in enumerate(rows_per_frame):
            t_mid = (k + 0.5) * duration
            for row in rows:
                j = int(np.argmin([abs(row["range_m"] - (r + v * t_mid)) for r, v, _ in targets]))
                n += int(np.sign(row["azimuth_deg"]) != np.sign(targets[j][2]))
        return n

    alone = wrong(_run(s.plan, iqs, memory=False))
    kept = wrong(_run(s.plan, iqs, memory=True))
    assert kept <= alone, (kept, alone)
