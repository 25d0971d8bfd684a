"""The Coulomb mode's many-sphere kernel (coupling.coulomb_rows, from COULOMB_ROWS_MIN spheres on):
Coulomb's law summed row by row in SIMD lanes and threads, against a direct NumPy sum of the same
law; the closest pair only when patch shells intersect; the same bits on any number of threads;
and, in a LAMMPS run of the 500-primary agglomerate, the forces fix external injects.  The wall's
point images (coupling.coulomb_image_rows) the same way, against the image law summed by NumPy."""
import math

import numba
import numpy as np
import pytest

from lammps_plugin.charges import exponential_surface_charges, net_charges
from lammps_plugin.coupling import (COULOMB_ROWS_MIN, EPS0, coulomb_forces, coulomb_image_rows, coulomb_images,
                                    coulomb_pair_loop, coulomb_pairs, coulomb_rows)
from lammps_plugin.runner import INPUTS_DIR, run_deck

RP = 10e-6


def coulomb_numpy(x, q, kappa_0=1.0):
    """F_i = sum_j q_i q_j (x_i - x_j)/(4 pi eps0 kappa_0 |x_i - x_j|^3) and U = sum_{i<j} q_i q_j /
    (4 pi eps0 kappa_0 r_ij) by broadcasting; also sum_{i<j} |q_i q_j|/(4 pi eps0 kappa_0 r_ij),
    the size of U's terms (U itself cancels between + and - charges)."""
    d = x[:, None, :] - x[None, :, :]
    r = np.linalg.norm(d, axis=2)
    np.fill_diagonal(r, np.inf)
    c = 1.0 / (4.0 * math.pi * EPS0 * kappa_0)
    qq = c * q[:, None] * q[None, :]
    F = np.einsum("ij,ijk->ik", qq / r**3, d)
    return F, 0.5 * np.sum(qq / r), 0.5 * np.sum(np.abs(qq) / r)


def ball(n, seed=1):
    """n sphere centres [m] on a jittered cubic lattice 2.2 r_p apart, and Eq. 23's charges [C]."""
    k = math.ceil(n ** (1 / 3))
    g = np.stack(np.meshgrid(*[np.arange(k)] * 3, indexing="ij"), -1).reshape(-1, 3)[:n] * 2.2 * RP
    rng = np.random.default_rng(seed)
    x = g + rng.uniform(-0.05, 0.05, g.shape) * RP
    return x, net_charges(exponential_surface_charges(n, 5e-6, seed), RP)


@pytest.mark.parametrize("n", [COULOMB_ROWS_MIN, 700])
def test_rows_are_coulombs_law(n):
    x, q = ball(n)
    F, U, _, _, _, _ = coulomb_pairs(x, q, 1.0, np.full(n, RP))
    Fr, Ur, size = coulomb_numpy(x, q)
    scale = np.abs(Fr).max()
    assert np.abs(F - Fr).max() <= 1e-13 * scale          # round-off of a 700-term sum: ~1e-15
    assert abs(U - Ur) <= 1e-13 * size
    assert np.abs(F.sum(axis=0)).max() <= 1e-12 * scale    # Newton's third law, row by row
    Fl, Ul, _, _, _, _ = coulomb_pair_loop(x, q, 1.0, np.full(n, RP))
    assert np.abs(F - Fl).max() <= 1e-13 * scale


def test_rows_name_the_closest_pair_only_when_shells_intersect():
    n = 400
    x, q = ball(n)
    radii = np.full(n, RP)
    assert coulomb_rows(x, q, 1.0, radii)[2:] == (-1, -1, math.inf, math.inf)
    x[123] = x[0] - np.array([0.0, 0.0, 1.9 * RP])           # below the corner sphere, 0.1 r_p into its shell
    _, _, i, j, d, gap = coulomb_rows(x, q, 1.0, radii)
    assert (i, j) == (0, 123) and d == pytest.approx(1.9 * RP, rel=1e-12)
    assert gap == pytest.approx(-0.1 * RP, rel=1e-9)
    assert coulomb_pair_loop(x, q, 1.0, radii)[2:] == (i, j, d, gap)


def images_numpy(x, q, wall_z, beta, kappa_0=1.0):
    """The force [N] of every sphere's image charge -beta q_j at (x_j, y_j, 2 z_w - z_j) (its own
    included) on each sphere, and their energy (1/2) sum_i q_i phi_img(x_i) [J], by broadcasting;
    also the size of the energy's terms."""
    xm = x * np.array([1.0, 1.0, -1.0]) + np.array([0.0, 0.0, 2.0 * wall_z])
    d = x[:, None, :] - xm[None, :, :]
    r = np.linalg.norm(d, axis=2)
    qq = -beta * q[:, None] * q[None, :] / (4.0 * math.pi * EPS0 * kappa_0)
    return np.einsum("ij,ijk->ik", qq / r**3, d), 0.5 * np.sum(qq / r), 0.5 * np.sum(np.abs(qq) / r)


@pytest.mark.parametrize("n", [COULOMB_ROWS_MIN, 700])
def test_image_rows_are_the_image_law(n):
    """A ball 0.5 r_p over a wall of kappa_w = 5 (beta = 2/3): the rows against NumPy and the
    serial loop; and coulomb_forces (pairs + images) is the sum of both laws."""
    x, q = ball(n)
    wall_z = x[:, 2].min() - 1.5 * RP
    beta = 4.0 / 6.0
    F = np.zeros((n, 3))
    U = coulomb_image_rows(x, q, 1.0, wall_z, beta, F)
    Fr, Ur, size = images_numpy(x, q, wall_z, beta)
    scale = np.abs(Fr).max()
    assert np.abs(F - Fr).max() <= 1e-13 * scale
    assert abs(U - Ur) <= 1e-13 * size
    Fl = np.zeros((n, 3))
    assert abs(coulomb_images(x, q, 1.0, wall_z, beta, Fl) - U) <= 1e-13 * size
    assert np.abs(F - Fl).max() <= 1e-13 * scale
    Fc, Uc, csize = coulomb_numpy(x, q)
    Ft, Ut = coulomb_forces(x, q, 1.0, wall_z, beta)
    assert np.abs(Ft - Fc - Fr).max() <= 1e-13 * max(scale, np.abs(Fc).max())
    assert abs(Ut - Uc - Ur) <= 1e-13 * (size + csize)


def test_rows_do_not_depend_on_the_number_of_threads():
    x, q = ball(600)
    radii = np.full(600, RP)
    F, U = coulomb_rows(x, q, 1.0, radii)[:2]
    Ui = coulomb_image_rows(x, q, 1.0, x[:, 2].min() - 2 * RP, 1.0, F)
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        F1, U1 = coulomb_rows(x, q, 1.0, radii)[:2]
        Ui1 = coulomb_image_rows(x, q, 1.0, x[:, 2].min() - 2 * RP, 1.0, F1)
    finally:
        numba.set_num_threads(threads)
    np.testing.assert_array_equal(F, F1)
    assert U == U1 and Ui == Ui1


@pytest.mark.parametrize("wall_kappa", ["none", "5"])
def test_a_500_primary_impact_injects_coulombs_forces(tmp_path, wall_kappa):
    """kappa_p = 1 through the driver, 40 steps: the forces LAMMPS holds in fix external are
    Coulomb's law on the positions of the last update (and, over a wall of kappa_w = 5, those of
    the spheres' images, beta = 2/3)."""
    data = INPUTS_DIR / "agglomerates" / "agglomerate_np500_seed1.data"
    res = run_deck(INPUTS_DIR / "impact.lmp", {"charged": 1, "kappa_p": 1, "data": str(data), "tmax": 1e-7,
                                               "gap0": 1e-6, "dump_every": 40, "wall_kappa": wall_kappa},
                   tmp_path, progress=False, keep_open=True)
    L = res.lmp
    try:
        assert res.summary["bem_mode"] == "coulomb" and res.summary["n_bem_updates"] == 2
        n = L.extract_global("nlocal")
        assert n == 500
        order = np.argsort(np.array(L.numpy.extract_atom("id")[:n]))
        x = np.array(L.numpy.extract_atom("x")[:n])[order]              # the last update's (step 40)
        q = np.array(L.numpy.extract_atom("q")[:n])[order]
        injected = np.array(L.numpy.fix_external_get_force("bem")[:n])[order]
    finally:
        L.close()
    F, U, _ = coulomb_numpy(x, q)
    if wall_kappa != "none":
        Fi, Ui, _ = images_numpy(x, q, 0.0, 4.0 / 6.0)
        assert np.abs(Fi).max() > 1e-3 * np.abs(F).max()     # the images count
        F, U = F + Fi, U + Ui
    assert np.abs(injected - F).max() <= 1e-13 * np.abs(F).max()
    assert res.summary["u_inter_last_J"] == pytest.approx(U, rel=1e-10)
