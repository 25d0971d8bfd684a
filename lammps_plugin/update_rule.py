"""When to re-solve the BEM: the adaptive update rule (``-var bem_adapt EPS``).

The induced charges, forces and U_inter of the spheres depend on their relative
positions only (translation and rotation of the whole set move the forces with it,
and fragments in free flight keep their internal geometry).  The rule measures, for
every pair (i, j), how far the separation vector r_ij = x_i - x_j has moved since the
last solve, relative to the pair's surface distance plus one patch radius,

    m = max_ij |r_ij - r_ij^last| / (|r_ij^last| - r_i - r_j + r_p),

and re-solves at a callback only when m >= EPS.  For touching pairs the denominator
is ~ r_p (the measure is the relative displacement in units of r_p); for far pairs
it is ~ their distance, the scale on which their Coulomb/dipole forces change
(relative force change ~ 2 m).  EPS = 0 re-solves at every callback (the paper's
fixed dt_E = bem_every dt_C).  Bounding m bounds the force error of holding stale
forces however the time is spent: in free flight before the impact, in a static
agglomerate on the wall, and between fragments far apart nothing is re-solved.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, fastmath=False)
def relative_motion(pos, pos_last, radii, rp):
    """m of the module docstring; pos, pos_last (N, 3) [m], radii (N,) [m], rp [m]."""
    n = pos.shape[0]
    worst = 0.0
    for i in range(n):
        for j in range(i + 1, n):
            a0 = pos_last[i, 0] - pos_last[j, 0]
            a1 = pos_last[i, 1] - pos_last[j, 1]
            a2 = pos_last[i, 2] - pos_last[j, 2]
            b0 = pos[i, 0] - pos[j, 0] - a0
            b1 = pos[i, 1] - pos[j, 1] - a1
            b2 = pos[i, 2] - pos[j, 2] - a2
            denom = np.sqrt(a0 * a0 + a1 * a1 + a2 * a2) - radii[i] - radii[j] + rp
            if denom < 1e-3 * rp:
                denom = 1e-3 * rp
            m = np.sqrt(b0 * b0 + b1 * b1 + b2 * b2) / denom
            if m > worst:
                worst = m
    return worst


def needs_update(pos: np.ndarray, pos_last: np.ndarray | None, radii: np.ndarray, rp: float, eps: float) -> bool:
    """True when the BEM must be re-solved at these positions (always for eps <= 0 or no previous solve)."""
    if eps <= 0.0 or pos_last is None or len(pos) < 2:
        return True
    return relative_motion(pos, pos_last, radii, rp) >= eps
