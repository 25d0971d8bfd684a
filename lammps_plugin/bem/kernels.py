"""Numba direct-sum kernel of point charges (the treecode's leaf sum and ``direct_field``).

All field kernels compute the *vacuum-kernel field without eps0*,

    e(x) = sum_j q_j (x - y_j) / (4 pi |x - y_j|^3)          [C/m^2 if q in C]

so that the physical field is ``E = e / eps0`` (Eqs. 4-6, 15, 18 of the paper) and
the potential ``psi = p / eps0`` with ``p(x) = sum_j q_j / (4 pi |x - y_j|)`` [C/m].
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

FOUR_PI = 4.0 * np.pi
INV_FOUR_PI = 1.0 / FOUR_PI


@njit(parallel=True, fastmath=True, cache=True)
def direct_field_kernel(sx, sy, sz, q, tgt, out):
    """O(M N) field sum  e(x_t) = sum_j q_j (x_t - y_j)/(4 pi |x_t - y_j|^3).

    Sources as separate coordinate arrays (vectorisable).  Source-target pairs
    at zero distance are skipped (the self-term exclusion when the targets are
    the sources).  ``out`` (M, 3) is overwritten.
    """
    M = tgt.shape[0]
    N = sx.shape[0]
    for t in prange(M):
        x0 = tgt[t, 0]
        x1 = tgt[t, 1]
        x2 = tgt[t, 2]
        e0 = 0.0
        e1 = 0.0
        e2 = 0.0
        for j in range(N):
            d0 = x0 - sx[j]
            d1 = x1 - sy[j]
            d2 = x2 - sz[j]
            r2 = d0 * d0 + d1 * d1 + d2 * d2
            s = q[j] / (r2 * np.sqrt(r2)) if r2 > 0.0 else 0.0
            e0 += s * d0
            e1 += s * d1
            e2 += s * d2
        out[t, 0] = e0 * INV_FOUR_PI
        out[t, 1] = e1 * INV_FOUR_PI
        out[t, 2] = e2 * INV_FOUR_PI
