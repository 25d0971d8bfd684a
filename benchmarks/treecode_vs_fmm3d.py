#!/usr/bin/env python3
"""Point-field evaluation: numba direct sum vs our treecode vs fmm3dpy (FMM3D), same points.

    python benchmarks/treecode_vs_fmm3d.py [--repeats 5]

The 19,600 surface nodes of the 50-sphere agglomerate (seed 1, 392 nodes per sphere) carry
random-sign charges; E(x_i) = sum_{j != i} q_j (x_i - x_j)/(4 pi |x_i - x_j|^3).  Relative L2
error against the direct sum; median time of --repeats after a warm-up call.  fmm3dpy is an
optional comparison (``pip install fmm3dpy``), not a dependency; its gradient is converted
to this kernel (FMM3D 2.x includes 1/(4 pi): E = -grad phi, checked against the direct sum).
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np


def points():
    from lammps_plugin.agglomerate import read_data
    from lammps_plugin.bem.mesh import sphere_grid

    d = read_data(Path(__file__).resolve().parents[1] / "inputs" / "agglomerates" / "agglomerate_seed1.data")
    g = sphere_grid(13)
    x = (d.positions[:, None, :] + 10e-6 * g.nodes[None, :, :]).reshape(-1, 3)
    q = np.random.default_rng(0).normal(size=len(x)) * 1e-18
    return x, q


def med(fn, repeats):
    fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args(argv)
    from lammps_plugin.bem import direct_field, treecode_field

    x, q = points()
    t_dir, e_ref = med(lambda: direct_field(x, q), a.repeats)
    norm = np.linalg.norm(e_ref)
    rows = [("direct (numba)", "-", t_dir, 0.0)]
    for tol in (1e-2, 1e-3, 1e-4):
        t, e = med(lambda: treecode_field(x, q, tol=tol), a.repeats)
        rows.append(("treecode", f"tol {tol:g}", t, np.linalg.norm(e - e_ref) / norm))
    try:
        import fmm3dpy

        for eps in (1e-3, 1e-4, 1e-5):
            def f():
                out = fmm3dpy.lfmm3d(eps=eps, sources=x.T.copy(), charges=q, pg=2)
                return -np.asarray(out.grad).T  # FMM3D pot = sum q/(4 pi r): E = -grad
            t, e = med(f, a.repeats)
            rows.append(("fmm3dpy", f"eps {eps:g}", t, np.linalg.norm(e - e_ref) / norm))
    except ImportError:
        rows.append(("fmm3dpy", "not installed", float("nan"), float("nan")))
    print(f"{len(x)} points, median of {a.repeats}")
    print(f"{'method':>15} {'setting':>12} {'time [s]':>9} {'rel. L2 error':>14} {'speed vs direct':>16}")
    for m, s, t, e in rows:
        print(f"{m:>15} {s:>12} {t:9.3f} {e:14.2e} {t_dir / t:16.2f}")


if __name__ == "__main__":
    main()
