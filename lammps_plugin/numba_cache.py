"""Where numba caches the package's compiled kernels: a folder named after the package's sources.

numba's on-disk cache (``cache=True``) is invalidated only when the file that *defines* a function
changes.  A function compiled together with functions of other files keeps their old machine code
when only those files change: the compiled ``fix external`` callback (held_callback.py) carries
coupling.gather_and_hold and update_rule.hold_near; the pair kernels of bem/translate.py carry
bem/rotations90.py.  After an update of the sources such a cached kernel would silently run the
old code.  So every kernel is cached under ``__pycache__/numba-<hash>/`` beside this file, the hash
taken over every ``.py`` file of the package: any change of any source compiles everything anew
(once, ~1-2 min), and two checkouts of different sources never share machine code.  A user's own
``NUMBA_CACHE_DIR`` is kept as the parent folder.  Older folders are left where they are.
"""
from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent


def source_hash(package: Path = PACKAGE) -> str:
    """SHA-1 (16 hex digits) over the relative paths and contents of every ``.py`` file under
    ``package``, in sorted order."""
    h = hashlib.sha1()
    for p in sorted(package.rglob("*.py")):
        if "__pycache__" in p.parts:
            continue
        h.update(str(p.relative_to(package)).encode())
        h.update(b"\0")
        h.update(p.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


def cache_dir(package: Path = PACKAGE) -> Path:
    """The folder the kernels of these sources are cached in: ``numba-<hash>`` under the user's
    own ``NUMBA_CACHE_DIR`` if one was set when the first process of a run imported the package
    (kept for its subprocesses in ``LAMMPS_PLUGIN_NUMBA_PARENT``), else under the package's
    ``__pycache__``."""
    parent = os.environ.get("LAMMPS_PLUGIN_NUMBA_PARENT")
    if parent is None:
        parent = os.environ.get("NUMBA_CACHE_DIR", "")
    return (Path(parent) if parent else package / "__pycache__") / f"numba-{source_hash(package)}"


def configure() -> Path:
    """Point numba's cache at :func:`cache_dir` (before any kernel is decorated: the package
    calls this on import).  Works whether or not numba was imported already."""
    d = cache_dir()
    if "LAMMPS_PLUGIN_NUMBA_PARENT" not in os.environ:        # the first process: for its children
        os.environ["LAMMPS_PLUGIN_NUMBA_PARENT"] = os.environ.get("NUMBA_CACHE_DIR", "")
    os.environ["NUMBA_CACHE_DIR"] = str(d)
    if "numba" in sys.modules:
        from numba.core import config

        config.CACHE_DIR = str(d)
    return d
