"""The electrostatic wall (bem/wall.py, issue 23) against things nobody here wrote:

* a grounded conductor is exactly the mirror system (the spheres plus mirror spheres of the
  same kappa_p carrying -q: the plane is then an equipotential at 0), solved by the exact
  multipole reference (bem/reference.py): forces, energy (U_wall = U_mirror / 2) and the
  force on the wall (= the mirror spheres' total force);
* a dielectric wall far from the sphere: the point image -beta q plus the sphere's induced
  dipole, F = -beta q^2/(4 pi eps0 D^2) (1 + 4 beta alpha/D^3), alpha = a^3 (kp-1)/(kp+2),
  D = 2h (derived in docs/wall.md); what is left is O((a/h)^5);
* kappa_w -> kappa_0 is free space; the momentum balance (no lateral force on the wall);
* the Coulomb mode's point images (coupling.coulomb_forces) against the solver at kappa_p = kappa_0.
"""
import math

import numpy as np
import pytest

from lammps_plugin.bem import Solver
from lammps_plugin.bem.reference import solve_reference
from lammps_plugin.constants import EPS0

RP = 10e-6
Q1 = 5e-6 * 4 * math.pi * RP ** 2          # sigma0 = 5 uC/m^2 on a 10 um sphere [C]


def mirror_reference(c, q, kp, **kw):
    """Exact conductor solution: the spheres and their mirror spheres with -q."""
    return solve_reference(np.concatenate([c, c * [1, 1, -1]]), RP, np.concatenate([q, -np.asarray(q)]), kp, **kw)


@pytest.mark.parametrize("gap, ftol, utol", [(0.03, 2e-3, 1e-4), (0.5, 1e-8, 1e-10), (2.0, 1e-8, 1e-10)])
def test_one_sphere_at_a_conductor_is_the_mirror_pair(gap, ftol, utol):
    h = RP * (1 + gap)
    r = Solver([RP], [Q1], 10.0, wall_kappa=math.inf, tol=1e-8).solve(np.array([[0.0, 0.0, h]]))
    ref = mirror_reference(np.array([[0.0, 0.0, h]]), [Q1], 10.0, tol=1e-10)
    assert abs(r.forces[0, 2] / ref.forces[0, 2] - 1) < ftol     # measured 1.2e-3 / 3e-12 / 2e-16
    assert np.abs(r.forces[0, :2]).max() == 0.0 and r.forces[0, 2] < 0     # pulled straight down
    assert abs(r.energy / (0.5 * ref.energy) - 1) < utol           # 3.3e-5 / 4e-14 / 0
    assert r.wall_force[2] == pytest.approx(-r.forces[0, 2], rel=1e-12)
    if gap == 0.03:   # the number: 2.1e-9 N, 2.5x the point image of the same charge
        assert r.forces[0, 2] == pytest.approx(-2.11e-9, rel=5e-3)
        assert -r.forces[0, 2] / (Q1 ** 2 / (16 * math.pi * EPS0 * h * h)) == pytest.approx(2.53, rel=5e-3)


def test_cluster_at_a_conductor_is_the_mirror_system():
    """Three spheres of unequal charge over a grounded plane, 0.5 r_p above it: forces within
    the reference's own convergence (1e-7 in L; measured 9.4e-6 of max |F|), U_wall = U_mirror/2,
    and the force on the wall = the mirror spheres' total force, normal to the plane."""
    q = Q1 * np.array([1.0, -0.6, 2.0])
    h = 1.5 * RP
    c = np.array([[0, 0, h], [2.1 * RP, 0.3 * RP, h + 0.4 * RP], [0.9 * RP, 1.9 * RP, h + 1.5 * RP]])
    ref = mirror_reference(c, q, 10.0, tol=1e-7)
    r = Solver([RP] * 3, q, 10.0, wall_kappa=math.inf, tol=1e-8).solve(c)
    F = ref.forces[:3]
    assert np.abs(r.forces - F).max() < 3e-5 * np.abs(F).max()
    assert r.energy == pytest.approx(0.5 * ref.energy, rel=3e-7)           # 5.6e-8
    Fw = ref.forces[3:].sum(axis=0)
    assert r.wall_force[2] == pytest.approx(Fw[2], rel=3e-5)                # 1.2e-7
    assert np.abs(r.wall_force[:2]).max() < 1e-9 * abs(r.wall_force[2])    # no lateral force: 4e-12


def test_conductor_with_an_applied_normal_field_is_the_mirror_system():
    """A uniform field normal to a grounded plane keeps it an equipotential, so the mirror
    system in the same field is exact: a charged sphere pushed up by E while its image pulls."""
    h = 1.5 * RP
    E = np.array([0.0, 0.0, 2e5])
    c = np.array([[0.0, 0.0, h]])
    r = Solver([RP], [Q1], 10.0, wall_kappa=math.inf, tol=1e-8).solve(c, external_field=E)
    ref = mirror_reference(c, [Q1], 10.0, tol=1e-10, external_field=E)
    assert r.forces[0, 2] == pytest.approx(ref.forces[0, 2], rel=1e-6)
    assert r.forces[0, 2] > 0 > Solver([RP], [Q1], 10.0, wall_kappa=math.inf, tol=1e-8).solve(c).forces[0, 2]


@pytest.mark.parametrize("kw", [5.0, 0.5])
@pytest.mark.parametrize("npatch", [392, 8])
def test_dielectric_wall_point_image_limit(kw, npatch):
    """Far from a dielectric wall (beta = 2/3 glass-like, -1/3 a wall less polarizable than the
    medium: repulsive) the force is the point image plus the induced dipole's first correction;
    the remainder falls as (a/h)^5 (x32 per doubling of h), for the full solve and for the
    induced-dipole model (npatch 8, exact for a dipole's polarizability)."""
    kp = 10.0
    beta = (kw - 1.0) / (kw + 1.0)
    rem = []
    for hr in (5.0, 10.0):
        h = hr * RP
        r = Solver([RP], [Q1], kp, wall_kappa=kw, tol=1e-10, n_patches=npatch).solve(np.array([[0, 0, h]]))
        D = 2 * h
        F0 = -beta * Q1 * Q1 / (4 * math.pi * EPS0 * D * D)
        F1 = F0 * (1 + 4 * beta * RP ** 3 * (kp - 1) / (kp + 2) / D ** 3)
        assert abs(r.forces[0, 2] / F0 - 1) > 5e-5          # the dipole correction is seen ...
        rem.append(abs(r.forces[0, 2] / F1 - 1))
    assert rem[0] < 4e-5 and rem[1] < rem[0] / 20            # ... and what is left is O((a/h)^5)


def test_wall_at_kappa_0_is_free_space():
    """kappa_w = kappa_0: no image, the free-space solve; kappa_w -> kappa_0 tends to it (beta ~ 5e-7)."""
    rng = np.random.default_rng(4)
    c = np.array([[0, 0, 1.2], [2.15, 0, 1.5], [1.0, 1.9, 1.3], [1.1, 0.6, 3.2]]) * RP
    q = Q1 * rng.exponential(1.0, 4)
    free = Solver([RP] * 4, q, 10.0, tol=1e-9).solve(c)
    same = Solver([RP] * 4, q, 10.0, tol=1e-9, wall_kappa=1.0).solve(c)
    assert np.array_equal(same.forces, free.forces) and same.energy == free.energy
    near = Solver([RP] * 4, q, 10.0, tol=1e-9, wall_kappa=1.0 + 1e-6).solve(c)
    scale = np.abs(free.forces).max()
    d = np.abs(near.forces - free.forces).max() / scale
    metal = Solver([RP] * 4, q, 10.0, tol=1e-9, wall_kappa=math.inf).solve(c)
    dm = np.abs(metal.forces - free.forces).max() / scale
    assert 0 < d < 2e-6 * dm                 # linear in beta = 5e-7: the image path, continuously


def test_coulomb_mode_images_match_the_coupling():
    """kappa_p = kappa_0 (no polarization): the solver's monopoles and images against the
    coupling's Coulomb-mode kernel, two separate codes of the same point-image sums; a single
    charge at a conductor is q^2/(16 pi eps0 h^2)."""
    from lammps_plugin.coupling import coulomb_forces

    rng = np.random.default_rng(5)
    c = np.array([[0, 0, 1.2], [2.15, 0, 1.5], [1.0, 1.9, 1.3], [1.1, 0.6, 3.2]]) * RP
    q = Q1 * rng.normal(size=4)
    for kw, beta in ((math.inf, 1.0), (5.0, 2.0 / 3.0)):
        r = Solver([RP] * 4, q, 1.0, wall_kappa=kw).solve(c)
        F, U = coulomb_forces(c, q, 1.0, 0.0, beta)
        assert np.allclose(r.forces, F, rtol=0, atol=1e-6 * np.abs(F).max())
        assert r.interaction_energy == pytest.approx(U, rel=1e-6)
    h = 3 * RP
    F1, U1 = coulomb_forces(np.array([[0.0, 0.0, h]]), np.array([Q1]), 1.0, 0.0, 1.0)
    assert F1[0, 2] == pytest.approx(-Q1 ** 2 / (16 * math.pi * EPS0 * h * h), rel=1e-12)
    assert U1 == pytest.approx(-Q1 ** 2 / (16 * math.pi * EPS0 * h), rel=1e-12)


@pytest.mark.filterwarnings("ignore::lammps_plugin.bem.BEMResolutionWarning")   # 72 patches: a cheap case
@pytest.mark.parametrize("far_field", ["tree", "fmm"])
def test_octree_paths_take_the_images(far_field):
    """The treecode and the FMM over the spheres and their images against pair by pair
    (tree_min lowered so that 60 spheres go through cells)."""
    from lammps_plugin.bem.testing import packed_ball

    c = np.asarray(packed_ball(60, RP, 0.2, 0.05, 3))
    c[:, 2] += RP * 1.2 - c[:, 2].min()
    q = Q1 * np.random.default_rng(6).normal(size=len(c))
    ref = Solver([RP] * len(c), q, 10.0, tol=1e-6, wall_kappa=5.0, n_patches=72).solve(c)
    S = Solver([RP] * len(c), q, 10.0, tol=1e-6, wall_kappa=5.0, n_patches=72, far_field=far_field)
    S.tree_min = 10
    r = S.solve(c)
    assert np.abs(r.forces - ref.forces).max() < 1e-5 * np.abs(ref.forces).max()
    assert r.energy == pytest.approx(ref.energy, rel=1e-7)


def test_spheres_must_stay_above_the_wall():
    S = Solver([RP], [Q1], 10.0, wall_kappa=5.0, wall_z=1e-6)
    with pytest.raises(ValueError, match=r"sphere 0 touches or crosses the wall plane z = 1e-06 m"):
        S.solve(np.array([[0.0, 0.0, RP + 0.5e-6]]))
    for bad in (0.0, -2.0, float("nan"), "glass", True):
        with pytest.raises(ValueError, match="wall_kappa must be None, a number > 0 or math.inf"):
            Solver([RP], [Q1], 10.0, wall_kappa=bad)
    with pytest.raises(ValueError, match="wall_z must be a finite number"):
        Solver([RP], [Q1], 10.0, wall_kappa=5.0, wall_z=float("inf"))


def test_resolution_warning_counts_the_image():
    """A sphere 0.01 r_p above a conductor is 0.02 r_p from its image: below what 392 patches resolve."""
    from lammps_plugin.bem import BEMResolutionWarning

    with pytest.warns(BEMResolutionWarning, match="sphere 0 and its wall image are 0.02 radii apart"):
        Solver([RP], [Q1], 10.0, wall_kappa=math.inf).solve(np.array([[0.0, 0.0, 1.01 * RP]]))
