"""``hil mock serve``: the mock bench in a process of its own, every board on loopback TCP.

The three mock boards and the RF world run as in mock mode (:func:`hil.mockbench.start_mock_bench`),
but each board is served on a TCP port of 127.0.0.1 (``mocks.phy.tcp_end``), reached with
pyserial's ``socket://127.0.0.1:PORT`` URL. A ``[bench] mode = "hardware"`` config naming
those URLs in ``[links]`` runs ``hil acquire`` across processes exactly as on real boards;
``[mock] process = "separate"`` (:mod:`hil.mockprocess`) starts one such server per bench.

With ``socketcand_port`` (``hil mock serve --socketcand``) the RF switch is on ISO-TP on
a classic CAN bus instead, served to other processes by a socketcand server
(:mod:`hil.mockcan`); its line names a ``can://socketcand/...`` URL and one more line,
``can-bus URL``, names the bus for the CAN output and for python-can tools.

Standard output carries one line per board, ``NAME URL``, and nothing else, so a parent
process can read the URLs; messages go to standard error.
"""
from __future__ import annotations

import os
import select
import selectors
import signal
import subprocess
import sys
import threading
import time
from typing import Any, TextIO

from hil.errors import MockServerError

__all__ = ["BOARD_NAMES", "MockServer", "read_board_urls", "run_server"]

BOARD_NAMES = ("modulator", "switch", "adc")

#: Longest wait for a starting server's URLs: it imports numpy/scipy and builds the RF
#: world, which takes seconds on a loaded machine.
STARTUP_TIMEOUT_S = 60.0

_POLL_S = 0.2  # how often the serving loop looks at its stop conditions


class MockServer:
    """The mock bench of ``config`` with every board on TCP, until :meth:`close`.

    Parameters
    ----------
    config : BenchConfig
        Its ``[mock]`` and ``[array]`` sections describe the world; ``[links]`` is ignored
        (every board is on TCP), so a hardware-mode config serves too.
    port_base : int
        0: free ports; otherwise the modulator listens on ``port_base``, the RF switch on
        ``port_base + 1`` and the ADC board on ``port_base + 2``.
    socketcand_port : int, optional
        Serve the RF switch on CAN through socketcand on this port (0: a free one).
    """

    def __init__(self, config: Any, *, port_base: int = 0, socketcand_port: int | None = None) -> None:
        if port_base and not 1 <= port_base <= 65535 - len(BOARD_NAMES) + 1:
            raise MockServerError(f"--port {port_base}: the base port must be in 1..{65535 - len(BOARD_NAMES) + 1}"
                                  f" (the boards take {len(BOARD_NAMES)} consecutive ports)")
        from hil.mockbench import start_mock_bench

        ports = {name: port_base + i for i, name in enumerate(BOARD_NAMES)} if port_base else None
        kinds = {name: "tcp" for name in BOARD_NAMES}
        if socketcand_port is not None:
            kinds["switch"] = "can"
        try:
            self.bench = start_mock_bench(config, kinds=kinds, ports=ports, can_fd=socketcand_port is None)
        except OSError as exc:
            where = f"ports {port_base}..{port_base + len(BOARD_NAMES) - 1}" if port_base else "free ports"
            raise MockServerError(f"cannot serve the mock boards on 127.0.0.1 ({where}): {exc}") from exc
        self.can = None
        if socketcand_port is not None:
            from hil.mockcan import MockCanBus
            from hil.socketcand import SocketcandError

            try:
                self.can = MockCanBus(self.bench.url("switch"), port=socketcand_port)
            except SocketcandError as exc:
                self.bench.close()
                raise MockServerError(f"--socketcand {socketcand_port}: {exc}") from exc

    def urls(self) -> dict[str, str]:
        """Board name -> ``socket://127.0.0.1:PORT`` (the switch: ``can://socketcand/...`` if served so)."""
        urls = {name: self.bench.url(name) for name in BOARD_NAMES}
        if self.can is not None:
            urls["switch"] = self.can.board_url()
        return urls

    def extra_lines(self) -> dict[str, str]:
        """Further ``NAME URL`` lines: ``can-bus`` when the CAN bus is served through socketcand."""
        return {"can-bus": self.can.bus_url()} if self.can is not None else {}

    def close(self) -> None:
        """Stop every board (threads joined, sockets closed) and the socketcand server."""
        try:
            if self.can is not None:
                self.can.close()
        finally:
            self.bench.close()

    def __enter__(self) -> "MockServer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def run_server(config: Any, *, port_base: int = 0, out: TextIO | None = None, exit_on_eof: bool = False,
               stop: threading.Event | None = None, socketcand_port: int | None = None) -> int:
    """Serve the mock bench until SIGINT/SIGTERM, ``stop`` is set, or (``exit_on_eof``) stdin closes.

    Prints ``NAME URL`` per board on ``out`` (default stdout) and flushes it. Returns 0
    after a clean stop. ``exit_on_eof`` ties the server's life to a parent holding a pipe
    to its standard input: when the parent exits, even killed, the pipe closes.
    """
    out = sys.stdout if out is None else out
    stop = stop or threading.Event()
    restore = _install_stop_handlers(stop)
    try:
        with MockServer(config, port_base=port_base, socketcand_port=socketcand_port) as server:
            for name, url in {**server.urls(), **server.extra_lines()}.items():
                print(f"{name} {url}", file=out)
            out.flush()
            if not exit_on_eof:  # a parent holding the pipe reads the URLs; a person reads this
                print(f"hil mock serve: {len(BOARD_NAMES)} boards on 127.0.0.1 ({config.source}); Ctrl-C to stop",
                      file=sys.stderr, flush=True)
            _wait(stop, exit_on_eof)
    finally:
        restore()
    return 0


def _wait(stop: threading.Event, exit_on_eof: bool) -> None:
    fd = sys.stdin.fileno() if exit_on_eof else -1
    while not stop.is_set():
        if fd < 0:
            stop.wait(_POLL_S)
            continue
        ready, _, _ = select.select([fd], [], [], _POLL_S)
        if ready and not os.read(fd, 4096):
            return  # end of file: the parent is gone or asked us to stop


def _install_stop_handlers(stop: threading.Event):
    """SIGINT and SIGTERM set ``stop`` (main thread only); returns what puts the old handlers back."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    old = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}

    def restore() -> None:
        for sig, handler in old.items():
            signal.signal(sig, handler)

    return restore


def read_board_urls(proc: subprocess.Popen, *, timeout_s: float = STARTUP_TIMEOUT_S) -> dict[str, str]:
    """Read the ``NAME URL`` lines of a starting ``hil mock serve`` from its stdout pipe.

    Raises
    ------
    MockServerError
        The server exited, or did not name every board within ``timeout_s`` seconds.
    """
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    urls: dict[str, str] = {}
    buf = b""
    deadline = time.monotonic() + timeout_s
    with selectors.DefaultSelector() as sel:
        sel.register(fd, selectors.EVENT_READ)
        while len(urls) < len(BOARD_NAMES):
            left = deadline - time.monotonic()
            if left <= 0:
                raise MockServerError(f"the mock server (pid {proc.pid}) named {sorted(urls) or 'no board'} within"
                                      f" {timeout_s:g} s; expected {', '.join(BOARD_NAMES)}")
            if not sel.select(min(left, 0.5)):
                continue
            chunk = os.read(fd, 4096)
            if not chunk:
                status = proc.wait(timeout=10.0)
                raise MockServerError(f"the mock server exited with status {status} before naming its boards"
                                      f" (its error is on standard error above)")
            buf += chunk
            *lines, buf = buf.split(b"\n")
            for line in lines:
                name, _, url = line.decode(errors="replace").strip().partition(" ")
                if name in BOARD_NAMES and url.startswith(("socket://", "can://socketcand/")):
                    urls[name] = url
    return urls
