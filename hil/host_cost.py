"""The host's CPU cost per frame, as a model: ``cost = per_frame + per_sample x n_samples`` seconds.

``hil config show`` divides the cost by the frame period to estimate the host load (the
fraction of one core the host process needs: link reading and decoding, frame assembly,
processing, recording, CAN output, in every thread, wake-ups included). A load above 1
cannot keep up: frames would be lost.

The constants are measured, per waveform kind (its processing differs), by
``bench/host_cost_model.py``: for each kind it runs ``hil`` sessions paced with the mock
boards in their own process at two frame sizes, takes the whole host process's CPU time
per frame (``time.process_time`` over a long session minus a short one, so what a session
costs once drops out) and fits the line through both. ``python bench/host_cost_model.py --write``
measures again and rewrites the block below (nothing else reads or writes it). A kind
not measured uses ``"default"`` (the largest of the measured constants).
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["COSTS", "MEASURED", "HostLoad", "host_cost_s", "host_load"]

# BEGIN MEASURED (bench/host_cost_model.py --write)
MEASURED = '2026-12-16 on vm (2 cores, load average 1.1 at the start), whole host process CPU, paced, (3F - F frames) / 2F with F >= 20 and >= 3 s, lowest of 2 per size, x1 and x4'
COSTS: dict[str, tuple[float, float]] = {
    'stepped': (0.0001943, 1.298e-07),  # re-measured with the cheap residual search (--kinds stepped --repeats 3, load 6.2-9.3; main 8e54891 right after: 0.410 / 1.785 ms at x1 / x4)
    'pn_stepped': (0.004376, 1.57e-06),  # the fitted bank search (s8-foldbank): --kinds, 2 repeats, load average 7.6
    'bitreversed': (0.005673, 1.4e-06),  # the fitted bank search (s8-foldbank): --kinds, 2 repeats, load average 7.6
    'band_hop': (0.005457, 1.349e-06),  # the fitted bank search (s8-foldbank): --kinds, 2 repeats, load average 7.6
    'dual_cw': (0.002796, 4.92e-07),  # re-measured on session 8's main (--kinds, 1 repeat, load ~1)
    'dual_cw_random': (0.001935, 1.582e-07),
    'two_period': (0.002819, 5.357e-07),  # re-measured on session 8's main (--kinds, 1 repeat, load ~1)
    'fmcw_pattern': (0.001634, 1.278e-06),  # re-measured on session 8's main (--kinds, 1 repeat, load ~1)
    'fmcw_sawtooth': (0.0007535, 1.937e-07),
    'two_phase': (0.002588, 7.956e-08),  # re-measured on session 8's main (--kinds two_phase --repeats 2, load 0.5)
    'default': (0.005673, 1.57e-06),  # the largest of the kinds above (an unknown kind is charged the worst)
}
# END MEASURED


@dataclass(frozen=True)
class HostLoad:
    """Estimated host load: ``load`` (fraction of one core), the cost per frame (s) and how."""

    load: float
    cost_s: float
    how: str


def host_cost_s(kind: str, samples_per_frame: int) -> tuple[float, str]:
    """Host CPU seconds per frame of ``kind`` with ``samples_per_frame`` samples, and the model used."""
    key = kind if kind in COSTS else "default"
    per_frame, per_sample = COSTS[key]
    how = (f"{per_frame * 1e3:.3g} ms + {per_sample * 1e9:.3g} ns x {samples_per_frame} samples per frame "
           f"({key!r} constants, {MEASURED})")
    return per_frame + per_sample * samples_per_frame, how


def host_load(kind: str, samples_per_frame: int, frame_period_s: float) -> HostLoad:
    """The host load of frames of ``kind`` every ``frame_period_s`` seconds."""
    cost, how = host_cost_s(kind, samples_per_frame)
    return HostLoad(cost / frame_period_s, cost, how)
