"""The rows of an evaluation split over MPI ranks (the distributed matvec of issue 22).

Each far-field evaluation computes, for every target (a sphere, or a cell of the FMM), its
local expansion from all sources -- rows that are independent of each other.  On P ranks
rank r takes the targets r, r + P, r + 2P, ... (strided: a packing's costly inner spheres
are spread evenly) and the rows are allgathered (``MPI_Allgatherv``), so that every rank
holds the whole result and runs the same GMRES on the same numbers.  Communication per
evaluation: N (Q+1)^2 doubles received by each rank (1.8 MB at N = 1,000, 392 nodes).
Without a communicator (or P = 1) everything is local and nothing is copied.
"""
from __future__ import annotations

import numpy as np


class RowPartition:
    """``mine(n)``: this rank's targets among n; ``gather(out)``: the other ranks' rows into
    ``out`` (n, k), whose rows ``mine(n)`` this rank filled."""

    def __init__(self, comm=None):
        self.comm = comm if comm is not None and comm.Get_size() > 1 else None
        self.rank = comm.Get_rank() if self.comm is not None else 0
        self.size = comm.Get_size() if self.comm is not None else 1
        self._cache = {}

    def mine(self, n: int) -> np.ndarray:
        return np.arange(self.rank, n, self.size, dtype=np.int64)

    def gather(self, out: np.ndarray) -> np.ndarray:
        if self.comm is None:
            return out
        n, k = out.shape
        if n not in self._cache:
            counts = np.array([len(range(r, n, self.size)) for r in range(self.size)], np.int64)
            order = np.concatenate([np.arange(r, n, self.size) for r in range(self.size)])
            self._cache[n] = counts, order
        counts, order = self._cache[n]
        recv = np.empty((n, k))
        self.comm.Allgatherv(np.ascontiguousarray(out[self.mine(n)]), [recv, counts * k])
        out[order] = recv
        return out
