#!/usr/bin/env python3
"""BEM cost against the number of spheres: the FMM against the treecode (prints a table).

    python3 benchmarks/bench_bem_scale.py [--sizes 50,1000,4000,10000] [--far-field fmm,tree]
                                          [--updates 2] [--pairs-up-to 4000] [--npatch 392] [--csv FILE]

Workload: ``packed_ball(N)`` (lammps_plugin/bem/testing.py: jittered fcc ball, every sphere
with ~12 neighbours 0.06-0.26 r_p apart), r_p = 10 um, kappa_p = 10, ``--npatch`` nodes (392:
the full model, L = 13; 72: L = 5; 18: L = 2), tol 1e-4,
Eq. 23 charges (sigma0 5e-6 C/m^2, seed 1).  Each (N, far field) runs in a fresh
subprocess: one cold solve, then ``--updates`` warm updates, each after every sphere moved
by a normal random 0.35 % r_p per coordinate from the packing (the motion between two
updates); reported: the median warm update [s], per sphere [ms], GMRES iterations, the
child's peak resident memory (ru_maxrss) [GB].  N < 200 has no octree (pair by pair,
serial kernels), whatever the far-field column says.

FMM error: one evaluation of the local expansions of all other spheres on every sphere
(degree L + 1, truncation tolerance 1e-5 = the solver's field tolerance), FMM and treecode
against the pair-by-pair sum, max |B - B_pairs| / max |B_pairs|, for N <= --pairs-up-to.
Ctrl-C stops with one line (exit 130); rows already printed stand.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from lammps_plugin.cli import Parser  # noqa: E402  one-line errors, exit 2

CHILD = r"""
import json, resource, sys, time, warnings
import numpy as np
sys.path.insert(0, {root!r})
warnings.simplefilter("ignore")
from lammps_plugin.bem import Solver, spheretree, translate, fmm
from lammps_plugin.bem.testing import packed_ball
from lammps_plugin.charges import exponential_surface_charges, net_charges
N, ff, updates, pairs, npatch = {n}, {ff!r}, {updates}, {pairs}, {npatch}
RP = 10e-6
x = packed_ball(N, RP, seed=1)
q = net_charges(exponential_surface_charges(N, 5e-6, 1), RP)
S = Solver(np.full(N, RP), q, 10.0, n_patches=npatch, tol=1e-4, far_field=ff)
t = time.perf_counter(); r = S.solve(x); cold = time.perf_counter() - t
rng = np.random.default_rng(3)
warm, its = [], []
for _ in range(updates):
    y = x + 0.0035 * RP * rng.standard_normal(x.shape)
    t = time.perf_counter(); r = S.solve(y); warm.append(time.perf_counter() - t)
    its.append(r.iterations)
out = dict(N=N, far_field=ff, cold_s=cold, warm_s=float(np.median(warm)),
           iterations=float(np.mean(its)), residual=r.residual,
           maxrss_gb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20)
if pairs and N >= 200:
    L = S.L
    C = np.asarray(r.coefficients)
    tabs = translate.sparse_tables(L)
    Bp = np.empty((N, (L + 2) ** 2))
    translate.m2l_local(x, S.radii, C, L, L + 1, L, np.log(1e-5), *tabs, Bp, np.arange(N))
    tree = spheretree.build_tree(x, S.radii)
    if ff == "fmm":
        B = fmm.m2l_local_fmm(x, S.radii, C, L, L + 1, 1e-5, tree)
    else:
        B = np.empty_like(Bp)
        spheretree.local_expansions(x, S.radii, C, L, L + 1, 1e-5, tree, B, np.arange(N))
    out["error_vs_pairs"] = float(np.abs(B - Bp).max() / np.abs(Bp).max())
print(json.dumps(out))
"""


def _list(p, text, conv, name, allowed):
    try:
        vals = [conv(v) for v in text.split(",") if v.strip()]
    except ValueError:
        vals = []
    if not vals or not all(allowed(v) for v in vals):
        p.error(f"argument --{name}: {text!r}; allowed: a comma-separated list of {allowed.__doc__}")
    return vals


def main(argv=None):
    p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", default="50,1000,4000,10000")
    p.add_argument("--far-field", default="fmm,tree")
    p.add_argument("--updates", type=int, default=2)
    p.add_argument("--pairs-up-to", type=int, default=4000)
    p.add_argument("--npatch", type=int, default=392, choices=(392, 72, 18),
                   help="nodes per sphere: the polarization model (392: L = 13, 72: L = 5, 18: L = 2)")
    p.add_argument("--csv", default=None, help="also write the rows to this (new) file")
    a = p.parse_args(argv)

    def size(n):
        """integers >= 2"""
        return n >= 2

    def field(f):
        """'fmm' or 'tree'"""
        return f in ("fmm", "tree")

    sizes = _list(p, a.sizes, int, "sizes", size)
    fields = _list(p, a.far_field, str.strip, "far-field", field)
    if a.updates < 1:
        p.error(f"argument --updates: {a.updates}; allowed: integers >= 1")
    if a.csv and Path(a.csv).exists():
        p.error(f"argument --csv: {a.csv} exists; allowed: a new file name (nothing is overwritten)")
    rows = []
    print(f"{a.npatch} nodes (L = {{392: 13, 72: 5, 18: 2}}[a.npatch]), kappa_p = 10, tol 1e-4")
    print("| N | far field | cold solve [s] | warm update [s] | per sphere [ms] | GMRES it. | peak RSS [GB] | error vs pairs |")
    print("|---|---|---|---|---|---|---|---|")
    try:
        for n in sizes:
            for ff in (fields if n >= 200 else fields[:1]):
                code = CHILD.format(root=str(ROOT), n=n, ff=ff, updates=a.updates,
                                    pairs=int(n <= a.pairs_up_to), npatch=a.npatch)
                res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                     env=dict(os.environ))
                if res.returncode != 0:
                    tail = (res.stderr.strip().splitlines() or ["(no output)"])[-1]
                    raise SystemExit(f"error: N = {n}, {ff}: the child failed: {tail}")
                r = json.loads(res.stdout.strip().splitlines()[-1])
                rows.append(r)
                err = f"{r['error_vs_pairs']:.1e}" if "error_vs_pairs" in r else "-"
                print(f"| {n:,} | {ff if n >= 200 else 'pairs'} | {r['cold_s']:.2f} | {r['warm_s']:.3f} | "
                      f"{1e3 * r['warm_s'] / n:.2f} | {r['iterations']:.1f} | {r['maxrss_gb']:.2f} | {err} |",
                      flush=True)
    except KeyboardInterrupt:
        print("error: interrupted; the rows above are complete", file=sys.stderr)
        return 130
    if a.csv:
        with open(a.csv, "x", newline="") as f:
            w = csv.DictWriter(f, fieldnames=sorted({k for r in rows for k in r}))
            w.writeheader()
            w.writerows(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
