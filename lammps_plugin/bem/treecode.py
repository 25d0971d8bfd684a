"""Barnes-Hut treecode with Cartesian (Taylor) multipole expansions, parallel over targets.

Kernel (no eps0):  e(x) = sum_j q_j (x - y_j) / (4 pi |x - y_j|^3).

Far cells: the Taylor coefficients a_k(z) = (1/k!) D_y^k |x - y|^-1 at the cell centre
y_c, z = x - y_c, follow the recurrence (Lindsay & Krasny 2001; Duan & Krasny)

    |k| |z|^2 a_k - (2|k| - 1) sum_i z_i a_{k-e_i} + (|k| - 1) sum_i a_{k-2e_i} = 0,

and with the cell moments m_k = sum_j q_j (y_j - y_c)^k the field is

    e_i(x) = (1/4 pi) sum_{|k|<=p} (k_i + 1) a_{k+e_i}(z) m_k.

A cell (radius r_c = max |y_j - y_c|) is accepted when r_c < theta |z|; otherwise
it is opened; leaves are summed directly.  The truncation error of one accepted
cell is O(theta^(p+1)) relative to its own contribution.

tol -> (theta, p), calibrated on uniformly random points with random-sign charges
(the hardest case: fields cancel) so that the global relative L2 error
||e_tree - e_direct|| / ||e_direct|| is <= tol; measured on 2,000 and 19,600
points (see tests/test_bem_treecode.py and benchmarks/bem_benchmark.py):

    tol >= 1e-2 : theta 0.6,  p 3   (err 4.5e-3)
    tol >= 1e-3 : theta 0.5,  p 5   (err 4.0e-4)
    tol >= 1e-4 : theta 0.45, p 8   (err 1.5e-5)
    tol >= 1e-5 : theta 0.4,  p 10  (err 7.3e-7)
    tol >= 1e-6 : theta 0.35, p 11
    smaller     : theta 0.3,  p 14  (err 2e-10)

Cost: each accepted cell costs O(p^3) (the recurrence), so at 19,600 points this
particle-cluster treecode beats the (vectorised) direct sum only for tol >= ~1e-2
on 2 cores; see benchmarks/bem_benchmark.py.  The BEM default path does not use it.

Exclusion (BEM mode): each target may carry a list of spheres whose nodes must be
skipped (its own sphere and the near spheres handled exactly).  A cell whose
bounding box intersects an excluded ball is never accepted as far; at leaves the
sphere id of each source is checked.  Coincident source/target pairs (r = 0) are
always skipped, which is the self-term exclusion when targets are the sources.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from .kernels import INV_FOUR_PI, direct_field_kernel

__all__ = ["treecode_field", "direct_field", "tol_to_params"]


def tol_to_params(tol):
    """Map a relative tolerance to (opening angle theta, expansion order p)."""
    tol = float(tol)
    if not np.isfinite(tol) or tol <= 0 or tol >= 1:
        raise ValueError(f"tol must be in (0, 1), got {tol!r}")
    if tol >= 1e-2:
        return 0.6, 3
    if tol >= 1e-3:
        return 0.5, 5
    if tol >= 1e-4:
        return 0.45, 8
    if tol >= 1e-5:
        return 0.4, 10
    if tol >= 1e-6:
        return 0.35, 11
    return 0.3, 14


# ----------------------------------------------------------------------------- multi-indices
def _multi_indices(P):
    """Tables for |k| <= P+1 ordered by total degree."""
    ks = []
    for n in range(P + 2):
        for k1 in range(n, -1, -1):
            for k2 in range(n - k1, -1, -1):
                ks.append((k1, k2, n - k1 - k2))
    ks = np.array(ks, np.int64)
    lut = -np.ones((P + 3, P + 3, P + 3), np.int64)
    for i, (a, b, c) in enumerate(ks):
        lut[a, b, c] = i
    nk = len(ks)
    minus1 = -np.ones((nk, 3), np.int64)
    minus2 = -np.ones((nk, 3), np.int64)
    plus1 = -np.ones((nk, 3), np.int64)
    for i, k in enumerate(ks):
        for d in range(3):
            kk = k.copy()
            kk[d] -= 1
            if kk[d] >= 0:
                minus1[i, d] = lut[kk[0], kk[1], kk[2]]
            kk[d] -= 1
            if kk[d] >= 0:
                minus2[i, d] = lut[kk[0], kk[1], kk[2]]
            kk = k.copy()
            kk[d] += 1
            if kk.sum() <= P + 1:
                plus1[i, d] = lut[kk[0], kk[1], kk[2]]
    nlow = int(np.sum(ks.sum(axis=1) <= P))
    return ks, ks.sum(axis=1).astype(np.int64), minus1, minus2, plus1, nlow


_MI_CACHE = {}


def _mi(P):
    if P not in _MI_CACHE:
        _MI_CACHE[P] = _multi_indices(P)
    return _MI_CACHE[P]


# ----------------------------------------------------------------------------- tree build
@njit(cache=True)
def _build_tree(pts, leaf_size):
    n = pts.shape[0]
    perm = np.arange(n)
    cap = 16 + 8 * (n // max(leaf_size, 1) + 1) * 4
    start = np.empty(cap, np.int64)
    end = np.empty(cap, np.int64)
    child = -np.ones((cap, 8), np.int64)
    nchild = np.zeros(cap, np.int64)
    lo = np.empty((cap, 3))
    hi = np.empty((cap, 3))
    start[0] = 0
    end[0] = n
    ncell = 1
    code = np.empty(n, np.int64)
    tmp = np.empty(n, np.int64)
    c = 0
    while c < ncell:
        s = start[c]
        e = end[c]
        for d in range(3):
            lo[c, d] = np.inf
            hi[c, d] = -np.inf
        for ii in range(s, e):
            p = perm[ii]
            for d in range(3):
                v = pts[p, d]
                if v < lo[c, d]:
                    lo[c, d] = v
                if v > hi[c, d]:
                    hi[c, d] = v
        ext = max(hi[c, 0] - lo[c, 0], max(hi[c, 1] - lo[c, 1], hi[c, 2] - lo[c, 2]))
        if e - s > leaf_size and ext > 0.0:
            m0 = 0.5 * (lo[c, 0] + hi[c, 0])
            m1 = 0.5 * (lo[c, 1] + hi[c, 1])
            m2 = 0.5 * (lo[c, 2] + hi[c, 2])
            cnt = np.zeros(8, np.int64)
            for ii in range(s, e):
                p = perm[ii]
                o = 0
                if pts[p, 0] > m0:
                    o += 1
                if pts[p, 1] > m1:
                    o += 2
                if pts[p, 2] > m2:
                    o += 4
                code[ii] = o
                cnt[o] += 1
            off = np.zeros(8, np.int64)
            acc = s
            for o in range(8):
                off[o] = acc
                acc += cnt[o]
            pos = off.copy()
            for ii in range(s, e):
                o = code[ii]
                tmp[pos[o]] = perm[ii]
                pos[o] += 1
            for ii in range(s, e):
                perm[ii] = tmp[ii]
            for o in range(8):
                if cnt[o] > 0:
                    if ncell >= cap:  # grow
                        ncap = 2 * cap
                        start2 = np.empty(ncap, np.int64)
                        end2 = np.empty(ncap, np.int64)
                        child2 = -np.ones((ncap, 8), np.int64)
                        nchild2 = np.zeros(ncap, np.int64)
                        lo2 = np.empty((ncap, 3))
                        hi2 = np.empty((ncap, 3))
                        start2[:cap] = start
                        end2[:cap] = end
                        child2[:cap] = child
                        nchild2[:cap] = nchild
                        lo2[:cap] = lo
                        hi2[:cap] = hi
                        start, end, child, nchild, lo, hi = start2, end2, child2, nchild2, lo2, hi2
                        cap = ncap
                    start[ncell] = off[o]
                    end[ncell] = off[o] + cnt[o]
                    child[c, nchild[c]] = ncell
                    nchild[c] += 1
                    ncell += 1
        c += 1
    return (perm, start[:ncell].copy(), end[:ncell].copy(), child[:ncell].copy(),
            nchild[:ncell].copy(), lo[:ncell].copy(), hi[:ncell].copy())


@njit(parallel=True, cache=True)
def _moments(spts, sq, start, end, lo, hi, ks, nlow, center, radius, mom):
    ncell = start.shape[0]
    for c in prange(ncell):
        c0 = 0.5 * (lo[c, 0] + hi[c, 0])
        c1 = 0.5 * (lo[c, 1] + hi[c, 1])
        c2 = 0.5 * (lo[c, 2] + hi[c, 2])
        center[c, 0] = c0
        center[c, 1] = c1
        center[c, 2] = c2
        P = ks[nlow - 1, 0] + ks[nlow - 1, 1] + ks[nlow - 1, 2]
        px = np.empty(P + 1)
        py = np.empty(P + 1)
        pz = np.empty(P + 1)
        rmax = 0.0
        for k in range(nlow):
            mom[c, k] = 0.0
        for ii in range(start[c], end[c]):
            dx = spts[ii, 0] - c0
            dy = spts[ii, 1] - c1
            dz = spts[ii, 2] - c2
            r = np.sqrt(dx * dx + dy * dy + dz * dz)
            if r > rmax:
                rmax = r
            px[0] = 1.0
            py[0] = 1.0
            pz[0] = 1.0
            for d in range(1, P + 1):
                px[d] = px[d - 1] * dx
                py[d] = py[d - 1] * dy
                pz[d] = pz[d - 1] * dz
            q = sq[ii]
            for k in range(nlow):
                mom[c, k] += q * px[ks[k, 0]] * py[ks[k, 1]] * pz[ks[k, 2]]
        radius[c] = rmax


@njit(cache=True)
def _ball_hits_box(b0, b1, b2, br, lo, hi, c):
    d2 = 0.0
    t = lo[c, 0] - b0
    if t > 0.0:
        d2 += t * t
    t = b0 - hi[c, 0]
    if t > 0.0:
        d2 += t * t
    t = lo[c, 1] - b1
    if t > 0.0:
        d2 += t * t
    t = b1 - hi[c, 1]
    if t > 0.0:
        d2 += t * t
    t = lo[c, 2] - b2
    if t > 0.0:
        d2 += t * t
    t = b2 - hi[c, 2]
    if t > 0.0:
        d2 += t * t
    return d2 < br * br


@njit(parallel=True, fastmath=True, cache=True)
def _evaluate(tgt, spts, sq, sgroup, start, end, child, nchild, lo, hi, center, radius, mom,
              ks, deg, minus1, minus2, plus1, nlow, theta, ex_ptr, ex_ids, sph_c, sph_r, out):
    """Add the tree field at every target to out (M,3) (parallel over targets)."""
    M = tgt.shape[0]
    nk = ks.shape[0]
    nchunk = max(1, min(M, 256))
    per = (M + nchunk - 1) // nchunk
    th2 = theta * theta
    for ch in prange(nchunk):
        stack = np.empty(4096, np.int64)
        a = np.empty(nk)
        t0 = ch * per
        t1 = min(M, t0 + per)
        for t in range(t0, t1):
            x0 = tgt[t, 0]
            x1 = tgt[t, 1]
            x2 = tgt[t, 2]
            e0 = 0.0
            e1 = 0.0
            e2 = 0.0
            f0 = 0.0
            f1 = 0.0
            f2 = 0.0
            exs = ex_ptr[t]
            exe = ex_ptr[t + 1]
            sp = 0
            stack[0] = 0
            sp = 1
            while sp > 0:
                sp -= 1
                c = stack[sp]
                z0 = x0 - center[c, 0]
                z1 = x1 - center[c, 1]
                z2 = x2 - center[c, 2]
                r2 = z0 * z0 + z1 * z1 + z2 * z2
                hit = False
                for s in range(exs, exe):
                    j = ex_ids[s]
                    if _ball_hits_box(sph_c[j, 0], sph_c[j, 1], sph_c[j, 2], sph_r[j], lo, hi, c):
                        hit = True
                        break
                if (not hit) and radius[c] * radius[c] < th2 * r2:
                    # far: Taylor recurrence
                    inv = 1.0 / r2
                    a[0] = np.sqrt(inv)
                    for k in range(1, nk):
                        n = deg[k]
                        v = 0.0
                        i0 = minus1[k, 0]
                        if i0 >= 0:
                            v += z0 * a[i0]
                        i1 = minus1[k, 1]
                        if i1 >= 0:
                            v += z1 * a[i1]
                        i2 = minus1[k, 2]
                        if i2 >= 0:
                            v += z2 * a[i2]
                        v *= (2.0 * n - 1.0)
                        w = 0.0
                        j0 = minus2[k, 0]
                        if j0 >= 0:
                            w += a[j0]
                        j1 = minus2[k, 1]
                        if j1 >= 0:
                            w += a[j1]
                        j2 = minus2[k, 2]
                        if j2 >= 0:
                            w += a[j2]
                        a[k] = (v - (n - 1.0) * w) * inv / n
                    for k in range(nlow):
                        m = mom[c, k]
                        e0 += m * (ks[k, 0] + 1) * a[plus1[k, 0]]
                        e1 += m * (ks[k, 1] + 1) * a[plus1[k, 1]]
                        e2 += m * (ks[k, 2] + 1) * a[plus1[k, 2]]
                elif nchild[c] == 0:
                    check = hit
                    for ii in range(start[c], end[c]):
                        if check:
                            g = sgroup[ii]
                            skip = False
                            for s in range(exs, exe):
                                if ex_ids[s] == g:
                                    skip = True
                                    break
                            if skip:
                                continue
                        d0 = x0 - spts[ii, 0]
                        d1 = x1 - spts[ii, 1]
                        d2 = x2 - spts[ii, 2]
                        rr = d0 * d0 + d1 * d1 + d2 * d2
                        if rr > 0.0:
                            s3 = sq[ii] / (rr * np.sqrt(rr))
                            f0 += s3 * d0
                            f1 += s3 * d1
                            f2 += s3 * d2
                else:
                    for o in range(nchild[c]):
                        stack[sp] = child[c, o]
                        sp += 1
            out[t, 0] += (e0 + f0) * INV_FOUR_PI
            out[t, 1] += (e1 + f1) * INV_FOUR_PI
            out[t, 2] += (e2 + f2) * INV_FOUR_PI


class _Tree:
    """Octree over fixed source positions; charges may change between evaluations."""

    def __init__(self, points, leaf_size=48, group=None):
        pts = np.ascontiguousarray(points, float)
        self.n = pts.shape[0]
        (self.perm, self.start, self.end, self.child, self.nchild, self.lo,
         self.hi) = _build_tree(pts, int(leaf_size))
        self.spts = np.ascontiguousarray(pts[self.perm])
        g = np.full(self.n, -1, np.int64) if group is None else np.asarray(group, np.int64)
        self.sgroup = np.ascontiguousarray(g[self.perm])
        ncell = self.start.size
        self.center = np.empty((ncell, 3))
        self.radius = np.empty(ncell)
        self._P = None

    def evaluate(self, q, targets, tol, ex_ptr=None, ex_ids=None, sph_c=None, sph_r=None,
                 out=None):
        theta, P = tol_to_params(tol)
        ks, deg, m1, m2, p1, nlow = _mi(P)
        sq = np.ascontiguousarray(np.asarray(q, float).ravel()[self.perm])
        mom = np.empty((self.start.size, nlow))
        _moments(self.spts, sq, self.start, self.end, self.lo, self.hi, ks, nlow,
                 self.center, self.radius, mom)
        tg = np.ascontiguousarray(targets, float)
        M = tg.shape[0]
        if ex_ptr is None:
            ex_ptr = np.zeros(M + 1, np.int64)
            ex_ids = np.zeros(1, np.int64)
            sph_c = np.zeros((1, 3))
            sph_r = np.zeros(1)
        if out is None:
            out = np.zeros((M, 3))
        _evaluate(tg, self.spts, sq, self.sgroup, self.start, self.end, self.child, self.nchild,
                  self.lo, self.hi, self.center, self.radius, mom, ks, deg, m1, m2, p1, nlow,
                  float(theta), ex_ptr, ex_ids, sph_c, sph_r, out)
        return out


# ----------------------------------------------------------------------------- public
def _check_points(name, x):
    a = np.asarray(x, float)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (M, 3), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    return np.ascontiguousarray(a)


def _check_sources(sources, charges):
    s = _check_points("sources", sources)
    q = np.asarray(charges, float)
    if q.shape != (s.shape[0],):
        raise ValueError(f"charges must have shape ({s.shape[0]},), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError("charges must be finite")
    return s, np.ascontiguousarray(q)


def direct_field(sources, charges, targets=None):
    """O(M N) numba sum  E(x) = sum_j q_j (x - x_j) / (4 pi |x - x_j|^3)  (no eps0).

    targets default to the sources, with the self term (r = 0) excluded.
    Units: [charge]/m^2 (divide by eps0 for V/m if q in C).
    """
    s, q = _check_sources(sources, charges)
    t = s if targets is None else _check_points("targets", targets)
    out = np.empty((t.shape[0], 3))
    direct_field_kernel(np.ascontiguousarray(s[:, 0]), np.ascontiguousarray(s[:, 1]),
                        np.ascontiguousarray(s[:, 2]), q, t, out)
    return out


def treecode_field(sources, charges, targets=None, *, tol=1e-4, leaf_size=48):
    """Treecode approximation of :func:`direct_field`; see module docstring for tol -> (theta, p)."""
    s, q = _check_sources(sources, charges)
    t = s if targets is None else _check_points("targets", targets)
    tol_to_params(tol)
    tree = _Tree(s, leaf_size)
    return tree.evaluate(q, t, tol)
