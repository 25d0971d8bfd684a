"""Rotation-based M2L (translate.py): against direct sums over the surface nodes and finite
differences, serial == parallel, warm-start / zero-iteration path, Newton's third law."""
import numpy as np
import pytest

from lammps_plugin.bem import Solver, direct_field, solve, translate
from lammps_plugin.bem.mesh import real_sph_harm, sphere_grid
from lammps_plugin.bem.testing import random_agglomerate

RP = 10e-6
Q0 = 5e-6 * 4 * np.pi * RP ** 2
L = 13


def _deg(L):
    return np.concatenate([np.full(2 * l + 1, l) for l in range(L + 1)])


def _node_charges(C, c, r, Lg):
    """Surface nodes (M, 3) and their charges sigma * w (M,) of densities C on spheres (c, r),
    on the product grid of degree Lg (exact quadrature for degree <= 2 Lg + 1)."""
    g = sphere_grid(Lg)
    Y = real_sph_harm(L, np.arccos(np.clip(g.nodes[:, 2], -1, 1)), np.arctan2(g.nodes[:, 1], g.nodes[:, 0]))
    X = (c[:, None, :] + r[:, None, None] * g.nodes[None]).reshape(-1, 3)
    qw = ((C @ Y.T) * r[:, None] ** 2 * g.weights[None, :]).ravel()
    return X, qw


def test_rotation_m2l_matches_direct_node_sums():
    """Well separated spheres (centre distances >= 3.5 a): Pi_lm[eps0 E_others . n] from the
    M2L (-l/a_i B_lm) equals the projection of the field of the other spheres' node charges
    (a direct sum over a fine grid, degree 40) at sphere i's nodes, to 1e-9."""
    rng = np.random.default_rng(3)
    c = np.array([[0.0, 0, 0], [3.6, 0.4, -0.2], [-0.5, 3.8, 0.9], [1.0, -1.2, 4.1]])
    r = rng.uniform(0.9, 1.1, 4)
    C = rng.standard_normal((4, (L + 1) ** 2))
    B = np.empty_like(C)
    translate.m2l_local(c, r, C, L, L, L, np.log(1e-14), *translate.sparse_tables(L), B, np.arange(len(c)))
    o2 = -_deg(L)[None, :] / r[:, None] * B
    g = sphere_grid(40)        # fine target grid: its projection does not alias degrees > L
    o1 = np.empty_like(C)
    for i in range(4):
        others = [j for j in range(4) if j != i]
        X, qw = _node_charges(C[others], c[others], r[others], 40)
        tgt = c[i] + r[i] * g.nodes
        e = direct_field(X, qw, tgt)                      # sum_k q_k (x - x_k)/(4 pi |x - x_k|^3)
        o1[i] = (g.proj @ np.einsum("kd,kd->k", e, g.nodes))[: (L + 1) ** 2]
    assert np.abs(o1 - o2).max() <= 1e-9 * np.abs(o1).max()


def test_local_potential_matches_multipole_series():
    """B (degree L+1) resampled at points inside ball i = the potential of sphere j's density,
    summed directly over its nodes (fine grid: the quadrature error is round-off here)."""
    rng = np.random.default_rng(4)
    c = np.array([[0.0, 0, 0], [2.3, 0.5, -0.7]])
    r = np.array([1.0, 0.8])
    C = rng.standard_normal((2, (L + 1) ** 2))
    C[0] = 0.0                                 # only sphere 1 is a source for sphere 0
    B = np.empty((2, (L + 2) ** 2))
    translate.m2l_local(c, r, C, L, L + 1, L, np.log(1e-16), *translate.sparse_tables(L), B, np.arange(len(c)))
    u = rng.standard_normal((20, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    rho = 0.3                                  # |x - c_0| = 0.3 a_0: local series converges fast
    x = c[0] + rho * r[0] * u
    th, ph = np.arccos(u[:, 2]), np.arctan2(u[:, 1], u[:, 0])
    p_loc = (real_sph_harm(L + 1, th, ph) * rho ** _deg(L + 1)[None, :]) @ B[0]
    X, qw = _node_charges(C[1:], c[1:], r[1:], 40)
    P = (qw[None, :] / (4 * np.pi * np.linalg.norm(x[:, None, :] - X[None], axis=2))).sum(axis=1)
    np.testing.assert_allclose(p_loc, P, rtol=0, atol=1e-9 * np.abs(P).max())


def test_gradient_and_angular_matrices_by_finite_differences():
    Lq = 6
    G = translate.tables(Lq)[3]
    Lam = translate.angular_matrices(Lq)
    rng = np.random.default_rng(0)
    B = rng.standard_normal((Lq + 2) ** 2)
    deg = _deg(Lq + 1)

    def f(x):
        rr = np.linalg.norm(x, axis=-1)
        Y = real_sph_harm(Lq + 1, np.arccos(x[..., 2] / rr), np.arctan2(x[..., 1], x[..., 0]))
        return (Y * rr[..., None] ** deg) @ B

    x = rng.standard_normal((6, 3))
    x /= np.linalg.norm(x, axis=1)[:, None]
    Y = real_sph_harm(Lq, np.arccos(x[:, 2]), np.arctan2(x[:, 1], x[:, 0]))
    h = 1e-5
    grad = np.empty((6, 3))
    for c in range(3):
        e = np.zeros(3)
        e[c] = h
        grad[:, c] = (f(x + e) - f(x - e)) / (2 * h)
        np.testing.assert_allclose(Y @ (G[c] @ B), grad[:, c], atol=1e-7 * np.abs(grad).max())
    # (u x grad) f restricted to the sphere: only degrees <= Lq of B enter Lam
    Bl = B.copy()
    Bl[(Lq + 1) ** 2:] = 0.0
    B_sv = B.copy()
    B[:] = Bl
    for c in range(3):
        e = np.zeros(3)
        e[c] = h
        grad[:, c] = (f(x + e) - f(x - e)) / (2 * h)
    B[:] = B_sv
    ang = np.cross(x, grad)
    for c in range(3):
        np.testing.assert_allclose(Y @ (Lam[c] @ Bl[:(Lq + 1) ** 2]), ang[:, c],
                                   atol=1e-7 * np.abs(ang).max())


def test_serial_equals_parallel_kernel():
    c = random_agglomerate(12, 1.0, 0.06, seed=2)
    r = np.ones(12)
    C = np.random.default_rng(1).standard_normal((12, (L + 1) ** 2))
    tabs = translate.sparse_tables(L)
    B1 = np.empty((12, (L + 2) ** 2))
    B2 = np.empty_like(B1)
    translate.m2l_local(c, r, C, L, L + 1, L, np.log(1e-7), *tabs, B1, np.arange(len(c)))
    translate.m2l_local_serial(c, r, C, L, L + 1, L, np.log(1e-7), *tabs, B2, np.arange(len(c)))
    np.testing.assert_allclose(B1, B2, rtol=1e-12, atol=1e-12 * np.abs(B1).max())


@pytest.fixture(scope="module")
def cluster20():
    c = random_agglomerate(20, RP, 0.06, seed=5)
    rng = np.random.default_rng(1)
    q = rng.choice([-1.0, 1.0], 20) * rng.exponential(1.0, 20) * Q0
    return c, q


def test_zero_iteration_warm_start_gives_the_same_forces(cluster20):
    c, q = cluster20
    S = Solver([RP] * 20, q, 10.0)
    r1 = S.solve(c)
    assert r1.iterations > 0 and r1.residual <= 1e-4
    r2 = S.solve(c)                       # warm start already meets tol
    assert r2.iterations == 0 and r2.residual <= 1e-4
    Fm = np.linalg.norm(r1.forces, axis=1).max()
    assert np.abs(r2.forces - r1.forces).max() <= 1e-6 * Fm
    assert abs(r2.energy - r1.energy) <= 1e-9 * abs(r1.energy)
    # small move: a few iterations, true residual reported and met
    x = c + 0.002 * RP * np.random.default_rng(3).standard_normal(c.shape)
    r3 = S.solve(x)
    assert 0 < r3.iterations < r1.iterations and r3.residual <= 1e-4
    cold = Solver([RP] * 20, q, 10.0).solve(x)
    assert np.abs(r3.forces - cold.forces).max() <= 2e-3 * Fm


def test_internal_forces_obey_newton_and_angular_momentum(cluster20):
    """Internal forces and torques of 20 touching spheres: Newton's third law and zero total
    angular momentum, to 1e-5 of the force scale."""
    c, q = cluster20
    a = solve(c, [RP] * 20, q, 10.0)
    Fm = np.linalg.norm(a.forces, axis=1).max()
    assert np.linalg.norm(a.forces.sum(axis=0)) <= 1e-5 * Fm
    Ttot = a.torques.sum(axis=0) + np.cross(c, a.forces).sum(axis=0)
    assert np.linalg.norm(Ttot) <= 1e-5 * Fm * RP * 10


def test_dielectric_torque_vanishes_two_spheres_off_axis():
    """Linear isotropic dielectric spheres with uniform free charge feel no torque."""
    c = np.array([[0.0, 0, 0], [1.3 * RP, 1.1 * RP, -1.2 * RP]])
    q = np.array([1.0, -3.0]) * Q0
    r = solve(c, [RP, RP], q, 10.0)
    F = np.linalg.norm(r.forces, axis=1).max()
    assert np.abs(r.torques).max() <= 1e-9 * F * RP


def _turn(axis, th):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def test_rotated_coefficients_are_the_turned_density():
    """rotate_coefficients: out_i(u) = C_i(R_i^T u) at the grid nodes, to round-off, for
    random rotations and the Euler-degenerate ones (identity, about z, by pi about x/z)."""
    from lammps_plugin.bem.mesh import sphere_grid

    rng = np.random.default_rng(11)
    Rs = [_turn(rng.standard_normal(3), rng.uniform(0, np.pi)) for _ in range(4)]
    Rs += [np.eye(3), _turn([0, 0, 1], 0.3), _turn([0, 0, 1], np.pi), _turn([1, 0, 0], np.pi)]
    Rs = np.array(Rs)
    C = rng.standard_normal((len(Rs), (L + 1) ** 2))
    out = np.empty_like(C)
    Jp, Jc, Jv, Tp, Tc, Tv, _ = translate.sparse_tables(L)
    translate.rotate_coefficients(C, Rs, L, Jp, Jc, Jv, Tp, Tc, Tv, out)
    g = sphere_grid(L)
    for i, R in enumerate(Rs):
        u = g.nodes @ R                                   # rows R^T u
        th, ph = np.arccos(np.clip(u[:, 2], -1, 1)), np.arctan2(u[:, 1], u[:, 0])
        assert np.abs(g.Y @ out[i] - real_sph_harm(L, th, ph) @ C[i]).max() <= 1e-12 * np.abs(C[i]).sum()


def test_turned_warm_start_saves_iterations():
    """50 charged spheres turned rigidly by 0.2 rad (plus a 1e-3 r_p jitter): the lab-frame
    warm start is off by ~ l * 0.2 per degree and needs more iterations than the solution
    turned with the spheres, which needs about as few as an unturned jitter (measured
    8 vs 4 vs 4); both reach the same forces."""
    from lammps_plugin.agglomerate import read_data
    from lammps_plugin.charges import exponential_surface_charges, net_charges
    from lammps_plugin.runner import INPUTS_DIR

    x = read_data(INPUTS_DIR / "agglomerates" / "agglomerate_seed1.data").positions
    q = net_charges(exponential_surface_charges(50, 5e-6, 1), RP)
    jitter = 1e-3 * RP * np.random.default_rng(0).standard_normal(x.shape)
    its = {}
    forces = {}
    for th, mode in ((0.0, "lab"), (0.2, "lab"), (0.2, "turned")):
        R = _turn([0.3, -1, 0.5], th)
        x1 = (x - x.mean(0)) @ R.T + x.mean(0) + jitter
        S = Solver([RP] * 50, q, 10.0)
        S.solve(x)
        if mode == "turned":
            S.rotate_warm_start(np.repeat(R[None], 50, axis=0))
        r = S.solve(x1)
        its[th, mode], forces[th, mode] = r.iterations, r.forces
    assert its[0.2, "turned"] <= its[0.0, "lab"] + 1
    assert its[0.2, "turned"] <= its[0.2, "lab"] - 2
    Fm = np.abs(forces[0.2, "lab"]).max()
    assert np.abs(forces[0.2, "turned"] - forces[0.2, "lab"]).max() <= 1e-3 * Fm


def test_written_out_rotations_are_the_csr_products_and_up_to_date():
    """rotations90 (generated) covers the degrees gen_rotations writes today, and its J, J^T turns
    equal the CSR products of this process's sparse_tables to round-off at every one of them (the
    tables' quadrature goes through BLAS, whose round-off depends on its threads: the file's text
    is not compared); above them the translations' _rot_j falls back to the CSR product."""
    from lammps_plugin.bem import gen_rotations, rotations90

    assert rotations90.LMAX_UNROLLED == gen_rotations.LMAX_UNROLLED
    assert gen_rotations.source().count("\n") == gen_rotations.TARGET.read_text().count("\n")
    top = rotations90.LMAX_UNROLLED
    Jp, Jc, Jv, Tp, Tc, Tv, _ = translate.sparse_tables(top - 1)   # the same quadrature (degree top)
    rng = np.random.default_rng(3)
    for lmax in range(1, top + 1):
        v = rng.normal(size=(top + 4) ** 2)
        for fast, ptr, col, val in ((rotations90.rot_j, Jp, Jc, Jv), (rotations90.rot_jt, Tp, Tc, Tv)):
            a, b, t = v.copy(), v.copy(), np.empty_like(v)
            fast(a, t, lmax)
            translate._srot(b, t, lmax, ptr, col, val)
            assert np.abs(a - b).max() <= 1e-14 * np.abs(v).max(), lmax
            n = (lmax + 1) ** 2
            assert np.array_equal(a[n:], v[n:]) and a[0] == v[0]        # other degrees untouched
    Jp, Jc, Jv = translate.sparse_tables(top + 2)[:3]
    for lmax in (top + 1, top + 2):                                     # the CSR fallback
        v = rng.normal(size=(top + 4) ** 2)
        a, b, t = v.copy(), v.copy(), np.empty_like(v)
        translate._rot_j(a, t, lmax, Jp, Jc, Jv)
        translate._srot(b, t, lmax, Jp, Jc, Jv)
        assert np.array_equal(a, b)


@pytest.mark.parametrize("n", [2, 7, 13])
def test_lanes_kernel_is_the_pair_by_pair_sum_to_the_tolerance(n):
    """The four-pairs-at-a-time direct sum (:mod:`lammps_plugin.bem.lanes`) against the
    pair-by-pair kernel of :mod:`.translate`: at a tight tolerance (1e-13: both run every pair
    to its full degrees, the same series) to round-off, at 1e-7 within the truncation
    tolerance (a lane taken beyond its own degrees adds terms below it), with spare lanes
    (n - 1 sources not a multiple of four), radii 0.7-1.0 and gaps down to 0.06 radii; serial
    and parallel builds the same sums to round-off (1e-13 of the largest coefficient: both are
    fastmath builds, and numba inlines a callee compiled in the same process but only calls one
    loaded from its cache, so the two may contract and reorder differently; measured 4e-18)."""
    from lammps_plugin.bem import lanes

    rng = np.random.default_rng(n)
    c = random_agglomerate(n, 1.0, 0.06, seed=n)
    r = rng.uniform(0.7, 1.0, n)
    C = rng.standard_normal((n, (L + 1) ** 2))
    tabs = translate.sparse_tables(L)
    for Q in (L, L + 1):
        for tol, rtol in ((1e-13, 1e-12), (1e-7, 1e-6)):
            ref = np.empty((n, (Q + 1) ** 2))
            got = np.empty_like(ref)
            par = np.empty_like(ref)
            targets = np.arange(n)
            translate.m2l_local_serial(c, r, C, L, Q, L, np.log(tol), *tabs, ref, targets)
            lanes.m2l_local_lanes_serial(c, r, C, L, Q, np.log(tol), tabs[-1], got, targets)
            lanes.m2l_local_lanes(c, r, C, L, Q, np.log(tol), tabs[-1], par, targets)
            scale = np.abs(ref).max()
            assert np.abs(got - ref).max() <= rtol * scale, (Q, tol)
            assert np.abs(par - got).max() <= 1e-13 * scale, (Q, tol)
