#!/usr/bin/env python3
"""The paper's own BEM, as a method point for the accuracy report (Eqs. 13-18, exactly as written).

Flat triangular patches (near-uniform Fibonacci points + scipy ConvexHull: 2n - 4 triangles,
392 for n = 198), centroid collocation, I_ii = 0, dense solve of Eq. 17, forces by Eq. 11 with
the field of Eq. 18 (all other patches).  Small systems only (dense O(N_tot^2)); used to put
the paper's discretization on the error-vs-run-time plot next to lammps_plugin.bem.

    python benchmarks/paper_bem.py     # two spheres, gap 0.06 r_p, kappa_p = 10: error vs patches
"""
from __future__ import annotations

import math
import time

import numpy as np
from scipy.spatial import ConvexHull

from lammps_plugin.constants import EPS0  # noqa: E402


def sphere_mesh(n_patches: int):
    """Unit-sphere mesh: flat-triangle centroids, outward unit normals, flat areas (not rescaled, as in the paper)."""
    if n_patches % 2 or n_patches < 8:
        raise ValueError(f"n_patches must be even and >= 8, got {n_patches}")
    n = (n_patches + 4) // 2
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = math.pi * (1 + 5**0.5) * k
    p = np.c_[np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z]
    tri = ConvexHull(p).simplices
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    cen = (a + b + c) / 3
    nrm = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(nrm, axis=1)
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    nrm *= np.sign((nrm * cen).sum(axis=1))[:, None]   # outward
    return cen, nrm, area


def solve(centers, radius, charges, kappa_p, kappa_0=1.0, n_patches=392):
    """Forces (N, 3) [N] by the paper's discretization (Eq. 17 dense, I_ii = 0, Eq. 11 + 18)."""
    cen, nrm, area = sphere_mesh(n_patches)
    N = len(centers)
    r = (centers[:, None, :] + radius * cen[None]).reshape(-1, 3)
    nv = np.tile(nrm, (N, 1))
    a = np.tile(area * radius**2, N)
    owner = np.repeat(np.arange(N), len(cen))
    sig_f = np.repeat(np.asarray(charges) / (4 * math.pi * radius**2), len(cen))
    kbar, dk = (kappa_p + kappa_0) / 2, kappa_0 - kappa_p
    d = r[:, None, :] - r[None, :, :]
    dist3 = np.linalg.norm(d, axis=2) ** 3
    np.fill_diagonal(dist3, np.inf)                      # I_ii = 0
    I = d / (4 * math.pi * dist3[:, :, None])            # Eq. 15
    K = np.einsum("ik,ijk->ij", nv, I) * a[None, :]      # n_i . I_ij a_j
    A = kbar * np.eye(len(r)) + dk * K                   # Eq. 14
    b = (1 - kbar) * sig_f - dk * K @ sig_f              # Eq. 16
    sig_b = np.linalg.solve(A, b)                        # Eq. 13
    s = sig_f + sig_b
    E = np.einsum("ijk,j->ik", I, s * a) / EPS0          # Eq. 18
    F = np.zeros((N, 3))
    np.add.at(F, owner, kappa_0 * (s * a)[:, None] * E)  # Eq. 11a
    return F


def main():
    from lammps_plugin.bem.reference import solve_reference

    rp, s0 = 10e-6, 5e-6
    q0 = 4 * math.pi * rp**2 * s0
    print("paper discretization, two spheres, gap 0.06 rp, kappa_p = 10")
    print(f"{'charges':>10} {'patches':>8} {'F [N]':>11} {'exact [N]':>11} {'error':>8} {'time [s]':>9}")
    for s1, s2 in ((1, -1), (1, 3), (1, 10)):
        c = np.array([[0, 0, 0], [0, 0, 2.06 * rp]])
        q = np.array([s1, s2]) * q0
        ref = solve_reference(c, rp, q, 10.0, tol=1e-9).forces[1, 2]
        fc = q[0] * q[1] / (4 * math.pi * EPS0 * (2.06 * rp) ** 2)
        for n in (92, 392, 1568):
            t0 = time.perf_counter()
            f = solve(c, rp, q, 10.0, n_patches=n)[1, 2]
            t = time.perf_counter() - t0
            print(f"{f'({s1},{s2})':>10} {n:8d} {f:11.3e} {ref:11.3e} {abs(f - ref) / max(abs(ref), abs(fc)):8.2%} {t:9.2f}")


if __name__ == "__main__":
    main()
