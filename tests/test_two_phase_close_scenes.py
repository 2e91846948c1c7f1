"""Two targets close in range (US 7,928,897 B2, 5th embodiment): fixed scenes of
bench/close_targets_000.py and bench/scenes_000.py, one class of failure each, that the
processing got wrong before (hil.methods.two_phase_close: shape screen, masked beats,
leftovers of a merged beat's cross-pairings)."""
from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "bench" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def close():
    return _load("close_targets_000")


# Scenes pinned by their targets (range m, velocity m/s, azimuth deg, amplitude) and noise
# seed, so a change of the bench's generator cannot change what is tested. They are
# scenes 47, 73, 89, 7, 24, 34, 70, 90 of bin 0-1.5 m and 38 of bin 1.5-3 m of
# bench/close_targets_000.py (seed 0), each one the processing got wrong before:
# MERGED_ON_BOTH: beats within a main lobe on both ramp directions: one row, a target missed
MERGED_ON_BOTH = {
    "merged-47": ([(19.64400493465, 10.368989162306, -8.937329928013, 0.089420652636),
                   (20.028175266218, 14.758661397699, -14.322624833295, 0.057869089086)], 933652406),
    "merged-73": ([(51.947919589798, 2.610513997198, 7.336824700737, 0.052683875433),
                   (51.971249085388, 13.479498773692, 12.742778895872, 0.066767229549)], 976803394),
    "merged-89": ([(17.561339760194, -3.866131496475, -1.940149386839, 0.095889859155),
                   (18.499772514648, -4.125525171891, 17.707447977425, 0.066156494613)], 1034736662),
}
# CROSS_PAIRINGS: a merged beat's peaks paired both ways: two extra rows at wrong velocities
CROSS_PAIRINGS = {
    "cross-7": ([(17.777003445603, 16.431261214262, 11.565968303753, 0.0780290605),
                 (18.719460540861, 11.912323142049, -10.890027295766, 0.066733073385)], 296246510),
    "cross-24": ([(44.510310416765, 9.88283847223, 10.178974855967, 0.098565942199),
                  (45.009434752483, 6.808475703543, 3.59884017436, 0.092741983459)], 985207579),
    "cross-34": ([(51.388606672423, 8.924724725749, 10.21509770668, 0.061629036357),
                  (51.602213000315, 13.292898249839, -1.091324078389, 0.061279927374)], 345293130),
}
# MASKED_DOWN: one target's down peak masked by the other's: no refit, azimuth 1 deg off
MASKED_DOWN = {
    "masked-70": ([(22.637987957965, 16.833930019726, 13.947478869066, 0.071791500682),
                   (22.857177420309, -7.656644967489, 8.236133353966, 0.095800277319)], 793131670),
    "masked-90": ([(51.292015892394, 14.419175449635, 8.261744547547, 0.053080269236),
                   (52.695373779975, 14.058294787501, 14.614245507817, 0.099019323419)], 1045126750),
}
# SPLIT_AGAIN (1.5-3 m apart): the pair refitted, but the cell's velocity-less row split once
# more (two extra rows)
SPLIT_AGAIN = {
    "split-38": ([(22.064110615585, 21.211129913656, -15.815996594507, 0.096159929515),
                  (24.920930742718, -8.490950056636, 0.361718590508, 0.064632034989)], 840073629),
}
SCENES = {**MERGED_ON_BOTH, **CROSS_PAIRINGS, **MASKED_DOWN, **SPLIT_AGAIN}


@pytest.mark.parametrize("name", sorted(SCENES))
def test_resolvable_close_pairs_are_measured(close, name):
    """Pairs more than a Rayleigh cell apart in the up beat, the down beat or the apparent
    angle (bench/close_targets_000.separations): both targets within 0.3 m, 0.5 km/h and
    0.5 deg, and no other row."""
    targets, noise_seed = SCENES[name]
    targets, rows, failed, errs = close.run_targets(targets, noise_seed)
    assert close.resolvable(close.separations(targets, close._SETUP.plan.waveform))
    assert not failed, (targets, rows, errs)


def test_shape_excess_tells_one_tone_from_two(close):
    """Closed form on noise-free ramps of the seed's plan: one tone migrating at 20 m/s
    fits its own profile to 2 % of its power (what is left is the model's ramps evenly
    spread over the frame; the phases' intervals differ by dt); a second tone 1.5 bins
    away at half its power departs by more than SHAPE_EXCESS (8 %), and with that tone
    known fits to 2 % again."""
    from hil.methods.two_phase_close import SHAPE_EXCESS
    from hil.methods.two_phase_shape import shape_excess, single_tone_excess

    close.run_scene(2, 0)
    plan = close._SETUP.plan
    n = plan.waveform.samples_per_ramp
    t = np.arange(n) - n / 2
    v = 20.0
    times = plan._t_up
    rng = np.random.default_rng(3)
    amps = np.exp(2j * np.pi * rng.random((2, times.size)))

    def ramps(*tones):
        x = np.zeros((times.size, n), dtype=np.complex64)
        for (p, a), amp in zip(tones, amps):
            track = p + v * plan._migration_bins_per_mps_s * (times - plan._t_ref)
            x += (a * amp[:, None] * np.exp(2j * np.pi * np.outer(track, t) / plan.n_fft)).astype(np.complex64)
        return x

    base = plan._sides(np.zeros(plan.schedule.n_samples, dtype=np.complex64))[0]  # the up ramps

    def side(x):
        spectrum = np.fft.fft(x * plan._window, n=plan.n_fft, axis=-1)
        return dataclasses.replace(base, spectrum=spectrum, power=plan.detector.integrate(spectrum))

    one = side(ramps((60.3, 1.0)))
    assert shape_excess(plan, one, 60.3, v) < 0.02
    assert single_tone_excess(plan, (one, None), np.array([[60.3, np.nan]]), np.array([v]))[0, 0] < 0.02
    two = side(ramps((60.3, 1.0), (61.8, np.sqrt(0.5))))
    assert shape_excess(plan, two, 60.3, v) > SHAPE_EXCESS
    assert single_tone_excess(plan, (two, None), np.array([[60.3, np.nan]]), np.array([v]))[0, 0] > SHAPE_EXCESS
    assert shape_excess(plan, two, 60.3, v, [(61.8, v)]) < 0.02


def test_a_split_must_stay_at_its_beat():
    """bench/scenes_000.py, two_phase_unequal scene 120: a row next to another target's
    down beat (3 bins away) departs from one tone's profile; its two-tone fit wandered 10-15
    bins off and made two extra rows. The split is refused (beats moved, profile not
    explained): the three targets, no other row."""
    scenes = _load("scenes_000")
    targets, rows, fails = scenes.Example("two_phase_unequal").run_direct(120)
    assert sum(fails.values()) == 0, (fails, scenes.fmt(targets, rows))


def test_up_ramps_only_close_beats_are_fitted_jointly():
    """bench/scenes_000.py, fig14_sawtooth (FIG. 14, up ramps only) scene 177: two targets
    whose up beats are 3.9 bins apart leaked into each other's snapshots (both azimuths
    0.5 deg off: nothing refitted close beats without down ramps). Jointly fitted: the
    three targets within 0.3 m, 0.5 km/h, 0.5 deg."""
    scenes = _load("scenes_000")
    targets, rows, fails = scenes.Example("fig14_sawtooth").run_direct(177)
    assert sum(fails.values()) == 0, (fails, scenes.fmt(targets, rows))
