"""Design rules of the two_phase kind refused by the config validator (US 7,928,897 B2,
Eqs. 9, 14, 17; claims 5-9, 13-17): each bad config names its key and its rule."""
from __future__ import annotations

from pathlib import Path

import pytest

from hil.config import load_config
from hil.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
BAD = sorted((ROOT / "tests" / "data" / "bad_configs").glob("two_phase_*.toml"))


def header(path: Path, tag: str) -> str:
    for line in path.read_text().splitlines():
        if line.startswith(f"# {tag}: "):
            return line[len(tag) + 4:]
    raise AssertionError(f"{path.name} has no '# {tag}:' line")


def test_the_example_passes_the_rules():
    cfg = load_config(ROOT / "examples" / "two_phase.toml")
    assert cfg.waveform.kind == "two_phase"


@pytest.mark.parametrize("path", BAD, ids=lambda p: p.stem)
def test_bad_config_is_refused_naming_key_and_rule(path):
    with pytest.raises(ConfigError) as exc:
        load_config(path)
    msg = str(exc.value)
    assert header(path, "expect") in msg
    assert header(path, "key") in msg
    assert path.name in msg  # and the file


def test_rules_are_at_their_limits():
    """dt = 50 us passes at 140 km/h span (limit 50.4 us) and fails just beyond 141 km/h."""
    import tomllib

    import tomli_w

    from hil.config import load_config_text

    d = tomllib.loads((ROOT / "examples" / "two_phase.toml").read_text())
    d["waveform"]["v_max_mps"] = 100 / 3.6 + 0.5  # span 39.4 m/s: limit 49.7 us < 50 us
    with pytest.raises(ConfigError, match="waveform.delta_ticks = 50"):
        load_config_text(tomli_w.dumps(d))
    d["waveform"]["v_max_mps"] = 100 / 3.6
    d["waveform"]["azimuth_max_deg"] = 20.1  # d = 1.46 lambda needs |sin| span < 1/1.46
    with pytest.raises(ConfigError, match="waveform.element_spacing_m"):
        load_config_text(tomli_w.dumps(d))


@pytest.mark.parametrize("path", sorted((ROOT / "examples").glob("two_phase*.toml")), ids=lambda p: p.stem)
def test_two_phase_configs_round_trip_through_to_toml(path):
    from hil.config import load_config_text

    cfg = load_config(path)
    again = load_config_text(cfg.to_toml())
    assert again == cfg and again.waveform == cfg.waveform
