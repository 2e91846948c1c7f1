"""TCP stand-in: the board's byte stream served on a loopback TCP port.

Another process reaches the board with pyserial's ``socket://127.0.0.1:PORT`` URL, as it
would a serial-over-Ethernet adapter: one host at a time, bytes in order, nothing framed
by TCP itself. A host that disconnects and connects again is served again; a second host
while one is connected is turned away (its connection is closed at once), as a tty opened
exclusively refuses a second opener.

Only 127.0.0.1 is ever bound: the mock bench is for programs on this machine.
"""
from __future__ import annotations

import errno
import logging
import select
import socket
import threading
import time

from mocks.phy.base import DeviceByteEnd

log = logging.getLogger(__name__)

#: The only address the stand-in listens on.
LOOPBACK = "127.0.0.1"

_WRITE_POLL_S = 0.05
_GONE = (errno.ECONNRESET, errno.EPIPE, errno.ENOTCONN, errno.EBADF, errno.ESHUTDOWN, errno.ECONNABORTED)


class TcpDeviceEnd(DeviceByteEnd):
    """The board's side of a TCP byte stream on ``127.0.0.1``.

    Parameters
    ----------
    port : int
        TCP port to listen on; 0 picks a free one (see :attr:`port`).

    Attributes
    ----------
    address : tuple
        ``(host, port)`` actually bound (the host is always 127.0.0.1).
    port : int
        The port actually bound.
    connections : int
        Host connections served so far.
    refused : int
        Connections turned away because another host was connected.
    write_wait_s : float
        Total time writes have waited for room in the host's window.
    """

    def __init__(self, port: int = 0) -> None:
        if not 0 <= port < 65536:
            raise ValueError(f"TCP port {port!r} is outside 0..65535")
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            # a fixed port can be bound again at once after a restart (TIME_WAIT)
            self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._listener.bind((LOOPBACK, port))
            self._listener.listen(4)
        except OSError as exc:
            self._listener.close()
            raise OSError(exc.errno, f"cannot listen on {LOOPBACK}:{port}: {exc.strerror}") from exc
        self._listener.setblocking(False)
        self.address: tuple[str, int] = self._listener.getsockname()
        self.port: int = self.address[1]
        self._conn: socket.socket | None = None
        self._conn_lock = threading.Lock()  # the reader swaps connections while writers send
        self._closed = False
        self._unplugged = False
        self.connections = 0
        self.refused = 0
        #: Total time (s) writes have waited for room in the host's window: the link's own
        #: slowness, apart from the board's (the mock ADC's FIFO model uses it).
        self.write_wait_s = 0.0

    @property
    def url(self) -> str:
        """pyserial URL of this end (also a link URL of :func:`drivers.links.open_link`)."""
        return f"socket://{LOOPBACK}:{self.port}"

    @property
    def connected(self) -> bool:
        """Whether a host is connected now."""
        return self._conn is not None

    # ------------------------------------------------------------------ host -> board
    def read(self, timeout: float) -> bytes:
        """Bytes from the connected host within ``timeout`` s; accepts a host if none is connected."""
        if self._closed:
            return b""
        conn = self._conn
        watch = [self._listener] if conn is None else [conn, self._listener]
        try:
            ready, _, _ = select.select(watch, [], [], timeout)
        except (OSError, ValueError):  # closed under us by close()
            return b""
        data = b""
        if conn is not None and conn in ready:
            data = self._recv(conn)
        if self._listener in ready:
            self._accept()
        return data

    def _recv(self, conn: socket.socket) -> bytes:
        try:
            data = conn.recv(65536)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno not in _GONE:
                raise
            data = b""
        if not data:  # the host closed its end (or its process died)
            log.info("%s: host disconnected", self.url)
            self._drop(conn)
        return data

    def _accept(self) -> None:
        try:
            conn, peer = self._listener.accept()
        except (BlockingIOError, OSError):
            return
        if self._unplugged:
            conn.close()  # the board is off its network: the host's open fails on first read
            return
        current = self._conn
        if current is not None and not self._alive(current):
            self._drop(current)
            current = None
        if current is not None:
            self.refused += 1
            log.warning("%s: refused a second host (%s:%d) while one is connected", self.url, *peer)
            conn.close()
            return
        conn.setblocking(False)
        # Responses are small and awaited: send each at once instead of waiting for an ACK.
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        with self._conn_lock:
            if self._closed:
                conn.close()
                return
            self._conn = conn
        self.connections += 1
        log.info("%s: host connected from %s:%d", self.url, *peer)

    @staticmethod
    def _alive(conn: socket.socket) -> bool:
        """False if the host has closed ``conn`` (EOF or reset waiting to be read)."""
        try:
            ready, _, _ = select.select([conn], [], [], 0)
            if not ready:
                return True
            return bool(conn.recv(1, socket.MSG_PEEK))
        except BlockingIOError:
            return True
        except OSError:
            return False

    def _drop(self, conn: socket.socket) -> None:
        with self._conn_lock:
            if self._conn is conn:
                self._conn = None
        try:
            conn.close()
        except OSError:
            pass

    def unplug(self) -> None:
        """Pull the cable: the host's connection drops (its reads fail) and new ones are
        closed at once until :meth:`replug`. What was sent before still reaches the host."""
        self._unplugged = True
        conn = self._conn
        if conn is not None:
            self._drop(conn)

    def replug(self) -> None:
        """Plug the cable back in: the next host connection is served."""
        self._unplugged = False

    # ------------------------------------------------------------------ board -> host
    def write(self, data: bytes) -> bool:
        """Send all of ``data``, waiting while the host's window is full.

        False if no host is connected or it went away meanwhile: the bytes are lost, as on
        a wire with nobody at the other end.
        """
        conn = self._conn
        if conn is None:
            return False
        view = memoryview(data)
        while view:
            if self._closed or self._conn is not conn:
                return False
            try:
                n = conn.send(view)
                view = view[n:]
            except BlockingIOError:
                waited = time.monotonic()
                try:
                    select.select([], [conn], [], _WRITE_POLL_S)
                except (OSError, ValueError):
                    return False
                finally:
                    self.write_wait_s += time.monotonic() - waited
            except OSError as exc:
                if exc.errno in _GONE:
                    self._drop(conn)
                    return False
                raise
        return True

    def close(self) -> None:
        """Stop listening and close the host connection (the host's next read fails)."""
        with self._conn_lock:
            if self._closed:
                return
            self._closed = True
            conn, self._conn = self._conn, None
        for sock in (conn, self._listener):
            if sock is None:
                continue
            try:
                sock.close()
            except OSError:
                pass
