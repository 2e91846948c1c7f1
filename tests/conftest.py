"""Shared fixtures: every test must close what it opened (threads, links, boards)."""
from __future__ import annotations

import threading
import time

import pytest


def _ours(t: threading.Thread) -> bool:
    # Threads started by our code or by the links' libraries during a test.
    return t.is_alive() and t is not threading.main_thread() and not t.name.startswith(("pytest_timeout", "Dummy"))


@pytest.fixture(autouse=True)
def no_leaked_threads():
    """Fail a test that leaves threads running after its own teardown."""
    before = set(threading.enumerate())
    yield
    deadline = time.monotonic() + 3.0
    while True:
        leaked = [t for t in threading.enumerate() if t not in before and _ours(t)]
        if not leaked or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    assert not leaked, f"threads left running: {[t.name for t in leaked]}"
