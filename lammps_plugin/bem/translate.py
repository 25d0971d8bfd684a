"""Rotation-based multipole-to-local translation between spheres (O(p^3) per pair).

For each ordered pair (target i, source j), d = c_i - c_j = D dhat:

1. the exterior potential of sphere j, p_j = sum_lm A_lm (a_j/|X|)^(l+1) Y_lm(Xhat)
   with A_lm = a_j c_lm / (2l+1) (eps0 psi, real orthonormal Y_lm), is rotated to
   the frame in which dhat is the z axis (Wigner rotation of each degree block:
   R = Rz(alpha) Ry(beta), Ry(beta) = P^-1 Rz(beta) P with P a fixed 90-degree
   rotation whose real-basis matrices J are tabulated once, exactly, and applied as
   straight-line code up to degree 14, :mod:`.rotations90`, as CSR products above);
2. the axial translation maps it, per m, to the local expansion on S_i,

       p_j(c_i + r') = sum_nm B_nm (r'/a_i)^n Y_nm(r'hat),
       B_nm = sum_l T(n,l,|m|) (a_j/D)^(l+1) (a_i/D)^n A_lm,
       T(n,l,m) = (-1)^(n+m) (n+l)! / ((l-m)! (n+m)!) N_lm / N_nm,
       N_lm = sqrt((2l+1)/(4 pi) (l-m)!/(l+m)!);

3. and rotated back.  Degrees: source p_ij and target q_ij from the worst-case
   multipole/local convergence ratios a_j/(D - a_i), a_i/(D - a_j) and the field
   tolerance (for contacts both equal L).  Unlike a sampled (discrete) M2L this is the
   exact Galerkin projection of the truncated series (no aliasing at near-contact).

From the local coefficients B (degree L+1) the solver gets the matvec,
Pi_lm[eps0 E.n] = -(l/a_i) B_lm, the field at the nodes (eps0 E = -grad p, via the
fixed solid-harmonic gradient matrices, exact for degree <= L) and the potential
at the centre, B_00 Y_00 (energy, Eq. D1).
"""
from __future__ import annotations

from functools import lru_cache
from math import lgamma

import numpy as np
from numba import njit, prange

from .mesh import real_sph_harm, sphere_grid
from .rotations90 import LMAX_UNROLLED, rot_j, rot_jt


def _rot_op_blocks(L, M):
    """Per-degree real-basis matrices of f -> f o M (M a 3x3 rotation), packed."""
    g = sphere_grid(L)
    x = g.nodes @ M.T
    th = np.arccos(np.clip(x[:, 2], -1, 1))
    ph = np.arctan2(x[:, 1], x[:, 0])
    Yr = real_sph_harm(L, th, ph)            # Y_k(M u) at nodes
    full = g.proj @ Yr                      # full[new, k]
    blocks = []
    for l in range(L + 1):
        s = slice(l * l, (l + 1) * (l + 1))
        blocks.append(full[s, s].copy())
    return blocks


@lru_cache(maxsize=8)
def tables(L):
    """(J packed, J offsets, T table (L+2, L+1, L+2), Gx, Gy, Gz) for degree L (+1 target)."""
    Q = L + 1
    P = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])   # Rx(90): y -> z
    Jb = _rot_op_blocks(Q, P)
    off = np.zeros(Q + 2, np.int64)
    for l in range(Q + 1):
        off[l + 1] = off[l] + (2 * l + 1) ** 2
    J = np.concatenate([b.ravel() for b in Jb])
    T = np.zeros((Q + 1, L + 1, Q + 1))
    for n in range(Q + 1):
        for l in range(L + 1):
            for m in range(min(n, l) + 1):
                lnl = 0.5 * (np.log((2 * l + 1) / (4 * np.pi)) + lgamma(l - m + 1) - lgamma(l + m + 1))
                lnn = 0.5 * (np.log((2 * n + 1) / (4 * np.pi)) + lgamma(n - m + 1) - lgamma(n + m + 1))
                T[n, l, m] = (-1.0) ** (n + m) * np.exp(
                    lgamma(n + l + 1) - lgamma(l - m + 1) - lgamma(n + m + 1) + lnl - lnn)
    G = _gradient_matrices(L)
    return J, off, T, G


def _csr(blocks):
    """Packed CSR (row pointers over all rows of all blocks, absolute column, value)."""
    ptr = [0]
    col = []
    val = []
    for l, b in enumerate(blocks):
        base = l * l
        for r in range(b.shape[0]):
            nz = np.flatnonzero(np.abs(b[r]) > 1e-15)
            col.extend(base + nz)
            val.extend(b[r, nz])
            ptr.append(len(col))
    return np.array(ptr, np.int64), np.array(col, np.int64), np.array(val, float)


@lru_cache(maxsize=8)
def sparse_tables(L):
    """(Jp, Jc, Jv, Tp, Tc, Tv, T): CSR of J and J^T (75 % zeros) and the axial table."""
    Q = L + 1
    J, off, T, _ = tables(L)
    blocks = [J[off[l]:off[l + 1]].reshape(2 * l + 1, 2 * l + 1) for l in range(Q + 1)]
    Jp, Jc, Jv = _csr(blocks)
    Tp, Tc, Tv = _csr([b.T.copy() for b in blocks])
    T2 = np.ascontiguousarray(T.transpose(2, 0, 1))      # T2[m, n, l]
    return Jp, Jc, Jv, Tp, Tc, Tv, T2


@lru_cache(maxsize=8)
def angular_matrices(L):
    """Lam (3, (L+1)^2, (L+1)^2): coefficients of (u x grad) f for f = sum B_lm Y_lm(u).

    Lam_z = d/dphi (within each degree); x and y by exact rotations (as the gradient).
    """
    n = (L + 1) ** 2
    Lz = np.zeros((n, n))
    for l in range(1, L + 1):
        c0 = l * l + l
        for m in range(1, l + 1):
            Lz[c0 + m, c0 - m] = m
            Lz[c0 - m, c0 + m] = -m

    def full_op(M):
        out = np.zeros((n, n))
        for l, bl in enumerate(_rot_op_blocks(L, M)):
            out[l * l:(l + 1) ** 2, l * l:(l + 1) ** 2] = bl
        return out

    Sx = np.array([[0, 0, -1.0], [0, 1.0, 0], [1.0, 0, 0]])
    Sy = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    Lam = np.stack([full_op(Sx) @ Lz @ full_op(Sx.T), full_op(Sy) @ Lz @ full_op(Sy.T), Lz])
    Lam[np.abs(Lam) < 1e-13] = 0.0
    return np.ascontiguousarray(Lam)


def _gradient_matrices(L):
    """G (3, (L+1)^2, (L+2)^2): coefficients of a d_c f for f = sum B_nm (r/a)^n Y_nm, n <= L+1.

    d_z (r^n Y_nm) = sqrt((2n+1)/(2n-1) (n-m)(n+m)) r^(n-1) Y_{n-1,m}; x and y by
    rotating the axis to z (exact real-basis rotation matrices).
    """
    Q = L + 1
    nL, nQ = (L + 1) ** 2, (Q + 1) ** 2
    Gz = np.zeros((nL, nQ))
    for n in range(1, Q + 1):
        for m in range(-(n - 1), n):
            am = abs(m)
            Gz[(n - 1) ** 2 + n - 1 + m, n * n + n + m] = np.sqrt(
                (2 * n + 1) / (2 * n - 1) * (n - am) * (n + am))

    def full_op(M, deg):
        b = _rot_op_blocks(deg, M)
        out = np.zeros(((deg + 1) ** 2,) * 2)
        for l, bl in enumerate(b):
            out[l * l:(l + 1) ** 2, l * l:(l + 1) ** 2] = bl
        return out

    def axis_deriv(S):
        # d_c f = (d_z g) o S with g = f o S^-1, S chat = z
        A = full_op(S.T, Q)          # f -> f o S^-1
        B = full_op(S, L)            # h -> h o S
        return B @ Gz @ A

    Sx = np.array([[0, 0, -1.0], [0, 1.0, 0], [1.0, 0, 0]])   # Ry(-90): x -> z
    Sy = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])   # Rx(90):  y -> z
    G = np.stack([axis_deriv(Sx), axis_deriv(Sy), Gz])
    G[np.abs(G) < 1e-13] = 0.0
    return np.ascontiguousarray(G)


@njit(fastmath=True, inline="always")
def _zrot(v, lmax, cm, sm, sign):
    """f -> f o Rz(sign*alpha) on degrees <= lmax (cm, sm = cos, sin of m alpha)."""
    for l in range(1, lmax + 1):
        c0 = l * l + l
        for m in range(1, l + 1):
            c = cm[m]
            s = sign * sm[m]
            a = v[c0 + m]
            b = v[c0 - m]
            v[c0 + m] = a * c + b * s
            v[c0 - m] = b * c - a * s


@njit(fastmath=True, inline="always")
def _multiples(c, s, n, cm, sm):
    """cm[m], sm[m] = cos, sin of m * angle for m <= n, from c, s of the angle."""
    cm[0] = 1.0
    sm[0] = 0.0
    for m in range(1, n + 1):
        cm[m] = cm[m - 1] * c - sm[m - 1] * s
        sm[m] = sm[m - 1] * c + cm[m - 1] * s


@njit(fastmath=True, inline="always")
def axis_frame(s0, s1, s2, n, cm, sm, cbm, sbm):
    """|s|, and the multiples cos/sin(m alpha), cos/sin(m beta) (m <= n) of the angles of
    s = |s| (sin b cos a, sin b sin a, cos b): the frame rotation of :func:`to_axis`."""
    rho2 = s0 * s0 + s1 * s1
    D = np.sqrt(rho2 + s2 * s2)
    if D > 0.0:
        rho = np.sqrt(rho2)
        if rho > 1e-300 * D:
            _multiples(s0 / rho, s1 / rho, n, cm, sm)
        else:
            _multiples(1.0, 0.0, n, cm, sm)
        _multiples(s2 / D, rho / D, n, cbm, sbm)
    return D


@njit(fastmath=True, inline="always")
def to_axis(v, n, cm, sm, cbm, sbm, tmp, Jp, Jc, Jv, Tp, Tc, Tv):
    """Coefficients (degrees <= n) in the frame whose z axis is s (:func:`axis_frame`)."""
    _zrot(v, n, cm, sm, 1.0)
    _rot_jt(v, tmp, n, Tp, Tc, Tv)
    _zrot(v, n, cbm, sbm, 1.0)
    _rot_j(v, tmp, n, Jp, Jc, Jv)


@njit(fastmath=True, inline="always")
def from_axis(v, n, cm, sm, cbm, sbm, tmp, Jp, Jc, Jv, Tp, Tc, Tv):
    """The inverse of :func:`to_axis`."""
    _rot_jt(v, tmp, n, Tp, Tc, Tv)
    _zrot(v, n, cbm, sbm, -1.0)
    _rot_j(v, tmp, n, Jp, Jc, Jv)
    _zrot(v, n, cm, sm, -1.0)


@njit(inline="always")
def interleaved(k, N):
    """k-th target in the order 0, ceil(N/2), 1, ceil(N/2) + 1, ... (a permutation of 0..N-1):
    the agglomerates' inner spheres, with the costly near pairs, come first in index order
    and would otherwise all land in the first thread's contiguous share of a prange."""
    return (k % 2) * ((N + 1) // 2) + k // 2


@njit(fastmath=True, inline="always")
def _srot(v, tmp, lmax, ptr, col, val):
    """v <- M v on degrees 1..lmax, M block-diagonal in CSR (rows = coefficient index)."""
    n = (lmax + 1) * (lmax + 1)
    for k in range(1, n):
        tmp[k] = v[k]
    for r in range(1, n):
        s = 0.0
        for t in range(ptr[r], ptr[r + 1]):
            s += val[t] * tmp[col[t]]
        v[r] = s


@njit(fastmath=True, inline="always")
def _rot_j(v, tmp, lmax, Jp, Jc, Jv):
    """v <- J v on degrees 1..lmax: written out (:mod:`.rotations90`) up to its degree, else
    the CSR product :func:`_srot`."""
    if lmax <= LMAX_UNROLLED:
        rot_j(v, tmp, lmax)
    else:
        _srot(v, tmp, lmax, Jp, Jc, Jv)


@njit(fastmath=True, inline="always")
def _rot_jt(v, tmp, lmax, Tp, Tc, Tv):
    """v <- J^T v on degrees 1..lmax (:func:`_rot_j`)."""
    if lmax <= LMAX_UNROLLED:
        rot_jt(v, tmp, lmax)
    else:
        _srot(v, tmp, lmax, Tp, Tc, Tv)


@njit(fastmath=True, inline="always")
def pair_degrees(ai, aj, D, L, Q, cap, log_tol):
    """(p, q): the source degree (<= cap, the source's own: a sphere's <= L, a cell's) and the
    target degree (<= Q; L the spheres' degree, Q = L or L + 1) of a pair of radii ai (target),
    aj (source) whose centres are D apart, from the convergence ratios aj/(D - ai) and
    ai/(D - aj) and the truncation tolerance exp(log_tol)."""
    p = cap
    rp = aj / (D - ai)
    if rp < 1.0:
        need = int(np.ceil(log_tol / np.log(rp))) - 1
        if need < p:
            p = max(need, 0 if cap == 0 else 1)
    q = Q
    rq = ai / (D - aj)
    if rq < 1.0:
        need = int(np.ceil(log_tol / np.log(rq))) - 2 + (Q - L)
        if need < q:
            q = max(need, 1)
    return p, q


@njit(fastmath=True, cache=True)
def _m2l_target(i, xi, ai, src_c, src_r, A, idx, nidx, L, Lc, Q, pcap, nsph, log_tol, Jp, Jc, Jv,
                Tp, Tc, Tv, T, out):
    """out[i] = local coefficients (degree <= Q, scale ai) at the target centre xi of the
    exterior series sum_lm A[j, lm] (src_r[j]/|X|)^(l+1) Y_lm about src_c[j], j in idx[:nidx]
    (source degree <= min(pcap, L) for the spheres j < nsph, <= Lc for the cells beyond)."""
    ncQ = (Q + 1) * (Q + 1)
    lmax = max(Lc, Q)
    nc = (lmax + 1) * (lmax + 1)
    va = np.empty(nc)
    vb = np.empty(nc)
    tmp = np.empty(nc)
    cm = np.empty(lmax + 2)
    sm = np.empty(lmax + 2)
    pw = np.empty(lmax + 2)
    cbm = np.empty(lmax + 2)
    ap = np.empty(lmax + 2)
    an = np.empty(lmax + 2)
    sbm = np.empty(lmax + 2)
    acc = np.zeros(ncQ)
    for t_ in range(nidx):
        j = idx[t_]
        aj = src_r[j]
        d0 = xi[0] - src_c[j, 0]
        d1 = xi[1] - src_c[j, 1]
        d2 = xi[2] - src_c[j, 2]
        rho2 = d0 * d0 + d1 * d1
        D = np.sqrt(rho2 + d2 * d2)
        p, q = pair_degrees(ai, aj, D, L, Q, min(pcap, L) if j < nsph else Lc, log_tol)
        mx = max(p, q)
        # angles: dhat = (sin b cos a, sin b sin a, cos b)
        rho = np.sqrt(rho2)
        if rho > 1e-300 * D:
            ca = d0 / rho
            sa = d1 / rho
        else:
            ca = 1.0
            sa = 0.0
        cb = d2 / D
        sb = rho / D
        # cos/sin(m alpha)
        cm[0] = 1.0
        sm[0] = 0.0
        for m in range(1, mx + 1):
            cm[m] = cm[m - 1] * ca - sm[m - 1] * sa
            sm[m] = sm[m - 1] * ca + cm[m - 1] * sa
        # source vector
        for k in range((p + 1) * (p + 1)):
            va[k] = A[j, k]
        # forward rotation: Zrot(alpha), J^T, Zrot(beta), J
        _zrot(va, p, cm, sm, 1.0)
        _rot_jt(va, tmp, p, Tp, Tc, Tv)
        cbm[0] = 1.0
        sbm[0] = 0.0
        for m in range(1, mx + 1):
            cbm[m] = cbm[m - 1] * cb - sbm[m - 1] * sb
            sbm[m] = sbm[m - 1] * cb + cbm[m - 1] * sb
        _zrot(va, p, cbm, sbm, 1.0)
        _rot_j(va, tmp, p, Jp, Jc, Jv)
        # scale (a_j/D)^(l+1)
        tj = aj / D
        s = tj
        for l in range(p + 1):
            for k in range(l * l, (l + 1) * (l + 1)):
                va[k] *= s
            s *= tj
        ti = ai / D
        pw[0] = 1.0
        for n in range(1, q + 1):
            pw[n] = pw[n - 1] * ti
        # axial translation, per m (T[m, n, l] contiguous in l)
        for k in range((q + 1) * (q + 1)):
            vb[k] = 0.0
        for m in range(0, min(p, q) + 1):
            for l in range(m, p + 1):
                ap[l] = va[l * l + l + m]
                an[l] = va[l * l + l - m]
            for n in range(m, q + 1):
                sp = 0.0
                sn = 0.0
                for l in range(m, p + 1):
                    t = T[m, n, l]
                    sp += t * ap[l]
                    sn += t * an[l]
                vb[n * n + n + m] = pw[n] * sp
                if m > 0:
                    vb[n * n + n - m] = pw[n] * sn
        # back rotation: J^T, Zrot(-beta), J, Zrot(-alpha)
        _rot_jt(vb, tmp, q, Tp, Tc, Tv)
        _zrot(vb, q, cbm, sbm, -1.0)
        _rot_j(vb, tmp, q, Jp, Jc, Jv)
        _zrot(vb, q, cm, sm, -1.0)
        for k in range((q + 1) * (q + 1)):
            acc[k] += vb[k]
    for k in range(ncQ):
        out[i, k] = acc[k]


@njit(parallel=True, fastmath=True, cache=True)
def m2l_local(centers, radii, C, L, Q, pcap, log_tol, Jp, Jc, Jv, Tp, Tc, Tv, T, out, targets):
    """Local coefficients B (N, (Q+1)^2) of the potential of all other spheres on each S_i,
    written for the spheres i in ``targets`` (all of them: np.arange(N); a rank's share
    under MPI).

    C (N, (L+1)^2) density coefficients (real Y_lm) [C/m^2]; out in eps0 psi [C/m].
    Source degree p_ij <= min(L, pcap), target degree q_ij <= Q (Q = L or L + 1).
    """
    N = centers.shape[0]
    nt = targets.shape[0]
    A = exterior_coefficients(C, radii, L)
    for k in prange(nt):
        i = targets[interleaved(k, nt)]
        idx = _others(i, N)
        _m2l_target(i, centers[i], radii[i], centers, radii, A, idx, N - 1, L, L, Q, pcap, N, log_tol,
                    Jp, Jc, Jv, Tp, Tc, Tv, T, out)


@njit(fastmath=True, cache=True)
def m2l_local_serial(centers, radii, C, L, Q, pcap, log_tol, Jp, Jc, Jv, Tp, Tc, Tv, T, out, targets):
    """Serial build of :func:`m2l_local` (few spheres: no parallel start-up)."""
    N = centers.shape[0]
    A = exterior_coefficients(C, radii, L)
    for i in targets:
        idx = _others(i, N)
        _m2l_target(i, centers[i], radii[i], centers, radii, A, idx, N - 1, L, L, Q, pcap, N, log_tol,
                    Jp, Jc, Jv, Tp, Tc, Tv, T, out)


@njit(cache=True)
def _others(i, N):
    """All sphere indices but i."""
    idx = np.empty(max(N - 1, 1), np.int64)
    k = 0
    for j in range(N):
        if j != i:
            idx[k] = j
            k += 1
    return idx


@njit(fastmath=True, cache=True)
def exterior_coefficients(C, radii, L):
    """A_jlm = a_j C_jlm / (2l+1): sphere j's exterior potential sum A (a_j/|X|)^(l+1) Y_lm
    (eps0 psi [C/m]) of its density C_j (real Y_lm, C/m^2)."""
    A = np.empty((C.shape[0], (L + 1) * (L + 1)))
    for j in range(C.shape[0]):
        for l in range(L + 1):
            f = radii[j] / (2 * l + 1)
            for k in range(l * l, (l + 1) * (l + 1)):
                A[j, k] = f * C[j, k]
    return A


@lru_cache(maxsize=8)
def legendre_norms(Q):
    """N_lm = sqrt((2l+1)/(4 pi) (l-m)!/(l+m)!) (times sqrt 2 for m > 0), (Q+1, Q+1)."""
    Nn = np.zeros((Q + 1, Q + 1))
    for l in range(Q + 1):
        for m in range(l + 1):
            Nn[l, m] = np.sqrt((2 * l + 1) / (4 * np.pi) * np.exp(lgamma(l - m + 1) - lgamma(l + m + 1)))
            if m:
                Nn[l, m] *= np.sqrt(2.0)
    return Nn


@njit(fastmath=True, cache=True)
def _monopole_target(i, centers, radii, A0, Q, log_tol, Nn, out):
    N = centers.shape[0]
    ncQ = (Q + 1) * (Q + 1)
    y00 = 0.5 / np.sqrt(np.pi)
    acc = np.zeros(ncQ)
    P = np.empty((Q + 1, Q + 1))
    cm = np.empty(Q + 1)
    sm = np.empty(Q + 1)
    ai = radii[i]
    for j in range(N):
        if j == i:
            continue
        v0 = centers[j, 0] - centers[i, 0]
        v1 = centers[j, 1] - centers[i, 1]
        v2 = centers[j, 2] - centers[i, 2]
        D = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        q = Q
        need = int(np.ceil(log_tol / np.log(ai / D))) - 1
        if need < q:
            q = max(need, 1)
        x = v2 / D
        rho = np.sqrt(v0 * v0 + v1 * v1)
        st = rho / D
        if rho > 1e-14 * D:
            ca = v0 / rho
            sa = v1 / rho
        else:
            ca = 1.0
            sa = 0.0
        cm[0] = 1.0
        sm[0] = 0.0
        for m in range(1, q + 1):
            cm[m] = cm[m - 1] * ca - sm[m - 1] * sa
            sm[m] = sm[m - 1] * ca + cm[m - 1] * sa
        # associated Legendre without Condon-Shortley phase
        P[0, 0] = 1.0
        for m in range(1, q + 1):
            P[m, m] = P[m - 1, m - 1] * (2 * m - 1) * st
        for m in range(0, q):
            P[m + 1, m] = (2 * m + 1) * x * P[m, m]
        for m in range(0, q + 1):
            for l in range(m + 2, q + 1):
                P[l, m] = ((2 * l - 1) * x * P[l - 1, m] - (l + m - 1) * P[l - 2, m]) / (l - m)
        f = A0[j] * y00 * radii[j] / D
        t = ai / D
        s = 1.0
        for n in range(q + 1):
            g = f * s * 4.0 * np.pi / (2 * n + 1)
            c0 = n * n + n
            acc[c0] += g * Nn[n, 0] * P[n, 0]
            for m in range(1, n + 1):
                w = g * Nn[n, m] * P[n, m]
                acc[c0 + m] += w * cm[m]
                acc[c0 - m] += w * sm[m]
            s *= t
    for k in range(ncQ):
        out[i, k] = acc[k]


@njit(parallel=True, fastmath=True, cache=True)
def monopole_local(centers, radii, A0, Q, log_tol, Nn, out, targets):
    """Local coefficients (N, (Q+1)^2) of the monopole potentials A0_j (a_j/|X|) Y_00 of all
    other spheres (the right-hand side of Eq. 10): by the addition theorem

        B_nm = A0_j Y_00 a_j a_i^n / D^(n+1) 4 pi/(2n+1) Y_nm(-dhat),   d = c_i - c_j,

    truncated at the smallest n with (a_i/D)^(n+1) <= tol (O(q^2) per pair); rows of ``targets``."""
    for k in prange(targets.shape[0]):
        _monopole_target(targets[k], centers, radii, A0, Q, log_tol, Nn, out)


@njit(fastmath=True, cache=True)
def monopole_local_serial(centers, radii, A0, Q, log_tol, Nn, out, targets):
    """Serial build of :func:`monopole_local` (few spheres: no parallel start-up)."""
    for i in targets:
        _monopole_target(i, centers, radii, A0, Q, log_tol, Nn, out)


@njit(fastmath=True, cache=True)
def rotate_coefficients(C, R, L, Jp, Jc, Jv, Tp, Tc, Tv, out):
    """Coefficients of the rotated densities: out_i(u) = C_i(R_i^T u), i.e. sphere i's
    density carried along by the rotation R_i (N, 3, 3); C, out (N, (L+1)^2), real Y_lm.

    R_i^T = Rz(a) Ry(b) Rz(c) (z-y-z Euler angles); f o Rz is the in-degree (m, -m)
    rotation, f o Ry(b) = f o (P^-1 Rz(b) P) with P = Rx(90 deg) tabulated (J = f o P,
    its transpose f o P^-1), so the whole rotation is O(L^3) per sphere."""
    N = C.shape[0]
    nc = (L + 1) * (L + 1)
    v = np.empty(nc)
    tmp = np.empty(nc)
    cm = np.empty(L + 1)
    sm = np.empty(L + 1)
    for i in range(N):
        # M = R^T: M[0,2] = R[2,0] etc.
        m02 = R[i, 2, 0]
        m12 = R[i, 2, 1]
        m22 = R[i, 2, 2]
        m20 = R[i, 0, 2]
        m21 = R[i, 1, 2]
        sb = np.sqrt(m02 * m02 + m12 * m12)
        b = np.arctan2(sb, m22)
        if sb > 1e-12:
            a = np.arctan2(m12, m02)
            c = np.arctan2(m21, -m20)
        elif m22 > 0.0:
            a = np.arctan2(R[i, 0, 1], R[i, 0, 0])       # M = Rz(a): M[1,0] = R[0,1]
            c = 0.0
        else:
            a = np.arctan2(-R[i, 0, 1], -R[i, 0, 0])
            c = 0.0
        for k in range(nc):
            v[k] = C[i, k]
        for ang, step in ((a, 0), (b, 1), (c, 2)):
            if step == 1:
                _rot_jt(v, tmp, L, Tp, Tc, Tv)
            _multiples(np.cos(ang), np.sin(ang), L, cm, sm)
            _zrot(v, L, cm, sm, 1.0)
            if step == 1:
                _rot_j(v, tmp, L, Jp, Jc, Jv)
        for k in range(nc):
            out[i, k] = v[k]
