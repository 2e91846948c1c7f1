"""The mock bench other programs reach: boards on loopback TCP (``hil mock serve``), and
mock mode with the simulation in a child process (``[mock] process = "separate"``)."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from benchutil import FMCW_BENCH, config_with, default_config_dict
from drivers.client import Client
from drivers.errors import LinkError
from drivers.links import open_link
from firmware_protocol.messages import BoardKind, PingRequest
from hil.bench import Bench
from hil.cli import main
from hil.config import load_config
from hil.constants import C
from hil.errors import MockServerError
from hil.mockprocess import MockServerProcess
from hil.mockserver import MockServer, read_board_urls
from hil.recording import open_recording
from mocks.firmware.core import MockFirmware
from mocks.serve import serve

ROOT = Path(__file__).resolve().parents[1]


def _expected_ranges(cfg, frame: int, frame_s: float) -> list[float]:
    """FMCW range of each scene target at the middle of ``frame`` (fmcw_sawtooth measures the
    velocity and corrects the range-Doppler coupling, as in test_acquisition)."""
    t_mid = (frame + 0.5) * frame_s
    return [t.range_m + t.velocity_mps * t_mid for t in cfg.mock.targets]


def _assert_scene_found(cfg, found: np.ndarray, frame: int, frame_s: float) -> None:
    bin_m = C / (2 * cfg.waveform.bandwidth_hz)
    expected = _expected_ranges(cfg, frame, frame_s)
    assert found.size == len(expected), found  # exactly the scene, nothing spurious
    for r in expected:
        k = int(np.argmin(np.abs(found["range_m"] - r)))
        assert abs(found["range_m"][k] - r) < 0.25 * bin_m, (r, found)


# --------------------------------------------------------------------------- the TCP stand-in
@pytest.fixture
def tcp_board():
    firmware = MockFirmware(board_kind=BoardKind.ADC, serial="TCP-1", board_name="tcp board")
    served = serve(firmware, "tcp")
    yield served
    served.stop()


def test_tcp_board_listens_on_loopback_only_and_serves_its_url(tcp_board):
    assert tcp_board.extra.address[0] == "127.0.0.1"
    assert tcp_board.url == f"socket://127.0.0.1:{tcp_board.extra.port}"
    # The same link through both URL forms the drivers accept.
    for url in (tcp_board.url, "serial://" + tcp_board.url):
        client = Client(open_link(url), timeout=2.0, retries=1)
        try:
            assert client.connect(expect_kind=BoardKind.ADC).serial == "TCP-1"
        finally:
            client.close()


def test_tcp_board_serves_one_host_at_a_time_and_again_after_a_reconnect(tcp_board):
    end = tcp_board.extra
    first = Client(open_link(tcp_board.url), timeout=2.0, retries=1)
    try:
        first.connect()
        with socket.create_connection(end.address, timeout=5.0) as intruder:
            intruder.settimeout(5.0)
            assert intruder.recv(1) == b""  # turned away: closed at once
        assert end.refused == 1
        assert first.request(PingRequest(nonce=7, data=b"still mine")).data == b"still mine"
    finally:
        first.close()
    again = Client(open_link(tcp_board.url), timeout=2.0, retries=1)
    try:
        assert again.connect().serial == "TCP-1"
        assert again.request(PingRequest(nonce=8, data=b"x")).nonce == 8
    finally:
        again.close()
    assert end.connections == 2


def test_an_unplugged_tcp_board_drops_its_host_and_refuses_it_until_replugged(tcp_board):
    end = tcp_board.extra
    link = open_link(tcp_board.url)
    try:
        deadline = time.monotonic() + 5.0
        while not end.connected and time.monotonic() < deadline:
            time.sleep(0.01)
        end.unplug()
        with pytest.raises(LinkError, match="socket disconnected"):
            link.read(5.0)  # the host sees its link fail, as a USB host sees ENODEV
    finally:
        link.close()
    with socket.create_connection(end.address, timeout=5.0) as host:
        host.settimeout(5.0)
        assert host.recv(1) == b""  # still unplugged: closed at once
    end.replug()
    client = Client(open_link(tcp_board.url), timeout=2.0, retries=1)
    try:
        assert client.connect().serial == "TCP-1"
    finally:
        client.close()


def test_bytes_sent_with_no_host_connected_are_lost_not_waited_for(tcp_board):
    assert not tcp_board.extra.connected
    assert tcp_board.extra.write(b"\x01\x02\x00") is False


def test_a_port_in_use_is_a_clear_error():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        with pytest.raises(MockServerError, match=rf"ports {port}\.\.{port + 2}"):
            MockServer(config_with(), port_base=port)
    with pytest.raises(MockServerError, match="base port must be in"):
        MockServer(config_with(), port_base=65535)


# --------------------------------------------------------------------------- hil mock serve
def _start_server(*args: str) -> tuple[subprocess.Popen, dict[str, str]]:
    proc = subprocess.Popen([sys.executable, "-m", "hil.cli", "mock", "serve", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    try:
        return proc, read_board_urls(proc, timeout_s=60.0)
    except BaseException:
        proc.kill()
        proc.communicate()
        raise


def test_hil_mock_serve_acquires_across_processes_as_a_hardware_bench(tmp_path, capsys):
    # Unpaced: what arrives must not depend on how fast the machine is.
    proc, urls = _start_server(str(FMCW_BENCH), "--set", "mock.realtime=false")  # the scene the host expects
    try:
        assert set(urls) == {"modulator", "switch", "adc"}
        assert all(u.startswith("socket://127.0.0.1:") for u in urls.values())
        d = default_config_dict()
        d["bench"]["mode"] = "hardware"
        d["links"] = urls
        hw = tmp_path / "hardware.toml"
        hw.write_text(tomli_w.dumps(d))
        assert main(["acquire", str(hw), "--frames", "4", "--out", str(tmp_path / "run")]) == 0
        assert "invalid frames  0" in capsys.readouterr().out
        with open_recording(tmp_path / "run" / "recording.h5") as rec:
            assert rec.n_frames == 4 and rec.closed_cleanly and rec.valid.all()
            frame_s = rec.schedule.attrs["tick_period_s"] * rec.schedule.ticks["dac_code"].size
            cfg = load_config(hw)
            for k in (0, 3):
                _assert_scene_found(cfg, rec.targets_of(k), k, frame_s)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            status = proc.wait(timeout=10.0)
        finally:
            if proc.poll() is None:
                proc.kill()
            _, err = proc.communicate()
    assert status == 0, err.decode()
    assert b"Traceback" not in err, err.decode()


# --------------------------------------------------------------------------- [mock] process = "separate"
def test_separate_mode_runs_the_boards_in_a_child_process(tmp_path):
    cfg = config_with(mock={"process": "separate"})
    with Bench.open(cfg) as bench:
        server = bench.mock
        assert isinstance(server, MockServerProcess) and server.pid != os.getpid() and server.running
        assert {board.url for board in bench.boards.values()} == set(server.urls.values())
        result = bench.acquire(3, out_path=tmp_path / "r.h5")
    assert result.ok and result.frames == 3 and result.invalid_frames == 0
    _assert_scene_found(cfg, result.targets_last_frame, 2, result.frame_duration_s)
    assert server.returncode == 0  # closing the bench stopped the child cleanly


_ORPHAN_PARENT = """
import sys, time
from benchutil import config_with
from hil.mockprocess import MockServerProcess
server = MockServerProcess(config_with())
print(server.pid, flush=True)
time.sleep(120)
"""


def _exited(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state in ("Z", "X")  # a zombie has exited; its reaper is not ours


def test_the_mock_server_does_not_outlive_a_killed_parent():
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "tests"), os.environ.get("PYTHONPATH", "")]))
    parent = subprocess.Popen([sys.executable, "-c", _ORPHAN_PARENT], stdout=subprocess.PIPE, cwd=ROOT, env=env)
    try:
        line = parent.stdout.readline()
        assert line.strip(), "the parent did not start its mock server"
        child = int(line)
        assert not _exited(child)
    finally:
        parent.kill()  # SIGKILL: no clean-up code of the parent runs
        parent.communicate()
    deadline = time.monotonic() + 15.0
    while not _exited(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    if not _exited(child):
        os.kill(child, signal.SIGKILL)
        pytest.fail(f"mock server {child} still running 15 s after its parent was killed")
