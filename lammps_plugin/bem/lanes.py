"""The direct sum of :func:`.translate.m2l_local`, four source spheres of a target at a time.

The rotation-based translation of :mod:`.translate` (turn the source's exterior series to the
pair's axis, translate along it, turn back; O(p^3) a pair) applied to one pair at a time is
scalar code: every J entry multiplies one coefficient.  Here a target's sources are ordered by
the degree their pair needs and taken LANES (= 4) at a time, their coefficients interleaved
(coefficient k of lane q at ``v[k * LANES + q]``), so that each J entry, each translation
coefficient T(n, l, m) and each z rotation step acts on four pairs in one vector instruction
(:func:`.rotations90.rot_j_lanes`).  A group runs to the highest degrees of its lanes: a lane
taken beyond its own p or q only adds terms of its series that are below the tolerance, so the
result agrees with the pair-by-pair sum to the truncation tolerance, not to the bit (tests/
test_bem_translate.py).  The degrees p_ij, q_ij and the angles are those of
:func:`.translate._m2l_target`, per lane.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from .rotations90 import LANES, LMAX_UNROLLED, rot_j_lanes, rot_jt_lanes
from .translate import _m2l_target, _others, exterior_coefficients, interleaved, pair_degrees

W = LANES


@njit(fastmath=True, inline="always")
def _zrot_lanes(v, lmax, cm, sm, sign):
    """f -> f o Rz(sign * alpha_q) on degrees <= lmax, lane by lane (cm, sm: cos, sin of
    m alpha_q at cm[m * W + q])."""
    for l in range(1, lmax + 1):
        c0 = l * l + l
        for m in range(1, l + 1):
            pa = (c0 + m) * W
            pb = (c0 - m) * W
            for q in range(W):
                c = cm[m * W + q]
                s = sign * sm[m * W + q]
                a = v[pa + q]
                b = v[pb + q]
                v[pa + q] = a * c + b * s
                v[pb + q] = b * c - a * s


@njit(fastmath=True, inline="always")
def _multiples_lanes(c, s, n, cm, sm):
    """cm[m * W + q], sm[m * W + q] = cos, sin of m angle_q for m <= n, from c[q], s[q]."""
    for q in range(W):
        cm[q] = 1.0
        sm[q] = 0.0
    for m in range(1, n + 1):
        for q in range(W):
            a = cm[(m - 1) * W + q]
            b = sm[(m - 1) * W + q]
            cm[m * W + q] = a * c[q] - b * s[q]
            sm[m * W + q] = b * c[q] + a * s[q]


@njit(fastmath=True, cache=True)
def _degrees(i, xi, ai, src_c, src_r, idx, nidx, L, Lc, Q, pcap, nsph, log_tol, p_out, q_out):
    """The source and target degrees of every pair (i, idx[k]): those of
    :func:`.translate._m2l_target` (source degree <= min(pcap, L) for the spheres j < nsph,
    <= Lc for the cells beyond; target <= Q)."""
    for t_ in range(nidx):
        j = idx[t_]
        d0 = xi[0] - src_c[j, 0]
        d1 = xi[1] - src_c[j, 1]
        d2 = xi[2] - src_c[j, 2]
        D = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        p, q = pair_degrees(ai, src_r[j], D, L, Q, min(pcap, L) if j < nsph else Lc, log_tol)
        p_out[t_] = p
        q_out[t_] = q


@njit(fastmath=True, cache=True)
def m2l_target_lanes(i, xi, ai, src_c, src_r, A, idx, nidx, L, Lc, Q, pcap, nsph, log_tol, T, out):
    """out[i] = local coefficients (degree <= Q, scale ai) at the target centre xi of the
    sources idx[:nidx]' exterior series A (spheres j < nsph of degree <= min(pcap, L), cells
    beyond of degree <= Lc; radius src_r), as :func:`.translate._m2l_target`; Lc, Q <= LMAX_UNROLLED."""
    ncQ = (Q + 1) * (Q + 1)
    lmax = max(Lc, Q)
    nc = (lmax + 1) * (lmax + 1)
    va = np.empty(nc * W)
    vb = np.empty(nc * W)
    tmp = np.empty(nc * W)
    cm = np.empty((lmax + 2) * W)
    sm = np.empty((lmax + 2) * W)
    cbm = np.empty((lmax + 2) * W)
    sbm = np.empty((lmax + 2) * W)
    pw = np.empty((lmax + 2) * W)
    ap = np.empty((lmax + 2) * W)
    an = np.empty((lmax + 2) * W)
    ca = np.empty(W)
    sa = np.empty(W)
    cb = np.empty(W)
    sb = np.empty(W)
    tj = np.empty(W)
    ti = np.empty(W)
    live = np.empty(W)
    sp = np.empty(W)
    sn = np.empty(W)
    acc = np.zeros(ncQ)
    pd = np.empty(nidx, np.int64)
    qd = np.empty(nidx, np.int64)
    _degrees(i, xi, ai, src_c, src_r, idx, nidx, L, Lc, Q, pcap, nsph, log_tol, pd, qd)
    order = np.argsort(-(pd * (Q + 2) + qd))        # by degree: a group's lanes alike
    for g0 in range(0, nidx, W):
        p = 0
        qg = 0
        for q in range(W):
            k = g0 + q
            live[q] = 1.0 if k < nidx else 0.0
            t_ = order[min(k, nidx - 1)]              # a spare lane repeats the last pair
            j = idx[t_]
            p = max(p, pd[t_])
            qg = max(qg, qd[t_])
            d0 = xi[0] - src_c[j, 0]
            d1 = xi[1] - src_c[j, 1]
            d2 = xi[2] - src_c[j, 2]
            rho2 = d0 * d0 + d1 * d1
            D = np.sqrt(rho2 + d2 * d2)
            rho = np.sqrt(rho2)
            if rho > 1e-300 * D:
                ca[q] = d0 / rho
                sa[q] = d1 / rho
            else:
                ca[q] = 1.0
                sa[q] = 0.0
            cb[q] = d2 / D
            sb[q] = rho / D
            tj[q] = src_r[j] / D
            ti[q] = ai / D
        # the lanes' source vectors (a lane's own degree may be below the group's p; a
        # sphere's series ends at pcap)
        for q in range(W):
            t_ = order[min(g0 + q, nidx - 1)]
            j = idx[t_]
            nj = (p + 1) * (p + 1)
            if j < nsph and min(pcap, L) < p:
                nj = (min(pcap, L) + 1) * (min(pcap, L) + 1)
            for kk in range(nj):
                va[kk * W + q] = A[j, kk]
            for kk in range(nj, (p + 1) * (p + 1)):
                va[kk * W + q] = 0.0
        mx = max(p, qg)
        _multiples_lanes(ca, sa, mx, cm, sm)
        _multiples_lanes(cb, sb, mx, cbm, sbm)
        # forward rotation: Zrot(alpha), J^T, Zrot(beta), J
        _zrot_lanes(va, p, cm, sm, 1.0)
        rot_jt_lanes(va, tmp, p)
        _zrot_lanes(va, p, cbm, sbm, 1.0)
        rot_j_lanes(va, tmp, p)
        # scale (a_j/D)^(l+1)
        for q in range(W):
            pw[q] = tj[q]
        for l in range(p + 1):
            for kk in range(l * l, (l + 1) * (l + 1)):
                for q in range(W):
                    va[kk * W + q] *= pw[q]
            for q in range(W):
                pw[q] *= tj[q]
        for q in range(W):
            pw[q] = 1.0
        for n in range(1, qg + 1):
            for q in range(W):
                pw[n * W + q] = pw[(n - 1) * W + q] * ti[q]
        # axial translation, per m (T[m, n, l] contiguous in l)
        for kk in range((qg + 1) * (qg + 1) * W):
            vb[kk] = 0.0
        for m in range(0, min(p, qg) + 1):
            for l in range(m, p + 1):
                for q in range(W):
                    ap[l * W + q] = va[(l * l + l + m) * W + q]
                    an[l * W + q] = va[(l * l + l - m) * W + q]
            for n in range(m, qg + 1):
                for q in range(W):
                    sp[q] = 0.0
                    sn[q] = 0.0
                for l in range(m, p + 1):
                    t = T[m, n, l]
                    for q in range(W):
                        sp[q] += t * ap[l * W + q]
                        sn[q] += t * an[l * W + q]
                for q in range(W):
                    vb[(n * n + n + m) * W + q] = pw[n * W + q] * sp[q]
                if m > 0:
                    for q in range(W):
                        vb[(n * n + n - m) * W + q] = pw[n * W + q] * sn[q]
        # back rotation: J^T, Zrot(-beta), J, Zrot(-alpha)
        rot_jt_lanes(vb, tmp, qg)
        _zrot_lanes(vb, qg, cbm, sbm, -1.0)
        rot_j_lanes(vb, tmp, qg)
        _zrot_lanes(vb, qg, cm, sm, -1.0)
        for kk in range((qg + 1) * (qg + 1)):
            s = 0.0
            for q in range(W):
                s += live[q] * vb[kk * W + q]
            acc[kk] += s
    for kk in range(ncQ):
        out[i, kk] = acc[kk]


@njit(fastmath=True, cache=True)
def m2l_target(i, xi, ai, src_c, src_r, A, idx, nidx, L, Lc, Q, pcap, nsph, log_tol, Jp, Jc, Jv, Tp, Tc,
               Tv, T, out):
    """:func:`.translate._m2l_target`'s sum (same arguments), four sources at a time where
    the rotations are written out to the source and target degrees; else pair by pair.
    The treecode's and the FMM's near fields and cell-to-cell translations go through here."""
    if max(Lc, Q) <= LMAX_UNROLLED:
        m2l_target_lanes(i, xi, ai, src_c, src_r, A, idx, nidx, L, Lc, Q, pcap, nsph, log_tol, T, out)
    else:
        _m2l_target(i, xi, ai, src_c, src_r, A, idx, nidx, L, Lc, Q, pcap, nsph, log_tol, Jp, Jc, Jv, Tp, Tc, Tv,
                    T, out)


@njit(parallel=True, fastmath=True, cache=True)
def m2l_local_lanes(centers, radii, C, L, Q, log_tol, T, out, targets):
    """:func:`.translate.m2l_local` (pcap = L) by :func:`m2l_target_lanes`."""
    N = centers.shape[0]
    nt = targets.shape[0]
    A = exterior_coefficients(C, radii, L)
    for k in prange(nt):
        i = targets[interleaved(k, nt)]
        m2l_target_lanes(i, centers[i], radii[i], centers, radii, A, _others(i, N), N - 1, L, L, Q, L, N, log_tol, T, out)


@njit(fastmath=True, cache=True)
def m2l_local_lanes_serial(centers, radii, C, L, Q, log_tol, T, out, targets):
    """Serial build of :func:`m2l_local_lanes`."""
    N = centers.shape[0]
    A = exterior_coefficients(C, radii, L)
    for i in targets:
        m2l_target_lanes(i, centers[i], radii[i], centers, radii, A, _others(i, N), N - 1, L, L, Q, L, N, log_tol, T, out)


def usable(Q: int) -> bool:
    """Whether the lane kernel covers target degree Q (the written-out rotations' range)."""
    return Q <= LMAX_UNROLLED
