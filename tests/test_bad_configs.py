"""The bad-config catalogue: every file in tests/data/bad_configs is refused before anything starts.

Each file's first line is ``# expect: <substring>``, the part of the message that names
the key and the rule. Every case runs through the real ``hil acquire`` code path
(``hil.cli.main``) in-process, with the bench's connect step replaced by a tripwire, so a
refusal proves it came before any board was started or sent a byte; an existing
recording in the output directory must be untouched even with ``--overwrite``. A handful
also run as a real subprocess (``python -m hil.cli``) for the exit status, stderr and the
absence of a traceback as a user sees them.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from hil import cli
from hil.bench import Bench, preflight
from hil.config import load_config
from hil.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
CATALOGUE = sorted((ROOT / "tests" / "data" / "bad_configs").glob("*.toml"))
SENTINEL = b"an earlier recording that a refused run must not touch\n"


def _expected(path: Path) -> str:
    first = path.read_text(encoding="utf-8").splitlines()[0]
    assert first.startswith("# expect: "), f"{path.name}: first line must be '# expect: <substring>'"
    return first.removeprefix("# expect: ")


def _out_dir_with_a_recording(tmp_path: Path) -> Path:
    out = tmp_path / "out"
    out.mkdir()
    (out / "recording.h5").write_bytes(SENTINEL)
    return out


def test_the_catalogue_covers_at_least_thirty_rules():
    assert len(CATALOGUE) >= 30
    assert len({_expected(p) for p in CATALOGUE}) == len(CATALOGUE)  # one rule per file


@pytest.fixture
def tripwire(monkeypatch):
    """Fails the test if a session gets as far as starting or connecting boards."""
    def refuse(self):
        raise AssertionError("Bench._connect reached: the bad config was not refused before the boards")

    monkeypatch.setattr(Bench, "_connect", refuse)


@pytest.mark.parametrize("path", CATALOGUE, ids=lambda p: p.stem)
def test_a_bad_config_is_refused_before_any_board_naming_key_and_rule(path, tmp_path, capsys, tripwire):
    expected = _expected(path)
    # The refusal comes from loading the file or from the pre-flight check, both board-free.
    with pytest.raises(ConfigError) as info:
        preflight(load_config(path))
    assert expected in str(info.value) and str(path) in str(info.value)
    out = _out_dir_with_a_recording(tmp_path)
    status = cli.main(["acquire", str(path), "--out", str(out), "--overwrite"])
    err = capsys.readouterr().err
    assert status == 2
    assert expected in err and err.startswith("hil acquire: error: ") and err.count("\n") == 1, err
    assert (out / "recording.h5").read_bytes() == SENTINEL
    assert sorted(p.name for p in out.iterdir()) == ["recording.h5"]


def _run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    # The tree under test, whatever hil is installed in the environment.
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "hil.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=120)


SUBPROCESS_CASES = ["target_outside_simulated_world", "data_rate_over_mock_can", "toml_syntax"]


@pytest.mark.parametrize("name", SUBPROCESS_CASES)
def test_hil_acquire_on_a_bad_config_exits_2_with_one_line_and_no_traceback(name, tmp_path):
    path = ROOT / "tests" / "data" / "bad_configs" / f"{name}.toml"
    out = _out_dir_with_a_recording(tmp_path)
    proc = _run_cli("acquire", str(path), "--out", str(out), "--overwrite", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1 and _expected(path) in proc.stderr, proc.stderr
    assert proc.stdout == ""  # refused before the session header is printed
    assert (out / "recording.h5").read_bytes() == SENTINEL


def test_a_negative_frame_count_exits_2_with_one_line_and_no_traceback(tmp_path):
    out = _out_dir_with_a_recording(tmp_path)
    proc = _run_cli("acquire", "--frames", "-3", "--out", str(out), "--overwrite", cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1 and "argument --frames: -3 must be >= 1" in proc.stderr, proc.stderr
    assert (out / "recording.h5").read_bytes() == SENTINEL


@pytest.mark.parametrize("value, expected", [
    ("0", "argument --frames: 0 must be >= 1"),
    ("many", "argument --frames: 'many' is not an integer"),
    ("2.5", "argument --frames: '2.5' is not an integer"),
])
def test_a_bad_frame_count_is_refused_by_the_parser(value, expected, tmp_path, capsys, tripwire):
    out = _out_dir_with_a_recording(tmp_path)
    with pytest.raises(SystemExit) as info:
        cli.main(["acquire", "--frames", value, "--out", str(out), "--overwrite"])
    err = capsys.readouterr().err
    assert info.value.code == 2 and err.count("\n") == 1 and expected in err, err
    assert (out / "recording.h5").read_bytes() == SENTINEL


def test_an_out_path_that_is_a_file_is_refused_and_left_alone(tmp_path, capsys, tripwire):
    target = tmp_path / "not-a-dir"
    target.write_bytes(SENTINEL)
    assert cli.main(["acquire", "--out", str(target)]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "is a file, not a directory" in err
    assert target.read_bytes() == SENTINEL


def test_an_adc_on_can_at_the_default_cycle_is_accepted_when_the_user_opts_in():
    path = ROOT / "tests" / "data" / "bad_configs" / "data_rate_over_mock_can.toml"
    text = path.read_text(encoding="utf-8").replace("[links]", "[bench]\nallow_overflow = true\n[links]")
    from hil.config import load_config_text

    cfg = load_config_text(text)
    preflight(cfg)
    assert cfg.bench.allow_overflow and cfg.links.adc == "can"
