"""Serial link (pyserial): a USB-CDC tty, a UART, or a pty standing in for one.

URL: ``serial:///dev/ttyACM0?baud=921600`` (any path pyserial opens, or a pyserial URL such
as ``serial://loop://``). Parameters: ``baud`` (default 921600), ``rtscts`` (0/1).
pyserial's TCP handler is reached as ``socket://HOST:PORT`` (or ``serial://socket://HOST:PORT``).
"""
from __future__ import annotations

import errno
import select
import socket

import serial

from drivers.errors import DeviceNotFoundError, LinkError
from drivers.links.base import ByteLink

_SOCKET_CHUNK = 1 << 18  # bytes read at most per call on a socket:// port
_AGAIN = (errno.EAGAIN, errno.EWOULDBLOCK, errno.EINTR)


class SerialLink(ByteLink):
    """A :class:`ByteLink` over a pyserial port.

    Parameters
    ----------
    url : str
        The link URL (kept for messages).
    port : str
        Device path or pyserial URL.
    baudrate : int
        Line rate; irrelevant for USB-CDC and ptys, honoured by real UARTs.
    """

    def __init__(self, url: str, *, port: str, baudrate: int = 921600, rtscts: bool = False) -> None:
        super().__init__(url)
        try:
            self._port = serial.serial_for_url(
                port, baudrate=baudrate, rtscts=rtscts, timeout=0, write_timeout=2.0, exclusive=True
            )
        except (serial.SerialException, ValueError) as exc:
            raise DeviceNotFoundError(f"cannot open serial port {port!r} for {url}: {exc}") from exc
        self._is_socket = port.lower().startswith("socket://")
        # socket:// without pyserial's ?logging=: read the socket directly (one poll and one
        # recv per read; pyserial's handler costs a select, a Timeout object and two copies
        # per call, and a second call for what follows the first byte)
        sock = getattr(self._port, "_socket", None) if self._is_socket else None
        self._sock = sock if sock is not None and getattr(self._port, "logger", None) is None else None
        if self._sock is not None:
            self._poller = select.poll()
            self._poller.register(self._sock, select.POLLIN)
            # close() shuts the socket down, which ends a waiting read at once
            self.max_read_wait_s = 1.0

    def _write(self, data: bytes) -> None:
        try:
            self._port.write(data)
        except serial.SerialTimeoutException as exc:
            raise LinkError(f"write to {self.url} timed out ({len(data)} bytes): is the device reading?") from exc
        except (serial.SerialException, OSError) as exc:
            raise LinkError(f"write to {self.url} failed: {exc}") from exc

    def _read(self, timeout: float) -> bytes:
        if self._sock is not None:
            return self._read_socket(timeout)
        try:
            self._port.timeout = timeout
            first = self._port.read(1)  # blocks up to the timeout for the first byte
            if not first:
                return b""
            if self._is_socket:
                # pyserial's socket handler reports in_waiting as 0 or 1 (select readiness):
                # read what the socket holds with a zero timeout instead
                self._port.timeout = 0
                return first + self._port.read(_SOCKET_CHUNK)
            waiting = self._port.in_waiting
            return first + self._port.read(waiting) if waiting else first
        except (serial.SerialException, OSError, TypeError) as exc:
            # pyserial raises TypeError from read() on a port closed under it
            raise LinkError(f"read from {self.url} failed: {exc}") from exc

    def _read_socket(self, timeout: float) -> bytes:
        """What the socket holds, waiting up to ``timeout`` s for the first byte."""
        try:
            if not self._poller.poll(timeout * 1e3):
                return b""
            data = self._sock.recv(_SOCKET_CHUNK)  # type: ignore[union-attr]
        except OSError as exc:
            if exc.errno in _AGAIN:
                return b""
            raise LinkError(f"read from {self.url} failed: {exc}") from exc
        if not data:  # readable and empty: the peer closed the connection (pyserial's words)
            raise LinkError(f"read from {self.url} failed: socket disconnected")
        return data

    def interrupt(self) -> None:
        """End a read waiting in another thread (the link is being closed): on a
        ``socket://`` port the socket is shut down, so the read sees it disconnected."""
        if self._sock is not None:
            try:
                self._sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass  # not connected any more

    def _close(self) -> None:
        if self._is_socket:
            self._close_socket()
        try:
            self._port.close()
        except (serial.SerialException, OSError):
            pass  # closing a port whose device vanished: nothing left to release

    def _close_socket(self) -> None:
        """Close a ``socket://`` port's socket at once.

        pyserial's socket handler sleeps 0.3 s in every ``close()`` ("give the server some
        time" before a quick reconnect); a session on the mock server closes three such
        links. The socket is shut down and closed here, and the port marked closed, so the
        handler's ``close()`` has nothing left to do. A server that accepts the next
        connection while the old one is still closing (``mocks.phy.tcp_end`` does) needs
        no pause.
        """
        sock = getattr(self._port, "_socket", None)
        if sock is None:
            return
        try:
            sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass  # the peer is gone already
        try:
            sock.close()
        except OSError:
            pass
        self._port._socket = None
        self._port.is_open = False
