"""The adaptive BEM update rule (lammps_plugin/update_rule.py): re-solve only after relative motion."""
import math

import numpy as np
import pytest

from lammps_plugin.coupling import EPS0
from lammps_plugin.runner import INPUTS_DIR, run_deck
from lammps_plugin.update_rule import fragments, held_forces, relative_motion, rigid_rotations

RP = 10e-6


def _cluster(seed=0, n=12):
    rng = np.random.default_rng(seed)
    return rng.uniform(-4 * RP, 4 * RP, (n, 3)) * 3


def _rot(axis, th):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


def _motion(x, x0, labels):
    R = rigid_rotations(x, x0, labels, int(labels.max()) + 1)
    return relative_motion(x, x0, np.full(len(x), RP), RP, labels, R), R


def test_rigid_translation_is_no_motion():
    x = _cluster()
    lab = np.zeros(len(x), np.int64)
    m, _ = _motion(x + np.array([3e-6, -1e-5, 2e-4]), x, lab)
    assert m <= 1e-9
    m, _ = _motion(x + np.array([3e-6, -1e-5, 2e-4]), x, np.arange(len(x)))   # every sphere alone
    assert m <= 1e-9


def test_rigid_rotation_of_a_fragment_is_no_motion_but_of_separate_spheres_is():
    """One fragment turned by 0.01 rad: Kabsch recovers the rotation exactly, no deformation.
    The same spheres as separate fragments: their pair vectors turned, m ~ 0.01."""
    x = _cluster()
    R = _rot([1, 2, 3], 0.01)
    x1 = (x - x.mean(0)) @ R.T + x.mean(0) + 1e-5
    m, Rfit = _motion(x1, x, np.zeros(len(x), np.int64))
    assert m <= 1e-9 and np.allclose(Rfit[0], R, atol=1e-12)
    m, _ = _motion(x1, x, np.arange(len(x)))
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)[np.triu_indices(len(x), 1)]
    assert 0.5 * 0.01 < m <= 0.01 * (d / (d - RP)).max()


def test_touching_pair_measures_deformation_in_rp():
    x0 = np.array([[0.0, 0, 0], [2.06 * RP, 0, 0], [20 * RP, 0, 0]])
    lab = fragments(x0, np.full(3, RP), RP)
    assert lab[0] == lab[1] != lab[2]                 # gap 0.06 rp linked, 18 rp apart not
    x1 = x0.copy()
    x1[1, 0] += 0.002 * RP                            # stretch the touching pair along its axis
    m, _ = _motion(x1, x0, lab)
    assert m == pytest.approx(0.002 / 1.06, rel=1e-6)
    F = np.ones((3, 3))
    assert held_forces(x1, x0, F, np.full(3, RP), RP, lab, 1e-3) is None
    np.testing.assert_allclose(held_forces(x1, x0, F, np.full(3, RP), RP, lab, 3e-3), F, atol=1e-12)
    assert held_forces(x0, x0, F, np.full(3, RP), RP, lab, 0.0) is None      # eps = 0: every callback
    assert held_forces(x0, None, F, np.full(3, RP), RP, lab, 1e-2) is None   # no previous solve


def test_held_forces_of_a_turned_agglomerate_equal_a_new_solve():
    """50 charged spheres (kappa_p = 10) turned rigidly by 0.05 rad: the rule re-solves nothing
    and the held forces, rotated with the fragment, equal a fresh BEM solve on the turned
    positions to the solver tolerance (the solve is rotation covariant)."""
    from lammps_plugin import bem
    from lammps_plugin.agglomerate import read_data
    from lammps_plugin.charges import exponential_surface_charges, net_charges

    x = read_data(INPUTS_DIR / "agglomerates" / "agglomerate_seed1.data").positions
    q = net_charges(exponential_surface_charges(50, 5e-6, 1), RP)
    radii = np.full(50, RP)
    # 200 nodes (fast) do not resolve the packing's closest gap, 0.06 r_p: warned, irrelevant to
    # a covariance check
    def low():
        return pytest.warns(bem.BEMResolutionWarning, match=r"0\.0599 radii apart.*n_patches = 200")

    with low():
        f0 = bem.solve(x, radii, q, 10.0, n_patches=200, tol=1e-8).forces
    R = _rot([0.3, -1, 0.5], 0.05)
    x1 = (x - x.mean(0)) @ R.T + x.mean(0) + 3e-6
    lab = fragments(x, radii, RP)
    assert lab.max() == 0                              # the agglomerate is one fragment
    held = held_forces(x1, x, f0, radii, RP, lab, 1e-3)
    assert held is not None
    with low():
        f1 = bem.solve(x1, radii, q, 10.0, n_patches=200, tol=1e-8).forces
    assert np.abs(held - f1).max() <= 1e-6 * np.abs(f1).max()
    assert np.abs(f0 - f1).max() > 1e-2 * np.abs(f1).max()    # holding them unrotated would be wrong


def test_adaptive_rule_keeps_coulomb_energy_balance_with_few_solves(tmp_path):
    """Like charges released at rest, callback every step, re-solve once the pair moved by
    1e-3 of (d - rp): the held force is at most ~2e-3 too large, so v stays within 1e-3 of
    the energy balance 1/2 mu v^2 = q^2/(4 pi eps0) (1/d0 - 1/d) -- with < 10 % of the solves."""
    d0, steps = 21e-6, 16000
    res = run_deck(INPUTS_DIR / "two_spheres.lmp", {"kappa_p": 1.0, "sigma1": 5e-5, "sigma2": 5e-5, "d0": d0,
                                                    "tmax": steps * 2.5e-9, "bem_every": 1, "bem_adapt": 1e-3},
                   tmp_path, progress=False)
    log = (tmp_path / "log.lammps").read_text().splitlines()
    rows = [[float(p) for p in ln.split()] for ln in log if len(ln.split()) == 7 and ln.split()[0].isdigit()]
    d, v = rows[-1][3], rows[-1][4]
    q = 4 * math.pi * RP**2 * 5e-5
    m = 4 / 3 * math.pi * RP**3 * 2500
    exact = math.sqrt(2 * q * q / (4 * math.pi * EPS0) * (1 / d0 - 1 / d) / (m / 2))
    s = res.summary
    assert s["n_bem_updates"] + s["n_bem_skipped"] == steps + 1
    assert s["n_bem_updates"] < steps / 10
    assert v == pytest.approx(exact, rel=1e-3)
    assert v > exact          # held forces are those of a smaller separation: too large


def test_bem_adapt_range_is_checked(tmp_path):
    from lammps_plugin.runner import DeckError

    with pytest.raises(DeckError, match=r"bem_adapt: value .* allowed: in \[0, 0.1\]"):
        run_deck(INPUTS_DIR / "impact.lmp", {"charged": 1, "bem_adapt": 0.5}, tmp_path, progress=False)


def test_rotation_fit_is_kabsch_and_a_dimer_never_spins():
    """fit_rotations (Newton/Mueller iteration) equals the SVD Kabsch solution on random
    clouds.  A dimer (closed form) and a straight trimer (the iteration) tumbling about an axis
    off their perpendicular (3,000 callbacks, 1e-3 rad each): their positions cannot show the
    spin about their own axis, and R stays the smallest
    rotation that turns the axis (to 1e-5, the spin the 1e-12 m noise can carry) -- a fit warm-started from the previous
    callback's R drifted by ~1 (random spins) along such a path and rotated the held forces."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        n = int(rng.integers(3, 15))
        x0 = rng.standard_normal((n, 3))
        x = x0 @ _rot(rng.standard_normal(3), rng.uniform(0, 3.1)).T + 0.05 * rng.standard_normal((n, 3))
        a, b = x0 - x0.mean(0), x - x.mean(0)
        U, _, Vt = np.linalg.svd(a.T @ b)
        V = Vt.T
        if np.linalg.det(V @ U.T) < 0:
            V[:, 2] *= -1
        Rk = V @ U.T
        assert np.abs(rigid_rotations(x, x0, np.zeros(n, np.int64), 1)[0] - Rk).max() <= 1e-9
    for chain in (2, 3):       # a dimer (closed form) and a straight trimer (the iteration)
        x0 = np.array([[0.0, 0, 0], [2.06 * RP, 0, 0], [4.12 * RP, 0, 0], [30 * RP, 0, 0]])[[0, 1, 2, 3][:chain] + [3]]
        x0 = x0 + np.array([1.2e-4, -5.6e-5, 3.3e-5])
        lab = np.array([0] * chain + [1])
        R = rigid_rotations(x0, x0, lab, 2)
        worst = 0.0
        for k in range(1, 3001):
            x = x0.copy()
            m = x0[:chain].mean(0)
            x[:chain] = (x0[:chain] - m) @ _rot([0.2, 1.0, 0.3], 1e-3 * k).T + m + 1e-7 * k
            R = rigid_rotations(x + 1e-12 * rng.standard_normal(x.shape), x0, lab, 2)
            u0 = (x0[1] - x0[0]) / np.linalg.norm(x0[1] - x0[0])
            u = (x[1] - x[0]) / np.linalg.norm(x[1] - x[0])
            v = np.cross(u0, u)
            K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
            worst = max(worst, np.abs(R[0] - (np.eye(3) + K + K @ K / (1 + u0 @ u))).max())
        assert worst <= 1e-5 and np.abs(R[1] - np.eye(3)).max() == 0.0, (chain, worst)


def test_linear_cost_rule_decides_as_all_pairs():
    """The callback's linear-cost rule (update_rule.hold_near: near pairs exact, the others
    bounded, and measured one by one where the bound reaches eps) against m over every pair, on
    the 50-sphere agglomerate cut into three or more fragments that turn (1e-7..1e-2 rad), drift
    (1e-7..1e-2 r_p) and deform (1e-8..3e-3 r_p): it holds exactly when all pairs' m < eps, its m
    never exceeds theirs; where the bounds alone decide (status 0) the far pairs' m is below eps,
    and small rigid motions are decided by the bounds alone."""
    from lammps_plugin.agglomerate import read_data
    from lammps_plugin.update_rule import HoldState, hold_near

    x0 = read_data(INPUTS_DIR / "agglomerates" / "agglomerate_seed1.data").positions.copy()
    x0[x0[:, 0] > 1.5 * RP] += [6 * RP, 0, 0]                      # three fragments
    x0[x0[:, 0] < -2.0 * RP] += [-5 * RP, 2 * RP, 0]
    r = np.full(len(x0), RP)
    rng = np.random.default_rng(5)
    eps = 3e-3
    decided = undecided = held = 0
    for trial in range(300):
        st = HoldState(x0, rng.standard_normal(x0.shape), r, RP, eps)
        assert st.labels.max() >= 2
        x = x0.copy()
        for c in range(st.labels.max() + 1):
            sel = st.labels == c
            R = _rot(rng.standard_normal(3), 10 ** rng.uniform(-7, -2))
            z = x0[sel].mean(0)
            x[sel] = (x0[sel] - z) @ R.T + z + rng.standard_normal(3) * RP * 10 ** rng.uniform(-7, -2)
        x += rng.standard_normal(x.shape) * RP * 10 ** rng.uniform(-8, -2.5)
        out = np.zeros_like(x)
        status, m_near, *_ = hold_near(x, st.pos_last, st.forces_last, st.pi, st.pj, st.inv_d2, st.gfar,
                                       st.labels, st.members, st.first, st.R, st.params, r, st.debt, np.arange(len(x)), out)
        m_all = relative_motion(x, x0, r, RP, st.labels, st.R)
        assert m_near <= m_all + 1e-12                        # (round-off of x ~ 1e-5 m)
        assert (m_near < eps) == (m_all < eps), (m_near, m_all)
        assert np.all(out == 0.0) != (m_all < eps)            # forces written exactly when held
        if status == 0 and m_near < eps:                 # held by the bounds alone
            decided += 1
            near = np.zeros((len(x), len(x)), bool)
            near[st.pi, st.pj] = True
            far = ~near & np.triu(np.ones_like(near), 1)
            i, j = np.nonzero(far)
            same = st.labels[i] == st.labels[j]
            Rr = st.R[st.labels[i]]
            a = x0[i] - x0[j]
            b = x[i] - x[j] - np.where(same[:, None], np.einsum("kab,kb->ka", Rr, a), a)
            den = np.maximum(np.linalg.norm(a, axis=1) - 2 * RP + RP, 1e-3 * RP)
            assert np.max(np.linalg.norm(b, axis=1) / den) < eps
        elif status == 1:                                  # far pairs measured one by one
            undecided += 1
        held += m_all < eps
    assert decided > 20 and undecided > 50 and held > 50


def test_wall_counts_motion_to_and_tilt_against_it():
    """With a wall z_w (issue 23) only translations parallel to it are free: a rigid move
    along z is the sphere-image pair's stretch, m = 2 dz / (2 (z - z_w - r) + r_p); with an
    applied field a fragment's turn about z is free, a tilt counts |R e_z - e_z|."""
    g = np.arange(3) * 2.06 * RP                           # a touching 3 x 3 x 2 block, one fragment
    x0 = np.array([[a, b, c] for a in g for b in g for c in g[:2]]) + np.array([0, 0, 1.5 * RP])
    r = np.full(len(x0), RP)                               # (lowest spheres 0.5 r_p above z = 0)
    lab = fragments(x0, r, RP)
    assert lab.max() == 0
    F = np.arange(3 * len(x0), dtype=float).reshape(-1, 3)
    side = x0 + np.array([7 * RP, -3 * RP, 0.0])
    np.testing.assert_allclose(held_forces(side, x0, F, r, RP, lab, 1e-3, wall_z=0.0), F, atol=1e-12)
    down = x0 - np.array([0, 0, 1e-3 * RP])
    assert held_forces(down, x0, F, r, RP, lab, 1e-3) is not None           # no wall: a translation
    assert held_forces(down, x0, F, r, RP, lab, 1.01e-3, wall_z=0.0) is not None   # 2e-3/2 = 1e-3 < eps
    assert held_forces(down, x0, F, r, RP, lab, 0.99e-3, wall_z=0.0) is None
    spin = (x0 - x0.mean(0)) @ _rot([0, 0, 1], 0.05).T + x0.mean(0)
    tilt = (x0 - x0.mean(0)) @ _rot([1, 0, 0], 2e-3).T + x0.mean(0) + np.array([0, 0, 5 * RP])
    assert held_forces(spin, x0, F, r, RP, lab, 1e-3, field=True) is not None
    assert held_forces(tilt, x0, F, r, RP, lab, 2.1e-3, field=True) is not None     # |R e_z - e_z| = 2e-3
    assert held_forces(tilt, x0, F, r, RP, lab, 1.9e-3, field=True) is None
    through = x0 - np.array([0, 0, 0.6 * RP])
    assert held_forces(through, x0, F, r, RP, lab, 0.1, wall_z=0.0) is None        # reaches the plane


def test_components_are_scipys_connected_components():
    """The union-find labels equal scipy.sparse.csgraph's (same numbering) on random graphs,
    self-links and repeated pairs included."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from lammps_plugin.update_rule import components

    rng = np.random.default_rng(0)
    for _ in range(200):
        n = int(rng.integers(1, 80))
        k = int(rng.integers(0, 2 * n))
        p = rng.integers(0, n, (k, 2))
        ref = connected_components(coo_matrix((np.ones(k), (p[:, 0], p[:, 1])), shape=(n, n)),
                                   directed=False)[1]
        assert np.array_equal(components(p, n), ref)
    assert np.array_equal(components(np.zeros((0, 2), np.int64), 3), [0, 1, 2])


def test_held_forces_written_by_fragment_equal_sphere_by_sphere():
    """write_held_grouped (the callback's: each fragment's rotation in registers, a single
    sphere's force copied) writes the same bits as write_held (R_c(i) F_i sphere by sphere),
    through a shuffled id order, with single spheres, dimers and larger fragments."""
    from lammps_plugin.update_rule import group_by_label, write_held, write_held_grouped

    rng = np.random.default_rng(3)
    n = 40
    labels = np.concatenate([np.arange(8), np.repeat(np.arange(8, 12), 2), np.repeat([12, 13], [10, 14])])
    rng.shuffle(labels)
    ncomp = int(labels.max()) + 1
    R = np.stack([np.eye(3) if np.sum(labels == c) == 1 else _rot(rng.standard_normal(3), rng.uniform(0, 3))
                  for c in range(ncomp)])
    F = rng.standard_normal((n, 3)) * 1e-9
    order = rng.permutation(n).astype(np.int64)
    members, first = group_by_label(labels.astype(np.int64), ncomp)
    a, b = np.full((n, 3), np.nan), np.full((n, 3), np.nan)
    write_held(F, labels.astype(np.int64), R, order, a)
    write_held_grouped(F, members, first, R, order, b)
    assert np.array_equal(a, b)
