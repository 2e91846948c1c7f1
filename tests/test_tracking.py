"""Tracker: synthetic tracks with closed-form truth (constant velocity, crossings, drops, ID pool)."""
from __future__ import annotations

import numpy as np
import pytest

from hil.processing import make_targets
from hil.tracking import Tracker, TrackingError, benedict_beta

DT = 0.033


def rows_at(t, r0, v, *, measure_v=False, az=None, frame=0):
    """Target rows of constant-velocity targets at time t (range ascending like a detector)."""
    r = np.asarray(r0, float) + np.asarray(v, float) * t
    vel = np.asarray(v, float) if measure_v else None
    rows = make_targets(frame, r, np.full(r.size, -20.0), velocity_mps=vel, azimuth_deg=az)
    order = np.argsort(rows["range_m"], kind="stable")
    return rows[order], order


def run(tracker, times, r0, v, **kw):
    """Feed the targets at each time; return ids per frame, indexed by the target (not the row)."""
    out = []
    for k, t in enumerate(times):
        rows, order = rows_at(t, r0, v, frame=k, **kw)
        ids = tracker.update(rows, t)
        by_target = np.empty_like(ids)
        by_target[order] = ids
        out.append(by_target)
    return np.array(out)


def test_constant_velocity_targets_keep_ids_and_rates_converge_to_truth():
    r0, v = [10.0, 25.0, 60.0], [5.0, -12.0, 0.0]
    trk = Tracker()
    times = np.arange(120) * DT
    ids = run(trk, times, r0, v)
    assert (ids == ids[0]).all()                          # every frame, same ID per target
    assert sorted(ids[0]) == [0, 1, 2]
    assert all(t.confirmed for t in trk.tracks)
    # alpha-beta has no steady-state error on a constant-velocity path (closed form truth)
    for k, tid in enumerate(ids[0]):
        track = trk.track(int(tid))
        assert track.range_m == pytest.approx(r0[k] + v[k] * times[-1], abs=1e-9)
        assert track.range_rate_mps == pytest.approx(v[k], abs=1e-9)
        assert np.isnan(track.velocity_mps)             # no velocity was ever measured
        assert np.isnan(track.azimuth_deg)


def test_variable_frame_spacing():
    rng = np.random.default_rng(8)
    times = np.cumsum(rng.uniform(0.02, 0.06, 80))
    r0, v = [15.0, 40.0], [20.0, -8.0]
    trk = Tracker()
    ids = run(trk, times, r0, v)
    assert (ids == ids[0]).all()
    for k, tid in enumerate(ids[0]):
        assert trk.track(int(tid)).range_rate_mps == pytest.approx(v[k], abs=1e-6)


def test_confirmation_m_of_n():
    trk = Tracker(confirm_m=2, confirm_n=3)
    one = make_targets(0, [20.0], [-10.0])
    trk.update(one, 0.0)
    assert not trk.tracks[0].confirmed
    trk.update(make_targets(1, [], []), DT)            # miss: 1 hit of 2 updates, still possible
    assert len(trk.tracks) == 1 and not trk.tracks[0].confirmed
    trk.update(one, 2 * DT)                            # second hit within the first 3 updates
    assert trk.tracks[0].confirmed and trk.tracks[0].id == 0


def test_single_clutter_detection_dies_tentative_and_its_id_goes_to_the_back():
    trk = Tracker(confirm_m=2, confirm_n=3, max_tracks=4)
    trk.update(make_targets(0, [20.0], [-10.0]), 0.0)
    trk.update(make_targets(1, [], []), DT)
    trk.update(make_targets(2, [], []), 2 * DT)       # 1 hit in 3 updates: cannot confirm any more
    assert trk.tracks == []
    ids = trk.update(make_targets(3, [50.0], [-10.0]), 3 * DT)
    assert ids.tolist() == [1]                        # never-used IDs before the recycled 0


def test_crossing_in_range_without_velocity_keeps_identities():
    # A recedes, B approaches; they meet at t = 0.5 s (both at 25 m); detections merge there
    r0, v = [20.0, 30.0], [10.0, -10.0]
    trk = Tracker()
    times = np.arange(40) * DT
    ids_before = run(trk, times[:14], r0, v)
    a_id, b_id = ids_before[-1]
    # the two frames around the crossing (0.462 s, 0.495 s) see nothing (merged): tracks coast
    for t in times[14:16]:
        trk.update(make_targets(0, [], []), t)
    after = run(trk, times[16:], r0, v)
    assert (after[:, 0] == a_id).all() and (after[:, 1] == b_id).all()
    assert trk.track(int(a_id)).range_rate_mps == pytest.approx(10.0, abs=1e-6)


def test_crossing_with_measured_velocity_through_the_meeting_frame():
    r0, v = [20.0, 30.0], [10.0, -10.0]
    trk = Tracker()
    times = np.arange(0, 1.2, 0.025)                  # 0.5 s is an update: the rows coincide there
    ids = run(trk, times, r0, v, measure_v=True)
    assert (ids == ids[0]).all()                      # velocity gating tells them apart


def test_dropped_detections_coast_then_delete_and_a_return_gets_a_new_id():
    trk = Tracker(max_misses=3)
    times = np.arange(40) * DT
    keep = np.ones(times.size, bool)
    keep[10:12] = False                               # 2 misses: coast, keep the ID
    keep[20:23] = False                               # 3 misses: deleted
    seen = []
    for k, t in enumerate(times):
        rows = make_targets(k, [30.0 + 4.0 * t] if keep[k] else [], [-10.0] if keep[k] else [])
        ids = trk.update(rows, t)
        seen.append(int(ids[0]) if keep[k] else None)
    assert set(seen[:20]) - {None} == {0}
    assert set(seen[23:]) == {1}                      # old track died; ID 0 not reused while 1.. are free


def test_new_target_gets_a_new_id_and_others_keep_theirs():
    trk = Tracker()
    for k in range(10):
        ids = trk.update(make_targets(k, [10.0, 30.0], [-5.0, -5.0]), k * DT)
    assert ids.tolist() == [0, 1]
    ids = trk.update(make_targets(10, [10.0, 20.0, 30.0], [-5.0] * 3), 10 * DT)
    assert ids.tolist() == [0, 2, 1]


def test_id_pool_recycles_only_dead_ids_and_counts_overflow():
    trk = Tracker(max_tracks=3, max_misses=1, confirm_m=1)
    ids = trk.update(make_targets(0, [10.0, 20.0, 30.0], [-5.0] * 3), 0.0)
    assert ids.tolist() == [0, 1, 2]
    ids = trk.update(make_targets(1, [10.0, 20.0, 30.0, 40.0], [-5.0] * 4), DT)
    assert ids.tolist() == [0, 1, 2, -1] and trk.untracked == 1
    ids = trk.update(make_targets(2, [10.0, 30.0, 40.0], [-5.0] * 3), 2 * DT)  # 20 m gone: ID 1 dies
    assert ids.tolist() == [0, 2, 1]                  # 1 is free again, and only now


def test_azimuth_nan_tolerant_filter():
    trk = Tracker()
    az = [np.nan, 4.0, np.nan, 4.0, 4.0, np.nan, 4.0]
    for k, a in enumerate(az):
        trk.update(make_targets(k, [20.0], [-10.0], azimuth_deg=[a]), k * DT)
    t = trk.tracks[0]
    assert t.id == 0 and t.azimuth_deg == pytest.approx(4.0, abs=1e-9)
    # a detection at the same range but far off in azimuth is another target
    ids = trk.update(make_targets(9, [20.0, 20.0], [-10.0, -10.0], azimuth_deg=[4.0, -30.0]), 9 * DT)
    assert ids.tolist() == [0, 1]


def test_deterministic():
    rng = np.random.default_rng(3)
    frames = [make_targets(k, np.sort(rng.uniform(5, 80, rng.integers(0, 8))), -10.0) for k in range(60)]
    a, b = Tracker(), Tracker()
    for k, rows in enumerate(frames):
        np.testing.assert_array_equal(a.update(rows, k * DT), b.update(rows, k * DT))


def test_bad_input_is_named():
    trk = Tracker()
    trk.update(make_targets(0, [10.0], [-1.0]), 1.0)
    with pytest.raises(TrackingError, match="not after the previous update"):
        trk.update(make_targets(1, [10.0], [-1.0]), 1.0)
    with pytest.raises(TrackingError, match="range_m must be finite"):
        trk.update(make_targets(1, [np.nan], [-1.0]), 2.0)
    with pytest.raises(TrackingError, match="confirm_m"):
        Tracker(confirm_m=4, confirm_n=3)
    with pytest.raises(TrackingError, match="gate_range_m"):
        Tracker(gate_range_m=0)
    assert benedict_beta(0.5) == pytest.approx(0.25 / 1.5)


def test_small_scenes_cost_the_same_on_python_floats_as_on_arrays(monkeypatch):
    # Few track x detection pairs are costed on Python floats, many on arrays: the same
    # IDs and the same filtered states either way, NaN velocities and azimuths included.
    import hil.tracking as tracking

    rng = np.random.default_rng(11)
    frames = []
    for k in range(80):
        n = int(rng.integers(0, 9))
        r = np.sort(rng.uniform(5, 60, n))
        v = np.where(rng.random(n) < 0.3, np.nan, rng.uniform(-20, 20, n))
        az = np.where(rng.random(n) < 0.3, np.nan, rng.uniform(-20, 20, n))
        frames.append(make_targets(k, r, np.full(n, -20.0), velocity_mps=v, azimuth_deg=az))

    def states(small: int):
        monkeypatch.setattr(tracking, "_SMALL_COST", small)
        trk = Tracker(gate_range_m=8.0, gate_velocity_mps=10.0, gate_azimuth_deg=15.0)
        ids = [trk.update(rows, k * DT).tolist() for k, rows in enumerate(frames)]
        return ids, [(t.id, t.range_m, t.range_rate_mps, t.azimuth_deg) for t in trk.tracks]

    python_ids, python_tracks = states(10**9)  # every frame on Python floats
    array_ids, array_tracks = states(-1)  # every frame on arrays
    assert python_ids == array_ids
    np.testing.assert_array_equal(np.array(python_tracks), np.array(array_tracks))  # bit for bit, NaN = NaN
    assert sum(len(i) for i in python_ids) > 200 and any(i for i in python_ids)
