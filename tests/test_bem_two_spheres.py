"""Two-sphere forces and energies against the exact multipole reference (reference.py).

Table of the brief: r_p = 10 um, sigma0 = 5 uC/m^2, gaps d/r_p in {0.06, 0.1, 0.5, 2},
kappa_p in {4, 10}, free charges (s0,-s0), (s0,3 s0), (s0,10 s0); error measure
|F_bem - F_exact| / max(|F_exact|, |F_Coulomb|) <= 1 % at the default resolution
(n_patches = 392, degree 13) and at 4x (1568, degree 27).  Measured worst cases
(kp = 10, gap 0.06): 7.6e-3 (392) and 5e-6 (1568); all gaps >= 0.5: <= 3e-5.
"""
import warnings
from functools import lru_cache

import numpy as np
import pytest

from lammps_plugin.bem import EPS0, BEMResolutionWarning, solve

ref = pytest.importorskip("lammps_plugin.bem.reference")

RP = 10e-6
S0 = 5e-6
Q0 = S0 * 4 * np.pi * RP ** 2
GAPS = [0.06, 0.1, 0.5, 2.0]
KPS = [4.0, 10.0]
CHARGES = [(1, -1), (1, 3), (1, 10)]


def _geom(gap, ch):
    c = np.array([[0.0, 0.0, 0.0], [(2 + gap) * RP, 0.0, 0.0]])
    return c, np.array(ch, float) * Q0


@lru_cache(maxsize=None)
def _reference(gap, kp, ch):
    c, q = _geom(gap, ch)
    return ref.solve_reference(c, [RP, RP], q, kp)


@pytest.mark.parametrize("n_patches", [392, 1568])
@pytest.mark.parametrize("ch", CHARGES)
@pytest.mark.parametrize("kp", KPS)
@pytest.mark.parametrize("gap", GAPS)
def test_force_vs_exact(gap, kp, ch, n_patches):
    c, q = _geom(gap, ch)
    exact = _reference(gap, kp, ch)
    r = solve(c, [RP, RP], q, kp, n_patches=n_patches)
    Fc = q[0] * q[1] / (4 * np.pi * EPS0 * ((2 + gap) * RP) ** 2)
    scale = max(np.linalg.norm(exact.forces[0]), abs(Fc))
    err = np.linalg.norm(r.forces - exact.forces, axis=1).max() / scale
    assert err <= 1e-2, f"force error {err:.3e}"
    # interaction energy (Eq. D3), relative: measured max 1.2e-3 at 392 (kp 10,
    # gap 0.06, (s0, 10 s0)) and 4e-6 at 1568 -- no requirement in the brief
    eU = abs(r.interaction_energy - exact.interaction_energy) / abs(exact.interaction_energy)
    assert eU <= (2e-3 if n_patches == 392 else 1e-4), f"interaction energy error {eU:.3e}"
    # Newton's third law (limited by the aliasing of the force quadrature,
    # ~(a/D)^(L+2): measured 4.4e-6 at gap 0.06, degree 13) and axial symmetry
    assert np.linalg.norm(r.forces.sum(axis=0)) <= 1e-4 * scale
    assert np.abs(r.torques).max() <= 1e-9 * scale * RP


@pytest.mark.parametrize("kp", [10.0])
def test_force_converges_under_refinement(kp):
    """Gap 0.06: the error decreases monotonically and geometrically with the degree."""
    gap, ch = 0.06, (1, 10)
    c, q = _geom(gap, ch)
    exact = _reference(gap, kp, ch)
    errs = []
    for n in [200, 392, 800, 1568]:
        with warnings.catch_warnings():
            warnings.simplefilter("error", BEMResolutionWarning)    # none from 392 nodes on
            if n < 338:    # degree 9 resolves gaps >= 0.096 only: the solver says so, and by how much
                with pytest.warns(BEMResolutionWarning, match=r"0\.06 radii apart.*n_patches = 200.*"
                                  r"n_patches >= 338 resolves"):
                    r = solve(c, [RP, RP], q, kp, n_patches=n, tol=1e-8)
            else:
                r = solve(c, [RP, RP], q, kp, n_patches=n, tol=1e-8)
        errs.append(abs(r.forces[0, 0] - exact.forces[0, 0]) / abs(exact.forces[0, 0]))
    assert all(b < a for a, b in zip(errs, errs[1:])), errs
    assert errs[-1] < 1e-4, errs


def test_surface_charge_vs_exact():
    """sigma at the nodes vs reference.surface_charge (gap 0.5, kp 10, default resolution)."""
    gap, kp, ch = 0.5, 10.0, (1, 3)
    c, q = _geom(gap, ch)
    exact = _reference(gap, kp, ch)
    r = solve(c, [RP, RP], q, kp, tol=1e-8)
    for i in range(2):
        s_ex = exact.surface_charge(i, r.patch_centers[i])
        w = r.patch_areas[i]
        err = np.sqrt(np.sum(w * (r.sigma[i] - s_ex) ** 2) / np.sum(w * s_ex ** 2))
        assert err < 1e-4, err


def test_three_spheres_general_geometry_and_field():
    """Non-collinear triangle + uniform applied field vs the general (non-axial) reference."""
    c = np.array([[0.0, 0.0, 0.0], [2.2 * RP, 0.0, 0.3 * RP], [0.9 * RP, 2.1 * RP, -0.4 * RP]])
    q = np.array([1.0, -2.0, 3.0]) * Q0
    E0 = np.array([2e4, -1e4, 3e4])
    kp = [4.0, 10.0, 6.0]
    exact = ref.solve_reference(c, [RP, 0.9 * RP, 1.2 * RP], q, kp, external_field=E0, lmax=32)
    r = solve(c, [RP, 0.9 * RP, 1.2 * RP], q, kp, external_field=E0, tol=1e-8)
    scale = np.linalg.norm(exact.forces, axis=1).max()
    err = np.linalg.norm(r.forces - exact.forces, axis=1).max() / scale
    assert err < 1e-3, err
    # the applied field exerts a net force q E0 on the system (kappa_0 = 1)
    np.testing.assert_allclose(r.forces.sum(axis=0), q.sum() * E0, rtol=0,
                               atol=1e-4 * scale)
