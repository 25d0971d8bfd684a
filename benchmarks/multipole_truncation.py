#!/usr/bin/env python3
"""Force error of the truncated-polarization models against the exact solution (issue 13, part 3).

    python benchmarks/multipole_truncation.py

Models: the point-charge model (no polarization: Coulomb forces of the free charges) and the
spectral BEM truncated at degree L = 1 (charges + induced dipoles: the self-consistent
point-dipole model, tests/test_bem_low_degree.py), 2, 3, 5 and 13 (npatch = 2 (L+1)^2 =
8, 18, 32, 72, 392).  Two spheres, kappa_p = 10, charges (sigma0, -sigma0) and (sigma0,
3 sigma0) at surface gaps 0.06, 0.5 and 2 r_p against the exact multipole re-expansion
solution (lammps_plugin.bem.reference, tol 1e-9): |F - F_exact| / max(|F_exact|, |F_Coulomb|).
Then a 50-sphere agglomerate (the impact's primaries, gap 0.06 r_p between neighbours,
charges of Eq. 23) against L = 27 (npatch 1568): max_i |F_i - F_i,ref| / max_i |F_i,ref|, and
the median wall time of a warm solve (tol 1e-4) on this machine.  Prints markdown tables.
"""
from __future__ import annotations

import math
import time
import warnings

import numpy as np

from lammps_plugin.bem import Solver, solve
from lammps_plugin.bem.reference import solve_reference
from lammps_plugin.bem.testing import random_agglomerate
from lammps_plugin.charges import exponential_surface_charges, net_charges
from lammps_plugin.constants import EPS0

RP, SIGMA0 = 10e-6, 5e-6
Q0 = 4 * math.pi * RP**2 * SIGMA0
DEGREES = (1, 2, 3, 5, 13)


def coulomb(x, q):
    d = x[:, None, :] - x[None, :, :]
    r = np.linalg.norm(d, axis=2)
    np.fill_diagonal(r, np.inf)
    return (q[:, None, None] * q[None, :, None] * d / r[..., None] ** 3).sum(axis=1) / (4 * math.pi * EPS0)


def two_sphere_rows():
    rows = []
    for gap in (0.06, 0.5, 2.0):
        c = np.array([[0, 0, 0], [0, 0, (2 + gap) * RP]])
        for s1, s2 in ((1, -1), (1, 3)):
            q = np.array([s1, s2]) * Q0
            ref = solve_reference(c, RP, q, 10.0, tol=1e-9).forces[1, 2]
            fc = coulomb(c, q)[1, 2]
            scale = max(abs(ref), abs(fc))
            errs = {"point": abs(fc - ref) / scale}
            for L in DEGREES:
                f = solve(c, np.full(2, RP), q, 10.0, n_patches=2 * (L + 1) ** 2, tol=1e-9).forces[1, 2]
                errs[f"L={L}"] = abs(f - ref) / scale
            rows.append((gap, f"({s1}, {s2}) σ0", errs))
    return rows


def agglomerate_rows(n=50, seed=1):
    x = random_agglomerate(n, radius=RP, gap=0.06, seed=seed)     # touching double shells
    q = net_charges(exponential_surface_charges(n, SIGMA0, seed), RP)
    a = np.full(n, RP)
    ref = solve(x, a, q, 10.0, n_patches=1568, tol=1e-9).forces
    scale = np.abs(ref).max()
    out = {"point": (np.abs(coulomb(x, q) - ref).max() / scale, float("nan"))}
    rng = np.random.default_rng(0)
    for L in DEGREES:
        s = Solver(a, q, 10.0, n_patches=2 * (L + 1) ** 2, tol=1e-4)
        f = s.solve(x).forces
        ts = []
        for _ in range(7):
            t0 = time.perf_counter()
            s.solve(x + rng.normal(scale=1e-10, size=x.shape))
            ts.append(time.perf_counter() - t0)
        out[f"L={L}"] = (np.abs(f - ref).max() / scale, float(np.median(ts)))
    return out


def main():
    warnings.simplefilter("ignore")     # the resolution warnings: truncation is the point here
    cols = ["point"] + [f"L={L}" for L in DEGREES]
    print("| gap / r_p | charges | " + " | ".join(cols) + " |")
    print("|---|---|" + "---|" * len(cols))
    for gap, lab, errs in two_sphere_rows():
        print(f"| {gap:g} | {lab} | " + " | ".join(f"{errs[c]:.2g}" for c in cols) + " |")
    agg = agglomerate_rows()
    print()
    print("| 50 spheres (Eq. 23 charges, κp = 10) | " + " | ".join(cols) + " |")
    print("|---|" + "---|" * len(cols))
    print("| max force error / max force | " + " | ".join(f"{agg[c][0]:.2g}" for c in cols) + " |")
    print("| warm solve [ms] | – | " + " | ".join(f"{1e3 * agg[c][1]:.2g}" for c in cols[1:]) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
