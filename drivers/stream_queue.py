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
A consumer that can only use whole groups of frames (the ADC driver: the blocks of a
frame) sets :meth:`StreamQueue.wake_on`, and is then woken only by a frame that ends a
group, by a queue holding ``count`` frames, or by its own timeout, instead of by every
frame (each wake-up is a thread switch that costs more CPU than the frame's decoding).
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
        self._urgent: Callable[[T], bool] | None = None  # wake_on's predicate
        self._wake_count = bound
        self._ready = False  # with wake_on: a consumer waiting now has something to do

    def wake_on(self, urgent: Callable[[T], bool] | None, count: int = 0) -> None:
        """Wake a waiting consumer only for a frame ``urgent(frame)`` is true of, or once
        ``count`` frames (at most the bound) are queued; ``None`` restores a wake-up per
        frame. A consumer still gets whatever is queued when its own timeout ends.
        ``urgent`` runs in the reader thread, under the queue's lock: keep it to a glance."""
        with self._cond:
            self._urgent = urgent
            self._wake_count = max(1, min(self.bound, count or self.bound))
            self._ready = bool(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def has_ready(self) -> bool:
        """Whether a consumer would be woken now: a frame is queued (with :meth:`wake_on`:
        one worth waking for, or ``count`` of them)."""
        return self._ready if self._urgent is not None else bool(self._items)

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
            if self._urgent is None:
                if len(self._items) == 1:  # a consumer waits only on an empty queue
                    self._cond.notify_all()
            elif not self._ready and (self._urgent(item) or len(self._items) >= self._wake_count):
                self._ready = True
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
            self._ready = bool(self._items)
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
            self._ready = bool(items)  # frames left over: the next call need not wait
            self._cond.notify_all()  # room for a waiting reader
            return out

    def _wait_for_items(self, timeout: float | None) -> None:
        """Wait up to ``timeout`` s for a frame (with :meth:`wake_on`: for one worth waking for)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not (self._ready if self._urgent is not None else self._items):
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
            self._ready = False
            self._cond.notify_all()
            return n

    def wake(self) -> None:
        """Make a waiting :meth:`put` re-check (a request was just submitted)."""
        with self._cond:
            self._cond.notify_all()
