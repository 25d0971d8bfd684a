#!/usr/bin/env python3
"""Cost of a warm BEM update against the polarization model's degree, for one agglomerate.

    python3 benchmarks/bench_truncated_models.py [--data FILE] [--npatch 392,72,18] [--updates 3]

Workload: the agglomerate of ``--data`` (default the 1,000-primary packing,
inputs/agglomerates/agglomerate_np1000_seed1.data), r_p = 10 um, kappa_p = 10, tol 1e-4, Eq. 23
charges (sigma0 5e-6 C/m^2, realization 1).  Per patch count (= 2 (L+1)^2 nodes: 392 -> L = 13,
72 -> 5, 18 -> 2): one cold solve, then ``--updates`` warm updates, each after every sphere moved
by a normal random 0.35 % r_p per coordinate; prints the cold solve, the median warm update and
its ratio to the first model's, with the GMRES iterations.  The models run one after the other in
this process: compare the ratios, measured under the same load.  Ctrl-C stops with one line (exit
130); rows already printed stand.
"""
from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from lammps_plugin.cli import Parser, interruptible  # noqa: E402  one-line errors, exit 2

RP = 10e-6


def table(data: Path, npatches: list[int], updates: int) -> None:
    import numpy as np

    from lammps_plugin import agglomerate as A
    from lammps_plugin.bem import Solver
    from lammps_plugin.charges import exponential_surface_charges, net_charges

    d = A.read_data(data)
    n = len(d.radii)
    q = net_charges(exponential_surface_charges(n, 5e-6, 1), RP)
    print(f"{data.name}: {n} spheres, kappa_p = 10, tol 1e-4")
    print("| nodes | L | cold solve [s] | warm update [s] | / first | GMRES it. |")
    print("|---|---|---|---|---|---|")
    first = None
    for npatch in npatches:
        rng = np.random.default_rng(2)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")          # the low-L models warn of unresolved contacts
            S = Solver(np.full(n, RP), q, 10.0, n_patches=npatch, tol=1e-4)
            c = d.positions.copy()
            t0 = time.perf_counter()
            S.solve(c)
            cold = time.perf_counter() - t0
            warm, its = [], []
            for _ in range(updates):
                c = c + rng.normal(0.0, 3.5e-3 * RP, c.shape)
                t0 = time.perf_counter()
                its.append(S.solve(c).iterations)
                warm.append(time.perf_counter() - t0)
        w = float(np.median(warm))
        first = first or w
        print(f"| {npatch} | {S.L} | {cold:.2f} | {w:.3f} | {w / first:.2f} | {', '.join(map(str, its))} |",
              flush=True)


def main(argv=None):
    p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", default=str(ROOT / "inputs" / "agglomerates" / "agglomerate_np1000_seed1.data"))
    p.add_argument("--npatch", default="392,72,18")
    p.add_argument("--updates", type=int, default=3)
    a = p.parse_args(argv)
    from lammps_plugin.bem.mesh import valid_n_patches
    try:
        npatches = [int(s) for s in a.npatch.split(",")]
    except ValueError:
        npatches = []
    allowed = valid_n_patches()
    if not npatches or any(k not in allowed for k in npatches):
        p.error(f"argument --npatch: {a.npatch!r}; allowed: comma-separated values of 2 (L+1)^2, L >= 1 "
                f"({', '.join(map(str, allowed[:6]))}, ...)")
    if a.updates < 1:
        p.error(f"argument --updates: {a.updates}; allowed: integers >= 1")
    data = Path(a.data)
    if not data.is_file():
        p.error(f"argument --data: {data} is not a file; allowed: a LAMMPS data file of an agglomerate")
    return interruptible(lambda: table(data, npatches, a.updates))


if __name__ == "__main__":
    sys.exit(main())
