"""Load the PyPI ``lammps`` wheel without any environment variable.

The wheel's ``liblammps.so`` links against MPICH's ``libmpi.so.12``, which the
``lammps[mpi]`` extra (package ``mpich``) installs into ``<prefix>/lib``.  That
folder is not on the loader's search path, so a plain ``lammps.lammps()`` fails
with ``libmpi.so.12: cannot open shared object file``.  Loading the library once
with ``RTLD_GLOBAL`` by absolute path makes the later ``dlopen`` of
``liblammps.so`` find it already resident.
"""
from __future__ import annotations

import ctypes
import os
import sys
from pathlib import Path

_MPI_HANDLE = None


def _candidate_dirs():
    seen = set()
    for prefix in (sys.prefix, sys.base_prefix, os.environ.get("VIRTUAL_ENV", "")):
        if prefix and prefix not in seen:
            seen.add(prefix)
            yield Path(prefix) / "lib"
    try:  # the wheel may also sit in a user or system site-packages
        import site

        for sp in site.getsitepackages() + [site.getusersitepackages()]:
            yield Path(sp).parents[1]
    except Exception:  # pragma: no cover - exotic interpreters
        pass


def preload_mpi() -> str | None:
    """Make ``libmpi.so.12`` resident; return its path (None if MPI is already loadable)."""
    global _MPI_HANDLE
    if _MPI_HANDLE is not None:
        return _MPI_HANDLE._name
    for d in _candidate_dirs():
        lib = d / "libmpi.so.12"
        if lib.exists():
            _MPI_HANDLE = ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
            return str(lib)
    try:  # a system MPICH on the default path
        _MPI_HANDLE = ctypes.CDLL("libmpi.so.12", mode=ctypes.RTLD_GLOBAL)
        return "libmpi.so.12"
    except OSError as exc:
        raise ImportError(
            "libmpi.so.12 not found: install the wheel with its MPI extra, "
            "`pip install 'lammps[mpi]'` (it puts MPICH into <venv>/lib)"
        ) from exc


def new_lammps(log: str | os.PathLike | None = None, screen: bool = False, extra_args=(), comm=None):
    """Create a ``lammps.lammps`` instance after preloading MPICH.

    ``log``: path of the LAMMPS log file (None: no log).  ``screen``: echo to stdout.
    ``comm``: an mpi4py communicator to run on (lammps_plugin.parallel); None: one rank.
    """
    preload_mpi()
    import lammps  # noqa: WPS433 (import after preload on purpose)

    args = ["-nocite", "-log", str(log) if log else "none"]
    if not screen:
        args += ["-screen", "none"]
    args += list(extra_args)
    return lammps.lammps(cmdargs=args) if comm is None else lammps.lammps(cmdargs=args, comm=comm)
