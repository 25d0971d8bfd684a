"""Single/multi-sphere physics against closed-form results.

Tolerances: the spectral discretisation represents a degree-1 density and the
uniform free charge exactly, so the uniform-field, shell-theorem and Eq. (12)
checks are limited only by round-off and by the product-grid quadrature of the
force integrand (aliasing error ~ (a/D)^(2L+2) ~ 1e-9 at D = 2.06 a, L = 13).
"""
import numpy as np
import pytest

from lammps_plugin.bem import EPS0, solve

RP = 10e-6
S0 = 5e-6
Q0 = S0 * 4 * np.pi * RP ** 2


@pytest.mark.parametrize("kp", [4.0, 10.0, 100.0])
@pytest.mark.parametrize("k0", [1.0, 2.5])
def test_neutral_sphere_uniform_field(kp, k0):
    E0 = 1.0e5
    r = solve(np.zeros((1, 3)), [RP], [0.0], kp, k0, external_field=[0.0, 0.0, E0])
    ct = r.normals[:, 2]
    exact = 3 * EPS0 * E0 * ct * (kp - k0) / (kp + 2 * k0)
    w = r.patch_areas[0]
    err = np.sqrt(np.sum(w * (r.sigma_b[0] - exact) ** 2) / np.sum(w * exact ** 2))
    assert err < 1e-10          # requirement 1 %; measured 3e-15
    assert np.abs(r.forces).max() < 1e-20
    assert np.abs(r.torques).max() < 1e-25


def _coulomb(c, q, k0=1.0):
    F = np.zeros_like(c)
    for i in range(len(q)):
        for j in range(len(q)):
            if i != j:
                d = c[i] - c[j]
                F[i] += q[i] * q[j] * d / (4 * np.pi * EPS0 * k0 * np.linalg.norm(d) ** 3)
    return F


@pytest.mark.parametrize("k0", [1.0, 3.0])
def test_shell_theorem_kp_equals_k0(k0):
    c = np.array([[0, 0, 0], [2.06 * RP, 0, 0], [0, 3 * RP, 0.5 * RP], [-2 * RP, -2 * RP, 1 * RP]])
    q = np.array([1, -3, 2, 0.5]) * Q0
    r = solve(c, [RP] * 4, q, k0, k0)
    F = _coulomb(c, q, k0)
    assert np.abs(r.forces - F).max() / np.abs(F).max() < 1e-7   # required 1e-4; measured 2.5e-9
    assert r.iterations == 0
    # energy: sum of pair Coulomb energies + self energies
    U = sum(q[i] * q[j] / (4 * np.pi * EPS0 * k0 * np.linalg.norm(c[i] - c[j]))
            for i in range(4) for j in range(i + 1, 4))
    assert abs(r.interaction_energy - U) / abs(U) < 1e-9
    Uself = np.sum(q ** 2 / (8 * np.pi * EPS0 * k0 * RP))
    assert abs(r.energy - U - Uself) / (abs(U) + Uself) < 1e-9


@pytest.mark.parametrize("kp", [10.0, 100.0, 1000.0])
def test_charge_conservation_eq12(kp):
    c = np.array([[0, 0, 0], [2.06 * RP, 0, 0], [1.0 * RP, 1.8 * RP, 0.0]])
    q = np.array([1.0, -3.0, 10.0]) * Q0
    r = solve(c, [RP, RP, 0.7 * RP], q, kp)
    rel = np.abs(r.net_charge - q) / np.abs(q)
    assert rel.max() < 1e-12            # requirement 1e-6; measured ~1e-15
    # sigma_b carries no net charge (kappa_0 = 1)
    assert np.abs(np.sum(r.sigma_b * r.patch_areas, axis=1)).max() < 1e-12 * np.abs(q).max()


def test_charge_conservation_medium():
    c = np.array([[0, 0, 0], [2.1 * RP, 0, 0]])
    q = np.array([1.0, 2.0]) * Q0
    r = solve(c, [RP, RP], q, 10.0, 2.0)
    np.testing.assert_allclose(r.net_charge, q / 2.0, rtol=1e-12)


def test_isolated_sphere_energy():
    r = solve(np.zeros((1, 3)), [RP], [Q0], 10.0)
    assert abs(r.energy - Q0 ** 2 / (8 * np.pi * EPS0 * RP)) / r.energy < 1e-13
    assert r.interaction_energy == 0.0
