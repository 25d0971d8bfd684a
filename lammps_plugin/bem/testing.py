"""Test/benchmark helpers: reproducible dense agglomerates of equal spheres."""
from __future__ import annotations

import numpy as np


def random_agglomerate(n, radius=10e-6, gap=0.06, seed=0, n_candidates=64):
    """Dense cluster of ``n`` spheres grown by sequential attachment (SI units).

    Every new sphere touches an existing one at surface gap ``gap * radius``
    (the paper's double-shell contact gap is 2 * 3% r_p = 0.06 r_p) and no pair
    is closer than that; among ``n_candidates`` random attachment sites the one
    nearest to the centroid is kept, giving a compact agglomerate with many
    near-contacts.  Returns centers (n, 3) [m].
    """
    rng = np.random.default_rng(seed)
    dmin = (2.0 + gap) * radius
    c = np.zeros((n, 3))
    for k in range(1, n):
        best, bestd = None, np.inf
        cen = c[:k].mean(axis=0)
        for _ in range(n_candidates):
            j = rng.integers(k)
            u = rng.standard_normal(3)
            u /= np.linalg.norm(u)
            p = c[j] + dmin * u
            d = np.linalg.norm(c[:k] - p, axis=1)
            if np.all(d >= dmin * (1 - 1e-12)):
                dc = np.linalg.norm(p - cen)
                if dc < bestd:
                    best, bestd = p, dc
        if best is None:
            raise RuntimeError("could not place sphere; increase n_candidates")
        c[k] = best
    return c - c.mean(axis=0)


def packed_ball(n, radius=10e-6, gap=0.06, jitter=0.1, seed=0):
    """``n`` equal spheres on a jittered face-centred cubic lattice, the n sites nearest
    to a random origin (a compact ball, packing fraction ~0.6), SI units.

    Lattice nearest-neighbour distance (2 + gap + jitter) * radius; each centre moved by
    a uniform random vector of length <= jitter * radius / 2, so every surface gap lies
    in [gap, gap + 2 jitter] * radius: every sphere has ~12 near-contacts, as in the
    interior of a packed agglomerate.  Returns centers (n, 3) [m], centroid at 0.
    """
    rng = np.random.default_rng(seed)
    a = (2.0 + gap + jitter) * radius * np.sqrt(2.0)         # cubic cell edge
    m = int(np.ceil((n / 4.0) ** (1.0 / 3.0))) + 2
    g = np.arange(-m, m + 1)
    cube = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3).astype(float)
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    sites = (cube[:, None, :] + basis[None]).reshape(-1, 3) * a
    origin = rng.uniform(-0.5, 0.5, 3) * a
    sites = sites[np.argsort(np.linalg.norm(sites - origin, axis=1), kind="stable")[:n]]
    u = rng.standard_normal((n, 3))
    u *= (0.5 * jitter * radius * rng.uniform(0, 1, n) ** (1.0 / 3.0)
          / np.linalg.norm(u, axis=1))[:, None]
    c = sites + u
    return c - c.mean(axis=0)
