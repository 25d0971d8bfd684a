"""Electrostatic energy, Eq. (D1), and interaction energy, Eq. (D3).

U = 1/2 int_S sigma_f psi dS with psi the potential of the total surface charge
(vacuum kernel 1/(4 pi eps0); the potential of an external field is *not*
included).  sigma_f is uniform on S_i, so int_{S_i} sigma_f psi = q_i <psi>_{S_i}:

* own sphere: only its monopole contributes to the surface mean,
  <psi_ii> = (q_i / kappa_0) / (4 pi eps0 a_i);
* other spheres: psi_j is harmonic inside ball i, so its surface mean equals its
  value at the centre x_i (mean-value theorem), evaluated exactly from the
  degree-L exterior multipole series of sphere j.

U_inter = U - sum_i q_i^2 / (8 pi eps0 kappa_0 a_i)  (isolated-sphere energies, Eq. D2).
Units: J.
"""
from __future__ import annotations

import numpy as np

from ..constants import EPS0
from .operator import InteractionField


def electrostatic_energy(centers, radii, charges, kappa_0, grid, C):
    """U (Eq. D1) and U_inter (Eq. D3) [J] from the density coefficients C (N,(L+1)^2)."""
    N = radii.size
    U_self = charges ** 2 / (8.0 * np.pi * EPS0 * kappa_0 * radii)
    if N > 1:
        f = InteractionField(grid, centers, radii, centers, np.arange(N), 1.0,
                             method="multipole")
        _, p = f.evaluate(C, want_pot=True, tol_f=1e-300)   # full degree L: exact
        U_cross = 0.5 * np.sum(charges * p) / EPS0
    else:
        U_cross = 0.0
    U = float(np.sum(U_self) + U_cross)
    return U, float(U_cross)
