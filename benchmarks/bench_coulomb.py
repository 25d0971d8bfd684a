#!/usr/bin/env python3
"""Cost of the Coulomb mode (kappa_p = kappa_0) against N: the pair loop against the rows.

    python3 benchmarks/bench_coulomb.py [--sizes 256,1000,4000] [--repeats 7] [--wall] [--impact]

Kernel table: one Coulomb-mode force sum (forces, U_inter, shell-intersection test) of N spheres
on a jittered cubic lattice 2.2 r_p apart with Eq. 23's charges: ``coupling.coulomb_pair_loop``
(each pair once, serial) against ``coupling.coulomb_rows`` (each sphere's row in SIMD lanes, the
rows across numba's threads) on 1 thread and on all of numba's; medians of ``--repeats``, the
two interleaved.  ``--wall`` adds the same table for the wall's point images (kappa_w = 5, the
lattice 1.5 r_p above it): ``coupling.coulomb_images`` (serial, every sphere-image pair) against
``coupling.coulomb_image_rows``.

``--impact`` adds, side by side, the first 0.3 ms of the 1,000-primary agglomerate's impact at
0.2 m/s (inputs/agglomerates/agglomerate_np1000_seed1.data, callback every 20 steps): neutral,
kappa_p = 1 with the pair loop, kappa_p = 1 with the rows (the driver's choice from
``COULOMB_ROWS_MIN`` spheres on). Ctrl-C stops with one line (exit 130).
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from lammps_plugin.cli import Parser, interruptible  # noqa: E402  one-line errors, exit 2

RP = 10e-6


def lattice(n, seed=1):
    """n centres [m] on a jittered cubic lattice 2.2 r_p apart and Eq. 23's charges [C]."""
    import numpy as np

    from lammps_plugin.charges import exponential_surface_charges, net_charges

    k = math.ceil(n ** (1 / 3))
    g = np.stack(np.meshgrid(*[np.arange(k)] * 3, indexing="ij"), -1).reshape(-1, 3)[:n] * 2.2 * RP
    x = g + np.random.default_rng(seed).uniform(-0.05, 0.05, g.shape) * RP
    return x, net_charges(exponential_surface_charges(n, 5e-6, seed), RP)


def kernel_table(sizes, repeats, wall=False):
    import numba
    import numpy as np

    from lammps_plugin.coupling import coulomb_image_rows, coulomb_images, coulomb_pair_loop, coulomb_rows

    threads = numba.get_num_threads()
    what = "images: serial loop" if wall else "pair loop"
    print(f"| N | {what} [ms] | rows, 1 thread [ms] | rows, {threads} threads [ms] | loop / rows ({threads}) |")
    print("|---|---|---|---|---|")
    for n in sizes:
        x, q = lattice(n)
        radii = np.full(n, RP)
        frc = np.zeros((n, 3))
        zw = x[:, 2].min() - 1.5 * RP
        if wall:
            loop, rows = coulomb_images, coulomb_image_rows
            args = (x, q, 1.0, zw, 4.0 / 6.0, frc)
        else:
            loop, rows = coulomb_pair_loop, coulomb_rows
            args = (x, q, 1.0, radii)
        t = {"loop": [], "rows1": [], "rowsP": []}
        for _ in range(repeats + 1):                         # the first round compiles / loads
            for key, fn, nt in (("loop", loop, 1), ("rows1", rows, 1), ("rowsP", rows, threads)):
                numba.set_num_threads(nt)
                t0 = time.perf_counter()
                fn(*args)
                t[key].append(time.perf_counter() - t0)
        numba.set_num_threads(threads)
        m = {k: 1e3 * statistics.median(v[1:]) for k, v in t.items()}
        print(f"| {n:,} | {m['loop']:.2f} | {m['rows1']:.2f} | {m['rowsP']:.2f} | {m['loop'] / m['rowsP']:.1f}x |",
              flush=True)


def impact_table():
    from lammps_plugin import coupling
    from lammps_plugin.runner import run_deck

    data = ROOT / "inputs" / "agglomerates" / "agglomerate_np1000_seed1.data"
    base = {"vim": 0.2, "gap0": 1e-6, "data": str(data), "tmax": 3e-4, "dump_every": 40000, "bem_every": 20}
    cases = (("neutral", {"charged": 0}, None), ("kappa_p 1, pair loop", {"charged": 1, "kappa_p": 1}, 10 ** 9),
             ("kappa_p 1, rows", {"charged": 1, "kappa_p": 1}, coupling.COULOMB_ROWS_MIN))
    keep = coupling.COULOMB_ROWS_MIN
    print("\n| 1,000 primaries, first 0.3 ms | us/step | Coulomb updates | per update [ms] | / neutral |")
    print("|---|---|---|---|---|")
    neutral = None
    try:
        for name, v, rows_min in cases:
            if rows_min is not None:
                coupling.COULOMB_ROWS_MIN = rows_min
            with tempfile.TemporaryDirectory() as d:
                s = run_deck(ROOT / "inputs" / "impact.lmp", {**base, **v}, d, progress=False).summary
            neutral = neutral or s["us_per_step"]
            n_up = s.get("n_bem_updates", 0)
            per = f"{1e3 * s['bem_time_s'] / n_up:.2f}" if n_up else "-"
            print(f"| {name} | {s['us_per_step']:.0f} | {n_up:,} | {per} | {s['us_per_step'] / neutral:.2f} |",
                  flush=True)
    finally:
        coupling.COULOMB_ROWS_MIN = keep


def main(argv=None):
    p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", default="256,1000,4000")
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--wall", action="store_true")
    p.add_argument("--impact", action="store_true")
    a = p.parse_args(argv)
    try:
        sizes = [int(s) for s in a.sizes.split(",")]
    except ValueError:
        p.error(f"argument --sizes: {a.sizes!r}; allowed: comma-separated integers >= 2")
    if any(n < 2 for n in sizes):
        p.error(f"argument --sizes: {a.sizes!r}; allowed: comma-separated integers >= 2")
    if a.repeats < 1:
        p.error(f"argument --repeats: {a.repeats}; allowed: integers >= 1")

    def tables():
        kernel_table(sizes, a.repeats)
        if a.wall:
            print()
            kernel_table(sizes, a.repeats, wall=True)
        if a.impact:
            impact_table()
    return interruptible(tables)


if __name__ == "__main__":
    sys.exit(main())
