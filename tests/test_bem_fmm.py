"""The sphere FMM (bem/fmm.py): the local shift against the series it shifts, the dual-tree
traversal as a partition of all sphere pairs, the FMM against every sphere one by one, the
solver with the FMM, the treecode and pair by pair."""
import numpy as np
import pytest

from lammps_plugin.bem import Solver, fmm, spheretree, translate
from lammps_plugin.bem.mesh import real_sph_harm
from lammps_plugin.bem.testing import packed_ball

RP = 10e-6
L = 13


def _local_series(B, c, rho, X, Q):
    d = X - c
    r = np.linalg.norm(d, axis=1)
    Y = real_sph_harm(Q, np.arccos(d[:, 2] / r), np.arctan2(d[:, 1], d[:, 0]))
    deg = np.concatenate([np.full(2 * l + 1, l) for l in range(Q + 1)])
    return (Y * (r[:, None] / rho) ** deg[None, :]) @ B


@pytest.mark.parametrize("shift", [(0.2, -0.3, 0.25), (0.0, 0.0, -0.4), (0.0, 0.0, 0.0)])
def test_local_shift_is_exact(shift):
    """A degree-14 local series about 0 (scale 1) re-expanded about s with scale 0.3 is the
    same polynomial: equal to round-off at points around s (the shift truncates nothing)."""
    Q = L + 1
    rng = np.random.default_rng(0)
    B = rng.standard_normal((1, (Q + 1) ** 2))
    s = np.array(shift)
    out = np.zeros_like(B)
    fmm._l2l_add(B, 0, 1.0, *s, 0.3, Q, Q, *translate.sparse_tables(L)[:6], fmm.l2l_table(Q), out, 0)
    X = s + 0.3 * rng.uniform(-1, 1, (200, 3))
    ref = _local_series(B[0], np.zeros(3), 1.0, X, Q)
    assert np.abs(_local_series(out[0], s, 0.3, X, Q) - ref).max() <= 1e-12 * np.abs(ref).max()
    # into a sphere of lower degree Qd: the same shifted series, cut after degree Qd
    for Qd in (6, 3, 0):
        low = np.zeros((1, (Qd + 1) ** 2))
        fmm._l2l_add(B, 0, 1.0, *s, 0.3, Q, Qd, *translate.sparse_tables(L)[:6], fmm.l2l_table(Q), low, 0)
        assert np.abs(low[0] - out[0, :(Qd + 1) ** 2]).max() <= 1e-12 * np.abs(out).max()


@pytest.fixture(scope="module")
def ball():
    c = packed_ball(600, RP, seed=2)
    rng = np.random.default_rng(1)
    q = rng.choice([-1.0, 1.0], len(c)) * rng.exponential(1.0, len(c)) * 5e-6 * 4 * np.pi * RP ** 2
    return c, q


def _subtree_spheres(t, k):
    if t.nchild[k] == 0:
        return t.perm[t.first[k]:t.first[k] + t.count[k]]
    return np.concatenate([_subtree_spheres(t, c) for c in range(t.child0[k], t.child0[k] + t.nchild[k])])


def test_dual_traversal_covers_every_pair_once(ball):
    """Every ordered pair of distinct spheres is taken exactly once, by one M2L between cells
    that pass the acceptance test or by one near (leaf, leaf) pair; no sphere meets itself."""
    c, _ = ball
    r = np.full(len(c), RP)
    t = spheretree.build_tree(c, r)
    theta = spheretree.acceptance(L, 1e-5)
    li = fmm.interaction_lists(t, theta)
    seen = np.zeros((len(c), len(c)), np.int64)
    for A in range(len(t.z)):
        for B in li.m2l_src[li.m2l_ptr[A]:li.m2l_ptr[A + 1]]:
            assert t.R[A] + t.R[B] <= theta * np.linalg.norm(t.z[A] - t.z[B])
            seen[np.ix_(_subtree_spheres(t, A), _subtree_spheres(t, B))] += 1
        for B in li.near_src[li.near_ptr[A]:li.near_ptr[A + 1]]:
            assert t.nchild[A] == 0 and t.nchild[B] == 0
            seen[np.ix_(_subtree_spheres(t, A), _subtree_spheres(t, B))] += 1
    # a near (A, A) pair holds (i, i), which the near field skips: once on the diagonal too
    assert np.all(seen == 1)
    assert len(li.m2l_src) > 0


@pytest.mark.parametrize("tol, bound", [(1e-9, 1e-8), (1e-5, 1e-5)])
def test_fmm_equals_pair_by_pair(ball, tol, bound):
    """Local expansions (degree L + 1) of all other spheres on every sphere of a packed ball of
    600: the FMM against the pair-by-pair sum within the truncation tolerance (measured
    7e-12 at 1e-9, 4.5e-7 at 1e-5 on 1,000 spheres)."""
    c, _ = ball
    r = np.full(len(c), RP)
    C = np.random.default_rng(4).standard_normal((len(c), (L + 1) ** 2)) * 1e-6
    Bp = np.empty((len(c), (L + 2) ** 2))
    translate.m2l_local(c, r, C, L, L + 1, L, np.log(tol), *translate.sparse_tables(L), Bp, np.arange(len(c)))
    Bf = fmm.m2l_local_fmm(c, r, C, L, L + 1, tol, spheretree.build_tree(c, r))
    assert np.abs(Bf - Bp).max() <= bound * np.abs(Bp).max()


@pytest.mark.parametrize("Ls", [5, 2])
def test_fmm_of_low_degree_spheres_keeps_degree_13_cells(ball, Ls):
    """Spheres of degree 5 and 2 (``npatch 72`` and 18): the cells keep degree 13 and its
    acceptance (0.37 at 1e-6; truncated at L they would take theta 0.10 and 0.01, and every pair
    of this 600-sphere ball would be near), the FMM still within the tolerance of the pair-by-pair
    sum (degree L + 1 on every sphere; measured 3.7e-8 and 3.5e-9), a third of the pairs through
    cells (0.66 N^2 near)."""
    c, _ = ball
    r = np.full(len(c), RP)
    tol = 1e-6
    C = np.random.default_rng(5).standard_normal((len(c), (Ls + 1) ** 2)) * 1e-6
    Bp = np.empty((len(c), (Ls + 2) ** 2))
    translate.m2l_local(c, r, C, Ls, Ls + 1, Ls, np.log(tol), *translate.sparse_tables(Ls), Bp, np.arange(len(c)))
    t = spheretree.build_tree(c, r)
    li = fmm.interaction_lists(t, fmm.list_acceptance(Ls, tol))
    assert li.theta == pytest.approx(spheretree.acceptance(13, fmm.list_tolerance(tol)))
    Bf = fmm.m2l_local_fmm(c, r, C, Ls, Ls + 1, tol, t, li)
    assert np.abs(Bf - Bp).max() <= tol * np.abs(Bp).max()
    near = sum(t.count[A] * t.count[B] for A in range(len(t.z))
               for B in li.near_src[li.near_ptr[A]:li.near_ptr[A + 1]])
    assert near < 0.75 * len(c) ** 2


def test_fmm_monopoles_equal_the_addition_theorem(ball):
    """The right-hand side's monopole field (sources of degree 0 through the same FMM) against
    translate.monopole_local's all-pairs addition theorem, tolerance 1e-6."""
    c, q = ball
    S = Solver(np.full(len(c), RP), q, 10.0, far_field="fmm")
    tree = spheretree.build_tree(c, S.radii)
    S._lists = {}
    Bf = S._local_monopoles(c, L + 1, 1e-6, tree)
    S.far_field = "tree"                               # the tree path uses the all-pairs series
    Bm = S._local_monopoles(c, L + 1, 1e-6, tree)
    assert np.abs(Bf - Bm).max() <= 1e-6 * np.abs(Bm).max()


@pytest.mark.parametrize("npatch", [392, 72])
def test_solver_fmm_tree_and_pairs_agree(ball, npatch):
    """Default accuracy (392 nodes, tol 1e-4; and the L = 5 model), 600 packed spheres: FMM and
    treecode forces within 1e-5 of max |F| of the pair-by-pair solve (the evaluations'
    truncation tolerance), energies within 1e-7."""
    c, q = ball
    res = {}
    for name, far_field, tree_min in (("pairs", "fmm", 10 ** 9), ("fmm", "fmm", 2), ("tree", "tree", 2)):
        S = Solver([RP] * len(c), q, 10.0, n_patches=npatch, far_field=far_field)
        S.tree_min = tree_min
        res[name] = S.solve(c)
    Fm = np.abs(res["pairs"].forces).max()
    for name in ("fmm", "tree"):
        assert np.abs(res[name].forces - res["pairs"].forces).max() <= 1e-5 * Fm
        assert abs(res[name].energy - res["pairs"].energy) <= 1e-7 * abs(res["pairs"].energy)
        assert res[name].residual <= 1e-4


def test_far_field_name_is_checked():
    with pytest.raises(ValueError, match="far_field must be 'auto', 'fmm' or 'tree'"):
        Solver([RP, RP], [0.0, 0.0], 10.0, far_field="octree")
