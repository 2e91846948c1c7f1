"""Design rules of the switched-array radar (US 7,928,897 B2), checked before a run.

Called from :meth:`hil.methods.two_phase.TwoPhaseSwitched.check_bench` with the array and
the sample clock; each refusal is a :class:`~hil.errors.ConfigError` naming the key, the
rule (equation and claim) and the values.
"""
from __future__ import annotations

import math

import numpy as np

from hil.errors import ConfigError

__all__ = ["check_two_phase"]

_POSITION_RTOL = 1e-6  # positions must match slots * d to this fraction of d


def check_two_phase(w, *, positions_m: np.ndarray, sample_rate_hz: float) -> None:
    """Refuse a two-phase waveform that breaks a design rule.

    Rules
    -----
    * slots follow the geometry: ``x[elements[i]] - x[elements[0]] = slots[i] d`` (claims
      7, 16: the switching intervals are in the proportions of the spacings, ``d`` their
      greatest common divisor);
    * ``dt < lambda / (2 |v_max - v_min|)`` (Eq. 9, claims 5, 13): one velocity candidate;
    * ``d < lambda / |sin theta_max - sin theta_min|`` (Eq. 14, claims 6, 14): one true azimuth;
    * ``theta_cal = asin(lambda / (2 d))`` (Eq. 17, claims 8, 17) must exist, i.e. ``d >=
      lambda / 2``, or a virtual spacing ``d' >= lambda / 2`` is set (claims 9, 15); the
      spectrum search (``search_limit_deg``) may not exceed ``theta_cal``.
    """
    lam = w.wavelength_m
    d = w.element_spacing_m
    pos = np.asarray(positions_m, dtype=np.float64)
    elems = list(w.active_elements)
    x = pos[elems] - pos[elems[0]]
    want = np.asarray(w.active_slots, dtype=np.float64) * d
    bad = np.flatnonzero(np.abs(x - want) > _POSITION_RTOL * d)
    if bad.size:
        i = int(bad[0])
        raise ConfigError(
            f"waveform.slots = {list(w.slots)} with waveform.element_spacing_m = {d!r} m: pattern entry {i} "
            f"(element {elems[i]}) sits {float(x[i])!r} m from element {elems[0]} in array.positions_m, but the rule "
            f"x_i - x_0 = slots[i] * d (claims 7, 16: switching intervals in the proportions of the spacings) "
            f"wants {float(want[i])!r} m")
    dt = w.delta_ticks / float(sample_rate_hz)
    dt_max = lam / (2.0 * w.speed_span_mps)
    if not dt < dt_max:
        raise ConfigError(
            f"waveform.delta_ticks = {w.delta_ticks} (dt = {dt!r} s at timing.sample_rate_hz = {sample_rate_hz!r}) "
            f"breaks the rule dt < lambda / (2 |v_max - v_min|) (Eq. 9, claims 5, 13) = {dt_max!r} s for lambda = "
            f"{lam!r} m and waveform.v_min_mps .. v_max_mps = {w.v_min_mps!r} .. {w.v_max_mps!r}: more than one "
            "velocity candidate would fall in the range")
    s_lo, s_hi = (math.sin(math.radians(a)) for a in (w.azimuth_min_deg, w.azimuth_max_deg))
    d_max = lam / abs(s_hi - s_lo)
    if not d < d_max:
        raise ConfigError(
            f"waveform.element_spacing_m = {d!r} m breaks the rule d < lambda / |sin theta_max - sin theta_min| "
            f"(Eq. 14, claims 6, 14) = {d_max!r} m for waveform.azimuth_min_deg .. azimuth_max_deg = "
            f"{w.azimuth_min_deg!r} .. {w.azimuth_max_deg!r}: the true azimuth would be ambiguous")
    d_calc = w.calc_spacing_m
    if d_calc < 0.5 * lam:
        key = "waveform.virtual_spacing_m" if w.virtual_spacing_m else "waveform.element_spacing_m"
        raise ConfigError(
            f"{key} = {d_calc!r} m is below lambda / 2 = {0.5 * lam!r} m: theta_cal = asin(lambda / (2 d)) "
            "(Eq. 17, claims 8, 17) does not exist and the spectrum peak can be lost (FIG. 8); set "
            "waveform.virtual_spacing_m >= lambda / 2 (claims 9, 15)")
    theta_cal = w.theta_cal_deg()
    if w.search_limit_deg > theta_cal:
        raise ConfigError(
            f"waveform.search_limit_deg = {w.search_limit_deg!r} exceeds theta_cal = asin(lambda / (2 d)) = "
            f"{theta_cal!r} deg (Eq. 17, claims 8, 17) for d = {d_calc!r} m: a phase's spectrum could hold two "
            "peaks of one target")
