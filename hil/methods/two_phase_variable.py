"""Variable dt with tracking for the two_phase kind (US 7,928,897 B2, claims 4 and 12, Eq. 9
second form).

Several schedules of the same array and pattern that differ only in ``dt`` (``delta_ticks``)
are compiled up front (on a bench: held in the boards' table memory and selected per
frame). The first, with the smallest ``dt``, satisfies Eq. 9 for the whole velocity range
``[v_min, v_max]`` and is used while a target is not tracked. Once every detection belongs
to a confirmed track with a measured velocity ``V_prv`` (:class:`hil.tracking.Tracker`, the
project's one tracker), the next frame's velocity can only lie in
``[V_prv - beta tau, V_prv + alpha tau]`` (maximum acceleration ``alpha``, deceleration
``beta``, frame interval ``tau``), so Eq. 9 only needs

    dt < lambda / (2 (alpha + beta) tau)

and the largest preloaded ``dt`` below that is chosen: the velocity error falls as
``1 / dt`` and the true azimuth's (``sin theta = (T2 u1 - T1 u2) / dt``) as well. In such a
frame each detection takes its Eq. 1 candidate inside its own track's window; a detection
near no track gets no velocity (NaN: ambiguous at that ``dt``) and the next frame goes
back to the base schedule. When level and shape cannot pair a range cell's peaks
(``TwoPhasePlan.last_ambiguous``), the next frame uses the next shorter ``dt`` (5th
embodiment, Eq. 18: the window of admissible ``sin theta2`` shrinks with ``dt``).

On the bench (``waveform.table_delta_ticks``) the schedules are tables on the boards and
the choice reaches them as ADC_TABLE_NEXT (:mod:`hil.table_select`, docs/protocol.md 8.1):
it takes effect a frame or more later, so each frame is processed with the table it was
played from (``process(..., table=)``), whatever was asked for.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hil.errors import ConfigError
from hil.methods import processing_plan
from hil.schedule.types import Schedule
from hil.table_select import register_selector
from hil.tracking import Tracker

__all__ = ["VariableDeltaT", "FrameChoice"]


@dataclass
class FrameChoice:
    """What :meth:`VariableDeltaT.process` did with one frame."""

    schedule_index: int
    delta_t_s: float
    rows: np.ndarray
    track_ids: np.ndarray
    windows: dict[int, tuple[float, float]] = field(default_factory=dict)


class VariableDeltaT:
    """Per-frame choice of ``dt`` among preloaded two_phase schedules, driven by tracks.

    Parameters
    ----------
    schedules : sequence of Schedule
        ``two_phase`` schedules of one array and pattern, ``dt`` increasing.
    base : int
        Index of the schedule used while targets are not tracked; its ``dt`` must cover the
        waveform's ``[v_min, v_max]`` (Eq. 9). Schedules before it have shorter ``dt``s,
        used one after the other while a range cell's pairing is ambiguous (5th
        embodiment: narrowing ``dt`` until one ``theta2`` candidate remains in Eq. 18's
        window); those after it are for tracked targets.
    accel_mps2, decel_mps2 : float
        ``alpha`` and ``beta`` of Eq. 9, m/s^2 (defaults 5 and 10, the patent's vehicle).
    gate_m : float
        A detection within this range of a track's prediction takes that track's window.
    tracker : Tracker, optional
        Default: ``Tracker(max_speed_mps=max(|v_min|, |v_max|))``.
    frame_interval_s : float, optional
        ``tau``, the frame start-to-start time; default: each schedule's frame duration
        (back-to-back frames).
    **plan_options :
        ``[processing]`` options for every schedule's plan.
    """

    def __init__(self, schedules: Sequence[Schedule], *, base: int = 0, accel_mps2: float = 5.0,
                 decel_mps2: float = 10.0, gate_m: float = 2.0, tracker: Tracker | None = None,
                 frame_interval_s: float | None = None, **plan_options: Any) -> None:
        if not schedules:
            raise ConfigError("VariableDeltaT needs at least one schedule")
        self.plans = [processing_plan(s, **plan_options) for s in schedules]
        kinds = {p.waveform.kind for p in self.plans}
        if kinds != {"two_phase"}:
            raise ConfigError(f"VariableDeltaT takes two_phase schedules, got kinds {sorted(kinds)}")
        dts = [p.delta_t_s for p in self.plans]
        if any(b <= a for a, b in zip(dts, dts[1:])):
            raise ConfigError(f"schedules must have increasing dt, got {dts}")
        # One wrap memory for all tables (review 8, 4.3): "the previous frame" is the frame
        # before, whichever table it was played with, not that table's last frame seconds ago.
        # The tables differ in dt only: one period lambda / d and one span.
        shared = self.plans[0].wrap
        if all((p.wrap.period, p.wrap.lo, p.wrap.hi) == (shared.period, shared.lo, shared.hi) for p in self.plans):
            for p in self.plans[1:]:
                p.wrap = shared
        if not 0 <= base < len(self.plans):
            raise ConfigError(f"base = {base!r} must index one of the {len(self.plans)} schedules")
        self.base = int(base)
        wf = self.plans[self.base].waveform
        self.wavelength_m = wf.wavelength_m
        if not dts[self.base] < self.wavelength_m / (2 * wf.speed_span_mps):
            raise ConfigError(f"the base schedule's dt = {dts[self.base]!r} s must satisfy Eq. 9 for "
                              f"[v_min, v_max] = [{wf.v_min_mps!r}, {wf.v_max_mps!r}] m/s")
        if not (accel_mps2 >= 0 and decel_mps2 >= 0 and accel_mps2 + decel_mps2 > 0):
            raise ConfigError(f"accel_mps2 = {accel_mps2!r} and decel_mps2 = {decel_mps2!r} must be >= 0, "
                              "not both 0")
        self.accel_mps2, self.decel_mps2 = float(accel_mps2), float(decel_mps2)
        self.gate_m = float(gate_m)
        self.tracker = tracker or Tracker(max_speed_mps=max(abs(wf.v_min_mps), abs(wf.v_max_mps)))
        self.frame_interval_s = frame_interval_s
        self.current = self.base
        self._t_prev: float | None = None

    def dt_limit_s(self, tau_s: float) -> float:
        """Eq. 9 with ``|v_max - v_min| = (alpha + beta) tau``: the largest admissible ``dt``, s."""
        return self.wavelength_m / (2.0 * (self.accel_mps2 + self.decel_mps2) * tau_s)

    def _window_fn(self, tau: float, windows: dict[int, tuple[float, float]]):
        tracks = [t for t in self.tracker.tracks if t.confirmed and np.isfinite(t.velocity_mps)]

        def window(range_m: float) -> tuple[float, float] | None:
            best, dist = None, self.gate_m
            for t in tracks:
                d = abs(t.range_m + t.range_rate_mps * tau - range_m)
                if d <= dist:
                    best, dist = t, d
            if best is None:
                return None
            w = (best.velocity_mps - self.decel_mps2 * tau, best.velocity_mps + self.accel_mps2 * tau)
            windows[best.id] = w
            return w

        return window

    def process(self, iq: Any, frame_index: int, t_s: float, *, table: int | None = None) -> FrameChoice:
        """Process one frame acquired at time ``t_s`` (its centre) with ``self.plans[table]``
        (default :attr:`current`, the last choice), update the tracks and choose the next
        frame's schedule (:attr:`current`)."""
        index = self.current if table is None else int(table)
        if not 0 <= index < len(self.plans):
            raise ConfigError(f"frame {frame_index}: table {index} is not one of the {len(self.plans)} schedules")
        self.current = index
        plan = self.plans[index]
        windows: dict[int, tuple[float, float]] = {}
        if index <= self.base:
            rows = plan.process(iq, frame_index)
        else:
            tau = t_s - (self._t_prev if self._t_prev is not None else t_s)
            rows = plan.process(iq, frame_index, velocity_window=self._window_fn(tau, windows))
        ids = self.tracker.update(rows, t_s)
        self._t_prev = t_s
        self.current = self._next(rows, ids, bool(getattr(plan, "last_ambiguous", False)))
        return FrameChoice(index, plan.delta_t_s, rows, ids, windows)

    def _next(self, rows: np.ndarray, ids: np.ndarray, ambiguous: bool) -> int:
        """Narrower ``dt`` after an ambiguous pairing (5th embodiment: until one theta2
        candidate remains); the largest admissible ``dt`` once every detection is a
        confirmed, measured track; else the base (or the narrower ``dt`` already in use)."""
        if ambiguous:
            return max(self.current - 1, 0) if self.current <= self.base else self.base
        hold = self.current if self.current < self.base else self.base
        if rows.size == 0 or np.isnan(rows["velocity_mps"]).any() or np.any(ids < 0):
            return hold
        for i in ids:
            t = self.tracker.track(int(i))
            if t is None or not t.confirmed or not np.isfinite(t.velocity_mps):
                return hold
        choice = self.base
        for k, p in enumerate(self.plans):
            tau = self.frame_interval_s or p.schedule.frame_duration_s  # back to back: the frame's duration
            if p.delta_t_s < self.dt_limit_s(tau):
                choice = k
        return choice


def _selector(schedules: Sequence[Schedule], base: int, *, frame_interval_s: float | None = None,
              **plan_options: Any) -> VariableDeltaT:
    """The session's selector for a ``two_phase`` waveform with ``table_delta_ticks``."""
    from hil.schedule.waveforms import waveform_from_dict

    wf = waveform_from_dict(schedules[base].waveform)
    return VariableDeltaT(schedules, base=base, accel_mps2=wf.max_accel_mps2, decel_mps2=wf.max_decel_mps2,
                          frame_interval_s=frame_interval_s, **plan_options)


register_selector("two_phase", _selector)
