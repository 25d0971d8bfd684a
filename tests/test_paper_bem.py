"""The paper's discretization (benchmarks/paper_bem.py), as a method point: right limits, slow convergence."""
import math

import numpy as np
import pytest


import paper_bem  # noqa: E402

RP = 10e-6
Q0 = 4 * math.pi * RP**2 * 5e-6


def test_mesh_is_closed_and_outward():
    cen, nrm, area = paper_bem.sphere_mesh(392)
    assert len(area) == 392
    assert (nrm * cen).sum(axis=1).min() > 0.9          # outward
    assert area.sum() == pytest.approx(4 * math.pi, rel=0.02)   # flat triangles inside the sphere


def test_paper_method_limits_and_slow_convergence():
    from lammps_plugin.bem.reference import solve_reference

    c = np.array([[0, 0, 0], [0, 0, 2.06 * RP]])
    q = np.array([1, -1]) * Q0
    # kappa_p = kappa_0: sigma_b = 0; flat patches carry sigma_f * (flat area), so each sphere's charge
    # is short by the area deficit (Eq. 12 broken already here) and F = F_Coulomb * deficit^2 (to 1 %)
    f_c = q[0] * q[1] / (4 * math.pi * paper_bem.EPS0 * (2.06 * RP) ** 2)
    deficit = paper_bem.sphere_mesh(392)[2].sum() / (4 * math.pi)
    assert paper_bem.solve(c, RP, q, 1.0, n_patches=392)[1, 2] == pytest.approx(f_c * deficit**2, rel=0.01)
    # kappa_p = 10 near contact: large errors that shrink only slowly with refinement
    ref = solve_reference(c, RP, q, 10.0, tol=1e-9).forces[1, 2]
    errs = [abs(paper_bem.solve(c, RP, q, 10.0, n_patches=n)[1, 2] - ref) / abs(ref) for n in (92, 392)]
    assert errs[0] > errs[1] > 0.2
