#!/usr/bin/env python3
"""Where a sphere's far-field work goes: operation counts of the FMM's interactions (a table).

    python3 benchmarks/fmm_cost_model.py [--sizes 50,2000] [--leaves 2,4,8] [--thetas 0.25,0.32,0.38,0.44]

For packed balls (bem/testing.py:packed_ball, r_p = 10 um), 392 nodes (L = 13, local degree
14), truncation tolerance 1e-5: the dual-tree traversal of bem/fmm.py at each leaf size and
opening ratio theta, and for every interaction the degrees p, q that translate.py's rules
choose; an interaction costs ~ 2 (max(p, q) + 1)^3 (the four rotations) + (min + 1)^2 (p + q)/2
(the axial shift).  Printed per sphere, in units of one contact pair (p = 13, q = 14): the M2L
(cell to cell, shared by the target cell's spheres), the near field's sphere pairs and its
leaves taken whole.  theta > tol^(1/(L+1)) = 0.44 would break the tolerance at degree L.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from lammps_plugin.cli import Parser  # noqa: E402  one-line errors, exit 2

L, Q, TOL = 13, 14, 1e-5


def degrees(ai, aj, D):
    """(p, q) of translate._m2l_target for target scale ai, source scale aj, distance D."""
    lt = np.log(TOL)
    p, q = L, Q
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


def main(argv=None):
    p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", default="50,2000")
    p.add_argument("--leaves", default="2,4,8")
    p.add_argument("--thetas", default="0.25,0.32,0.38,0.44")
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
