"""Serial stand-in: a pty pair. The host opens the slave path with pyserial like any tty;
the mock board reads and writes the master side."""
from __future__ import annotations

import errno
import os
import select
import tty

from mocks.phy.base import DeviceByteEnd


class PtyDeviceEnd(DeviceByteEnd):
    """The board's side of a pseudo-terminal.

    Attributes
    ----------
    port_path : str
        The slave device path (``/dev/pts/N``) to hand to the host as ``serial://PATH``.
    """

    def __init__(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line discipline: the host sees raw bytes
        os.set_blocking(self._master, False)
        self.port_path = os.ttyname(self._slave)
        self._closed = False

    @property
    def url(self) -> str:
        return f"serial://{self.port_path}"

    def write(self, data: bytes) -> bool:
        """Write all of ``data``, waiting while the tty is full; False if the host is gone."""
        view = memoryview(data)
        while view and not self._closed:
            try:
                n = os.write(self._master, view)
                view = view[n:]
            except BlockingIOError:
                select.select([], [self._master], [], 0.05)
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EBADF):
                    return False  # host side gone: bytes are lost as on a real wire
                raise
        return not view

    def read(self, timeout: float) -> bytes:
        if self._closed:
            return b""
        try:
            ready, _, _ = select.select([self._master], [], [], timeout)
            if not ready:
                return b""
            return os.read(self._master, 65536)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno in (errno.EIO, errno.EBADF):  # EIO: no process has the slave open
                return b""
            raise

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            for fd in (self._master, self._slave):
                try:
                    os.close(fd)
                except OSError:
                    pass
