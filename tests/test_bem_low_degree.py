"""Truncated polarization (issue 13, part 3): npatch = 8 (degree L = 1) is the self-consistent
point-dipole model, checked against that model written out independently here
(Clausius-Mossotti polarizability, dipole-dipole tensor, F = qE + (p.grad)E); and the force
error against the exact multipole re-expansion solution falls with L at every gap."""
import math
import warnings

import numpy as np
import pytest

from lammps_plugin.bem import solve
from lammps_plugin.bem.reference import solve_reference
from lammps_plugin.constants import EPS0

RP = 10e-6
Q0 = 4 * math.pi * RP**2 * 5e-6


def point_dipole_forces(x, a, q, kappa_p):
    """Charges q_i at the centres and induced dipoles p_i = 4 pi eps0 a_i^3 beta E_i,
    beta = (kappa_p - 1)/(kappa_p + 2), E_i the field of every other charge and dipole
    (vacuum medium), solved self-consistently; F_i = q_i E_i + (p_i . grad) E_i [N]."""
    n = len(q)
    k = 1 / (4 * math.pi * EPS0)
    alpha = 4 * math.pi * EPS0 * a**3 * (kappa_p - 1) / (kappa_p + 2)
    I3 = np.eye(3)

    def tensor(r):   # E = T p for a dipole at the origin, field at r
        d = np.linalg.norm(r)
        return k * (3 * np.outer(r, r) / d**5 - I3 / d**3)

    A, b = np.eye(3 * n), np.zeros(3 * n)
    for i in range(n):
        for j in range(n):
            if i != j:
                r = x[i] - x[j]
                A[3 * i:3 * i + 3, 3 * j:3 * j + 3] = -alpha[i] * tensor(r)
                b[3 * i:3 * i + 3] += alpha[i] * k * q[j] * r / np.linalg.norm(r) ** 3
    p = np.linalg.solve(A, b).reshape(n, 3)
    F = np.zeros((n, 3))
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            r = x[i] - x[j]
            d = np.linalg.norm(r)
            E = k * q[j] * r / d**3 + tensor(r) @ p[j]
            # grad[a, b] = d E_b / d r_a of the charge's and the dipole's fields
            gq = k * q[j] * (I3 / d**3 - 3 * np.outer(r, r) / d**5)
            pr = p[j] @ r
            gp = 3 * k * ((np.outer(p[j], r) + pr * I3 + np.outer(r, p[j])) / d**5
                          - 5 * pr * np.outer(r, r) / d**7)
            F[i] += q[i] * E + p[i] @ (gq + gp)
    return F


@pytest.mark.parametrize("gap", [0.06, 0.5, 2.0])
def test_degree_one_is_the_point_dipole_model(gap):
    rng = np.random.default_rng(7)
    x = np.array([[0, 0, 0], [(2 + gap) * RP, 0, 0], [0.7 * RP, (2.2 + gap) * RP, 0.4 * RP]])
    q = np.array([1.0, -1.3, 2.1]) * Q0
    a = np.full(3, RP)
    x = x @ np.linalg.qr(rng.normal(size=(3, 3)))[0]   # no special axis
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")            # the resolution warning: wanted here
        res = solve(x, a, q, 10.0, n_patches=8, tol=1e-10)
    ref = point_dipole_forces(x, a, q, 10.0)
    assert np.abs(res.forces - ref).max() <= 1e-7 * np.abs(ref).max()
    assert np.abs(res.forces.sum(axis=0)).max() <= 1e-9 * np.abs(ref).max()


def test_force_error_falls_with_degree_at_every_gap():
    """Two spheres (sigma0, -sigma0), kappa_p = 10: relative error of F_z against the exact
    solution at L = 1, 2, 3, 5, 13; measured 0.42/0.27/0.17/0.066/1.2e-3 at gap 0.06 r_p,
    0.085/0.024/6e-3/4e-4/5e-9 at 0.5 r_p, 5e-3/5e-4/4e-5/2e-7/7e-15 at 2 r_p."""
    for gap, limit_l1 in ((0.06, 0.5), (0.5, 0.1), (2.0, 6e-3)):
        c = np.array([[0, 0, 0], [0, 0, (2 + gap) * RP]])
        q = np.array([1.0, -1.0]) * Q0
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = solve_reference(c, RP, q, 10.0, tol=1e-9).forces[1, 2]
            errs = [abs(solve(c, np.full(2, RP), q, 10.0, n_patches=2 * (L + 1) ** 2, tol=1e-9).forces[1, 2] - ref)
                    / abs(ref) for L in (1, 2, 3, 5, 13)]
        assert all(e2 < e1 for e1, e2 in zip(errs, errs[1:])), (gap, errs)
        assert errs[0] < limit_l1 and errs[-1] < 2e-3, (gap, errs)
