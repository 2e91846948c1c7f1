"""ProcessingPlan.process_batch gives frame by frame what process gives, for the vectorised
range stage and for methods that keep their own per-frame processing.

The frames are synthesized from the closed form of docs/conventions.md (static point
targets, seeded noise), as in tests/test_processing.py; nothing of the processing is mocked.
"""
from __future__ import annotations

import numpy as np
import pytest

from hil.errors import InputError
from hil.methods import processing_plan
from hil.processing import ProcessingPlan
from test_processing import SCHEDULES, synthesize

TARGETS = [(8.0, 0.1), (17.5, 0.03), (29.3, 0.01)]  # inside the stepped sweep's 37.5 m


def _frames(schedule, n, seed):
    rng = np.random.default_rng(seed)
    frames = np.stack([synthesize(schedule, TARGETS, 0.01, rng) for _ in range(n)])
    frames[3] = 0.0  # a frame without targets (nothing detected) inside the batch
    return frames


def _same_rows(a, b):
    assert a.dtype == b.dtype and a.shape == b.shape
    # bit for bit, NaN included
    assert a.tobytes() == b.tobytes(), (a, b)


@pytest.mark.parametrize("name", sorted(SCHEDULES))
@pytest.mark.parametrize("n_fft", [None, 512])
def test_batch_rows_equal_per_frame_rows_bit_for_bit(name, n_fft):
    schedule = SCHEDULES[name]
    frames = _frames(schedule, 9, seed=11)
    single = processing_plan(schedule, n_fft=n_fft)
    batch = processing_plan(schedule, n_fft=n_fft)
    expected = [single.process(f, 40 + k) for k, f in enumerate(frames)]
    got = batch.process_batch(frames, 40)
    assert len(got) == len(expected)
    assert sum(r.size for r in expected) >= 3 * 8  # the targets were found, the test compares something
    for a, b in zip(got, expected):
        _same_rows(a, b)
    # the last frame's profile is kept, as after process()
    assert batch.last_profile.frame == single.last_profile.frame == 48
    np.testing.assert_array_equal(batch.last_profile.power, single.last_profile.power)
    np.testing.assert_array_equal(batch.last_profile.spectrum, single.last_profile.spectrum)
    np.testing.assert_array_equal(batch.last_profile.threshold, single.last_profile.threshold)


def test_the_range_stage_plan_is_vectorised_and_an_overriding_method_loops():
    stepped = processing_plan(SCHEDULES["stepped"])
    fmcw = processing_plan(SCHEDULES["fmcw"])
    assert type(stepped).process is ProcessingPlan.process  # the vectorised path is the one tested above
    assert type(fmcw).process is not ProcessingPlan.process  # FMCW adds its Doppler stage: frame by frame


def test_batches_of_different_sizes_reuse_the_plan():
    schedule = SCHEDULES["stepped"]
    frames = _frames(schedule, 7, seed=3)
    plan, single = processing_plan(schedule), processing_plan(schedule)
    got = plan.process_batch(frames[:5], 0) + plan.process_batch(frames[5:6], 5) + plan.process_batch(frames[6:], 6)
    for k, rows in enumerate(got):
        _same_rows(rows, single.process(frames[k], k))
    assert plan.process_batch(frames[:0], 7) == []


def test_batch_input_is_refused_when_real_or_misshaped():
    plan = processing_plan(SCHEDULES["stepped"])
    n = SCHEDULES["stepped"].n_samples
    with pytest.raises(InputError, match="complex"):
        plan.process_batch(np.zeros((2, n)), 0)
    with pytest.raises(InputError, match="one frame per row"):
        plan.process_batch(np.zeros(n, dtype=np.complex64), 0)
    with pytest.raises(InputError, match=f"{n} samples"):
        plan.process_batch(np.zeros((2, n + 1), dtype=np.complex64), 0)
