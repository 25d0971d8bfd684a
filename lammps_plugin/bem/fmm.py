"""A fast multipole method for the far field of many spheres (O(N) per evaluation).

The octree, the spheres' exterior series and the cells' multipoles are those of
:mod:`.spheretree` (upward pass, M2M), the cells of degree L_c = ``spheretree.cell_degree(L)``
(at least 13) whatever the spheres' degree L: a cell's series has every degree, and truncated
at L = 5 it would only be accepted at theta = 0.15 (tol 1e-5), every pair near.  The cells'
local expansions are of degree Q_c = Q + L_c - L (the spheres' offset Q - L), and the last
L2L, leaf -> sphere, keeps the sphere's Q.  What this module adds is the rest of an FMM:

* a dual-tree traversal (Dehnen 2002; the partition of all (target, source) sphere pairs
  into pairs of cells): a target cell A and a source cell B interact through their
  expansions when

      R_A + R_B <= theta |z_A - z_B|,      theta = tol^(1/(L_c+1)) (<= 0.7),

  the same acceptance as a sphere's in the treecode, with the target cell in the place
  of the target sphere; otherwise the larger cell is split, and two leaves that fail it
  go to the near field;
* M2L, cell multipole -> cell local, by the rotation-based pair translation of
  :mod:`.translate` with the target cell's radius as the local scale (its degree rules
  bound the truncation on the whole target ball by the tolerance, as for two spheres);
* L2L, local of a cell -> local of a child cell and of each sphere (the downward pass),
  rotate the shift s = z_new - z_old onto z, shift axially and rotate back.  From
  R_n^m(x + t z) = sum_k t^k / k! R_(n-k)^m(x) (regular solid harmonics
  R_n^m = r^n P_n^m e^(i m phi) / (n+m)!, as in spheretree's M2M), for a local series
  p = sum_nm B_nm (|X - z_old| / rho)^n Y_nm, rho the old scale and rho' the new:

      B'_lm = sum_{n=l..Q} binom(n+|m|, l+|m|) (N_n|m| / N_l|m|) (rho'/rho)^l (t/rho)^(n-l) B_nm,

  exact for a series of degree <= Q (a shifted polynomial keeps its degree), so the
  downward pass adds no error; into a sphere the sum keeps l <= Q of the cell's n <= Q_c
  (the degrees l > Q of a polynomial of degree Q_c, dropped as the pair M2L drops them);
* the near field, as the treecode does it: for each target sphere and each near leaf,
  the leaf whole (when R_leaf + a_i <= theta |c_i - z_leaf|) or its spheres pair by pair.

Every M2L here is shared by all spheres of its target cell, so a 10^4-sphere evaluation
costs ~ N (near pairs + a few M2L per sphere) instead of the treecode's ~N log N cells.
Units as in :mod:`.translate`: densities C [C/m^2], coefficients in eps0 psi [C/m].
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from math import comb

import numpy as np
from numba import njit, prange

from . import lanes, spheretree, translate
from .partition import RowPartition
from .translate import axis_frame, from_axis, to_axis


@lru_cache(maxsize=8)
def l2l_table(Q: int) -> np.ndarray:
    """V[m, n, l] = binom(n+m, l+m) N_nm / N_lm (l <= n <= Q): the axial L2L of the docstring."""
    Nn = translate.legendre_norms(Q)          # (its sqrt 2 for m > 0 cancels in the ratio)
    V = np.zeros((Q + 1, Q + 1, Q + 1))
    for m in range(Q + 1):
        for n in range(m, Q + 1):
            for l in range(m, n + 1):
                V[m, n, l] = comb(n + m, l + m) * Nn[n, m] / Nn[l, m]
    return V


@njit(fastmath=True, cache=True)
def _l2l_add(src, k, rho, s0, s1, s2, rho_new, Q, Qd, Jp, Jc, Jv, Tp, Tc, Tv, V, dst, kd):
    """dst[kd] += the local series src[k] (degrees <= Q, scale rho, centre z) re-expanded about
    z + s with scale rho_new, degrees <= Qd <= Q (exact for Qd = Q; V = l2l_table(Q))."""
    nc = (Q + 1) * (Q + 1)
    ncd = (Qd + 1) * (Qd + 1)
    va = np.empty(nc)
    vb = np.empty(ncd)
    tmp = np.empty(nc)
    cm = np.empty(Q + 1)
    sm = np.empty(Q + 1)
    cbm = np.empty(Q + 1)
    sbm = np.empty(Q + 1)
    pt = np.empty(Q + 1)
    pr = np.empty(Q + 1)
    for t in range(nc):
        va[t] = src[k, t]
    D = axis_frame(s0, s1, s2, Q, cm, sm, cbm, sbm)
    if D > 0.0:
        to_axis(va, Q, cm, sm, cbm, sbm, tmp, Jp, Jc, Jv, Tp, Tc, Tv)
    pt[0] = 1.0
    pr[0] = 1.0
    for n in range(1, Q + 1):
        pt[n] = pt[n - 1] * (D / rho)
        pr[n] = pr[n - 1] * (rho_new / rho)
    for m in range(Qd + 1):
        for l in range(m, Qd + 1):
            sp = 0.0
            sn = 0.0
            for n in range(l, Q + 1):
                f = V[m, n, l] * pt[n - l]
                sp += f * va[n * n + n + m]
                sn += f * va[n * n + n - m]
            vb[l * l + l + m] = pr[l] * sp
            if m > 0:
                vb[l * l + l - m] = pr[l] * sn
    if D > 0.0:
        from_axis(vb, Qd, cm, sm, cbm, sbm, tmp, Jp, Jc, Jv, Tp, Tc, Tv)
    for t in range(ncd):
        dst[kd, t] += vb[t]


@njit(cache=True)
def _dual_traversal(z, R, child0, nchild, theta):
    """(target, source) cell pairs: M2L pairs and near (leaf, leaf) pairs, as arrays."""
    sa = [0]
    sb = [0]
    ma = [0]
    mb = [0]
    na = [0]
    nb = [0]
    ma.pop()
    mb.pop()
    na.pop()
    nb.pop()
    while len(sa) > 0:
        A = sa.pop()
        B = sb.pop()
        leafA = nchild[A] == 0
        leafB = nchild[B] == 0
        if A == B:
            if leafA:
                na.append(A)
                nb.append(A)
            else:
                for c1 in range(child0[A], child0[A] + nchild[A]):
                    for c2 in range(child0[A], child0[A] + nchild[A]):
                        sa.append(c1)
                        sb.append(c2)
            continue
        d = np.sqrt((z[A, 0] - z[B, 0]) ** 2 + (z[A, 1] - z[B, 1]) ** 2 + (z[A, 2] - z[B, 2]) ** 2)
        if R[A] + R[B] <= theta * d:
            ma.append(A)
            mb.append(B)
        elif leafA and leafB:
            na.append(A)
            nb.append(B)
        elif leafB or (not leafA and R[A] >= R[B]):
            for c in range(child0[A], child0[A] + nchild[A]):
                sa.append(c)
                sb.append(B)
        else:
            for c in range(child0[B], child0[B] + nchild[B]):
                sa.append(A)
                sb.append(c)
    return (np.array(ma, np.int64), np.array(mb, np.int64),
            np.array(na, np.int64), np.array(nb, np.int64))


def _csr(targets, sources, n):
    order = np.argsort(targets, kind="stable")
    ptr = np.zeros(n + 1, np.int64)
    np.add.at(ptr, targets + 1, 1)
    return np.cumsum(ptr), np.ascontiguousarray(sources[order])


@dataclass
class InteractionLists:
    """CSR lists over cells: ``m2l_src[m2l_ptr[A]:m2l_ptr[A+1]]`` the cells whose multipoles
    enter cell A's local expansion, ``near_src[near_ptr[A]:...]`` the leaves in a leaf A's
    near field (A itself included); ``levels`` the first cell of each tree depth (cells are
    in breadth-first order) and ``leaf_of`` each sphere's leaf."""

    m2l_ptr: np.ndarray
    m2l_src: np.ndarray
    near_ptr: np.ndarray
    near_src: np.ndarray
    levels: np.ndarray
    leaf_of: np.ndarray
    near_max: int
    theta: float


def interaction_lists(tree: spheretree.SphereTree, theta: float) -> InteractionLists:
    """The dual-tree traversal of ``tree`` at acceptance ``theta`` (see the module docstring)."""
    ncell = len(tree.z)
    ma, mb, na, nb = _dual_traversal(tree.z, tree.R, tree.child0, tree.nchild, float(theta))
    m2l_ptr, m2l_src = _csr(ma, mb, ncell)
    near_ptr, near_src = _csr(na, nb, ncell)
    depth = np.zeros(ncell, np.int64)
    for k in range(ncell):
        c0, nc = tree.child0[k], tree.nchild[k]
        depth[c0:c0 + nc] = depth[k] + 1
    levels = np.searchsorted(depth, np.arange(depth.max() + 2))
    leaf_of = np.empty(len(tree.perm), np.int64)
    for k in np.flatnonzero(tree.nchild == 0):
        leaf_of[tree.perm[tree.first[k]:tree.first[k] + tree.count[k]]] = k
    near_count = np.zeros(ncell, np.int64)
    np.add.at(near_count, na, tree.count[nb])
    return InteractionLists(m2l_ptr, m2l_src, near_ptr, near_src, levels, leaf_of,
                            int(near_count.max()) + 1, float(theta))


@njit(parallel=True, fastmath=True, cache=True)
def _m2l_cells(sc, sr, S, N, z, R, m2l_ptr, m2l_src, Lc, Qc, log_tol, Jp, Jc, Jv, Tp, Tc, Tv, T, Loc, cells):
    """Loc[k] (degree Qc) = the M2L of every cell of k's list (degree Lc), for k in ``cells``."""
    for t_ in prange(cells.shape[0]):
        k = cells[t_]
        a, b = m2l_ptr[k], m2l_ptr[k + 1]
        idx = np.empty(max(b - a, 1), np.int64)
        for t in range(a, b):
            idx[t - a] = N + m2l_src[t]
        lanes.m2l_target(k, z[k], R[k], sc, sr, S, idx, b - a, Lc, Lc, Qc, Lc, N, log_tol,
                         Jp, Jc, Jv, Tp, Tc, Tv, T, Loc)


@njit(parallel=True, fastmath=True, cache=True)
def _downward(Loc, z, R, child0, nchild, levels, Q, Jp, Jc, Jv, Tp, Tc, Tv, V):
    for d in range(len(levels) - 2):
        for k in prange(levels[d], levels[d + 1]):
            for c in range(child0[k], child0[k] + nchild[k]):
                _l2l_add(Loc, k, R[k], z[c, 0] - z[k, 0], z[c, 1] - z[k, 1], z[c, 2] - z[k, 2],
                         R[c], Q, Q, Jp, Jc, Jv, Tp, Tc, Tv, V, Loc, c)


@njit(parallel=True, fastmath=True, cache=True)
def _targets(centers, radii, sc, sr, S, N, z, R, perm, first, count, near_ptr, near_src, leaf_of,
             near_max, Loc, L, Lc, Q, Qc, pcap, log_tol, theta, Jp, Jc, Jv, Tp, Tc, Tv, T, V, out, targets):
    """out[i] (degree Q) for i in ``targets``: the near field (leaves whole or sphere by
    sphere) plus the leaf's local expansion Loc[leaf] (degree Qc) shifted onto the sphere."""
    nt = targets.shape[0]
    for k in prange(nt):
        i = targets[translate.interleaved(k, nt)]
        A = leaf_of[i]
        xi = centers[i]
        ai = radii[i]
        idx = np.empty(near_max, np.int64)
        n = 0
        for t in range(near_ptr[A], near_ptr[A + 1]):
            B = near_src[t]
            d = np.sqrt((xi[0] - z[B, 0]) ** 2 + (xi[1] - z[B, 1]) ** 2 + (xi[2] - z[B, 2]) ** 2)
            if B != A and count[B] > 1 and R[B] + ai <= theta * d:
                idx[n] = N + B
                n += 1
            else:
                for u in range(first[B], first[B] + count[B]):
                    j = perm[u]
                    if j != i:
                        idx[n] = j
                        n += 1
        lanes.m2l_target(i, xi, ai, sc, sr, S, idx, n, L, Lc, Q, pcap, N, log_tol,
                         Jp, Jc, Jv, Tp, Tc, Tv, T, out)
        _l2l_add(Loc, A, R[A], xi[0] - z[A, 0], xi[1] - z[A, 1], xi[2] - z[A, 2], ai, Qc, Q,
                 Jp, Jc, Jv, Tp, Tc, Tv, V, out, i)


def list_tolerance(tol: float) -> float:
    """The tolerance the interaction lists are built for: ``tol`` rounded down to a quarter
    decade, so that the few lists a solve needs are built once each (stricter, never looser)."""
    return float(10.0 ** (np.floor(4.0 * np.log10(tol)) / 4.0))


def list_acceptance(L: int, tol: float) -> float:
    """The acceptance theta of the interaction lists for spheres of degree L at tolerance tol:
    that of the cells' degree (:func:`.spheretree.cell_degree`) at :func:`list_tolerance`."""
    return spheretree.acceptance(spheretree.cell_degree(L), list_tolerance(tol))


def m2l_local_fmm(centers, radii, C, L, Q, tol, tree: spheretree.SphereTree,
                  lists: InteractionLists | None = None, out=None, pcap=None, part=None, n_targets=None):
    """Local coefficients B (N, (Q+1)^2) of the potential of all other spheres on each S_i
    (as :func:`.translate.m2l_local`, pcap = L), by the FMM over ``tree``; truncation
    tolerance ``tol`` (relative, per interaction, as the pair translations').  ``lists``:
    built for ``list_acceptance(L, tol)`` or any smaller theta (by :func:`interaction_lists`);
    ``pcap``: the spheres' own degree in the near field (0 for monopoles; default L); ``part``:
    a :class:`.partition.RowPartition` (MPI: this rank's cells and spheres, then allgathered);
    ``n_targets``: only the first n_targets spheres are targets (the rest sources only, e.g. wall
    images; default all), the rows of ``out`` returned."""
    N = len(centers)
    nt = N if n_targets is None else int(n_targets)
    pcap = L if pcap is None else int(pcap)
    if lists is None:
        lists = interaction_lists(tree, list_acceptance(L, tol))
    theta = lists.theta
    log_tol = float(np.log(tol))
    Lc = spheretree.cell_degree(L)
    Qc = Q + Lc - L
    tabs = translate.sparse_tables(Lc)    # (the rotations up to degree Lc + 1 >= Qc)
    Jp, Jc, Jv, Tp, Tc, Tv, T = tabs
    A = translate.exterior_coefficients(np.ascontiguousarray(C, float), radii, L)
    Ap = np.zeros((N, (Lc + 1) ** 2))    # the spheres' series, zero beyond degree L
    Ap[:, :A.shape[1]] = A
    P = Lc if theta >= 1.0 else min(Lc, max(1, int(np.ceil(log_tol / np.log(theta))) - 1))
    M = spheretree.cell_multipoles(centers, radii, Ap, Lc, P, tree.z, tree.R, tree.perm, tree.first,
                                   tree.count, tree.child0, tree.nchild, Jp, Jc, Jv, Tp, Tc, Tv,
                                   spheretree.m2m_table(Lc))
    S = np.concatenate((Ap, M))
    sc = np.concatenate((centers, tree.z))
    sr = np.concatenate((radii, tree.R))
    Loc = np.empty((len(tree.z), (Qc + 1) ** 2))
    part = part if part is not None else RowPartition()
    _m2l_cells(sc, sr, S, N, tree.z, tree.R, lists.m2l_ptr, lists.m2l_src, Lc, Qc, log_tol,
               Jp, Jc, Jv, Tp, Tc, Tv, T, Loc, part.mine(len(tree.z)))
    part.gather(Loc)
    V = l2l_table(Qc)
    _downward(Loc, tree.z, tree.R, tree.child0, tree.nchild, lists.levels, Qc, *tabs[:6], V)
    if out is None:
        out = np.empty((N, (Q + 1) ** 2))
    _targets(centers, radii, sc, sr, S, N, tree.z, tree.R, tree.perm, tree.first, tree.count,
             lists.near_ptr, lists.near_src, lists.leaf_of, lists.near_max, Loc, L, Lc, Q, Qc, pcap,
             log_tol, theta, Jp, Jc, Jv, Tp, Tc, Tv, T, V, out, part.mine(nt))
    return part.gather(out[:nt])
