"""When to re-solve the BEM: the adaptive update rule (``-var bem_adapt EPS``).

The induced charges, forces and U_inter of the spheres depend on their relative
positions only: translating the whole set changes nothing, rotating it rotates the
forces with it.  At the last solve the spheres are split into *fragments*
(connected components of the pairs closer than ``LINK_GAP`` r_p surface to
surface).  At a later callback each fragment's best-fit rotation R_c since the
last solve is found (the Kabsch problem, :func:`fit_rotations`) and, for every pair (i, j),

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

Cost per callback, linear in N (:class:`HoldState`, :func:`hold_near`): m is computed
exactly for the *near* pairs (surface gap < LINK_GAP r_p at the last solve, the pairs
that also define the fragments) and bounded for all others.  With w_i = x_i - R_c x_i^last,
e_i = w_i - mean_c w and d_i = x_i - x_i^last, a far pair in one fragment has
|r_ij - R_c r_ij^last| = |w_i - w_j| <= |e_i| + |e_j| over a denominator >= (LINK_GAP + 1) r_p,
and a pair across fragments c, c' has |d_i - d_j| <= |mean_c d - mean_c' d| + |d_i - mean_c d|
+ |d_j - mean_c' d| over a denominator >= g_cc' + r_p, g_cc' a lower bound of their gap at the
last solve (>= LINK_GAP r_p; from the fragments' centroids and extents when they are far
apart).  The bounds are taken fragment by fragment and pair of fragments by pair of
fragments, first with each fragment's two largest |e| (its largest |d - mean d|): where that
is below EPS its pairs cannot reach EPS; where it is not, only the pairs whose two spheres
can both reach it are measured one by one (a sphere with |e_i| + max |e| below the bound
cannot be in a pair over it), without storing
anything per pair; in a fragment of more than ``PRUNE_MIN`` spheres (its members sorted by x at
the last solve) sphere i only against those within (|e_i| + max |e|)/(EPS - a_i) + r_i + max r - r_p
of it at the last solve (a farther pair's m is below its threshold): O(n) candidates instead of
O(n^2) (2.8x less time a held callback on frames of the 1,000-primary impact, docs/performance.md;
smaller fragments keep the all-against-all loop and their members' order, so their results stay
the same to the bit).  So the decision is the all-pairs one (m < EPS exactly when every pair's
m is), and while m < EPS no far pair can have come into contact (EPS <= 0.1 < LINK_GAP /
(LINK_GAP + 1)): the closest gap is searched over the near pairs only, and over every pair
once a far pair has moved by EPS.

Local re-solves (``bem_local 1``, :meth:`lammps_plugin.coupling.Coupling._local_update`) re-solve
only the spheres that moved; every other sphere i carries a_i < EPS, the motion its forces were
held through (the sum of its :func:`sphere_motion` m_i since its own last re-solve).  Its pairs
then hold only while m_ij < EPS - max(a_i, a_j) (:class:`HoldState`'s ``debt``: each near pair's
denominator scaled by 1 - a/EPS; the far pairs' bounds compared with EPS - max a, params[5]; where
a bound decides nothing, its pairs are measured each against its own threshold, :func:`held_motion`).

A wall or an applied field (both normal to z, issue 23) break the invariance in part: only
translations parallel to the wall and rotations about z remain symmetries.  With a wall at
z_w every sphere is paired with its own image as well (:func:`frame_motion`),

    m_ii' = 2 |z_i - z_i^last| / (2 (z_i^last - z_w - r_i) + r_p),

the pair formula for the sphere and its mirror image (no rotation removed across the
wall); with an applied field each fragment's tilt counts, m_c = |R_c e_z - e_z| (the
relative change of the field-induced forces on turning the fragment by that angle).  A
sphere whose patch shell reaches the wall plane gives m = inf: the callback re-solves (and
reports it).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

#: surface gap [r_p] below which two spheres belong to the same fragment
LINK_GAP = 0.5
#: length of HoldState.params: (eps, r_p [m], LINK_GAP r_p [m], wall z_w [m] or -inf, 1.0 if a field,
#: the largest motion a sphere was held through, max_i a_i (local re-solves; 0 otherwise))
NPARAMS = 6


@njit(cache=True, inline="always")
def _u(i):
    """An index as uint64: numba indexes with it without the negative-index fix-up (a compare
    and a select per access); for indices read from arrays (members, order, pairs), which
    are >= 0 by construction.  Only for indexing: uint64 with int64 arithmetic gives floats."""
    return np.uint64(i)


def near_pairs(pos: np.ndarray, radii: np.ndarray, gap_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (i < j, shape (k, 2)) with surface gap < ``gap_max`` [m], and their gaps [m]."""
    from scipy.spatial import cKDTree

    pos = np.asarray(pos, float)
    if len(pos) < 2:
        return np.zeros((0, 2), np.int64), np.zeros(0)
    pairs = cKDTree(pos).query_pairs(2.0 * float(np.max(radii)) + gap_max, output_type="ndarray")
    pairs = np.sort(pairs.reshape(-1, 2), axis=1).astype(np.int64)
    gap = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1) - radii[pairs[:, 0]] - radii[pairs[:, 1]]
    keep = gap < gap_max
    return pairs[keep], gap[keep]


def components(pairs: np.ndarray, n: int) -> np.ndarray:
    """Connected-component label of each of n spheres linked by ``pairs`` (k, 2), numbered in
    the order of each component's lowest index (scipy.sparse.csgraph's labels; a union-find,
    ~100x faster than building the sparse graph for the 50-sphere scenes' every solve)."""
    return _union_find(np.ascontiguousarray(pairs, np.int64).reshape(-1, 2), int(n))


@njit(cache=True)
def _union_find(pairs, n):
    parent = np.arange(n)
    for k in range(pairs.shape[0]):
        a, b = pairs[k, 0], pairs[k, 1]
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        while parent[b] != b:
            parent[b] = parent[parent[b]]
            b = parent[b]
        if a != b:
            if a < b:
                parent[b] = a
            else:
                parent[a] = b
    labels = np.empty(n, np.int64)
    root_label = np.full(n, -1, np.int64)
    nxt = 0
    for i in range(n):
        r = i
        while parent[r] != r:
            r = parent[r]
        if root_label[r] < 0:
            root_label[r] = nxt
            nxt += 1
        labels[i] = root_label[r]
    return labels


def fragments(pos: np.ndarray, radii: np.ndarray, rp: float, link_gap: float = LINK_GAP) -> np.ndarray:
    """Fragment label per sphere: components of pairs with surface gap < link_gap r_p."""
    return components(near_pairs(pos, radii, link_gap * rp)[0], len(pos))


@njit(cache=True)
def group_by_label(labels, ncomp):
    """(members, first): the sphere indices sorted by fragment, increasing inside each (a
    counting sort), and the offsets: fragment c is members[first[c]:first[c + 1]].  The
    callback's per-fragment sums run over these in local variables (summing straight into
    per-fragment arrays chains every update through memory: ~3x slower at 50 spheres)."""
    n = labels.shape[0]
    first = np.zeros(ncomp + 1, np.int64)
    for i in range(n):
        first[labels[i] + 1] += 1
    for c in range(ncomp):
        first[c + 1] += first[c]
    fill = first[:ncomp].copy()
    members = np.empty(n, np.int64)
    for i in range(n):
        c = labels[i]
        members[fill[c]] = i
        fill[c] += 1
    return members, first


@njit(cache=True)
def fit_rotations(pos, pos_last, labels, R):
    """Best-fit proper rotations R_c, written into R (ncomp, 3, 3).

    R_c maximises sum_i (x_i - m_c) . R_c (x_i,last - m_c,last) (the Kabsch problem), found
    as the rotation part of A_c = sum_i (x_i - m_c)(x_i,last - m_c,last)^T by the iteration
    of Mueller, Bender, Chentanez & Macklin (MIG 2016), R <- Rot(w) R from R = 1, with
    Newton's step (tr M - sym M) w = g, g = sum_k R e_k x A e_k, M = A R^T, where that
    matrix is positive definite (else Mueller's w = g / |tr M|), until |w| < 1e-10 rad; an
    SVD only if the iteration ends elsewhere than at a maximum.  No LAPACK call per
    fragment in the normal case.  For collinear points (a dimer, a straight chain) the
    spin about their axis is not determined by the positions: starting from the identity
    (not from the previous callback's R, whose composition along a tumbling path would
    accumulate an arbitrary spin) and with a regularised Newton matrix, R is the smallest
    rotation that turns the axis (for a dimer, two spheres, given in closed form:
    :func:`_dimer_rotation`).  R of a single sphere (A = 0) is the identity."""
    members, first = group_by_label(labels, R.shape[0])
    fit_grouped(pos, pos_last, members, first, R, np.empty((R.shape[0], 6)))


@njit(cache=True, inline="always")
def _kabsch_column(r0, r1, r2, a0, a1, a2):
    """Column k's share of the fit's gradient R e_k x A e_k, of R e_k . A e_k (tr M) and of
    sym M's six entries (M = A R^T), from column k of R (r) and of A (a)."""
    return (r1 * a2 - r2 * a1, r2 * a0 - r0 * a2, r0 * a1 - r1 * a0, r0 * a0 + r1 * a1 + r2 * a2,
            a0 * r0, a1 * r1, a2 * r2, 0.5 * (a0 * r1 + a1 * r0), 0.5 * (a0 * r2 + a2 * r0), 0.5 * (a1 * r2 + a2 * r1))


@njit(cache=True, inline="always")
def _dimer_rotation(pos, pos_last, i, j, Rc):
    """A dimer's rotation in closed form, into Rc (3, 3): the smallest rotation that turns its
    axis u (at the last solve) onto its axis v now, R = 1 + K + K^2 / (1 + u.v), K = [u x v]x --
    what the iteration converges to for two points (their spin about the axis is not
    determined).  False (Rc untouched) if an axis vanishes or turned by more than 120 degrees."""
    u0, u1, u2 = pos_last[j, 0] - pos_last[i, 0], pos_last[j, 1] - pos_last[i, 1], pos_last[j, 2] - pos_last[i, 2]
    v0, v1, v2 = pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1], pos[j, 2] - pos[i, 2]
    nu = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    nv = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if not (nu > 0.0 and nv > 0.0):
        return False
    fu, fv = 1.0 / nu, 1.0 / nv
    u0, u1, u2, v0, v1, v2 = u0 * fu, u1 * fu, u2 * fu, v0 * fv, v1 * fv, v2 * fv
    cs = u0 * v0 + u1 * v1 + u2 * v2
    if not cs > -0.5:
        return False
    k0, k1, k2 = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0
    f = 1.0 / (1.0 + cs)
    d = 1.0 - f * (k0 * k0 + k1 * k1 + k2 * k2)      # K^2 = k k^T - |k|^2 1
    Rc[0, 0], Rc[0, 1], Rc[0, 2] = d + f * k0 * k0, f * k0 * k1 - k2, f * k0 * k2 + k1
    Rc[1, 0], Rc[1, 1], Rc[1, 2] = f * k1 * k0 + k2, d + f * k1 * k1, f * k1 * k2 - k0
    Rc[2, 0], Rc[2, 1], Rc[2, 2] = f * k2 * k0 - k1, f * k2 * k1 + k0, d + f * k2 * k2
    return True


@njit(cache=True)
def fit_grouped(pos, pos_last, members, first, R, means):
    """:func:`fit_rotations` with the fragments given as (members, first) of
    :func:`group_by_label` (what the callback keeps from the solve); also writes each
    fragment's centroid at the last solve and now into means (ncomp, 6) [m]."""
    ncomp = R.shape[0]
    for c in range(ncomp):
        for a in range(3):
            for b in range(3):
                R[c, a, b] = 1.0 if a == b else 0.0
        lo, hi = first[c], first[c + 1]
        cnt = float(hi - lo)
        m00 = m01 = m02 = m10 = m11 = m12 = 0.0
        for t in range(lo, hi):
            i = _u(members[_u(t)])
            m00 += pos_last[i, 0]
            m01 += pos_last[i, 1]
            m02 += pos_last[i, 2]
            m10 += pos[i, 0]
            m11 += pos[i, 1]
            m12 += pos[i, 2]
        if cnt > 1.0:
            m00 /= cnt
            m01 /= cnt
            m02 /= cnt
            m10 /= cnt
            m11 /= cnt
            m12 /= cnt
        means[c, 0], means[c, 1], means[c, 2], means[c, 3], means[c, 4], means[c, 5] = m00, m01, m02, m10, m11, m12
        if cnt < 2.0:
            continue
        if hi - lo == 2 and _dimer_rotation(pos, pos_last, members[lo], members[lo + 1], R[c]):
            continue
        s2 = a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0
        for t in range(lo, hi):
            i = _u(members[_u(t)])
            p0, p1, p2 = pos[i, 0] - m10, pos[i, 1] - m11, pos[i, 2] - m12
            l0, l1, l2 = pos_last[i, 0] - m00, pos_last[i, 1] - m01, pos_last[i, 2] - m02
            s2 += l0 ** 2
            s2 += l1 ** 2
            s2 += l2 ** 2
            a00 += p0 * l0
            a01 += p0 * l1
            a02 += p0 * l2
            a10 += p1 * l0
            a11 += p1 * l1
            a12 += p1 * l2
            a20 += p2 * l0
            a21 += p2 * l1
            a22 += p2 * l2
        if s2 <= 0.0:
            continue
        f = 1.0 / s2                              # dimensionless: tr M ~ 1 at the optimum
        a00, a01, a02, a10, a11, a12, a20, a21, a22 = (a00 * f, a01 * f, a02 * f, a10 * f, a11 * f, a12 * f,
                                                       a20 * f, a21 * f, a22 * f)
        # R_c and A in registers (r_ab = R[c, a, b]); R = 1 to start
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
        converged = False
        for it in range(60):
            # gradient g = sum_k R e_k x A e_k, tr M, and sym M with M = A R^T
            c0 = _kabsch_column(r00, r10, r20, a00, a10, a20)
            c1 = _kabsch_column(r01, r11, r21, a01, a11, a21)
            c2 = _kabsch_column(r02, r12, r22, a02, a12, a22)
            w0, w1, w2, dot = c0[0] + c1[0] + c2[0], c0[1] + c1[1] + c2[1], c0[2] + c1[2] + c2[2], c0[3] + c1[3] + c2[3]
            h00, h11, h22 = c0[4] + c1[4] + c2[4], c0[5] + c1[5] + c2[5], c0[6] + c1[6] + c2[6]
            h01, h02, h12 = c0[7] + c1[7] + c2[7], c0[8] + c1[8] + c2[8], c0[9] + c1[9] + c2[9]
            # Newton step: solve (tr M - sym M) w = g (the Hessian of tr(R^T A) over rotations);
            # where that matrix is not positive definite (far from the optimum) take Mueller's
            # step w = g / |tr M| instead
            tr = h00 + h11 + h22
            # collinear points (a dimer) leave the spin about their axis undetermined: the
            # regularisation keeps the step there at round-off / 1e-6 (no spurious spin)
            reg = 1e-6 * abs(tr) + 1e-300
            b00, b11, b22 = tr - h00 + reg, tr - h11 + reg, tr - h22 + reg
            b01, b02, b12 = -h01, -h02, -h12
            d1 = b00
            d2 = b00 * b11 - b01 * b01
            det = (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02)
                   + b02 * (b01 * b12 - b11 * b02))
            newton = d1 > 0.0 and d2 > 0.0 and det > 0.0
            if newton:
                idet = 1.0 / det
                i00 = (b11 * b22 - b12 * b12) * idet
                i01 = (b02 * b12 - b01 * b22) * idet
                i02 = (b01 * b12 - b02 * b11) * idet
                i11 = (b00 * b22 - b02 * b02) * idet
                i12 = (b01 * b02 - b00 * b12) * idet
                i22 = (b00 * b11 - b01 * b01) * idet
                w0, w1, w2 = (i00 * w0 + i01 * w1 + i02 * w2, i01 * w0 + i11 * w1 + i12 * w2,
                              i02 * w0 + i12 * w1 + i22 * w2)
            else:
                f = 1.0 / (abs(dot) + 1e-9)
                w0 *= f
                w1 *= f
                w2 *= f
            th = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
            if th < 1e-10:
                converged = newton               # a maximum, not a saddle
                break
            if th > 1.0:                         # trust region: at most 1 rad per step
                w0, w1, w2, th = w0 / th, w1 / th, w2 / th, 1.0
            # Rodrigues, rotation by th about w / th: Q = cos th + sb [w]x + ta w w^T with
            # sb = sin(th) / th, ta = (1 - cos th) / th^2; below 1e-3 rad their Taylor series
            # (next terms th^6 / 720, / 5040, / 40320: below round-off) -- the common case of
            # a callback, without the libm calls or 1 - cos th's cancellation
            th2 = th * th
            if th < 1e-3:
                cs = 1.0 - th2 * (0.5 - th2 * (1.0 / 24.0))
                sb = 1.0 - th2 * (1.0 / 6.0 - th2 * (1.0 / 120.0))
                ta = 0.5 - th2 * (1.0 / 24.0 - th2 * (1.0 / 720.0))
            else:
                cs = math.cos(th)
                sb = math.sin(th) / th
                ta = (1.0 - cs) / th2
            q00 = cs + ta * w0 * w0
            q01 = ta * w0 * w1 - sb * w2
            q02 = ta * w0 * w2 + sb * w1
            q10 = ta * w1 * w0 + sb * w2
            q11 = cs + ta * w1 * w1
            q12 = ta * w1 * w2 - sb * w0
            q20 = ta * w2 * w0 - sb * w1
            q21 = ta * w2 * w1 + sb * w0
            q22 = cs + ta * w2 * w2
            r00, r10, r20 = (q00 * r00 + q01 * r10 + q02 * r20, q10 * r00 + q11 * r10 + q12 * r20,
                               q20 * r00 + q21 * r10 + q22 * r20)
            r01, r11, r21 = (q00 * r01 + q01 * r11 + q02 * r21, q10 * r01 + q11 * r11 + q12 * r21,
                               q20 * r01 + q21 * r11 + q22 * r21)
            r02, r12, r22 = (q00 * r02 + q01 * r12 + q02 * r22, q10 * r02 + q11 * r12 + q12 * r22,
                               q20 * r02 + q21 * r12 + q22 * r22)
        if not converged:                        # rare (a start near a saddle): Kabsch by SVD
            At = np.empty((3, 3))
            At[0, 0], At[0, 1], At[0, 2] = a00, a10, a20
            At[1, 0], At[1, 1], At[1, 2] = a01, a11, a21
            At[2, 0], At[2, 1], At[2, 2] = a02, a12, a22
            U, S, Vt = np.linalg.svd(At)
            V = Vt.T
            Rc = V @ U.T
            if np.linalg.det(Rc) < 0.0:
                for k in range(3):
                    V[k, 2] = -V[k, 2]
                Rc = V @ U.T
            r00, r01, r02 = Rc[0, 0], Rc[0, 1], Rc[0, 2]
            r10, r11, r12 = Rc[1, 0], Rc[1, 1], Rc[1, 2]
            r20, r21, r22 = Rc[2, 0], Rc[2, 1], Rc[2, 2]
        # re-orthonormalise (Gram-Schmidt on the columns): round-off of up to 60 Rodrigues products
        f = 1.0 / math.sqrt(r00 * r00 + r10 * r10 + r20 * r20)
        r00, r10, r20 = r00 * f, r10 * f, r20 * f
        d = r01 * r00 + r11 * r10 + r21 * r20
        r01, r11, r21 = r01 - d * r00, r11 - d * r10, r21 - d * r20
        f = 1.0 / math.sqrt(r01 * r01 + r11 * r11 + r21 * r21)
        r01, r11, r21 = r01 * f, r11 * f, r21 * f
        d = r02 * r00 + r12 * r10 + r22 * r20
        r02, r12, r22 = r02 - d * r00, r12 - d * r10, r22 - d * r20
        d = r02 * r01 + r12 * r11 + r22 * r21
        r02, r12, r22 = r02 - d * r01, r12 - d * r11, r22 - d * r21
        f = 1.0 / math.sqrt(r02 * r02 + r12 * r12 + r22 * r22)
        R[c, 0, 0], R[c, 1, 0], R[c, 2, 0] = r00, r10, r20
        R[c, 0, 1], R[c, 1, 1], R[c, 2, 1] = r01, r11, r21
        R[c, 0, 2], R[c, 1, 2], R[c, 2, 2] = r02 * f, r12 * f, r22 * f


def rigid_rotations(pos, pos_last, labels, ncomp):
    """(ncomp, 3, 3) best-fit proper rotations R_c with x - m_c ~ R_c (x_last - m_c,last)
    (:func:`fit_rotations`)."""
    R = np.empty((ncomp, 3, 3))
    fit_rotations(np.ascontiguousarray(pos, float), np.ascontiguousarray(pos_last, float),
                  np.ascontiguousarray(labels, np.int64), R)
    return R


@njit(cache=True, inline="always")
def _pair_motion2(pos, pos_last, radii, rp, labels, R, i, j):
    """m_ij^2 of the module docstring (denominator at least 1e-3 rp)."""
    ci = labels[i]
    a0 = pos_last[i, 0] - pos_last[j, 0]
    a1 = pos_last[i, 1] - pos_last[j, 1]
    a2 = pos_last[i, 2] - pos_last[j, 2]
    if labels[j] == ci:
        r0 = R[ci, 0, 0] * a0 + R[ci, 0, 1] * a1 + R[ci, 0, 2] * a2
        r1 = R[ci, 1, 0] * a0 + R[ci, 1, 1] * a1 + R[ci, 1, 2] * a2
        r2 = R[ci, 2, 0] * a0 + R[ci, 2, 1] * a1 + R[ci, 2, 2] * a2
    else:
        r0, r1, r2 = a0, a1, a2
    b0 = pos[i, 0] - pos[j, 0] - r0
    b1 = pos[i, 1] - pos[j, 1] - r1
    b2 = pos[i, 2] - pos[j, 2] - r2
    denom = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2) - radii[i] - radii[j] + rp
    if denom < 1e-3 * rp:
        denom = 1e-3 * rp
    return (b0 * b0 + b1 * b1 + b2 * b2) / (denom * denom)


@njit(cache=True)
def relative_motion(pos, pos_last, radii, rp, labels, R):
    """m of the module docstring over every pair; pos, pos_last (N, 3) [m], radii (N,) [m], rp [m],
    labels (N,) fragment of each sphere at the last solve, R (ncomp, 3, 3) their rotations.
    Denominators |x_i^last - x_j^last| - r_i - r_j + rp (at least 1e-3 rp) computed on the fly."""
    n = pos.shape[0]
    worst2 = 0.0
    for i in range(n):
        for j in range(i + 1, n):
            m2 = _pair_motion2(pos, pos_last, radii, rp, labels, R, i, j)
            if m2 > worst2:
                worst2 = m2
    return math.sqrt(worst2)


@njit(cache=True)
def held_motion(pos, pos_last, radii, rp, labels, R, debt, eps):
    """The rule's m over every pair with each sphere's held motion a_i (local re-solves; the O(N^2)
    definition :func:`hold_near` reproduces, kept for the tests):
    max_ij m_ij eps / (eps - max(a_i, a_j)), so that it is below eps exactly when every pair
    is below its own threshold eps - max(a_i, a_j) (all a_i < eps)."""
    n = pos.shape[0]
    worst = 0.0
    for i in range(n):
        for j in range(i + 1, n):
            m = math.sqrt(_pair_motion2(pos, pos_last, radii, rp, labels, R, i, j))
            m *= eps / (eps - max(debt[i], debt[j]))
            if m > worst:
                worst = m
    return worst


@njit(cache=True)
def sphere_motion(pos, pos_last, radii, rp, labels, R, out):
    """out[i] = max_j m_ij over every pair with sphere i (:func:`relative_motion`'s m, per
    sphere; the local re-solves' measure of what moved, O(N^2))."""
    n = pos.shape[0]
    for i in range(n):
        out[i] = 0.0
    for i in range(n):
        for j in range(i + 1, n):
            m2 = _pair_motion2(pos, pos_last, radii, rp, labels, R, i, j)
            if m2 > out[i]:
                out[i] = m2
            if m2 > out[j]:
                out[j] = m2
    for i in range(n):
        out[i] = math.sqrt(out[i])


@njit(cache=True)
def frame_motion(pos, pos_last, radii, labels, R, params):
    """The wall's and the applied field's terms of m (module docstring): max over spheres of
    m_ii' (params[3] = z_w [m]; -inf: no wall) and, if params[4] != 0, over fragments of the
    tilt |R_c e_z - e_z|; inf if a sphere reaches the wall plane."""
    rp, zw = params[1], params[3]
    worst = 0.0
    if zw > -np.inf:
        for i in range(pos.shape[0]):
            if pos[i, 2] - radii[i] <= zw:
                return np.inf
            m = 2.0 * abs(pos[i, 2] - pos_last[i, 2]) / (2.0 * (pos_last[i, 2] - zw - radii[i]) + rp)
            if m > worst:
                worst = m
    if params[4] != 0.0:
        for c in range(R.shape[0]):
            t = math.sqrt(R[c, 0, 2] ** 2 + R[c, 1, 2] ** 2 + (R[c, 2, 2] - 1.0) ** 2)
            if t > worst:
                worst = t
    return worst


@njit(cache=True)
def write_held(forces_last, labels, R, order, f_out):
    """f_out[order[i]] = R_c(i) F_i^last [N]: the last forces turned with their fragments (the
    definition; the callback and the local re-solves use :func:`write_held_grouped`, the same bits)."""
    for i in range(forces_last.shape[0]):
        c = labels[i]
        o = order[i]
        for a in range(3):
            f_out[o, a] = (R[c, a, 0] * forces_last[i, 0] + R[c, a, 1] * forces_last[i, 1]
                           + R[c, a, 2] * forces_last[i, 2])


@njit(cache=True)
def write_held_grouped(forces_last, members, first, R, order, f_out):
    """:func:`write_held` with the fragments as (members, first) of :func:`group_by_label`: each
    fragment's R_c in registers, a single sphere's force copied (its R is the identity)."""
    for c in range(R.shape[0]):
        lo, hi = first[c], first[c + 1]
        if hi - lo == 1:
            i = _u(members[_u(lo)])
            o = _u(order[i])
            f_out[o, 0], f_out[o, 1], f_out[o, 2] = forces_last[i, 0], forces_last[i, 1], forces_last[i, 2]
            continue
        r00, r01, r02 = R[c, 0, 0], R[c, 0, 1], R[c, 0, 2]
        r10, r11, r12 = R[c, 1, 0], R[c, 1, 1], R[c, 1, 2]
        r20, r21, r22 = R[c, 2, 0], R[c, 2, 1], R[c, 2, 2]
        for t in range(lo, hi):
            i = _u(members[_u(t)])
            o = _u(order[i])
            f0, f1, f2 = forces_last[i, 0], forces_last[i, 1], forces_last[i, 2]
            f_out[o, 0] = r00 * f0 + r01 * f1 + r02 * f2
            f_out[o, 1] = r10 * f0 + r11 * f1 + r12 * f2
            f_out[o, 2] = r20 * f0 + r21 * f1 + r22 * f2


#: fragments of more spheres than this keep their members sorted by x at the last solve, and
#: :func:`hold_near` measures a far pair of theirs one by one only where its spheres are close
#: enough at the last solve for the pair to reach its threshold (O(n^2) -> ~O(n) candidates)
PRUNE_MIN = 64


class HoldState:
    """What the linear-cost rule keeps from a solve: the positions [m], forces [N], fragment
    labels (members sorted by x inside fragments of more than PRUNE_MIN spheres), the near
    pairs (pi < pj) with 1/denom^2 [1/m^2], the fragments' far-gap bounds
    gfar (ncomp, ncomp) [m], their rotations R (ncomp, 3, 3), and params = (eps, r_p [m],
    LINK_GAP r_p [m], z_w [m] of a wall or -inf, 1.0 with an applied field else 0.0) --
    contiguous arrays, as the compiled callback reads them."""

    def __init__(self, pos_last, forces_last, radii, rp, eps, wall_z=None, field=False, debt=None):
        self.pos_last = np.array(pos_last, float, order="C")          # copies: the callers
        self.forces_last = np.array(forces_last, float, order="C")    # refill their buffers
        radii = np.ascontiguousarray(radii, float)
        n = len(self.pos_last)
        G = LINK_GAP * rp
        pairs, gap = near_pairs(self.pos_last, radii, G)      # the fragments' own links
        self.pi = np.ascontiguousarray(pairs[:, 0])
        self.pj = np.ascontiguousarray(pairs[:, 1])
        denom = np.maximum(gap + rp, 1e-3 * rp)
        # a_i (local re-solves, :func:`sphere_motion`): the motion sphere i's forces were already
        # held through; a near pair then holds while m_ij < eps - max(a_i, a_j), i.e. its m
        # scaled by eps / (eps - max(a_i, a_j)) stays below eps (every a_i < eps)
        self.debt = np.zeros(n) if debt is None else np.array(debt, float)
        if np.any(self.debt >= eps) or np.any(self.debt < 0.0):
            raise ValueError("HoldState: a sphere held through m >= eps must be re-solved first")
        a = np.maximum(self.debt[self.pi], self.debt[self.pj]) if len(pairs) else np.zeros(0)
        denom = denom * (1.0 - a / eps)
        self.inv_d2 = np.ascontiguousarray(1.0 / denom ** 2)
        self.labels = components(pairs, n)
        ncomp = int(self.labels.max()) + 1 if n else 1
        self.R = identity_rotations(ncomp)
        self.members, self.first = group_by_label(self.labels, ncomp)
        for c in np.flatnonzero(np.diff(self.first) > PRUNE_MIN):   # by x at the last solve
            seg = self.members[self.first[c]:self.first[c + 1]]
            seg[:] = seg[np.argsort(self.pos_last[seg, 0], kind="stable")]
        z = np.zeros((ncomp, 3))
        np.add.at(z, self.labels, self.pos_last)
        z /= np.bincount(self.labels, minlength=ncomp)[:, None]
        ext = np.zeros(ncomp)
        np.maximum.at(ext, self.labels, np.linalg.norm(self.pos_last - z[self.labels], axis=1))
        cz = np.linalg.norm(z[:, None, :] - z[None, :, :], axis=2)
        self.gfar = np.ascontiguousarray(np.maximum(G, cz - ext[:, None] - ext[None, :] - 2.0 * float(np.max(radii))))
        self.params = np.array([float(eps), float(rp), G, -np.inf if wall_z is None else float(wall_z),
                                1.0 if field else 0.0, float(self.debt.max()) if n else 0.0])


@njit(cache=True, inline="always")
def _scaled_motion(pos, pos_last, radii, rp, labels, R, debt, eps, i, j):
    """m_ij, over its own threshold when spheres were held through motion (:func:`held_motion`)."""
    m = math.sqrt(_pair_motion2(pos, pos_last, radii, rp, labels, R, i, j))
    a = max(debt[i], debt[j])
    return m * (eps / (eps - a)) if a > 0.0 else m


@njit(cache=True, inline="always")
def _may_reach(ws, i, cut2, G, rp, eps, debt, e1):
    """Whether sphere i of a fragment (|e_i|^2 = ws[i, 3], max |e| = e1) can be the tighter
    sphere of a far pair over its threshold: |e_i| >= the fragment's cut and |e_i| + max |e| >=
    (G + r_p)(eps - a_i)."""
    if ws[i, 3] < cut2:
        return False
    own = (G + rp) * (eps - debt[i]) - e1
    return not (own > 0.0 and ws[i, 3] < own * own)


@njit(cache=True)
def _fragment_pairs_pruned(pos, pos_last, radii, rp, labels, R, debt, eps, G, members, lo, hi, ws, e1, cut2):
    """:func:`hold_near`'s far pairs of one fragment, members[lo:hi] sorted by x at the last
    solve: the same candidates (|e_i|, |e_j| >= the cut, i the tighter sphere, a_j <= a_i),
    each i only against the spheres j within
        |r_ij^last| <= (|e_i| + max |e|) / (eps - a_i) + r_i + max r - r_p:
    farther, m_ij <= (|e_i| + |e_j|) / (|r_ij^last| - r_i - r_j + r_p) < eps - a_i, below its
    threshold.  Returns the largest scaled m_ij measured (0 if none)."""
    rmax = 0.0
    for u in range(lo, hi):
        rmax = max(rmax, radii[members[u]])
    worst = 0.0
    for t in range(lo, hi):
        i = members[t]
        if not _may_reach(ws, i, cut2, G, rp, eps, debt, e1):
            continue
        reach = (math.sqrt(ws[i, 3]) + e1) / (eps - debt[i]) + radii[i] + rmax - rp
        xi, yi, zi = pos_last[i, 0], pos_last[i, 1], pos_last[i, 2]
        a = lo                                  # the first member with x >= xi - reach
        b = hi
        while a < b:
            mid = (a + b) // 2
            if pos_last[members[mid], 0] < xi - reach:
                a = mid + 1
            else:
                b = mid
        for u in range(a, hi):
            j = members[u]
            dx = pos_last[j, 0] - xi
            if dx > reach:
                break
            if ws[j, 3] >= cut2 and (debt[j] < debt[i] or (debt[j] == debt[i] and u > t)):
                dy = pos_last[j, 1] - yi
                dz = pos_last[j, 2] - zi
                if dx * dx + dy * dy + dz * dz <= reach * reach:
                    worst = max(worst, _scaled_motion(pos, pos_last, radii, rp, labels, R, debt, eps, i, j))
    return worst


@njit(cache=True)
def hold_near(pos, pos_last, forces_last, pi, pj, inv_d2, gfar, labels, members, first, R, params, radii,
              debt, order, f_out):
    """One callback of the rule at linear cost where it can be (module docstring): fit the
    fragments' rotations into R; m exactly over the near pairs; the far pairs inside each
    fragment and between each two fragments bounded, and measured pair by pair only where that
    bound reaches eps - max a, and then only the pairs whose spheres' own terms can reach it
    (each pair against its own threshold: :func:`held_motion`).  Indices read from arrays go
    through :func:`_u` (no negative-index fix-up: ~1/3 fewer instructions at 50 spheres).
    Returns (status, m, i, j, gap): status 1 if some far pairs were measured, else 0; m (not
    the full maximum once it reached eps: the rule re-solves); the closest pair (i, j) and its
    surface gap ``gap`` [m] -- over the near pairs (no far pair can have closed while m < eps,
    eps <= 0.1), over every pair (:func:`closest_pair`'s search) when m >= eps after a far pair
    was measured (i = -1: no pairs).  If m < eps and gap >= 0 the held forces R_c(i) F_i^last
    [N] are written into f_out[order[i]].  (members, first): the fragments as
    :func:`group_by_label` gives them; ``debt`` (N,): each sphere's held motion a_i."""
    eps, rp, G = params[0], params[1], params[2]
    thr = eps - params[5]                   # (params[5]: the largest motion already held through)
    n = pos.shape[0]
    ncomp = R.shape[0]
    buf = np.empty(12 * ncomp + 5 * n)     # (one allocation)
    means = buf[:6 * ncomp].reshape((ncomp, 6))
    fs = buf[6 * ncomp:12 * ncomp].reshape((6, ncomp))
    ws = buf[12 * ncomp:].reshape((n, 5))
    fit_grouped(pos, pos_last, members, first, R, means)
    # per sphere: e = (x - m_c) - R_c (x_last - m_c,last) (w minus its fragment mean), |e|^2 and
    # |d - mean_c d|^2; per fragment: mean_c d, max |d - mean d|, the two largest |e|
    for c in range(ncomp):
        lo, hi = first[c], first[c + 1]
        m00, m01, m02, m10, m11, m12 = means[c, 0], means[c, 1], means[c, 2], means[c, 3], means[c, 4], means[c, 5]
        fs[0, c], fs[1, c], fs[2, c] = m10 - m00, m11 - m01, m12 - m02
        if hi - lo == 1:                    # a single sphere: R = 1, no spread
            k = _u(members[_u(lo)])
            ws[k, 0] = ws[k, 1] = ws[k, 2] = ws[k, 3] = ws[k, 4] = 0.0
            fs[3, c] = fs[4, c] = fs[5, c] = 0.0
            continue
        r00, r01, r02 = R[c, 0, 0], R[c, 0, 1], R[c, 0, 2]
        r10, r11, r12 = R[c, 1, 0], R[c, 1, 1], R[c, 1, 2]
        r20, r21, r22 = R[c, 2, 0], R[c, 2, 1], R[c, 2, 2]
        E1 = E2 = D2 = 0.0
        for t in range(lo, hi):
            k = _u(members[_u(t)])
            l0, l1, l2 = pos_last[k, 0] - m00, pos_last[k, 1] - m01, pos_last[k, 2] - m02
            p0, p1, p2 = pos[k, 0] - m10, pos[k, 1] - m11, pos[k, 2] - m12
            e0 = p0 - (r00 * l0 + r01 * l1 + r02 * l2)
            e1 = p1 - (r10 * l0 + r11 * l1 + r12 * l2)
            e2 = p2 - (r20 * l0 + r21 * l1 + r22 * l2)
            q = e0 * e0 + e1 * e1 + e2 * e2
            g = (p0 - l0) ** 2 + (p1 - l1) ** 2 + (p2 - l2) ** 2
            ws[k, 0], ws[k, 1], ws[k, 2], ws[k, 3], ws[k, 4] = e0, e1, e2, q, g
            if q > E2:
                if q > E1:
                    E1, E2 = q, E1
                else:
                    E2 = q
            D2 = max(D2, g)
        fs[3, c] = math.sqrt(D2)
        fs[4, c] = math.sqrt(E1)
        fs[5, c] = math.sqrt(E2)
    # the near pairs (inside one fragment: w_i - w_j = e_i - e_j), exactly, and their smallest
    # surface gap (its square root only where it may be below the current one)
    worst2 = 0.0
    bi = bj = -1
    gap = np.inf
    for t in range(pi.shape[0]):
        i = _u(pi[t])
        j = _u(pj[t])
        b0 = ws[i, 0] - ws[j, 0]
        b1 = ws[i, 1] - ws[j, 1]
        b2 = ws[i, 2] - ws[j, 2]
        v = (b0 * b0 + b1 * b1 + b2 * b2) * inv_d2[t]
        if v > worst2:
            worst2 = v
        d2 = (pos[i, 0] - pos[j, 0]) ** 2 + (pos[i, 1] - pos[j, 1]) ** 2 + (pos[i, 2] - pos[j, 2]) ** 2
        lim = gap + radii[i] + radii[j]
        if lim > 0.0 and d2 < lim * lim:
            g = math.sqrt(d2) - radii[i] - radii[j]
            if g < gap:
                gap, bi, bj = g, pi[t], pj[t]
    m = max(math.sqrt(worst2), frame_motion(pos, pos_last, radii, labels, R, params))
    # the far pairs: a fragment's own, |w_i - w_j| <= |e_i| + |e_j| over >= G + rp; two
    # fragments', |d_i - d_j| <= |mean d - mean d'| + |d_i - mean d| + |d_j - mean d'| over
    # >= gfar + rp.  Where the fragment's (or the two fragments') largest terms reach the
    # threshold, only the pairs of spheres whose own terms can reach it are measured: a pair
    # with |e_i| < K - max |e| has |e_i| + |e_j| < K
    status = 0
    K = thr * (G + rp)
    for c in range(ncomp):
        if m >= eps:
            break
        if fs[4, c] + fs[5, c] >= K:
            # a pair over its own threshold (G + rp)(eps - max(a_i, a_j)) needs both |e| >= K -
            # max |e| (K: the smallest threshold), and its tighter sphere i (the larger a) needs
            # |e_i| + max |e| >= (G + rp)(eps - a_i): the loop runs over those i, each against
            # the spheres not tighter than itself (a tie: both are such an i, measured once)
            status = 1
            e1 = fs[4, c]
            cut = K - e1
            cut2 = cut * cut if cut > 0.0 else 0.0
            if first[c + 1] - first[c] > PRUNE_MIN:
                m = max(m, _fragment_pairs_pruned(pos, pos_last, radii, rp, labels, R, debt, eps, G, members,
                                                  first[c], first[c + 1], ws, e1, cut2))
            else:
                for t in range(first[c], first[c + 1]):
                    i = members[t]
                    if not _may_reach(ws, i, cut2, G, rp, eps, debt, e1):
                        continue
                    for u in range(first[c], first[c + 1]):
                        j = members[u]
                        if ws[j, 3] >= cut2 and (debt[j] < debt[i] or (debt[j] == debt[i] and u > t)):
                            m = max(m, _scaled_motion(pos, pos_last, radii, rp, labels, R, debt, eps, i, j))
        a0, a1, a2, dm = fs[0, c], fs[1, c], fs[2, c], fs[3, c]
        cu = _u(c)
        hit = 0
        for c2 in range(c + 1, ncomp):
            # (dd + dmax + dmax') / (gfar + rp) >= thr, without a square root or a division
            u = _u(c2)
            room = thr * (gfar[cu, u] + rp) - dm - fs[3, u]
            dd2 = (a0 - fs[0, u]) ** 2 + (a1 - fs[1, u]) ** 2 + (a2 - fs[2, u]) ** 2
            hit += (room <= 0.0) | (dd2 >= room * room)
        if hit == 0:
            continue
        for c2 in range(c + 1, ncomp):
            if m >= eps:
                break
            room = thr * (gfar[c, c2] + rp) - dm - fs[3, c2]
            dd2 = (a0 - fs[0, c2]) ** 2 + (a1 - fs[1, c2]) ** 2 + (a2 - fs[2, c2]) ** 2
            if room <= 0.0 or dd2 >= room * room:
                status = 1
                # the pair's own terms: dev_i >= K - dd - dmax' (and the same for c2's spheres)
                room = thr * (gfar[c, c2] + rp) - math.sqrt(dd2)
                cut, cut_2 = room - fs[3, c2], room - dm
                cut = cut * cut if cut > 0.0 else 0.0
                cut_2 = cut_2 * cut_2 if cut_2 > 0.0 else 0.0
                for t in range(first[c], first[c + 1]):
                    i = members[t]
                    if ws[i, 4] < cut:
                        continue
                    for u in range(first[c2], first[c2 + 1]):
                        if ws[members[u], 4] >= cut_2:
                            m = max(m, _scaled_motion(pos, pos_last, radii, rp, labels, R, debt, eps, i, members[u]))
    if m < eps:
        if gap >= 0.0:
            write_held_grouped(forces_last, members, first, R, order, f_out)
    elif status == 1:                       # a far pair moved by eps: it may have closed in too
        bi, bj, _, gap = closest_pair(pos, radii)
    return status, m, bi, bj, gap


@njit(cache=True)
def closest_pair(x, radii):
    """(i, j, centre distance, surface gap) [m] of the pair whose spheres (``radii`` [m]) are
    closest surface to surface (O(N^2), the square root only where the gap may be smaller;
    (-1, -1, inf, inf) for fewer than two spheres)."""
    n = x.shape[0]
    bi = bj = -1
    best = gap = np.inf
    for i in range(n):
        for j in range(i + 1, n):
            d2 = (x[i, 0] - x[j, 0]) ** 2 + (x[i, 1] - x[j, 1]) ** 2 + (x[i, 2] - x[j, 2]) ** 2
            lim = gap + radii[i] + radii[j]
            if lim > 0.0 and d2 < lim * lim:
                d = math.sqrt(d2)
                g = d - radii[i] - radii[j]
                if g < gap:
                    best, gap, bi, bj = d, g, i, j
    return bi, bj, best, gap


def identity_rotations(ncomp: int) -> np.ndarray:
    """(ncomp, 3, 3) identities (the fragments' rotations right after a solve)."""
    R = np.zeros((ncomp, 3, 3))
    R[:, 0, 0] = R[:, 1, 1] = R[:, 2, 2] = 1.0
    return R


def held_forces(pos, pos_last, forces_last, radii, rp, labels, eps, wall_z=None, field=False):
    """The last forces rotated with their fragments, or None when the BEM must be re-solved or
    two patch shells intersect (the callback's rule, :func:`hold_near`; a wall
    at ``wall_z`` [m] and an applied ``field`` add the terms of :func:`frame_motion`).

    Always None for eps <= 0, no previous solve, or fewer than two spheres.  ``labels`` must
    be the fragments of ``pos_last`` (:func:`fragments`)."""
    if eps <= 0.0 or pos_last is None or len(pos) < 2:
        return None
    st = HoldState(pos_last, forces_last, radii, rp, eps, wall_z, field)
    if not np.array_equal(st.labels, np.asarray(labels)):
        raise ValueError("labels must be fragments(pos_last, radii, rp)")
    pos = np.ascontiguousarray(pos, float)
    radii = np.ascontiguousarray(radii, float)
    out = np.empty((len(pos), 3))
    order = np.arange(len(pos))
    _, m, _, _, gap = hold_near(pos, st.pos_last, st.forces_last, st.pi, st.pj, st.inv_d2, st.gfar,
                                st.labels, st.members, st.first, st.R, st.params, radii, st.debt, order, out)
    if not (m < eps and gap >= 0.0):
        return None
    return out
