"""examples/notebook.py: acquire, process and plot through the public API only."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

from benchutil import FMCW_BENCH

NOTEBOOK = Path(__file__).resolve().parents[1] / "examples" / "notebook.py"
PUBLIC = {"hil.bench", "hil.config", "hil.derived", "hil.offline", "hil.plots", "hil.recording", "hil.report"}


def test_notebook_uses_only_the_public_api():
    tree = ast.parse(NOTEBOOK.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            assert not node.module.startswith(("mocks", "drivers")), node.module
            if node.module.startswith("hil"):
                assert node.module in PUBLIC, node.module
                assert all(not a.name.startswith("_") for a in node.names), [a.name for a in node.names]
        if isinstance(node, ast.Import):
            assert all(not a.name.startswith(("mocks", "drivers", "hil")) for a in node.names)


def test_notebook_runs_acquires_processes_and_plots(tmp_path):
    proc = subprocess.run(
        [sys.executable, str(NOTEBOOK), "--config", str(FMCW_BENCH), "--frames", "2", "--unpaced", "--out", str(tmp_path),
         "--set", "waveform.chirps=16"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "range resolution" in out and "2 frames, 0 invalid" in out
    assert "reprocessed targets identical to the recorded ones: True" in out
    assert "process_fmcw on the last frame:" in out
    assert (tmp_path / "recording.h5").exists()
    assert sorted(p.name for p in tmp_path.glob("*.png")) == [
        "recording_calibration.png", "recording_iq.png", "recording_range_profile.png", "recording_targets.png"]
