"""When to re-solve the BEM: the adaptive update rule (``-var bem_adapt EPS``).

The induced charges, forces and U_inter of the spheres depend on their relative
positions only: translating the whole set changes nothing, rotating it rotates the
forces with it.  At the last solve the spheres are split into *fragments*
(connected components of the pairs closer than ``LINK_GAP`` r_p surface to
surface).  At a later callback each fragment's best-fit rotation R_c since the
last solve is found (Kabsch, SVD of the 3x3 covariance) and, for every pair (i, j),

    m_ij = |r_ij - R r_ij^last| / (|r_ij^last| - r_i - r_j + r_p),

with R = R_c for pairs inside fragment c and R = 1 for pairs in different
fragments (r_ij = x_i - x_j).  The callback re-solves only when m = max_ij m_ij
>= EPS; otherwise it applies the last forces, each rotated with its fragment
(F_i = R_c(i) F_i^last; U_inter is rotation invariant).  For touching pairs the
denominator is ~ r_p (m is the deformation in units of r_p); for far pairs it is
~ their distance, the scale on which their Coulomb/dipole forces change (relative
force change ~ 2 m).  EPS = 0 re-solves at every callback (the paper's fixed
dt_E = bem_every dt_C).  Nothing is re-solved in free flight, in a resting
agglomerate, while fragments spin, or while they drift apart slowly.  The fragment
split only chooses which rotation is removed; deformation inside a fragment and
motion between fragments always count.
"""
from __future__ import annotations

import numpy as np
from numba import njit

#: surface gap [r_p] below which two spheres belong to the same fragment
LINK_GAP = 0.5


def fragments(pos: np.ndarray, radii: np.ndarray, rp: float, link_gap: float = LINK_GAP) -> np.ndarray:
    """Fragment label per sphere: components of pairs with surface gap < link_gap r_p."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(pos)
    if n < 2:
        return np.zeros(n, dtype=np.int64)
    pairs = cKDTree(pos).query_pairs(2.0 * float(np.max(radii)) + link_gap * rp, output_type="ndarray")
    if len(pairs):
        gap = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1) - radii[pairs[:, 0]] - radii[pairs[:, 1]]
        pairs = pairs[gap < link_gap * rp]
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1].astype(np.int64)


@njit(cache=True)
def rigid_rotations(pos, pos_last, labels, ncomp):
    """(ncomp, 3, 3) best-fit proper rotations R_c with x - m_c ~ R_c (x_last - m_c,last)."""
    cnt = np.zeros(ncomp)
    m0 = np.zeros((ncomp, 3))
    m1 = np.zeros((ncomp, 3))
    for i in range(pos.shape[0]):
        c = labels[i]
        cnt[c] += 1.0
        for k in range(3):
            m0[c, k] += pos_last[i, k]
            m1[c, k] += pos[i, k]
    for c in range(ncomp):
        for k in range(3):
            m0[c, k] /= max(cnt[c], 1.0)
            m1[c, k] /= max(cnt[c], 1.0)
    H = np.zeros((ncomp, 3, 3))
    for i in range(pos.shape[0]):
        c = labels[i]
        for a in range(3):
            for b in range(3):
                H[c, a, b] += (pos_last[i, a] - m0[c, a]) * (pos[i, b] - m1[c, b])
    R = np.zeros((ncomp, 3, 3))
    for c in range(ncomp):
        if cnt[c] < 2.0:
            for k in range(3):
                R[c, k, k] = 1.0
            continue
        U, S, Vt = np.linalg.svd(np.ascontiguousarray(H[c]))
        V = Vt.T
        Rc = V @ U.T
        if np.linalg.det(Rc) < 0.0:          # reflection: flip the least significant axis
            for k in range(3):
                V[k, 2] = -V[k, 2]
            Rc = V @ U.T
        R[c] = Rc
    return R


@njit(cache=True)
def relative_motion(pos, pos_last, radii, rp, labels, R):
    """m of the module docstring; pos, pos_last (N, 3) [m], radii (N,) [m], rp [m],
    labels (N,) fragment of each sphere at the last solve, R (ncomp, 3, 3) their rotations."""
    n = pos.shape[0]
    worst = 0.0
    for i in range(n):
        for j in range(i + 1, n):
            a0 = pos_last[i, 0] - pos_last[j, 0]
            a1 = pos_last[i, 1] - pos_last[j, 1]
            a2 = pos_last[i, 2] - pos_last[j, 2]
            r0, r1, r2 = a0, a1, a2
            if labels[i] == labels[j]:
                c = labels[i]
                r0 = R[c, 0, 0] * a0 + R[c, 0, 1] * a1 + R[c, 0, 2] * a2
                r1 = R[c, 1, 0] * a0 + R[c, 1, 1] * a1 + R[c, 1, 2] * a2
                r2 = R[c, 2, 0] * a0 + R[c, 2, 1] * a1 + R[c, 2, 2] * a2
            b0 = pos[i, 0] - pos[j, 0] - r0
            b1 = pos[i, 1] - pos[j, 1] - r1
            b2 = pos[i, 2] - pos[j, 2] - r2
            denom = np.sqrt(a0 * a0 + a1 * a1 + a2 * a2) - radii[i] - radii[j] + rp
            if denom < 1e-3 * rp:
                denom = 1e-3 * rp
            m = np.sqrt(b0 * b0 + b1 * b1 + b2 * b2) / denom
            if m > worst:
                worst = m
    return worst


def held_forces(pos, pos_last, forces_last, radii, rp, labels, eps):
    """The last forces rotated with their fragments, or None when the BEM must be re-solved.

    Always None for eps <= 0, no previous solve, or fewer than two spheres."""
    if eps <= 0.0 or pos_last is None or len(pos) < 2:
        return None
    ncomp = int(labels.max()) + 1
    R = rigid_rotations(pos, pos_last, labels, ncomp)
    if relative_motion(pos, pos_last, radii, rp, labels, R) >= eps:
        return None
    return np.einsum("nab,nb->na", R[labels], forces_last)
