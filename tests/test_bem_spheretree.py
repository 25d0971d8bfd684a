"""Cell multipoles over an octree of spheres (bem/spheretree.py): the multipole shift against
the original series, the tree against every sphere one by one, the solver with and without it."""
import numpy as np
import pytest

from lammps_plugin.bem import Solver, spheretree, translate
from lammps_plugin.bem.mesh import real_sph_harm
from lammps_plugin.bem.testing import random_agglomerate

RP = 10e-6
Q0 = 5e-6 * 4 * np.pi * RP ** 2
L = 13


def _exterior(A, c, a, X):
    d = X - c
    r = np.linalg.norm(d, axis=1)
    Y = real_sph_harm(L, np.arccos(d[:, 2] / r), np.arctan2(d[:, 1], d[:, 0]))
    deg = np.concatenate([np.full(2 * l + 1, l) for l in range(L + 1)])
    return (Y * (a / r[:, None]) ** (deg[None, :] + 1)) @ A


def test_multipole_shift_reproduces_the_series_to_its_truncation():
    """A degree-13 series about c (radius 1) re-expanded about z with R = |c - z| + 1: at
    distance k R the two differ by at most the first dropped term's bound (1/k)^14."""
    rng = np.random.default_rng(0)
    c, z = np.array([0.3, -0.5, 0.8]), np.zeros(3)
    R = np.linalg.norm(c) + 1.0
    A = rng.standard_normal((1, (L + 1) ** 2)) / np.arange(1, (L + 1) ** 2 + 1)
    M = np.zeros_like(A)
    Jp, Jc, Jv, Tp, Tc, Tv, _ = translate.sparse_tables(L)
    spheretree._m2m_add(A, 0, 1.0, *(c - z), R, L, Jp, Jc, Jv, Tp, Tc, Tv, spheretree.m2m_table(L), M, 0)
    for k in (2.5, 4.0, 8.0):
        X = rng.standard_normal((200, 3))
        X *= k * R / np.linalg.norm(X, axis=1)[:, None]
        e = _exterior(A[0], c, 1.0, X)
        assert np.abs(_exterior(M[0], z, R, X) - e).max() <= (1 / k) ** (L + 1) * np.abs(e).max()


@pytest.fixture(scope="module")
def agglomerate200():
    c = random_agglomerate(200, RP, 0.06, seed=2)
    rng = np.random.default_rng(1)
    q = rng.choice([-1.0, 1.0], 200) * rng.exponential(1.0, 200) * Q0
    return c, q


def test_tree_cells_partition_and_enclose_the_spheres(agglomerate200):
    c, _ = agglomerate200
    r = np.full(len(c), RP)
    t = spheretree.build_tree(c, r)
    assert np.array_equal(np.sort(t.perm), np.arange(len(c)))
    leaves = np.flatnonzero(t.nchild == 0)
    assert t.count[leaves].sum() == len(c) and t.count[leaves].max() <= spheretree.LEAF
    for k in leaves:
        members = t.perm[t.first[k]:t.first[k] + t.count[k]]
        assert np.all(np.linalg.norm(c[members] - t.z[k], axis=1) + RP <= t.R[k] * (1 + 1e-12))
    assert t.count[0] == len(c) and np.all(t.R[t.child0[0]:t.child0[0] + t.nchild[0]] <= t.R[0])


@pytest.mark.parametrize("Ls", [13, 5, 2])
def test_tree_far_field_equals_pair_by_pair(agglomerate200, Ls):
    """Local expansions of all other spheres on every sphere, 200 spheres, truncation
    tolerance 1e-6 (theta 0.37: ~12 cells taken whole per target): cells and pairs agree
    to the tolerance of the largest coefficient, for the full model (L = 13) and the truncated ones
    (L = 5, 2), whose cells keep degree 13 (truncated at degree 2 a cell would only be taken at
    theta 0.01: never)."""
    c, q = agglomerate200
    r = np.full(len(c), RP)
    C = np.random.default_rng(4).standard_normal((len(c), (Ls + 1) ** 2)) * 1e-6
    t = spheretree.build_tree(c, r)
    Bp = np.empty((len(c), (Ls + 2) ** 2))
    translate.m2l_local(c, r, C, Ls, Ls + 1, Ls, np.log(1e-12), *translate.sparse_tables(Ls), Bp, np.arange(len(c)))
    Bt = np.empty_like(Bp)
    spheretree.local_expansions(c, r, C, Ls, Ls + 1, 1e-6, t, Bt, np.arange(len(c)))
    assert np.abs(Bt - Bp).max() <= 1e-6 * np.abs(Bp).max()          # measured 5e-8 (L = 13)
    assert spheretree.cell_degree(Ls) == L
    theta = spheretree.acceptance(spheretree.cell_degree(Ls), 1e-6)
    assert theta ** (L + 1) == pytest.approx(1e-6)
    nc = len(t.z)
    idx, stack = np.empty(len(c) + nc, np.int64), np.empty(8 * nc + 8, np.int64)
    taken = 0
    for i in range(len(c)):
        n = spheretree._sources(i, c[i], RP, len(c), t.z, t.R, t.perm, t.first, t.count, t.child0,
                                t.nchild, theta, idx, stack)
        taken += np.count_nonzero(idx[:n] >= len(c))
    assert taken >= 5 * len(c)


@pytest.mark.parametrize("npatch", [392, 72])
def test_solver_with_and_without_the_tree(agglomerate200, npatch):
    """Default accuracy (392 nodes, tol 1e-4) and the L = 5 model (72 nodes, cells of degree
    13): forces agree to 1e-5 of max |F| (the truncation tolerance of the evaluations is 1e-5;
    measured 1.9e-6 at N = 1000), energy to 1e-7."""
    c, q = agglomerate200
    res = {}
    for tree_min in (10 ** 9, 2):
        S = Solver([RP] * len(c), q, 10.0, n_patches=npatch)
        S.tree_min = tree_min
        res[tree_min] = S.solve(c)
    a, b = res[10 ** 9], res[2]
    Fm = np.abs(a.forces).max()
    assert np.abs(a.forces - b.forces).max() <= 1e-5 * Fm
    assert abs(a.energy - b.energy) <= 1e-7 * abs(a.energy)
    assert b.residual <= 1e-4
