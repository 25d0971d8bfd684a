#!/usr/bin/env python3
"""The FMM's far field for the truncated polarization models against its cells' degree (a table).

    python3 benchmarks/bench_fmm_cell_degree.py [--sizes 4000,10000] [--degrees 5,2] [--cells 0,9,13]
                                                [--rounds 3]

Workload: ``packed_ball(N)`` (lammps_plugin/bem/testing.py), r_p = 10 um, spheres of degree L
(``--degrees``: 5 is ``npatch 72``, 2 is ``npatch 18``) with random exterior series, one
evaluation of the local expansions (degree L + 1) of all other spheres on every sphere by
:func:`lammps_plugin.bem.fmm.m2l_local_fmm` at truncation tolerance 1e-5 (the solver's field
tolerance), interaction lists built once per (N, L, cell degree) and not timed.  The cells'
degree is ``spheretree.CELL_DEGREE`` set to each of ``--cells`` in turn (0: the cells truncated at
L, as before; the solver uses 13), the rounds interleaved so that every row sees the same load;
best of ``--rounds`` [s].  Printed per sphere: the near pairs (sphere by sphere) and the cell M2L
of its leaf, and the evaluation's error against the cells of the last ``--cells`` entry
(max |B - B_ref| / max |B_ref|; every row is within 1e-5 of the pair-by-pair sum, tests/test_bem_fmm.py).
Run with NUMBA_NUM_THREADS=1 for one core's cost.  Ctrl-C stops with one line (exit 130).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from lammps_plugin.cli import Parser, interruptible  # noqa: E402  one-line errors, exit 2

RP = 10e-6
TOL = 1e-5


def _ints(p, text, name, lo):
    try:
        vals = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        vals = []
    if not vals or min(vals) < lo:
        p.error(f"argument --{name}: {text!r}; allowed: a comma-separated list of integers >= {lo}")
    return vals


def table(sizes, degrees, cells, rounds):
    import numpy as np

    from lammps_plugin.bem import fmm, spheretree
    from lammps_plugin.bem.testing import packed_ball

    print(f"FMM far field, truncation tolerance {TOL:g}, best of {rounds}")
    print("| N | L | cell degree | theta | near pairs / sphere | M2L / leaf sphere | time [s] | / cells at L | "
          "error vs last |")
    print("|---|---|---|---|---|---|---|---|---|")
    for n in sizes:
        x = packed_ball(n, RP, seed=1)
        r = np.full(n, RP)
        tree = spheretree.build_tree(x, r)
        for L in degrees:
            C = np.random.default_rng(4).standard_normal((n, (L + 1) ** 2)) * 1e-6
            lists, best, out = {}, {}, {}
            for cd in cells:
                spheretree.CELL_DEGREE = cd
                lists[cd] = fmm.interaction_lists(tree, fmm.list_acceptance(L, TOL))
            fmm.m2l_local_fmm(x, r, C, L, L + 1, TOL, tree, lists[cells[0]])   # compiles, not timed
            for _ in range(rounds):
                for cd in cells:
                    spheretree.CELL_DEGREE = cd
                    t0 = time.perf_counter()
                    out[cd] = fmm.m2l_local_fmm(x, r, C, L, L + 1, TOL, tree, lists[cd])
                    best[cd] = min(best.get(cd, np.inf), time.perf_counter() - t0)
            ref = out[cells[-1]]
            for cd in cells:
                li = lists[cd]
                near = sum(int(tree.count[A]) * int(tree.count[B]) for A in range(len(tree.z))
                           for B in li.near_src[li.near_ptr[A]:li.near_ptr[A + 1]]) / n
                # every M2L into a cell serves the spheres below it: count per sphere along its path
                m2l_cell = np.diff(li.m2l_ptr)
                up = np.zeros(len(tree.z), np.int64)
                up[0] = m2l_cell[0]
                for k in range(len(tree.z)):                      # breadth first: parents first
                    for c in range(tree.child0[k], tree.child0[k] + tree.nchild[k]):
                        up[c] = up[k] + m2l_cell[c]
                m2l = float(np.mean(up[li.leaf_of]))
                err = np.abs(out[cd] - ref).max() / np.abs(ref).max()
                base = best[cells[0]]
                print(f"| {n:,} | {L} | {max(L, cd)} | {li.theta:.3f} | {near:.0f} | "
                      f"{m2l:.0f} | {best[cd]:.3f} | {best[cd] / base:.2f} | {err:.1e} |", flush=True)
    spheretree.CELL_DEGREE = 13


def main(argv=None):
    p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", default="4000,10000")
    p.add_argument("--degrees", default="5,2")
    p.add_argument("--cells", default="0,9,13", help="CELL_DEGREE values (0: cells at the spheres' L)")
    p.add_argument("--rounds", type=int, default=3)
    a = p.parse_args(argv)
    sizes = _ints(p, a.sizes, "sizes", 200)
    degrees = _ints(p, a.degrees, "degrees", 1)
    cells = _ints(p, a.cells, "cells", 0)
    if max(degrees) > 13:
        p.error(f"argument --degrees: {a.degrees!r}; allowed: degrees 1..13 (L = 13 is the full model, 392 nodes)")
    if max(cells) > 13:
        p.error(f"argument --cells: {a.cells!r}; allowed: cell degrees 0..13 (0: the spheres' own L; the solver's is 13)")
    if a.rounds < 1:
        p.error(f"argument --rounds: {a.rounds}; allowed: integers >= 1")
    return interruptible(lambda: table(sizes, degrees, cells, a.rounds))


if __name__ == "__main__":
    sys.exit(main())
