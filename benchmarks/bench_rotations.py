#!/usr/bin/env python3
"""The 90-degree rotations of every pair translation: CSR products against the written-out code.

    python3 benchmarks/bench_rotations.py [--repeats 7] [--against REV] [--sizes 50,1000]

Table 1: one J turn on the degrees 1..lmax, ``translate._srot`` (CSR) against
``rotations90.rot_j`` (written out by ``python3 -m lammps_plugin.bem.gen_rotations``), interleaved
in this process, medians of ``--repeats``; one thread.

``--against REV`` (a git revision of this repository, e.g. one before the written-out rotations)
adds two side-by-side tables, REV's package extracted by ``git archive`` into a temporary folder
and imported under another name, both versions interleaved in this process: pair translations
of 200 spheres far apart at full degree (p = L, q = L + 1; ns per pair, one thread), and warm
BEM updates of the shipped agglomerates of ``--sizes`` primaries (kappa_p = 10, 392 nodes, tol
1e-4, every sphere moved by 0.35 % r_p / 3 per coordinate between updates; numba's threads),
with the largest force difference between the two versions.  Ctrl-C stops with one line (exit 130).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from lammps_plugin.cli import Parser, interruptible  # noqa: E402  one-line errors, exit 2

DATA = {50: "agglomerate_seed1.data", 500: "agglomerate_np500_seed1.data", 1000: "agglomerate_np1000_seed1.data"}


def rotation_table(repeats):
    import numpy as np
    from numba import njit

    from lammps_plugin.bem import translate
    from lammps_plugin.bem.rotations90 import rot_j

    @njit(fastmath=True)
    def csr(k, v, t, lmax, p, c, val):
        for _ in range(k):
            translate._srot(v, t, lmax, p, c, val)

    @njit(fastmath=True)
    def unrolled(k, v, t, lmax):
        for _ in range(k):
            rot_j(v, t, lmax)

    Jp, Jc, Jv = translate.sparse_tables(13)[:3]
    v = np.random.default_rng(1).normal(size=225)
    t = np.empty(225)
    print("| lmax | CSR [ns] | written out [ns] | CSR / written out |")
    print("|---|---|---|---|")
    for lmax in (2, 3, 5, 8, 13, 14):
        a, b = [], []
        csr(1, v, t, lmax, Jp, Jc, Jv)
        unrolled(1, v, t, lmax)
        for _ in range(repeats):
            t0 = time.perf_counter()
            csr(20000, v, t, lmax, Jp, Jc, Jv)
            a.append((time.perf_counter() - t0) / 20000)
            t0 = time.perf_counter()
            unrolled(20000, v, t, lmax)
            b.append((time.perf_counter() - t0) / 20000)
        ta, tb = statistics.median(a), statistics.median(b)
        print(f"| {lmax} | {1e9 * ta:.0f} | {1e9 * tb:.0f} | {ta / tb:.2f} |", flush=True)


def import_revision(rev: str, where: Path):
    """REV's translate and solver modules (:func:`revision.import_revision`)."""
    from revision import import_revision as extract

    return extract(rev, where, "bem.translate", "bem.solver")


def pair_table(old, repeats):
    import numba
    import numpy as np

    from lammps_plugin.bem import translate as new

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    rng = np.random.default_rng(1)
    n = 200
    c = rng.uniform(0, 1, (n, 3)) * 1e-3
    radii = np.full(n, 1e-6)
    targets = np.arange(n)
    print("\n| L | q | REV [ns/pair] | now [ns/pair] | REV / now | largest difference / max |")
    print("|---|---|---|---|---|---|")
    for L in (2, 5, 8, 13):
        Q = L + 1
        C = rng.normal(size=(n, (L + 1) ** 2))
        outs, times = {}, {"old": [], "new": []}
        for r in range(repeats + 1):
            for key, mod in (("old", old), ("new", new)):
                out = np.empty((n, (Q + 1) ** 2))
                tabs = mod.sparse_tables(L)
                t0 = time.perf_counter()
                mod.m2l_local_serial(c, radii, C, L, Q, L, np.log(1e-300), *tabs, out, targets)
                if r:
                    times[key].append(time.perf_counter() - t0)
                outs[key] = out
        to, tn = (1e9 * statistics.median(times[k]) / (n * (n - 1)) for k in ("old", "new"))
        diff = np.abs(outs["old"] - outs["new"]).max() / np.abs(outs["old"]).max()
        print(f"| {L} | {Q} | {to:.0f} | {tn:.0f} | {to / tn:.2f} | {diff:.1e} |", flush=True)
    numba.set_num_threads(threads)


def update_table(old_solver, sizes, repeats):
    import numpy as np

    from lammps_plugin.bem import solver as new_solver
    from lammps_plugin.charges import exponential_surface_charges, net_charges
    from lammps_plugin.data_file import read_checked

    print("\n| N | REV warm update [s] | now [s] | REV / now | GMRES it. | largest force difference / max |")
    print("|---|---|---|---|---|---|")
    rp = 10e-6
    for n in sizes:
        x = np.ascontiguousarray(read_checked(ROOT / "inputs" / "agglomerates" / DATA[n]).positions)
        radii = np.full(len(x), rp)
        q = net_charges(exponential_surface_charges(len(x), 5e-6, 1), rp)
        sols = {k: m.Solver(radii, q, 10.0, 1.0, n_patches=392, tol=1e-4)
                for k, m in (("old", old_solver), ("new", new_solver))}
        for s in sols.values():
            s.solve(x)
        rng = np.random.default_rng(2)
        times, res = {"old": [], "new": []}, {}
        for r in range(repeats + 1):
            x = x + rng.normal(size=x.shape) * 0.0035 * rp / 3
            for k, s in sols.items():
                t0 = time.perf_counter()
                res[k] = s.solve(x)
                if r:
                    times[k].append(time.perf_counter() - t0)
        to, tn = statistics.median(times["old"]), statistics.median(times["new"])
        dF = np.abs(res["old"].forces - res["new"].forces).max() / np.abs(res["old"].forces).max()
        print(f"| {len(x):,} | {to:.3f} | {tn:.3f} | {to / tn:.2f} | {res['new'].iterations} | {dF:.1e} |",
              flush=True)


def main(argv=None):
    p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--against", metavar="REV")
    p.add_argument("--sizes", default="50,1000")
    a = p.parse_args(argv)
    if a.repeats < 1:
        p.error(f"argument --repeats: {a.repeats}; allowed: integers >= 1")
    try:
        sizes = [int(s) for s in a.sizes.split(",")]
    except ValueError:
        sizes = []
    if not sizes or any(s not in DATA for s in sizes):
        p.error(f"argument --sizes: {a.sizes!r}; allowed: a comma-separated choice of {', '.join(map(str, DATA))}")
    with tempfile.TemporaryDirectory() as tmp:
        old = None
        if a.against:
            try:
                old = import_revision(a.against, Path(tmp))
            except ValueError as exc:
                p.error(str(exc))

        def tables():
            rotation_table(a.repeats)
            if old is not None:
                pair_table(old[0], a.repeats)
                update_table(old[1], sizes, max(1, a.repeats // 2))
        return interruptible(tables)

if __name__ == "__main__":
    sys.exit(main())
