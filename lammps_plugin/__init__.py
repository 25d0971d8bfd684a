"""DEM–BEM simulation of charged dielectric microsphere agglomerates (Ruan & Li 2022).

Importing this package makes the PyPI ``lammps`` wheel loadable: the wheel's
``liblammps.so`` needs MPICH's ``libmpi.so.12``, which the ``lammps[mpi]``
extra installs into ``<venv>/lib`` where the dynamic loader does not look; it is
preloaded here (one ``dlopen``, ~1 ms), so ``import lammps_plugin`` followed by a
user's own ``from lammps import lammps; lammps()`` works with no ``LD_LIBRARY_PATH``.
If MPICH is missing the import still succeeds and :func:`new_lammps` raises the
reason.  :func:`lammps_plugin.contact_plugin.load` adds the project's contact styles
to an instance.  numba's compiled kernels are cached in a folder named after the package's
sources (:mod:`.numba_cache`), so that no kernel runs stale machine code after an update.
"""
from . import numba_cache

numba_cache.configure()   # before any kernel is decorated: numba_cache.py says why

from .lammps_loader import new_lammps, preload_mpi  # noqa: E402,F401

try:
    preload_mpi()
except ImportError:  # reported by new_lammps(), not at import (analysis needs no LAMMPS)
    pass

__all__ = ["new_lammps", "preload_mpi"]
