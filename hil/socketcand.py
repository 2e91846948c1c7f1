"""A socketcand server: python-can buses served to other processes over TCP.

socketcand (https://github.com/linux-can/socketcand) is the daemon that puts a SocketCAN
bus on a TCP port; python-can's ``socketcand`` interface is its client. This module speaks
the daemon's side of the protocol's *raw mode* for a python-can bus in this process, so
that any python-can program — ``can.Bus(interface="socketcand", channel=..., host=...,
port=...)``, ``python -m can.viewer -i socketcand ...``, the host's own
``can://socketcand/CHANNEL?host=..&port=..`` link — joins that bus from another process.
``hil mock serve --socketcand`` serves the mock bench's CAN bus this way.

The server is a hub: a frame a client sends goes onto the bus and to every other client
in raw mode; a frame read from the bus goes to every client in raw mode. A client never
gets its own frames back (socketcand's CAN_RAW socket does not receive its own sends).

Protocol (ASCII, one element ``< ... >`` at a time), as python-can 4.x's client uses it:

=================================  =====================================================
client                             server
=================================  =====================================================
(connects)                         ``< hi >``
``< open NAME >``                  ``< ok >``, or ``< error ... >`` for an unknown bus
``< rawmode >``                    ``< ok >``; from then on every bus frame as
                                   ``< frame ID SECONDS.USECONDS DATA >`` (ID: 3 hex digits
                                   standard, 8 extended; DATA: hex bytes, no spaces)
``< send ID LEN B0 B1 ... >``      (nothing: the frame goes on the bus)
``< echo >``                       ``< echo >``
=================================  =====================================================

Not served: broadcast manager mode (``< bcmmode >``), control mode, ISO-TP mode, the UDP
discovery beacon, CAN FD (the protocol's ``< send >`` carries a classic DLC; a bus served
here should be run as classic CAN). Error and remote frames on the bus are not forwarded.

python-can's client reads each handshake answer with one ``recv`` and compares it whole,
so a bus frame must not follow ``< ok >`` in the same read: frames for a client that has
just entered raw mode are held until it sends its first element or
:data:`RAWMODE_HOLD_S` has passed, whichever comes first (then sent in order).

Only 127.0.0.1 is bound unless another host is asked for.
"""
from __future__ import annotations

import logging
import queue
import select
import socket
import threading
import time
from collections.abc import Mapping
from typing import Any

import can

from hil.errors import HilError

log = logging.getLogger(__name__)

__all__ = ["SocketcandError", "SocketcandServer", "DEFAULT_PORT", "format_frame", "parse_send"]

#: socketcand's own default TCP port.
DEFAULT_PORT = 29536
#: How long frames wait after ``< ok >`` to raw mode, at most, s (see the module docstring).
RAWMODE_HOLD_S = 1.0
#: Frames queued per client; more are dropped and counted (a client that stopped reading).
CLIENT_QUEUE_FRAMES = 100_000
_POLL_S = 0.05
_MAX_ELEMENT = 512  # longest element accepted from a client, bytes


class SocketcandError(HilError, OSError):
    """The socketcand server cannot start (port taken, bus not readable)."""


def format_frame(msg: can.Message) -> bytes:
    """A bus frame as the ``< frame ... >`` element of raw mode."""
    ident = f"{msg.arbitration_id & 0x1FFFFFFF:08X}" if msg.is_extended_id else f"{msg.arbitration_id & 0x7FF:03X}"
    ts = msg.timestamp if msg.timestamp else time.time()
    secs = int(ts)
    usecs = min(999_999, int(round((ts - secs) * 1e6)))
    return f"< frame {ident} {secs}.{usecs:06d} {bytes(msg.data).hex().upper()} >".encode("ascii")


def parse_send(element: str) -> can.Message:
    """``< send ID LEN B0 ... >`` as a message (ValueError naming what is wrong)."""
    parts = element[1:-1].split()
    if len(parts) < 3 or parts[0] != "send":
        raise ValueError(f"expected '< send ID LEN BYTES... >', got {element!r}")
    ident, length = parts[1], int(parts[2], 16)
    data = bytes(int(b, 16) for b in parts[3:])
    if not 0 <= length <= 8 or len(data) != length:
        raise ValueError(f"{element!r}: length {length} with {len(data)} data bytes (classic CAN: 0..8, equal)")
    extended = len(ident) > 3
    value = int(ident, 16)
    if value > (0x1FFFFFFF if extended else 0x7FF):
        raise ValueError(f"{element!r}: identifier 0x{value:X} too large")
    return can.Message(arbitration_id=value, data=data, is_extended_id=extended, timestamp=time.time())


class _Client:
    """One connected client: its socket, the bus it opened, and its outgoing queue."""

    def __init__(self, sock: socket.socket, peer: Any) -> None:
        self.sock, self.peer = sock, peer
        self.bus_name: str | None = None
        self.raw = False
        self.release_at = 0.0  # raw mode: frames wait until this monotonic time at most
        self.released = threading.Event()  # ... or until the client has sent an element
        self.out: queue.Queue[bytes | None] = queue.Queue(CLIENT_QUEUE_FRAMES)
        self.dropped = 0
        self.closed = threading.Event()

    def put(self, data: bytes) -> bool:
        try:
            self.out.put_nowait(data)
        except queue.Full:
            self.dropped += 1
            return False
        return True


class SocketcandServer:
    """Serve python-can buses to socketcand clients until :meth:`close`.

    Parameters
    ----------
    buses : mapping of str to can.BusABC
        Bus name a client opens (``< open NAME >``) -> an open bus in this process (not
        shut down here). Use a bus that does not receive its own messages.
    host : str
        Address to listen on (default loopback only).
    port : int
        TCP port; 0 picks a free one (see :attr:`port`).

    Attributes
    ----------
    port : int
        The port actually bound.
    stats : dict
        ``clients`` (connections so far), ``frames_from_clients``, ``frames_from_bus``,
        ``bad_elements`` (client elements refused), ``send_errors`` (bus refused a frame),
        ``frames_dropped`` (a client's queue was full).

    Raises
    ------
    SocketcandError
        The port cannot be bound.
    """

    def __init__(self, buses: Mapping[str, can.BusABC], *, host: str = "127.0.0.1", port: int = 0) -> None:
        if not buses:
            raise ValueError("a socketcand server needs at least one bus")
        self.buses = dict(buses)
        self.host = host
        self.stats = dict.fromkeys(("clients", "frames_from_clients", "frames_from_bus", "bad_elements",
                                    "send_errors", "frames_dropped"), 0)
        self._clients: list[_Client] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._listener.bind((host, port))
            self._listener.listen(8)
            self._listener.settimeout(_POLL_S)
        except OSError as exc:
            self._listener.close()
            raise SocketcandError(f"socketcand: cannot listen on {host}:{port}: {exc}") from exc
        self.port = int(self._listener.getsockname()[1])
        self._threads = [threading.Thread(target=self._accept_loop, name="socketcand-accept", daemon=True)]
        self._threads += [threading.Thread(target=self._bus_loop, args=(name, bus), name=f"socketcand-bus-{name}",
                                           daemon=True) for name, bus in self.buses.items()]
        for t in self._threads:
            t.start()

    # -- public ----------------------------------------------------------------------------
    def bus_kwargs(self, name: str) -> dict[str, Any]:
        """Keyword arguments of ``can.Bus`` that join bus ``name`` from another process."""
        return {"interface": "socketcand", "channel": name, "host": self.host, "port": self.port}

    def close(self) -> None:
        """Disconnect every client and stop serving (threads joined; the buses stay open)."""
        self._stop.set()
        self._listener.close()
        with self._lock:
            clients = list(self._clients)
        for c in clients:
            self._drop(c)
        for t in self._threads:
            t.join(timeout=2.0)

    def __enter__(self) -> "SocketcandServer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- threads ---------------------------------------------------------------------------
    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                sock, peer = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return  # closed
            sock.setblocking(True)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            client = _Client(sock, peer)
            with self._lock:
                self._clients.append(client)
                self.stats["clients"] += 1
            for target, name in ((self._read_loop, "read"), (self._write_loop, "write")):
                t = threading.Thread(target=target, args=(client,), name=f"socketcand-{name}-{peer[1]}", daemon=True)
                t.start()
                self._threads.append(t)
            client.put(b"< hi >")

    def _bus_loop(self, name: str, bus: can.BusABC) -> None:
        while not self._stop.is_set():
            try:
                msg = bus.recv(_POLL_S)
            except (can.CanError, OSError) as exc:
                log.error("socketcand: reading bus %r failed, no longer served: %s", name, exc)
                return
            if msg is None or msg.is_error_frame or msg.is_remote_frame:
                continue
            self.stats["frames_from_bus"] += 1
            self._fan_out(name, format_frame(msg), source=None)

    def _fan_out(self, bus_name: str, element: bytes, *, source: _Client | None) -> None:
        with self._lock:
            targets = [c for c in self._clients if c.raw and c.bus_name == bus_name and c is not source]
        for c in targets:
            if not c.put(element):
                self.stats["frames_dropped"] += 1

    def _write_loop(self, client: _Client) -> None:
        while not client.closed.is_set():
            try:
                data = client.out.get(timeout=_POLL_S)
            except queue.Empty:
                continue
            if data is None:
                return
            if data.startswith(b"< frame") and not client.released.is_set():
                client.released.wait(max(0.0, client.release_at - time.monotonic()))  # "< ok >" read alone
            try:
                client.sock.sendall(data)
            except OSError:
                self._drop(client)
                return

    def _read_loop(self, client: _Client) -> None:
        buf = b""
        # the socket stays blocking (its writer may block on a slow client); poll to see close()
        while not client.closed.is_set():
            try:
                ready, _, _ = select.select([client.sock], [], [], _POLL_S)
                if not ready:
                    continue
                chunk = client.sock.recv(4096)
            except (OSError, ValueError):  # ValueError: closed under us
                break
            if not chunk:
                break
            buf += chunk
            while True:
                start = buf.find(b"<")
                if start < 0:
                    buf = b""
                    break
                end = buf.find(b">", start)
                if end < 0:
                    buf = buf[start:]
                    if len(buf) > _MAX_ELEMENT:
                        self.stats["bad_elements"] += 1
                        buf = b""
                    break
                element, buf = buf[start:end + 1], buf[end + 1:]
                self._handle(client, element.decode("ascii", errors="replace"))
        self._drop(client)

    # -- protocol --------------------------------------------------------------------------
    def _handle(self, client: _Client, element: str) -> None:
        words = element[1:-1].split()
        command = words[0] if words else ""
        if client.raw:
            client.released.set()  # it has read its "< ok >": hold nothing back any more
        if command == "open" and len(words) == 2 and client.bus_name is None:
            if words[1] in self.buses:
                client.bus_name = words[1]
                client.put(b"< ok >")
            else:
                self.stats["bad_elements"] += 1
                client.put(f"< error could not open bus '{words[1]}' (served: {', '.join(self.buses)}) >"
                           .encode("ascii", errors="replace"))
        elif command == "rawmode" and client.bus_name is not None:
            client.release_at = time.monotonic() + RAWMODE_HOLD_S
            client.put(b"< ok >")
            client.raw = True
        elif command == "send" and client.raw:
            try:
                msg = parse_send(element)
            except ValueError as exc:
                self.stats["bad_elements"] += 1
                log.warning("socketcand: client %s: %s", client.peer, exc)
                return
            assert client.bus_name is not None
            try:
                self.buses[client.bus_name].send(msg)
            except can.CanError as exc:
                self.stats["send_errors"] += 1
                log.warning("socketcand: bus %r refused a frame from %s: %s", client.bus_name, client.peer, exc)
            self.stats["frames_from_clients"] += 1
            self._fan_out(client.bus_name, format_frame(msg), source=client)
        elif command == "echo":
            client.put(b"< echo >")
        else:
            self.stats["bad_elements"] += 1
            client.put(b"< error command not served >")

    def _drop(self, client: _Client) -> None:
        with self._lock:
            if client in self._clients:
                self._clients.remove(client)
        if client.closed.is_set():
            return
        client.closed.set()
        client.released.set()
        try:
            client.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        client.sock.close()
