"""The BEM's far-field evaluations split over MPI ranks (bem/partition.py): a solve on 2 and 3
ranks gives the 1-rank forces to the bit, with the treecode, the FMM and pair by pair, and with a wall."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT

BIN = Path(sys.executable).parent
CHILD = r"""
import sys, warnings
import numpy as np
sys.path.insert(0, {root!r})
warnings.simplefilter("ignore")
from lammps_plugin.parallel import world
W = world()
from lammps_plugin.bem import Solver
from lammps_plugin.bem.testing import packed_ball
x = packed_ball({n}, 10e-6, seed=3)
q = np.random.default_rng(1).standard_normal({n}) * 1e-14
S = Solver(np.full({n}, 10e-6), q, 10.0, far_field={ff!r}, comm=W.comm, wall_kappa={wall!r},
           wall_z=x[:, 2].min() - 13e-6)
S.tree_min = {tree_min}
S.solve(x)
r = S.solve(x + 0.035e-6 * np.random.default_rng(2).standard_normal(x.shape))
F = W.comm.gather(r.forces, root=0) if W.comm is not None else [r.forces]
if W.rank == 0:
    np.save({out!r}, np.stack(F))
"""


@pytest.mark.parametrize("ff, tree_min, wall", [("tree", 200, None), ("fmm", 200, None), ("tree", 10 ** 9, None),
                                                ("fmm", 200, 5.0)])
def test_distributed_solve_equals_one_rank(tmp_path, ff, tree_min, wall):
    """(the last case with a dielectric wall 0.3 r_p below the ball: images among the sources.)
    The first 1-rank run only fills numba's cache: a kernel compiled in the process that runs it
    can differ in the last bit from the same kernel loaded from the cache (measured: 5.8e-16 of
    max |F|; docs/parallel.md: compiled and cached machine code need not contract alike), and the
    ranks below all load it from the cache."""
    out = {}
    for ranks in (1, 1, 2, 3):
        f = tmp_path / f"F{ranks}.npy"
        code = CHILD.format(root=str(ROOT), n=300, ff=ff, tree_min=tree_min, out=str(f), wall=wall)
        cmd = [sys.executable, "-c", code] if ranks == 1 else [str(BIN / "mpirun"), "-np", str(ranks),
                                                               sys.executable, "-c", code]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=600,
                             env={"PATH": str(BIN), "NUMBA_NUM_THREADS": "1", "HOME": str(tmp_path)})
        assert res.returncode == 0, res.stderr
        out[ranks] = np.load(f)
    ref = out[1][0]
    for ranks in (2, 3):
        assert out[ranks].shape == (ranks, *ref.shape)
        for F in out[ranks]:                      # every rank holds the same forces
            assert np.array_equal(F, ref)
