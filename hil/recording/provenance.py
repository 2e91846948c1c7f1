"""Where a recording came from: package version, git revision, interpreter, host."""

from __future__ import annotations

import datetime as _dt
import platform
import socket
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

_GIT_TIMEOUT_S = 2.0  # git on a network share can hang; provenance must not


def _git(args: list[str], cwd: Path) -> str | None:
    try:
        done = subprocess.run(
            ["git", *args], cwd=cwd, capture_output=True, text=True, timeout=_GIT_TIMEOUT_S, check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip()


def git_revision(path: str | Path | None = None) -> tuple[str | None, bool | None]:
    """Return ``(revision, dirty)`` of the git work tree holding ``path``.

    Parameters
    ----------
    path : str or Path, optional
        Any path inside the work tree; defaults to this package's directory.

    Returns
    -------
    tuple
        The full commit hash and whether tracked files differ from it, or
        ``(None, None)`` when there is no git, no repository or no commit.
    """
    cwd = Path(path) if path is not None else Path(__file__).resolve().parent
    revision = _git(["rev-parse", "--verify", "--quiet", "HEAD"], cwd)
    if not revision:
        return None, None
    changes = _git(["status", "--porcelain", "--untracked-files=no"], cwd)
    return revision, (bool(changes) if changes is not None else None)


def provenance(*, mock_seed: int | None = None, path: str | Path | None = None) -> dict[str, Any]:
    """Compute the provenance attributes of a new recording.

    Parameters
    ----------
    mock_seed : int, optional
        Seed of the simulated world; ``None`` in hardware mode (stored as -1).
    path : str or Path, optional
        Where to look for the git work tree (default: this package's directory).

    Returns
    -------
    dict
        ``package_version``, ``python_version``, ``host``, ``created_utc``,
        ``mock_seed`` and, when known, ``git_revision`` and ``git_dirty``; ready to
        pass as ``RecordingWriter(provenance=...)``.
    """
    try:
        version = metadata.version("radar-hil")
    except metadata.PackageNotFoundError:
        version = "unknown"
    revision, dirty = git_revision(path)
    out: dict[str, Any] = {
        "package_version": version,
        "python_version": platform.python_version(),
        "host": socket.gethostname(),
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="microseconds"),
        "mock_seed": -1 if mock_seed is None else int(mock_seed),
    }
    if revision is not None:
        out["git_revision"] = revision
        if dirty is not None:
            out["git_dirty"] = dirty
    return out
