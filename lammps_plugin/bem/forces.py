"""Electrostatic force and torque on each sphere (Eqs. 11a, 11b).

F_i = kappa_0 * int_{S_i} sigma E_avg dS,   M_i = kappa_0 * int_{S_i} sigma (r - x_i) x E_avg dS.

The sphere's own field exerts no net force or torque on it (Coulomb pair forces
are equal, opposite and central), so only the field of the *other* spheres plus
E_ext enters; that field is smooth on S_i and the product-grid quadrature of the
integrals converges spectrally.  Units: N and N m.
"""
from __future__ import annotations

import numpy as np

from ..constants import EPS0


def forces_and_torques(qw, e, unodes, radii, kappa_0):
    """qw (N,n) node charges sigma*w [C]; e (N,n,3) eps0*(E_others + E_ext) [C/m^2].

    Returns F (N,3) [N] and torques about the centres (N,3) [N m].
    """
    E = e / EPS0
    F = kappa_0 * np.einsum("ik,ikd->id", qw, E)
    arm = radii[:, None, None] * unodes[None, :, :]
    T = kappa_0 * np.einsum("ik,ikd->id", qw, np.cross(arm, E))
    return F, T
