"""socketcand: the server against python-can's own client, and `hil acquire` (hardware mode)
against `hil mock serve --socketcand` with the RF switch and the CAN object list on the
served bus."""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import can
import numpy as np
import pytest
import tomli_w
from can.interfaces.socketcand import socketcand as pycan_socketcand

from benchutil import FMCW_BENCH, default_config_dict
from drivers.errors import LinkError
from drivers.links import open_link
from hil.cli import main
from hil.mockserver import read_board_urls
from hil.output.decode import decode_messages
from hil.recording import open_recording
from hil.socketcand import RAWMODE_HOLD_S, SocketcandServer, format_frame, parse_send

ROOT = Path(__file__).resolve().parents[1]


def _msg(ident: int, data: bytes, ext: bool = False) -> can.Message:
    return can.Message(arbitration_id=ident, data=data, is_extended_id=ext)


# --------------------------------------------------------------------------- wire format
@pytest.mark.parametrize("ident, data, ext", [(0x60A, bytes(range(8)), False), (0x123, b"", False),
                                              (0x1ABCDEF, b"\xff\x00", True), (0x7FF, b"\x10", False)])
def test_elements_agree_with_python_cans_own_client_codec(ident, data, ext):
    # what python-can's client sends, we parse; what we send, python-can's client parses
    sent = pycan_socketcand.convert_can_message_to_ascii_message(_msg(ident, data, ext))
    got = parse_send(sent)
    assert (got.arbitration_id, bytes(got.data), got.is_extended_id) == (ident, data, ext)
    back = pycan_socketcand.convert_ascii_message_to_can_message(format_frame(_msg(ident, data, ext)).decode())
    assert (back.arbitration_id, bytes(back.data), back.is_extended_id) == (ident, data, ext)


@pytest.mark.parametrize("element", ["< send 123 2 1 >", "< send 123 9 0 0 0 0 0 0 0 0 0 >", "< send 800 0 >",
                                     "< sned 123 0 >", "< send 123 >"])
def test_bad_send_elements_are_refused_naming_them(element):
    with pytest.raises(ValueError, match="send"):
        parse_send(element)


# --------------------------------------------------------------------------- the hub
@pytest.fixture
def hub():
    channel = f"socketcand-test-{id(object())}"
    bus = can.Bus(interface="virtual", channel=channel)
    peer = can.Bus(interface="virtual", channel=channel)  # a board on the served bus
    server = SocketcandServer({"bench": bus})
    yield server, peer
    server.close()
    peer.shutdown()
    bus.shutdown()


def test_python_can_clients_and_the_bus_see_each_others_frames_never_their_own(hub):
    server, peer = hub
    # what `python -m can.viewer -i socketcand -c bench --bus-kwargs host=.. port=..` opens
    a = can.Bus(interface="socketcand", channel="bench", host="127.0.0.1", port=server.port)
    b = can.Bus(**server.bus_kwargs("bench"))
    try:
        peer.send(_msg(0x60B, b"\x01\x02\x03\x04\x05\x06\x07\x08"))
        for client in (a, b):
            got = client.recv(5.0)
            assert got is not None and got.arbitration_id == 0x60B and bytes(got.data) == bytes(range(1, 9))
        a.send(_msg(0x611, b"\xaa"))
        a.send(_msg(0x18FF00AA, b"", ext=True))
        for reader in (peer, b):
            first, second = reader.recv(5.0), reader.recv(5.0)
            assert (first.arbitration_id, bytes(first.data)) == (0x611, b"\xaa")
            assert second.is_extended_id and second.arbitration_id == 0x18FF00AA and not second.data
        assert a.recv(0.3) is None  # no echo of its own frames
        assert server.stats["frames_from_clients"] == 2 and server.stats["frames_from_bus"] == 1
    finally:
        a.shutdown()
        b.shutdown()


def _read_until(proc: subprocess.Popen, needle: bytes, timeout_s: float) -> bytes:
    """Standard output of ``proc`` until ``needle`` appears (AssertionError after ``timeout_s``)."""
    import os
    import selectors
    import time

    buf, deadline = b"", time.monotonic() + timeout_s
    with selectors.DefaultSelector() as sel:
        sel.register(proc.stdout, selectors.EVENT_READ)
        while needle not in buf:
            left = deadline - time.monotonic()
            assert left > 0, f"no {needle!r} within {timeout_s} s: {buf!r}"
            if sel.select(min(left, 0.5)):
                chunk = os.read(proc.stdout.fileno(), 4096)
                assert chunk, f"the process ended before {needle!r}: {buf!r}"
                buf += chunk
    return buf


def test_python_can_logger_tool_reaches_the_served_bus(hub):
    server, peer = hub
    proc = subprocess.Popen([sys.executable, "-u", "-m", "can.logger", "-i", "socketcand", "-c", "bench",
                             "--bus-kwargs", "host=127.0.0.1", f"port={server.port}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        _read_until(proc, b"Connected to", 30.0)
        peer.send(_msg(0x60A, b"\x03\x00\x12\x34"))
        line = _read_until(proc, b"60a", 30.0).decode().splitlines()[-1]
        assert "03 00 12 34" in line and "Channel: bench" in line, line
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30.0)
        except subprocess.TimeoutExpired:  # a loaded machine: the tool's exit is not what is tested
            pass
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.communicate()


def test_a_burst_from_the_bus_reaches_a_client_whole_and_in_order(hub):
    server, peer = hub
    client = can.Bus(**server.bus_kwargs("bench"))
    try:
        n = 500  # many elements per TCP read: python-can's client splits them
        for i in range(n):
            peer.send(_msg(0x100 + i % 0x100, i.to_bytes(2, "big") * (1 + i % 4)))
        got = [client.recv(5.0) for _ in range(n)]
        assert all(m is not None for m in got)
        assert [int.from_bytes(bytes(m.data[:2]), "big") for m in got] == list(range(n))
        assert [len(m.data) for m in got] == [2 * (1 + i % 4) for i in range(n)]
        assert server.stats["frames_dropped"] == 0
    finally:
        client.shutdown()


def test_an_unknown_bus_name_is_refused_with_the_served_names(hub):
    server, _ = hub
    with pytest.raises(can.CanError, match="could not open bus 'can9' \\(served: bench\\)"):
        can.Bus(interface="socketcand", channel="can9", host="127.0.0.1", port=server.port)


def test_socketcand_link_urls_are_checked():
    with pytest.raises(LinkError, match="needs the server's address as host="):
        open_link("can://socketcand/bench?tx=0x610&rx=0x611")
    with pytest.raises(LinkError, match="fd=1 is not possible"):
        open_link("can://socketcand/bench?host=127.0.0.1&tx=0x610&rx=0x611&fd=1")
    with pytest.raises(LinkError, match="only apply to can://socketcand/"):
        open_link("can://virtual/x?host=127.0.0.1&tx=0x610&rx=0x611")


# --------------------------------------------------------------------------- hil mock serve --socketcand
def test_hil_acquire_hardware_mode_reaches_the_switch_and_sends_the_object_list_over_socketcand(tmp_path, capsys):
    proc = subprocess.Popen([sys.executable, "-m", "hil.cli", "mock", "serve", str(FMCW_BENCH), "--socketcand",
                             "--set", "mock.realtime=false"],  # unpaced: content must not depend on speed
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    listener = None
    try:
        urls = read_board_urls(proc, timeout_s=60.0)
        assert urls["switch"].startswith("can://socketcand/bench?host=127.0.0.1&port=")
        assert urls["modulator"].startswith("socket://") and urls["adc"].startswith("socket://")
        query = {k: v[-1] for k, v in parse_qs(urlsplit(urls["switch"]).query).items()}
        host, port = query["host"], int(query["port"])
        # an ECU-side program on the served bus, before the session starts
        listener = can.Bus(interface="socketcand", channel="bench", host=host, port=port)
        heard: list[can.Message] = []
        notifier = can.Notifier(listener, [heard.append], timeout=0.05)

        d = default_config_dict()
        d["bench"]["mode"] = "hardware"
        d["links"] = urls
        d.setdefault("output", {})["can"] = {"interface": "socketcand", "channel": "bench", "host": host,
                                             "port": port, "log": "can.blf"}
        hw = tmp_path / "hardware.toml"
        hw.write_text(tomli_w.dumps(d))
        assert main(["acquire", str(hw), "--frames", "3", "--out", str(tmp_path / "run")]) == 0
        assert "invalid frames  0" in capsys.readouterr().out
        # The server holds a new raw-mode client's frames up to RAWMODE_HOLD_S after its
        # "< ok >" (the listener never sends): a session shorter than that ends before the
        # listener has heard it. Wait for the switch's traffic and the 3 cycles, each whole
        # (a cycle's 0x60A header comes before its objects: on a busy machine they may lag).
        deadline = time.monotonic() + RAWMODE_HOLD_S + 10.0

        def heard_all() -> bool:
            got = decode_messages(list(heard))
            return ({0x610, 0x611} <= {m.arbitration_id for m in list(heard)}
                    and len(got) >= 3 and all(c.complete for c in got))

        while time.monotonic() < deadline and not heard_all():
            time.sleep(0.05)
        notifier.stop(timeout=2.0)

        # the switch's ISO-TP traffic went over the served bus too
        ids = {m.arbitration_id for m in heard}
        assert {0x610, 0x611} <= ids, sorted(map(hex, ids))
        cycles = decode_messages(heard)  # the project's DBC (cantools)
        with open_recording(tmp_path / "run" / "recording.h5") as rec:
            assert rec.n_frames == 3 and rec.valid.all()
            assert [c.meas_counter for c in cycles] == [0, 1, 2]
            for c in cycles:
                rows = rec.targets_of(c.meas_counter)
                assert c.complete and c.n_objects == len(rows) > 0
                got = sorted(o["Obj_DistLong"] for o in c.objects)
                cos = np.where(np.isnan(rows["azimuth_deg"]), 1.0, np.cos(np.deg2rad(rows["azimuth_deg"])))
                want = sorted(rows["range_m"] * cos)  # DistLong (no azimuth measured: along boresight)
                np.testing.assert_allclose(got, want, atol=0.1 + 1e-6)  # 0.2 m quantisation
    finally:
        proc.send_signal(signal.SIGINT)  # Ctrl-C, with the listener still connected
        try:
            status = proc.wait(timeout=15.0)
        finally:
            if proc.poll() is None:
                proc.kill()
            _, err = proc.communicate()
            if listener is not None:
                listener.shutdown()
    assert status == 0, err.decode()
    assert b"Traceback" not in err, err.decode()


@pytest.mark.parametrize("table, message", [
    ({"interface": "socketcand", "channel": "bench"}, "output.can.host = '' must name the socketcand server"),
    ({"interface": "virtual", "host": "127.0.0.1"}, "output.can.host = '127.0.0.1' only applies to interface"),
    ({"interface": "socketcand", "host": "h", "port": 0}, "output.can.port = 0"),
])
def test_output_can_socketcand_keys_are_checked(table, message):
    from hil.config import load_config_text
    from hil.errors import ConfigError

    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(".", r"\.")):
        load_config_text(tomli_w.dumps({**default_config_dict(), "output": {"can": table}}))


def test_a_socketcand_port_in_use_is_a_clear_error_and_starts_nothing():
    import socket

    from benchutil import config_with
    from hil.errors import MockServerError
    from hil.mockserver import MockServer

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        with pytest.raises(MockServerError, match=rf"--socketcand {port}: socketcand: cannot listen on 127\.0\.0\.1:{port}"):
            MockServer(config_with(), socketcand_port=port)
