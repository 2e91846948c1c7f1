"""``[mock] process = "separate"``: the mock bench in a child process, off the host's back.

The child is ``python -m hil.cli mock serve CONFIG --exit-on-eof`` (:mod:`hil.mockserver`)
with the resolved config; it prints each board's ``socket://127.0.0.1:PORT`` URL, which
the bench opens through the same drivers as a hardware bench's serial-over-TCP links.
Its simulation then competes with the host for CPU cores, not for the host's interpreter.

The child never outlives its parent: it stops when its standard input, a pipe held only by
the parent, reaches end of file, which happens on :meth:`MockServerProcess.close` and when
the parent exits, even killed. It runs in a session of its own, so a Ctrl-C at the
terminal reaches the host (which stops its session and then the child), not the child first.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from typing import Any

from hil.errors import MockServerError
from hil.mockserver import STARTUP_TIMEOUT_S, read_board_urls

__all__ = ["MockServerProcess"]

STOP_TIMEOUT_S = 10.0  #: per step of stopping the child (EOF, SIGTERM, SIGKILL)


class MockServerProcess:
    """A ``hil mock serve`` child serving the mock bench of ``config``; the bench's ``mock``.

    Parameters
    ----------
    config : BenchConfig
        Handed to the child as its resolved TOML (``config.to_toml()``).

    Attributes
    ----------
    pid : int
        The child's process id.
    urls : dict
        Board name -> ``socket://127.0.0.1:PORT``.
    """

    def __init__(self, config: Any, *, startup_timeout_s: float = STARTUP_TIMEOUT_S) -> None:
        with tempfile.NamedTemporaryFile("w", prefix="radar-hil-mock-", suffix=".toml", delete=False) as f:
            f.write(config.to_toml())
            path = f.name
        cmd = [sys.executable, "-m", "hil.cli", "mock", "serve", path, "--exit-on-eof"]
        try:
            self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, start_new_session=True)
        except OSError as exc:
            os.unlink(path)
            raise MockServerError(f"cannot start the mock server ({' '.join(cmd)}): {exc}") from exc
        self.pid = self._proc.pid
        try:
            self.urls = read_board_urls(self._proc, timeout_s=startup_timeout_s)
        except BaseException:
            self.close()
            raise
        finally:
            os.unlink(path)  # read by the child before it serves

    def url(self, name: str) -> str:
        """Link URL of board ``name`` (``socket://127.0.0.1:PORT``)."""
        return self.urls[name]

    def open_kwargs(self, name: str) -> dict[str, Any]:
        """Nothing beyond the URL: TCP links need no backend object."""
        return {}

    @property
    def running(self) -> bool:
        """Whether the child is still running."""
        return self._proc.poll() is None

    @property
    def returncode(self) -> int | None:
        """The child's exit status once it has stopped (0 = a clean stop), else None."""
        return self._proc.poll()

    def close(self) -> int:
        """Stop the child (end of file on its stdin, then SIGTERM, then SIGKILL); its exit status."""
        proc = self._proc
        for step in (self._close_stdin, proc.terminate, proc.kill):
            if proc.poll() is not None:
                break
            step()
            try:
                proc.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                continue
        if proc.stdout is not None:
            proc.stdout.close()
        return proc.wait()

    def _close_stdin(self) -> None:
        if self._proc.stdin is not None and not self._proc.stdin.closed:
            try:
                self._proc.stdin.close()
            except OSError:  # the child is gone already (broken pipe)
                pass

    def __enter__(self) -> "MockServerProcess":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
