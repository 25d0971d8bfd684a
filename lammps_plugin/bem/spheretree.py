"""Far field of many spheres through cell multipoles (an octree over the sphere centres).

The pair translations of :mod:`.translate` cost a fixed ~0.2 us per pair even at degree 1,
and at N = 1000 nine pairs in ten are far: all-pairs makes a 1000-sphere update scale as
~N^1.5.  Here the spheres are grouped into the cells of an octree (leaves of <= ``LEAF``
spheres).  Each cell k carries the exterior series of all its spheres about its centre
z_k, of degree L_c = max(L, ``CELL_DEGREE``), scaled by its radius R_k = max_j (|c_j - z_k| + a_j):

    p_k(X) = sum_lm M_klm (R_k/|X - z_k|)^(l+1) Y_lm,

built upward (sphere -> leaf, child -> parent) by exact multipole-to-multipole shifts:
rotate the shift s = c_old - z_new onto z (as the pair M2L does), shift axially,

    M'_nm = sum_{l=|m|..n} C(n-|m|, l-|m|) (N_l|m| / N_n|m|) (|s|/R')^(n-l) (a/R')^(l+1) M_lm,

(from R_n^m(x + t z) = sum_k t^k/k! R_(n-k)^m(x) for regular solid harmonics
R_n^m = r^n P_n^m e^(i m phi)/(n+m)!, N_lm the orthonormal Y_lm normalisation) and rotate
back.  A target sphere i takes a whole cell as one source, through the same pair M2L, when
R_k + a_i <= theta |c_i - z_k|; then R_k/(|c_i - z_k| - a_i) < theta and the cell series,
truncated at L_c, is accurate to theta^(L_c+1) <= tol (theta = tol^(1/(L_c+1)), at most 0.7),
the same relative truncation the pair translations use.  Spheres of cells that are not
accepted, down to the leaves, are taken one by one.

A cell's series has every degree, whatever its spheres' L: truncated at L it would only be
accepted at theta = tol^(1/(L+1)), 0.15 for L = 5 and 0.02 for L = 2 at tol 1e-5, i.e.
almost never (every pair taken one by one, costlier than without the tree).  So the cells
keep degree 13 (theta 0.44 at 1e-5) for every model from L = 13 down; a cell's translation
onto a low-degree target costs its source rotation, O(L_c^3), and little else.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from math import comb

import numpy as np
from numba import njit, prange

from . import lanes, translate
from .translate import axis_frame, from_axis, to_axis
from .treecode import _build_tree as _split

#: spheres per leaf cell
LEAF = 8
#: largest opening ratio (R_cell + a_i)/distance, whatever the tolerance
THETA_MAX = 0.7
#: lowest degree of the cell multipoles (npatch 392's L): a cell's series has every degree
#: whatever its spheres' L, and its acceptance theta = tol^(1/(degree + 1)) falls with it
CELL_DEGREE = 13


@dataclass
class SphereTree:
    """Octree over sphere centres, cells in breadth-first order (children after parents).

    ``z`` (nc, 3) cell centres [m] (centroid of the member centres), ``R`` (nc,) cell radii
    [m]; ``first``/``count`` index ``perm`` (a cell's spheres); ``child0``/``nchild`` the
    contiguous children (nchild = 0: a leaf)."""

    z: np.ndarray
    R: np.ndarray
    perm: np.ndarray
    first: np.ndarray
    count: np.ndarray
    child0: np.ndarray
    nchild: np.ndarray


def build_tree(centers: np.ndarray, radii: np.ndarray, leaf: int = LEAF) -> SphereTree:
    """Split at the bounding-box centre until a cell holds <= ``leaf`` spheres (or all its
    centres coincide), breadth first, each cell's spheres in their order of ``centers`` by
    octant: compiled (:func:`.treecode._build_tree`, the patch octree's own split), 14.6 ms -> 0.19 ms
    at 500 spheres, once per solve and per local re-solve."""
    c = np.ascontiguousarray(centers, float)
    perm, start, end, child, nchild, _, _ = _split(c, int(leaf))
    leaves = nchild == 0
    z, R = _cell_spheres(c, np.ascontiguousarray(radii, float), perm, start, end)
    return SphereTree(z=z, R=R, perm=perm, first=np.where(leaves, start, -1), count=end - start,
                      child0=np.where(leaves, 0, child[:, 0]), nchild=nchild)


@njit(cache=True)
def _cell_spheres(centers, radii, perm, start, end):
    """Cell centres z (the mean of the member centres) and radii R = max_j |c_j - z| + a_j [m]."""
    nc = start.shape[0]
    z = np.zeros((nc, 3))
    R = np.zeros(nc)
    for k in range(nc):
        for t in range(start[k], end[k]):
            for d in range(3):
                z[k, d] += centers[perm[t], d]
        for d in range(3):
            z[k, d] /= end[k] - start[k]
        for t in range(start[k], end[k]):
            j = perm[t]
            e0, e1, e2 = centers[j, 0] - z[k, 0], centers[j, 1] - z[k, 1], centers[j, 2] - z[k, 2]
            R[k] = max(R[k], np.sqrt(e0 * e0 + e1 * e1 + e2 * e2) + radii[j])
    return z, R


@lru_cache(maxsize=8)
def m2m_table(L: int) -> np.ndarray:
    """W[m, n, l] = C(n-m, l-m) N_lm / N_nm (l <= n <= L): the axial M2M of the docstring."""
    Nn = translate.legendre_norms(L)          # (its sqrt 2 for m > 0 cancels in the ratio)
    W = np.zeros((L + 1, L + 1, L + 1))
    for m in range(L + 1):
        for n in range(m, L + 1):
            for l in range(m, n + 1):
                W[m, n, l] = comb(n - m, l - m) * Nn[l, m] / Nn[n, m]
    return W


@njit(fastmath=True, cache=True)
def _m2m_add(src, j, a, s0, s1, s2, R, L, Jp, Jc, Jv, Tp, Tc, Tv, W, dst, k):
    """dst[k] += the exterior series src[j] (scale a, centre c) re-expanded about z = c - s
    with scale R, degrees <= L (a source degree l only feeds degrees >= l: the result is
    exact up to the truncation at L)."""
    nc = (L + 1) * (L + 1)
    va = np.empty(nc)
    vb = np.empty(nc)
    tmp = np.empty(nc)
    cm = np.empty(L + 1)
    sm = np.empty(L + 1)
    cbm = np.empty(L + 1)
    sbm = np.empty(L + 1)
    pw = np.empty(L + 1)
    rw = np.empty(L + 2)
    for t in range(nc):
        va[t] = src[j, t]
    # the pair M2L's rotation onto the shift axis (translate.py) and back below
    D = axis_frame(s0, s1, s2, L, cm, sm, cbm, sbm)
    if D > 0.0:
        to_axis(va, L, cm, sm, cbm, sbm, tmp, Jp, Jc, Jv, Tp, Tc, Tv)
    t_ = D / R
    pw[0] = 1.0
    for n in range(1, L + 1):
        pw[n] = pw[n - 1] * t_
    rw[0] = 1.0
    for n in range(1, L + 2):
        rw[n] = rw[n - 1] * (a / R)
    for m in range(L + 1):
        for n in range(m, L + 1):
            sp = 0.0
            sn = 0.0
            for l in range(m, n + 1):
                f = W[m, n, l] * pw[n - l] * rw[l + 1]
                sp += f * va[l * l + l + m]
                sn += f * va[l * l + l - m]
            vb[n * n + n + m] = sp
            if m > 0:
                vb[n * n + n - m] = sn
    if D > 0.0:
        from_axis(vb, L, cm, sm, cbm, sbm, tmp, Jp, Jc, Jv, Tp, Tc, Tv)
    for t in range(nc):
        dst[k, t] += vb[t]


@njit(parallel=True, fastmath=True, cache=True)
def cell_multipoles(centers, radii, A, L, P, z, R, perm, first, count, child0, nchild,
                    Jp, Jc, Jv, Tp, Tc, Tv, W):
    """(nc, (L+1)^2) exterior coefficients of every cell, degrees <= P (upward pass: the
    leaves in parallel, then every parent after its children)."""
    ncell = z.shape[0]
    M = np.zeros((ncell, (L + 1) * (L + 1)))
    for k in prange(ncell):
        if nchild[k] == 0:
            for t in range(first[k], first[k] + count[k]):
                j = perm[t]
                _m2m_add(A, j, radii[j], centers[j, 0] - z[k, 0], centers[j, 1] - z[k, 1],
                         centers[j, 2] - z[k, 2], R[k], P, Jp, Jc, Jv, Tp, Tc, Tv, W, M, k)
    for k in range(ncell - 1, -1, -1):
        if nchild[k] > 0:
            for c in range(child0[k], child0[k] + nchild[k]):
                _m2m_add(M, c, R[c], z[c, 0] - z[k, 0], z[c, 1] - z[k, 1], z[c, 2] - z[k, 2],
                         R[k], P, Jp, Jc, Jv, Tp, Tc, Tv, W, M, k)
    return M


@njit(cache=True)
def _sources(i, xi, ai, N, z, R, perm, first, count, child0, nchild, theta, idx, stack):
    """Sources of target i: cells accepted whole (index N + k) and single spheres."""
    n = 0
    top = 1
    stack[0] = 0
    while top > 0:
        top -= 1
        k = stack[top]
        d = np.sqrt((xi[0] - z[k, 0]) ** 2 + (xi[1] - z[k, 1]) ** 2 + (xi[2] - z[k, 2]) ** 2)
        if count[k] > 1 and R[k] + ai <= theta * d:
            idx[n] = N + k
            n += 1
        elif nchild[k] == 0:
            for t in range(first[k], first[k] + count[k]):
                j = perm[t]
                if j != i:
                    idx[n] = j
                    n += 1
        else:
            for c in range(child0[k], child0[k] + nchild[k]):
                stack[top] = c
                top += 1
    return n


@njit(parallel=True, fastmath=True, cache=True)
def m2l_local_tree(centers, radii, C, L, Lc, Q, log_tol, theta, z, R, perm, first, count, child0,
                   nchild, Jp, Jc, Jv, Tp, Tc, Tv, T, W, out, targets):
    """As :func:`.translate.m2l_local` (pcap = L; rows of ``targets``), far spheres grouped into
    cells of degree <= Lc >= L (the tables those of degree Lc)."""
    N = centers.shape[0]
    ncell = z.shape[0]
    A = translate.exterior_coefficients(C, radii, L)
    nL = (L + 1) * (L + 1)
    Ap = np.zeros((N, (Lc + 1) * (Lc + 1)))      # the spheres' series, zero beyond degree L
    for j in range(N):
        for t in range(nL):
            Ap[j, t] = A[j, t]
    # an accepted cell is seen under R/(D - a_i) < theta: degree P meets the tolerance
    P = Lc
    if theta < 1.0:
        P = min(Lc, max(1, int(np.ceil(log_tol / np.log(theta))) - 1))
    M = cell_multipoles(centers, radii, Ap, Lc, P, z, R, perm, first, count, child0, nchild,
                        Jp, Jc, Jv, Tp, Tc, Tv, W)
    S = np.concatenate((Ap, M))
    sc = np.concatenate((centers, z))
    sr = np.concatenate((radii, R))
    nt = targets.shape[0]
    for k in prange(nt):
        i = targets[translate.interleaved(k, nt)]
        idx = np.empty(N + ncell, np.int64)
        stack = np.empty(8 * ncell + 8, np.int64)
        n = _sources(i, centers[i], radii[i], N, z, R, perm, first, count, child0, nchild, theta,
                     idx, stack)
        lanes.m2l_target(i, centers[i], radii[i], sc, sr, S, idx, n, L, Lc, Q, L, N, log_tol,
                         Jp, Jc, Jv, Tp, Tc, Tv, T, out)


def cell_degree(L: int) -> int:
    """The degree of the cell multipoles for spheres of degree L: at least CELL_DEGREE."""
    return max(int(L), CELL_DEGREE)


def local_expansions(centers, radii, C, L, Q, tol, tree, out, targets) -> None:
    """out[targets] = the local coefficients (degree Q) on each target sphere of every other
    sphere's series C (degree L), far spheres through the cells of ``tree`` at truncation
    tolerance ``tol`` (:func:`m2l_local_tree` with cells of :func:`cell_degree` (L) and their
    :func:`acceptance`)."""
    Lc = cell_degree(L)
    t = tree
    m2l_local_tree(centers, radii, np.ascontiguousarray(C, float), L, Lc, Q, float(np.log(tol)),
                   acceptance(Lc, tol), t.z, t.R, t.perm, t.first, t.count, t.child0, t.nchild,
                   *translate.sparse_tables(Lc), m2m_table(Lc), out, targets)


def acceptance(L: int, tol: float) -> float:
    """theta with theta^(L+1) = tol (the evaluation's truncation tolerance), at most THETA_MAX."""
    return min(THETA_MAX, float(tol) ** (1.0 / (L + 1)))
