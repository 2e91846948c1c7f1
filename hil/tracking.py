"""Frame-to-frame target tracking: gating, alpha-beta filters, stable track IDs.

One tracker for the whole code base (the CAN object list takes its object IDs from it;
methods that switch between schedules of different frame spacing feed it the frame time,
so the frame-to-frame interval ``dt`` may vary from update to update).

Model
-----
Each track holds

* range ``r`` and range rate ``rdot`` (m, m/s), an alpha-beta filter on the measured
  range; a measured radial velocity (not NaN) is a direct measurement of ``rdot`` and is
  blended in with gain ``alpha_velocity``;
* azimuth ``az`` and its rate (deg, deg/s), an alpha-beta filter on the measured azimuth,
  NaN until the first finite azimuth arrives.

NaN in a row's velocity or azimuth means "not measured" (the row convention of
:data:`hil.processing.TARGET_DTYPE`): that part of the filter is predicted, not updated,
and it takes no part in gating. Until a track has had a finite velocity,
:attr:`Track.velocity_mps` is NaN even though ``rdot`` (estimated from range differences)
is used for prediction; :attr:`Track.range_rate_mps` gives it.

Per update (one frame, time ``t_s``):

1. predict every live track to ``t_s`` (``r += rdot dt``, ``az += azdot dt``);
2. gate: a detection may join a track when the normalised distance
   ``(dr/g_r)^2 + (dv/g_v)^2 + (daz/g_az)^2 <= 1`` (terms whose values are NaN on either
   side are left out). ``g_r = gate_range_m``, widened by ``max_speed_mps`` times the time
   since the track's first detection while its rate is still unknown (one range
   measurement, no velocity);
3. assign detections to tracks by global nearest neighbour (minimum total normalised
   distance, :func:`scipy.optimize.linear_sum_assignment`), confirmed tracks first, then
   tentative tracks with the detections left over;
4. update assigned tracks; a track's second range measurement sets ``rdot`` from the two
   ranges and their times (two-point initialisation) unless a velocity was measured;
5. unassigned detections start tentative tracks, in row order;
6. confirmation and deletion: a tentative track is confirmed when it has ``confirm_m`` hits
   in its first ``confirm_n`` updates and deleted as soon as it can no longer reach that; a
   confirmed track is deleted after ``max_misses`` consecutive misses.

IDs
---
Track IDs are the integers ``0 .. max_tracks - 1``. A new track takes the ID that has been
free the longest (never used ones first, in ascending order), so an ID comes back only after
its track has died, and as late as possible (a receiver holding the old object sees the ID
unused for as long as the pool allows). When every ID is taken, further detections stay
untracked (ID -1) and are counted in :attr:`Tracker.untracked`.

Gains: the default ``beta`` follows Benedict and Bordner's relation
``beta = alpha^2 / (2 - alpha)`` (T. R. Benedict, G. W. Bordner, "Synthesis of an optimal set
of radar track-while-scan smoothing equations", IRE Trans. Automatic Control, 1962).
Everything is deterministic: the same rows and times give the same IDs.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from hil.errors import HilError

__all__ = ["Track", "Tracker", "TrackingError", "benedict_beta"]

_OUT_OF_GATE = 1e9  # cost of a pair outside the gate (never assigned)
_SMALL_COST = 64  # track x detection pairs up to which the cost is computed on Python floats


class TrackingError(HilError, ValueError):
    """Bad tracker parameters or update input (non-increasing time, wrong row type)."""


def benedict_beta(alpha: float) -> float:
    """Benedict-Bordner ``beta = alpha^2 / (2 - alpha)`` for a given ``alpha`` in (0, 1]."""
    return alpha * alpha / (2.0 - alpha)


@dataclass
class Track:
    """State of one track (values filtered, at the time of the last update).

    Attributes
    ----------
    id : int
        Stable track ID, ``0 .. max_tracks - 1``.
    range_m, range_rate_mps :
        Range and range rate (alpha-beta filter).
    azimuth_deg, azimuth_rate_dps :
        Azimuth and its rate; NaN until an azimuth was measured.
    velocity_measured : bool
        Whether a finite radial velocity has ever been measured for this track.
    confirmed : bool
        M-of-N confirmation reached.
    hits, age, misses :
        Updates with a detection, updates since birth (birth counts as 1), consecutive
        updates without a detection.
    power_db : float
        Level of the last detection.
    """

    id: int
    range_m: float
    range_rate_mps: float
    azimuth_deg: float
    azimuth_rate_dps: float
    velocity_measured: bool
    power_db: float
    confirmed: bool = False
    hits: int = 1
    age: int = 1
    misses: int = 0
    _history: list[bool] = field(default_factory=lambda: [True], repr=False)
    _last_hit_t_s: float = field(default=0.0, repr=False)
    _last_hit_range_m: float = field(default=0.0, repr=False)

    @property
    def velocity_mps(self) -> float:
        """Filtered radial velocity (m/s, + receding); NaN if never measured."""
        return self.range_rate_mps if self.velocity_measured else math.nan


class Tracker:
    """Track target rows frame to frame (see the module docstring for the model).

    Parameters
    ----------
    gate_range_m : float
        Range gate half-width for a track with a known range rate.
    gate_velocity_mps : float
        Radial velocity gate half-width (used when both sides have a velocity).
    gate_azimuth_deg : float
        Azimuth gate half-width (used when both sides have an azimuth).
    max_speed_mps : float
        Largest range rate expected; widens the range gate of a one-hit track by
        ``max_speed_mps`` times the time since its detection.
    alpha, beta : float
        Range alpha-beta gains; ``beta`` defaults to :func:`benedict_beta` of ``alpha``.
    alpha_velocity : float
        Weight of a measured radial velocity in the range rate.
    alpha_azimuth, beta_azimuth : float
        Azimuth alpha-beta gains (``beta_azimuth`` defaults to Benedict-Bordner).
    confirm_m, confirm_n : int
        M-of-N confirmation: ``confirm_m`` hits in the first ``confirm_n`` updates.
    max_misses : int
        Consecutive misses after which a confirmed track is deleted.
    max_tracks : int
        Size of the ID pool (IDs ``0 .. max_tracks - 1``).
    """

    def __init__(self, *, gate_range_m: float = 1.5, gate_velocity_mps: float = 2.0, gate_azimuth_deg: float = 5.0,
                 max_speed_mps: float = 70.0, alpha: float = 0.5, beta: float | None = None,
                 alpha_velocity: float = 0.5, alpha_azimuth: float = 0.5, beta_azimuth: float | None = None,
                 confirm_m: int = 2, confirm_n: int = 3, max_misses: int = 3, max_tracks: int = 256) -> None:
        for name, value in (("gate_range_m", gate_range_m), ("gate_velocity_mps", gate_velocity_mps),
                            ("gate_azimuth_deg", gate_azimuth_deg)):
            if not (np.isfinite(value) and value > 0):
                raise TrackingError(f"{name} must be a positive number, got {value!r}")
        if not (np.isfinite(max_speed_mps) and max_speed_mps >= 0):
            raise TrackingError(f"max_speed_mps must be >= 0, got {max_speed_mps!r}")
        for name, value in (("alpha", alpha), ("alpha_velocity", alpha_velocity), ("alpha_azimuth", alpha_azimuth)):
            if not 0 < value <= 1:
                raise TrackingError(f"{name} must be in (0, 1], got {value!r}")
        beta = benedict_beta(alpha) if beta is None else beta
        beta_azimuth = benedict_beta(alpha_azimuth) if beta_azimuth is None else beta_azimuth
        for name, value in (("beta", beta), ("beta_azimuth", beta_azimuth)):
            if not 0 <= value < 2:
                raise TrackingError(f"{name} must be in [0, 2), got {value!r}")
        if not 1 <= confirm_m <= confirm_n:
            raise TrackingError(f"need 1 <= confirm_m <= confirm_n, got {confirm_m} of {confirm_n}")
        if max_misses < 1:
            raise TrackingError(f"max_misses must be >= 1, got {max_misses}")
        if max_tracks < 1:
            raise TrackingError(f"max_tracks must be >= 1, got {max_tracks}")
        self.gate_range_m = float(gate_range_m)
        self.gate_velocity_mps = float(gate_velocity_mps)
        self.gate_azimuth_deg = float(gate_azimuth_deg)
        self.max_speed_mps = float(max_speed_mps)
        self.alpha, self.beta = float(alpha), float(beta)
        self.alpha_velocity = float(alpha_velocity)
        self.alpha_azimuth, self.beta_azimuth = float(alpha_azimuth), float(beta_azimuth)
        self.confirm_m, self.confirm_n = int(confirm_m), int(confirm_n)
        self.max_misses = int(max_misses)
        self.max_tracks = int(max_tracks)
        self.reset()

    def reset(self) -> None:
        """Forget every track and return all IDs to the pool (in ascending order)."""
        self._tracks: list[Track] = []
        self._free: deque[int] = deque(range(self.max_tracks))
        self._t_s: float | None = None
        self.untracked = 0  #: detections left without a track because the ID pool was empty

    @property
    def tracks(self) -> list[Track]:
        """Live tracks (tentative and confirmed), in order of birth."""
        return list(self._tracks)

    def track(self, track_id: int) -> Track | None:
        """The live track with ``track_id``, or ``None``."""
        for t in self._tracks:
            if t.id == track_id:
                return t
        return None

    # -- the update -------------------------------------------------------------------

    def update(self, rows: np.ndarray, t_s: float) -> np.ndarray:
        """Feed one frame's detections taken at time ``t_s``.

        Parameters
        ----------
        rows : numpy.ndarray of :data:`hil.processing.TARGET_DTYPE`
            The frame's target rows (fields ``range_m``, ``velocity_mps``, ``azimuth_deg``,
            ``power_db``; NaN velocity/azimuth = not measured).
        t_s : float
            Time of the frame, s; must increase from update to update (any spacing).

        Returns
        -------
        numpy.ndarray of int64, shape (len(rows),)
            The track ID of each row, -1 for a row left untracked (ID pool exhausted).
        """
        t_s = float(t_s)
        if not np.isfinite(t_s):
            raise TrackingError(f"update time must be finite, got {t_s!r}")
        if self._t_s is not None and t_s <= self._t_s:
            raise TrackingError(f"update time {t_s!r} s is not after the previous update at {self._t_s!r} s")
        try:
            r = np.asarray(rows["range_m"], dtype=np.float64)
            v = np.asarray(rows["velocity_mps"], dtype=np.float64)
            az = np.asarray(rows["azimuth_deg"], dtype=np.float64)
            p = np.asarray(rows["power_db"], dtype=np.float64)
        except (ValueError, KeyError, IndexError) as exc:
            raise TrackingError(f"rows must be TARGET_DTYPE rows (range_m, velocity_mps, azimuth_deg, power_db): {exc}") from None
        if not np.all(np.isfinite(r)):
            raise TrackingError(f"rows at t = {t_s} s: range_m must be finite, got {r[~np.isfinite(r)][:3]}")
        dt = 0.0 if self._t_s is None else t_s - self._t_s
        self._t_s = t_s
        for trk in self._tracks:
            self._predict(trk, dt)

        ids = np.full(r.size, -1, dtype=np.int64)
        # per-row arithmetic on Python floats (numpy scalars are several times slower)
        rl, vl, azl, pl = r.tolist(), v.tolist(), az.tolist(), p.tolist()
        assigned: dict[int, int] = {}  # track index -> row
        free_rows = list(range(r.size))
        for want_confirmed in (True, False):
            idx = [i for i, t in enumerate(self._tracks) if t.confirmed == want_confirmed]
            if not idx or not free_rows:
                continue
            cost = self._cost([self._tracks[i] for i in idx], [rl[j] for j in free_rows], [vl[j] for j in free_rows],
                              [azl[j] for j in free_rows], t_s)
            ti, ri = linear_sum_assignment(cost)
            taken = set()
            for a, b in zip(ti.tolist(), ri.tolist()):
                if cost[a, b] < _OUT_OF_GATE:
                    assigned[idx[a]] = free_rows[b]
                    taken.add(b)
            free_rows = [j for k, j in enumerate(free_rows) if k not in taken]

        survivors: list[Track] = []
        for i, trk in enumerate(self._tracks):
            j = assigned.get(i)
            if j is None:
                self._miss(trk)
            else:
                self._hit(trk, rl[j], vl[j], azl[j], pl[j], t_s)
                ids[j] = trk.id
            if self._alive(trk):
                survivors.append(trk)
            else:
                self._free.append(trk.id)
        self._tracks = survivors

        for j in free_rows:  # row order = deterministic birth order
            if not self._free:
                self.untracked += 1
                continue
            v_ok, az_ok = math.isfinite(vl[j]), math.isfinite(azl[j])
            trk = Track(id=self._free.popleft(), range_m=rl[j], range_rate_mps=vl[j] if v_ok else 0.0,
                        azimuth_deg=azl[j], azimuth_rate_dps=0.0 if az_ok else math.nan,
                        velocity_measured=v_ok, power_db=pl[j], _last_hit_t_s=t_s, _last_hit_range_m=rl[j])
            trk.confirmed = self.confirm_m == 1
            self._tracks.append(trk)
            ids[j] = trk.id
        return ids

    # -- pieces -----------------------------------------------------------------------

    @staticmethod
    def _predict(trk: Track, dt: float) -> None:
        trk.range_m += trk.range_rate_mps * dt
        if math.isfinite(trk.azimuth_deg):
            trk.azimuth_deg += trk.azimuth_rate_dps * dt

    def _rate_unknown(self, trk: Track) -> bool:
        return trk.hits == 1 and not trk.velocity_measured

    def _gate_range(self, trk: Track, t_s: float) -> float:
        return self.gate_range_m + (self.max_speed_mps * (t_s - trk._last_hit_t_s) if self._rate_unknown(trk) else 0.0)

    def _cost(self, tracks: list[Track], r: list[float], v: list[float], az: list[float], t_s: float) -> np.ndarray:
        """Normalised squared distance, track x detection; out-of-gate pairs cost _OUT_OF_GATE.

        The same arithmetic on Python floats for the few pairs of a typical frame (numpy's
        cost per call exceeds the work there) and on arrays for many (tests hold the two
        to the same values)."""
        if len(tracks) * len(r) > _SMALL_COST:
            return self._cost_arrays(tracks, np.array(r), np.array(v), np.array(az), t_s)
        g_v, g_az, isfinite = self.gate_velocity_mps, self.gate_azimuth_deg, math.isfinite
        out = []
        for t in tracks:
            gate, tr, tv, taz = self._gate_range(t, t_s), t.range_m, t.velocity_mps, t.azimuth_deg
            row = []
            for rj, vj, azj in zip(r, v, az):
                d = (rj - tr) / gate
                d2 = d * d
                e = (vj - tv) / g_v
                e *= e
                if isfinite(e):
                    d2 += e
                e = (azj - taz) / g_az
                e *= e
                if isfinite(e):
                    d2 += e
                row.append(d2 if d2 <= 1.0 else _OUT_OF_GATE)
            out.append(row)
        return np.array(out)

    def _cost_arrays(self, tracks: list[Track], r: np.ndarray, v: np.ndarray, az: np.ndarray, t_s: float) -> np.ndarray:
        """:meth:`_cost` on arrays."""
        tr = np.array([t.range_m for t in tracks])[:, None]
        gate = np.array([self._gate_range(t, t_s) for t in tracks])[:, None]
        d2 = ((r[None, :] - tr) / gate) ** 2
        tv = np.array([t.velocity_mps for t in tracks])[:, None]
        dv = ((v[None, :] - tv) / self.gate_velocity_mps) ** 2
        d2 += np.where(np.isfinite(dv), dv, 0.0)
        taz = np.array([t.azimuth_deg for t in tracks])[:, None]
        daz = ((az[None, :] - taz) / self.gate_azimuth_deg) ** 2
        d2 += np.where(np.isfinite(daz), daz, 0.0)
        return np.where(d2 <= 1.0, d2, _OUT_OF_GATE)

    def _hit(self, trk: Track, r: float, v: float, az: float, p: float, t_s: float) -> None:
        dt = t_s - trk._last_hit_t_s  # a residual after coasting holds the rate error of the whole gap
        if self._rate_unknown(trk):  # two-point start from the first and this range
            trk.range_rate_mps = (r - trk._last_hit_range_m) / dt
            trk.range_m = r
        else:
            res = r - trk.range_m
            trk.range_m += self.alpha * res
            if dt > 0:
                trk.range_rate_mps += self.beta / dt * res
        if math.isfinite(v):
            if trk.velocity_measured:
                trk.range_rate_mps += self.alpha_velocity * (v - trk.range_rate_mps)
            else:
                trk.range_rate_mps = v
                trk.velocity_measured = True
        if math.isfinite(az):
            if math.isfinite(trk.azimuth_deg):
                res = az - trk.azimuth_deg
                trk.azimuth_deg += self.alpha_azimuth * res
                if dt > 0:
                    trk.azimuth_rate_dps += self.beta_azimuth / dt * res
            else:
                trk.azimuth_deg, trk.azimuth_rate_dps = az, 0.0
        trk.power_db = p
        trk._last_hit_t_s, trk._last_hit_range_m = t_s, r
        self._record(trk, True)

    def _miss(self, trk: Track) -> None:
        self._record(trk, False)

    def _record(self, trk: Track, hit: bool) -> None:
        trk.age += 1
        trk.hits += hit
        trk.misses = 0 if hit else trk.misses + 1
        if len(trk._history) < self.confirm_n:
            trk._history.append(hit)
        if not trk.confirmed and sum(trk._history) >= self.confirm_m:
            trk.confirmed = True

    def _alive(self, trk: Track) -> bool:
        if trk.confirmed:
            return trk.misses < self.max_misses
        # tentative: dead once the first confirm_n updates can no longer hold confirm_m hits
        remaining = self.confirm_n - len(trk._history)
        return sum(trk._history) + remaining >= self.confirm_m
