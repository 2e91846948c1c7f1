"""The client's queue of stream frames: bounded by backpressure, never by dropping.

The reader thread puts every stream frame here. When the queue holds ``bound`` frames the
reader waits for the consumer, so it stops reading the link and the board is slowed (or,
a real-time board, overflows its own FIFO and says so) - unless a request is waiting for
its response: the response may be behind those stream frames on the same wire, so the
reader goes on reading and the queue grows past its bound until the response is in. This
is what keeps ``TRIGGER`` (whose board starts streaming at once) from deadlocking against a
consumer that has not started consuming yet.

Each frame is stamped with ``time.monotonic()`` when it is queued (its arrival at the
host); :meth:`StreamQueue.get_many` hands over every queued frame with its stamp in one
call, so a consumer pays the lock and wake-up once per batch instead of once per block.
"""
from __future__ import annotations

import queue
import threading
import time
from collections import deque
from typing import Callable, Generic, TypeVar

T = TypeVar("T")


class StreamQueue(Generic[T]):
    """FIFO of stream frames with a soft bound (see the module docstring).

    Parameters
    ----------
    bound : int
        Frames queued before :meth:`put` waits (while ``requests_waiting()`` is false).
    requests_waiting : callable
        True while some request waits for its response; :meth:`wake` re-checks it.
    """

    def __init__(self, bound: int, requests_waiting: Callable[[], bool]) -> None:
        if bound < 1:
            raise ValueError(f"stream queue bound must be >= 1, got {bound!r}")
        self.bound = bound
        self._requests_waiting = requests_waiting
        self._items: deque[tuple[float, T]] = deque()  # (arrival time, frame)
        self._cond = threading.Condition()

    def __len__(self) -> int:
        return len(self._items)

    def put(self, item: T, *, give_up: Callable[[], bool]) -> str:
        """Append ``item``, first waiting while the queue is full and no request waits.

        Returns ``"queued"``, ``"waited"`` (queued after waiting for room: backpressure),
        or ``"gave_up"`` (``give_up()`` became true while waiting; not queued).
        """
        with self._cond:
            waited = False
            while len(self._items) >= self.bound and not self._requests_waiting():
                if give_up():
                    return "gave_up"
                waited = True
                self._cond.wait(0.05)  # also re-checks give_up() and requests_waiting()
            self._items.append((time.monotonic(), item))
            if len(self._items) == 1:  # a consumer waits only on an empty queue
                self._cond.notify_all()
            return "waited" if waited else "queued"

    def get(self, block: bool = True, timeout: float | None = None) -> T:
        """The oldest frame; :class:`queue.Empty` if none came within ``timeout`` s."""
        with self._cond:
            if block:
                self._wait_for_items(timeout)
            if not self._items:
                raise queue.Empty
            _, item = self._items.popleft()
            self._cond.notify_all()  # room for a waiting reader
            return item

    def get_many(self, max_items: int, timeout: float | None = None) -> list[tuple[float, T]]:
        """Up to ``max_items`` oldest frames with their arrival times (``time.monotonic``),
        waiting up to ``timeout`` s for the first; an empty list if none came."""
        with self._cond:
            self._wait_for_items(timeout)
            items = self._items
            n = min(max_items, len(items))
            if n == 0:
                return []
            out = [items.popleft() for _ in range(n)]
            self._cond.notify_all()  # room for a waiting reader
            return out

    def _wait_for_items(self, timeout: float | None) -> None:
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._items:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return
            self._cond.wait(left)

    def get_nowait(self) -> T:
        """The oldest frame, or :class:`queue.Empty`."""
        return self.get(block=False)

    def clear(self) -> int:
        """Throw every queued frame away; returns how many."""
        with self._cond:
            n = len(self._items)
            self._items.clear()
            self._cond.notify_all()
            return n

    def wake(self) -> None:
        """Make a waiting :meth:`put` re-check (a request was just submitted)."""
        with self._cond:
            self._cond.notify_all()
