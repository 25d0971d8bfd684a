"""Tribo-charges of the primaries: the exponential distribution of Eq. (23).

``N(sigma_f/sigma_0) ~ exp(-0.87 |sigma_f/sigma_0|)``: the magnitude
``|sigma_f|/sigma_0`` is exponentially distributed with rate 0.87 (mean 1.149);
half of the particles (rounded down) are positive and the rest negative, the
signs assigned by a random permutation.  One realization per seed
(``numpy.random.default_rng(seed)``), so a run is reproducible from its seed.
The net free charge of particle i is ``q_i = 4 pi r_p^2 sigma_f,i`` [C]
(uniform free charge on the patch shell r_p, Sec. II C).
"""
from __future__ import annotations

import math

import numpy as np

RATE = 0.87  # Eq. (23)


def exponential_surface_charges(n: int, sigma0: float, seed: int) -> np.ndarray:
    """Free surface charge densities sigma_f [C/m^2] of ``n`` particles (Eq. 23)."""
    if int(n) != n or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n}")
    if not (math.isfinite(sigma0) and sigma0 >= 0):
        raise ValueError(f"sigma0 must be finite and >= 0 C/m^2, got {sigma0}")
    if int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed}")
    rng = np.random.default_rng(int(seed))
    magnitude = rng.exponential(1.0 / RATE, size=int(n)) * sigma0
    signs = np.where(np.arange(int(n)) < n // 2, 1.0, -1.0)
    return magnitude * rng.permutation(signs)


def net_charges(sigma_f: np.ndarray, rp) -> np.ndarray:
    """q_i = 4 pi r_p,i^2 sigma_f,i [C]: Eq. 23's density on each particle's surface; ``rp`` [m]
    is one radius for all or one per particle."""
    rp = np.asarray(rp, dtype=float)
    if not np.all(rp > 0):
        raise ValueError(f"rp must be > 0 m, got {rp.min() if rp.size else rp}")
    return 4.0 * math.pi * rp * rp * np.asarray(sigma_f, dtype=float)
