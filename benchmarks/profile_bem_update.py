#!/usr/bin/env python3
"""Where the time of one BEM update goes (issue 7): cProfile of warm updates, before and after.

    python benchmarks/profile_bem_update.py [--updates 20] [--n-patches 392] [--top 8]

The DEM-like workload of benchmarks/bem_benchmark.py: the 50-sphere agglomerate of seed 1
(kappa_p = 10, exponential charges), each update moves every sphere by ~0.35 % r_p and
warm-starts from the previous one.  Profiles the solver (rotation-based exact M2L,
coefficient-space forces) and prints the share of the total time spent in the top
functions (own time, numba kernels appear as one call each).  (The earlier sampled-M2L
path it was compared with is retired: docs/accuracy_report.md.)
"""
from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def workload():
    from lammps_plugin.agglomerate import read_data
    from lammps_plugin.charges import exponential_surface_charges, net_charges

    x = read_data(ROOT / "inputs" / "agglomerates" / "agglomerate_seed1.data").positions
    q = net_charges(exponential_surface_charges(len(x), 5e-6, 1), 10e-6)
    return x, q


def profile(n_patches, updates, top):
    from lammps_plugin.bem import Solver

    x, q = workload()
    rng = np.random.default_rng(0)
    s = Solver(np.full(len(x), 10e-6), q, 10.0, n_patches=n_patches)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for _ in range(3):                       # compile + first warm start, not profiled
            s.solve(x + 0.002e-5 * rng.standard_normal(x.shape))
        pr = cProfile.Profile()
        t0 = time.perf_counter()
        pr.enable()
        for _ in range(updates):
            s.solve(x + 0.002e-5 * rng.standard_normal(x.shape))
        pr.disable()
    wall = (time.perf_counter() - t0) / updates
    st = pstats.Stats(pr, stream=io.StringIO())
    total = sum(v[2] for v in st.stats.values())
    rows = sorted(((v[2], f"{Path(k[0]).name}:{k[2]}") for k, v in st.stats.items()), reverse=True)[:top]
    return wall, [(name, t / updates, t / total) for t, name in rows]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--updates", type=int, default=20)
    p.add_argument("--n-patches", type=int, default=392)
    p.add_argument("--top", type=int, default=8)
    a = p.parse_args(argv)
    wall, rows = profile(a.n_patches, a.updates, a.top)
    print(f"{wall:.4f} s per warm update (mean of {a.updates}), 50 spheres, {a.n_patches} nodes")
    print(f"{'function (own time)':>48} {'s/update':>9} {'share':>6}")
    for name, t, share in rows:
        print(f"{name:>48} {t:9.4f} {100 * share:5.1f}%")
    return 0


if __name__ == "__main__":
    sys.exit(main())
