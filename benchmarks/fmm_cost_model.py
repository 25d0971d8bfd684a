#!/usr/bin/env python3
"""Where a sphere's far-field work goes: operation counts of the FMM's interactions (a table).

    python3 benchmarks/fmm_cost_model.py [--sizes 50,2000] [--leaves 2,4,8] [--thetas 0.25,0.32,0.38,0.44]
    python3 benchmarks/fmm_cost_model.py --cell-degrees [--sizes 1000]

For packed balls (bem/testing.py:packed_ball, r_p = 10 um), 392 nodes (L = 13, local degree
14), truncation tolerance 1e-5: the dual-tree traversal of bem/fmm.py at each leaf size and
opening ratio theta, and for every interaction the degrees p, q that translate.py's rules
choose; an interaction costs ~ 2 (max(p, q) + 1)^3 (the four rotations) + (min + 1)^2 (p + q)/2
(the axial shift).  Printed per sphere, in units of one contact pair (p = 13, q = 14): the M2L
(cell to cell, shared by the target cell's spheres), the near field's sphere pairs and its
leaves taken whole.  theta > tol^(1/(L+1)) = 0.44 would break the tolerance at degree L.

``--cell-degrees``: the treecode (bem/spheretree.py, leaves of 8) for the truncated polarization
models L = 5 (72 nodes) and L = 2 (18 nodes) with the cells' series at a degree L_c >= L (accepted at
theta = tol^(1/(L_c+1)); the treecode uses L_c = spheretree.CELL_DEGREE = 13, measured times in
docs/performance.md): per sphere, the sphere pairs and cells taken,
and the cost in contact pairs of the full model, each interaction with a fixed 300 units on top
(the ~0.2 us a pair translation costs even at degree 1, against ~5-7 us a contact pair).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from lammps_plugin.cli import Parser  # noqa: E402  one-line errors, exit 2

L, Q, TOL = 13, 14, 1e-5


def degrees(ai, aj, D, L=L, Q=Q, cap=None):
    """(p, q) of translate._m2l_target for target scale ai, source scale aj, distance D (sources
    of degree ``cap``, default L; targets of degree L, locals Q)."""
    lt = np.log(TOL)
    p, q = (L if cap is None else cap), Q
    rp = aj / (D - ai)
    if rp < 1:
        p = min(p, max(int(np.ceil(lt / np.log(rp))) - 1, 1))
    rq = ai / (D - aj)
    if rq < 1:
        q = min(q, max(int(np.ceil(lt / np.log(rq))) - 2 + (Q - L), 1))
    return p, q


def cost(p, q):
    return 2 * (max(p, q) + 1) ** 3 + (min(p, q) + 1) ** 2 * (p + q) / 2


def per_sphere(n, leaf, theta, stride=7):
    from lammps_plugin.bem import fmm, spheretree
    from lammps_plugin.bem.testing import packed_ball

    a = 10e-6
    c = packed_ball(n, a, seed=1)
    t = spheretree.build_tree(c, np.full(n, a), leaf=leaf)
    li = fmm.interaction_lists(t, theta)
    m2l = sum(cost(*degrees(t.R[A], t.R[B], np.linalg.norm(t.z[A] - t.z[B])))
              for A in range(len(t.z)) for B in li.m2l_src[li.m2l_ptr[A]:li.m2l_ptr[A + 1]]) / n
    pairs = cells = 0.0
    targets = range(0, n, stride)
    for i in targets:
        A = li.leaf_of[i]
        for B in li.near_src[li.near_ptr[A]:li.near_ptr[A + 1]]:
            d = np.linalg.norm(c[i] - t.z[B])
            if B != A and t.count[B] > 1 and t.R[B] + a <= theta * d:
                cells += cost(*degrees(a, t.R[B], d))
            else:
                for j in t.perm[t.first[B]:t.first[B] + t.count[B]]:
                    if j != i:
                        pairs += cost(*degrees(a, a, np.linalg.norm(c[i] - c[j])))
    unit = cost(L, Q)
    return m2l / unit, pairs / len(targets) / unit, cells / len(targets) / unit


FIXED = 300


def cell_degrees(n, models=((13, (13,)), (5, (5, 7, 9, 11, 13)), (2, (2, 7, 9, 11, 13))), stride=5):
    """Rows (L, L_c, theta, pairs, cells, cost per sphere in contact pairs) of the treecode's
    sources for a packed ball of n spheres (every ``stride``-th sphere as target)."""
    from lammps_plugin.bem import spheretree
    from lammps_plugin.bem.testing import packed_ball

    a = 10e-6
    c = packed_ball(n, a, seed=1)
    t = spheretree.build_tree(c, np.full(n, a))
    nc = len(t.z)
    unit = cost(L, Q) + FIXED
    rows = []
    for Lm, cells in models:
        for Lc in cells:
            theta = spheretree.acceptance(Lc, TOL)
            tot = npair = ncell = 0.0
            idx, stack = np.empty(n + nc, np.int64), np.empty(8 * nc + 8, np.int64)
            targets = range(0, n, stride)
            for i in targets:
                k = spheretree._sources(i, c[i], a, n, t.z, t.R, t.perm, t.first, t.count, t.child0,
                                        t.nchild, theta, idx, stack)
                for j in idx[:k]:
                    if j < n:
                        pq = degrees(a, a, np.linalg.norm(c[i] - c[j]), Lm, Lm + 1)
                        npair += 1
                    else:
                        pq = degrees(a, t.R[j - n], np.linalg.norm(c[i] - t.z[j - n]), Lm, Lm + 1, Lc)
                        ncell += 1
                    tot += cost(*pq) + FIXED
            m = len(targets)
            rows.append((Lm, Lc, theta, npair / m, ncell / m, tot / m / unit))
    return rows


def main(argv=None):
    p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", default="50,2000")
    p.add_argument("--leaves", default="2,4,8")
    p.add_argument("--thetas", default="0.25,0.32,0.38,0.44")
    p.add_argument("--cell-degrees", action="store_true")
    a = p.parse_args(argv)
    try:
        sizes = [int(v) for v in a.sizes.split(",")]
        leaves = [int(v) for v in a.leaves.split(",")]
        thetas = [float(v) for v in a.thetas.split(",")]
    except ValueError:
        p.error("argument --sizes: (or --leaves, --thetas) not a comma-separated list of numbers")
    if min(sizes) < 2:
        p.error(f"argument --sizes: {min(sizes)}; allowed: integers >= 2")
    if min(leaves) < 1:
        p.error(f"argument --leaves: {min(leaves)}; allowed: integers >= 1")
    if not all(0 < t <= 0.7 for t in thetas):
        p.error(f"argument --thetas: {a.thetas}; allowed: numbers in (0, 0.7]")
    if a.cell_degrees:
        print("| N | L | cell degree | θ | sphere pairs | cells | cost (contact pairs per sphere) |")
        print("|---|---|---|---|---|---|---|")
        try:
            for n in sizes:
                for Lm, Lc, th, npair, ncell, c in cell_degrees(n):
                    print(f"| {n:,} | {Lm} | {Lc} | {th:.3f} | {npair:.0f} | {ncell:.0f} | {c:.1f} |", flush=True)
        except KeyboardInterrupt:
            print("error: interrupted; the rows above are complete", file=sys.stderr)
            return 130
        return 0
    print("| N | leaf | θ | M2L | near pairs | near leaves | total (contact pairs per sphere) |")
    print("|---|---|---|---|---|---|---|")
    try:
        for n in sizes:
            for leaf in leaves:
                for th in thetas:
                    m, s, c = per_sphere(n, leaf, th)
                    print(f"| {n:,} | {leaf} | {th:.2f} | {m:.1f} | {s:.1f} | {c:.1f} | {m + s + c:.1f} |",
                          flush=True)
    except KeyboardInterrupt:
        print("error: interrupted; the rows above are complete", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
