"""Is a file locked by a live process?  One look at an flock, shared by the runner (``run.lock``
of a run folder), the sweeps (``<name>.partial.claim``) and the analyses (a run still running)."""
from __future__ import annotations

import fcntl
from pathlib import Path


def holder(path) -> str | None:
    """The text of ``path`` (the holder writes its pid there) if another open file holds an
    flock on it — a live run — else None (no such file, or a stale one).  Only looks: the
    probe's own lock is released at once, nothing is written."""
    try:
        fh = open(Path(path), "r")
    except OSError:
        return None
    with fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return fh.read().strip()
        fcntl.flock(fh, fcntl.LOCK_UN)
    return None
