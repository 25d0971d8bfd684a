"""The MPI world of a run started under ``mpirun -np P`` (or ``srun``): who writes, who decides.

A run on P ranks is P copies of the driver, one LAMMPS spread over them.  Rank 0 alone writes
the run folder (its lock, checkpoint.json, summary.json, the progress bar, the error lines);
LAMMPS itself writes its log, dumps and restart files from rank 0.  Decisions that steer the
run (stop now after a signal, stop because nothing changes any more) are taken on rank 0 and
broadcast, so that every rank issues the same LAMMPS commands.  The run folder must be on a
file system every rank sees (as on any cluster).

Launched without an MPI launcher (or with P = 1) there is no communicator and mpi4py is not
imported: a serial run, a sweep's forked workers and the tests never initialise MPI here.
"""
from __future__ import annotations

import os

#: prefixes of the environment variables in which MPI launchers state the job's number of
#: ranks (..._SIZE) and this process's rank (..._RANK): MPICH/Hydra and Slurm's PMI, Open MPI,
#: MVAPICH, PMIx
LAUNCHER_PREFIXES = ("PMI_", "OMPI_COMM_WORLD_", "MV2_COMM_WORLD_", "PMIX_")


def _launcher(kind: str, default: int) -> int:
    for prefix in LAUNCHER_PREFIXES:
        value = os.environ.get(prefix + kind, "").strip()
        if value.isdigit():
            return int(value)
    return default


def launched_size() -> int:
    """Number of ranks the launcher started (1 without a launcher)."""
    return _launcher("SIZE", 1)


def launched_rank() -> int:
    """This process's rank as the launcher numbers it (0 without a launcher)."""
    return _launcher("RANK", 0)


class World:
    """The communicator (mpi4py's COMM_WORLD, or None on one rank), its rank and size."""

    def __init__(self, comm=None):
        self.comm = comm
        self.rank = comm.Get_rank() if comm is not None else 0
        self.size = comm.Get_size() if comm is not None else 1

    @property
    def root(self) -> bool:
        return self.rank == 0

    def bcast(self, obj):
        """Rank 0's ``obj`` on every rank."""
        return obj if self.comm is None else self.comm.bcast(obj, root=0)

    def any(self, flag: bool) -> bool:
        """True on every rank if ``flag`` is true on any."""
        if self.comm is None:
            return bool(flag)
        from mpi4py import MPI

        return bool(self.comm.allreduce(bool(flag), op=MPI.LOR))

    def on_root(self, fn, *args, **kwargs):
        """``fn(*args, **kwargs)`` on rank 0; its result on every rank, or the exception it
        raised raised on every rank (rank 0 with its traceback, the others without)."""
        if self.comm is None:
            return fn(*args, **kwargs)
        result = error = None
        if self.root:
            try:
                result = fn(*args, **kwargs)
            except BaseException as exc:    # noqa: BLE001 (handed to every rank, then re-raised)
                error = exc
        result, error = self.comm.bcast((result, error) if self.root else None, root=0)
        if error is not None:
            raise error
        return result


_WORLD: World | None = None


def world() -> World:
    """The world of this process (created once; imports mpi4py only when launched on P > 1)."""
    global _WORLD
    if _WORLD is None:
        if launched_size() > 1:
            from .lammps_loader import preload_mpi

            preload_mpi()     # the lammps wheel's MPICH, which mpi4py then uses
            from mpi4py import MPI

            _WORLD = World(MPI.COMM_WORLD)
        else:
            _WORLD = World(None)
    return _WORLD
