"""Many recordings reprocessed in parallel on Dask (``hil process A.h5 B.h5 ...``).

Each recording is one task, :func:`hil.offline.process_recording`, run on a
``dask.distributed`` worker: a local cluster of processes by default, or an existing
cluster given by its scheduler address. A recording that fails is reported with its
error and does not stop the others.

::

    from hil.batch import process_many

    items = process_many(["runs/a/recording.h5", "runs/b/recording.h5"], out_dir="out",
                         overrides=["processing.pfa=1e-5"], n_workers=2)
    [(i.path, i.ok, i.error) for i in items]
"""
from __future__ import annotations

import logging
import os
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil.offline import check_offline_overrides, process_recording

__all__ = ["BatchItem", "output_names", "process_many"]


@dataclass
class BatchItem:
    """Outcome of one recording: ``summary`` if it worked, ``error`` (type and message) if not."""

    path: Path
    summary: dict[str, Any] | None = None
    error: str = ""

    @property
    def ok(self) -> bool:
        return not self.error


def output_names(paths: Sequence[str | os.PathLike[str]], out_dir: str | os.PathLike[str] | None) -> list[str]:
    """Output base name of each input: its stem, prefixed by its folder when stems collide in one folder.

    Recordings are usually ``<run>/recording.h5``; under one ``--out`` they become
    ``<run>_recording.targets.csv`` etc.
    """
    ps = [Path(p) for p in paths]
    dest = [Path(out_dir) if out_dir is not None else p.parent for p in ps]
    counts = Counter((d.resolve(), p.stem) for d, p in zip(dest, ps))
    names = [f"{p.parent.name}_{p.stem}" if counts[(d.resolve(), p.stem)] > 1 else p.stem for d, p in zip(dest, ps)]
    seen: Counter[tuple[Path, str]] = Counter()
    out = []
    for d, n in zip(dest, names):  # still equal (same folder names): number them
        seen[(d.resolve(), n)] += 1
        k = seen[(d.resolve(), n)]
        out.append(n if k == 1 else f"{n}_{k}")
    return out


def _describe(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


def process_many(
    paths: Sequence[str | os.PathLike[str]],
    *,
    overrides: Sequence[str] = (),
    out_dir: str | os.PathLike[str] | None = None,
    scheduler: str | None = None,
    n_workers: int | None = None,
    on_done: Callable[[BatchItem], None] | None = None,
) -> list[BatchItem]:
    """Reprocess ``paths`` in parallel on Dask; one :class:`BatchItem` per input, in input order.

    Parameters
    ----------
    paths : sequence of path
        Recordings.
    overrides : sequence of str
        ``processing.KEY=VALUE`` overrides, the same for every recording (checked before
        any work starts).
    out_dir : path, optional
        Where the outputs go (default: next to each input); see :func:`output_names`.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``); the workers must be
        able to import this package and read the paths. Default: a local cluster of
        ``n_workers`` processes, one thread each, started and stopped here.
    n_workers : int, optional
        Local cluster size; default ``min(len(paths), os.cpu_count())``.
    on_done : callable, optional
        Called with each item as it completes (progress bars).

    Raises
    ------
    ConfigError
        If an override is malformed or not a ``processing.*`` key.
    """
    from distributed import Client, LocalCluster, as_completed

    overrides = check_offline_overrides(list(overrides))
    paths = [Path(p) for p in paths]
    names = output_names(paths, out_dir)
    items = [BatchItem(p) for p in paths]
    if not paths:
        return items
    cluster = None
    if scheduler is None:
        workers = n_workers or max(1, min(len(paths), os.cpu_count() or 1))
        # Processes: the processing holds the GIL. Loopback only; the scheduler's HTTP server
        # cannot be switched off, so it takes a free port (two runs at once must not collide).
        # Worker errors come back through the futures; the workers' own logs stay quiet.
        if not logging.getLogger().isEnabledFor(logging.INFO):
            logging.getLogger("distributed").setLevel(logging.WARNING)
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=":0", silence_logs=logging.CRITICAL)
    try:
        with Client(cluster if cluster is not None else scheduler) as client:
            # Absolute paths: a worker of an existing cluster need not share our working directory.
            dest = None if out_dir is None else str(Path(out_dir).resolve())
            futures = {client.submit(process_recording, str(p.resolve()), overrides=overrides, out_dir=dest,
                                     name=n, pure=False): i
                       for i, (p, n) in enumerate(zip(paths, names))}
            for future in as_completed(futures):
                item = items[futures[future]]
                try:
                    item.summary = future.result()
                except Exception as exc:  # a failed recording is reported; the others carry on
                    item.error = _describe(exc)
                if on_done is not None:
                    on_done(item)
    finally:
        if cluster is not None:
            cluster.close()
    return items
