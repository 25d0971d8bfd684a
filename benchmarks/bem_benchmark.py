"""Timing and accuracy of lammps_plugin.bem (run: .venv/bin/python benchmarks/bem_benchmark.py).

Table 0: two-sphere force error vs the exact reference (reference.py) over the
brief's table (gaps 0.06, 0.1, 0.5, 2 r_p; kappa_p 4, 10; charges (1,-1), (1,3),
(1,10) s0), n_patches = 392, for the default path and the previous one.

Table 1: time per BEM solve of N spheres (r_p = 10 um, kappa_p = 10, gap 0.06 r_p
contacts, exponential charges, 392 patches, tol 1e-4):
  cold -- fresh Solver (median of the reps);
  warm -- the DEM-like update: the same Solver, particles moved by 0.002 r_p per
          coordinate (|dx| ~ 0.35 % r_p) from the previous update, warm-started
          from its solution (median over reps x steps updates);
and the force error max_i |F_i - F_ref| / max_i |F_ref| (reference: exact
multipole solution (reference.py) for N = 2; the default path at n_patches = 800
(degree 19), tol 1e-9 for 2 < N <= 200; N = 1000 has no reference).  Method: the solver
(rotation-based exact M2L, coefficient-space forces, inexact-Krylov GMRES); the earlier
paths it was compared with (sampled M2L, nodal direct and treecode far sums) are retired,
their last measurement is in docs/accuracy_report.md ("Retired far-field paths").

Table 2 (--treecode): treecode_field vs direct_field on the 50-sphere node set.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from lammps_plugin.bem import EPS0, Solver, direct_field, solve, treecode_field  # noqa: E402
from lammps_plugin.bem.mesh import sphere_grid  # noqa: E402
from lammps_plugin.bem.testing import random_agglomerate  # noqa: E402

RP = 10e-6
S0 = 5e-6
Q0 = S0 * 4 * np.pi * RP ** 2


def agglomerate_large(n, radius, gap, seed=0, n_candidates=256):
    """random_agglomerate's algorithm (sequential attachment at gap, site nearest the
    centroid) with the candidates vectorised -- for N = 1000, where 64 candidates fail."""
    rng = np.random.default_rng(seed)
    dmin = (2.0 + gap) * radius
    c = np.zeros((n, 3))
    for k in range(1, n):
        cen = c[:k].mean(axis=0)
        for _ in range(20):
            j = rng.integers(k, size=n_candidates)
            u = rng.standard_normal((n_candidates, 3))
            u /= np.linalg.norm(u, axis=1)[:, None]
            p = c[j] + dmin * u
            d2 = ((p[:, None, :] - c[None, :k, :]) ** 2).sum(-1)
            ok = np.all(d2 >= (dmin * (1 - 1e-12)) ** 2, axis=1)
            if ok.any():
                dc = np.linalg.norm(p[ok] - cen, axis=1)
                c[k] = p[ok][np.argmin(dc)]
                break
        else:
            raise RuntimeError("could not place sphere")
    return c - c.mean(axis=0)


def system(N, seed=1):
    if N == 2:
        c = np.array([[0.0, 0, 0], [2.06 * RP, 0, 0]])
        q = np.array([1.0, 10.0]) * Q0
    else:
        c = (random_agglomerate(N, RP, 0.06, seed=seed) if N <= 200 else
             agglomerate_large(N, RP, 0.06, seed=seed))
        rng = np.random.default_rng(0)
        q = rng.choice([-1.0, 1.0], N) * rng.exponential(1.0, N) * Q0
    return c, q


def reference_forces(c, q):
    if len(q) == 2:
        from lammps_plugin.bem.reference import solve_reference
        return solve_reference(c, [RP, RP], q, 10.0).forces
    if len(q) > 200:
        return None
    return solve(c, [RP] * len(q), q, 10.0, n_patches=800, tol=1e-9).forces


def time_solves(c, q, method, reps, steps):
    cold, warm, its_c, its_w = [], [], [], []
    r = None
    for k in range(reps):
        rng = np.random.default_rng(7 + k)
        S = Solver([RP] * len(q), q, 10.0)
        t = time.perf_counter()
        r = S.solve(c)
        cold.append(time.perf_counter() - t)
        its_c.append(r.iterations)
        x = c.copy()
        for _ in range(steps):
            x = x + 0.002 * RP * rng.standard_normal(c.shape)
            t = time.perf_counter()
            r2 = S.solve(x)
            warm.append(time.perf_counter() - t)
            its_w.append(r2.iterations)
    return np.median(cold), np.median(warm), its_c, its_w, r


def two_sphere_table(methods):
    from lammps_plugin.bem.reference import solve_reference
    worst = {m: (0.0, None) for m in methods}
    for gap in [0.06, 0.1, 0.5, 2.0]:
        for kp in [4.0, 10.0]:
            for ch in [(1, -1), (1, 3), (1, 10)]:
                c = np.array([[0.0, 0, 0], [(2 + gap) * RP, 0, 0]])
                q = np.array(ch, float) * Q0
                ex = solve_reference(c, [RP, RP], q, kp)
                Fc = q[0] * q[1] / (4 * np.pi * EPS0 * ((2 + gap) * RP) ** 2)
                scale = max(np.linalg.norm(ex.forces[0]), abs(Fc))
                for m in methods:
                    r = solve(c, [RP, RP], q, kp)
                    e = np.linalg.norm(r.forces - ex.forces, axis=1).max() / scale
                    if e > worst[m][0]:
                        worst[m] = (e, (gap, kp, ch))
    print("Table 0: two-sphere force error vs exact, 392 patches (max over the 24-case table)")
    for m in methods:
        e, case = worst[m]
        print(f"  {m:>10}: max err {e:.3e} at (gap, kappa_p, charges) = {case}")
    print()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="2,50,200,1000", help="comma-separated N")
    ap.add_argument("--reps", type=int, default=5, help="cold solves per N (N <= 50)")
    ap.add_argument("--steps", type=int, default=4, help="warm updates after each cold solve")
    ap.add_argument("--methods", default="multipole", choices=["multipole"], help="(one method left)")
    ap.add_argument("--old-max-n", type=int, default=200, help="largest N for the old path")
    ap.add_argument("--treecode", action="store_true", help="also print Table 2")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    methods = args.methods.split(",")

    # warm up the numba caches
    c, q = system(2)
    for m in methods:
        solve(c, [RP, RP], q, 10.0)

    two_sphere_table(methods)

    print("Table 1: BEM solve, kappa_p = 10, n_patches = 392 (degree 13), tol = 1e-4")
    print(f"{'N':>5} {'method':>10} {'cold [s]':>9} {'warm [s]':>9} {'it cold':>8} "
          f"{'it warm':>12} {'force err':>10} {'new/old cold':>13} {'new/old warm':>13}")
    base = {}
    for N in sizes:
        c, q = system(N)
        Fref = reference_forces(c, q)
        reps = args.reps if N <= 50 else (2 if N <= 200 else 1)
        steps = args.steps if N <= 200 else 2
        for m in methods:
            if m != "multipole" and N > args.old_max_n:
                print(f"{N:>5} {m:>10} {'skipped':>9}")
                continue
            tc, tw, itc, itw, r = time_solves(c, q, m, reps, steps)
            if Fref is not None:
                err = f"{np.linalg.norm(r.forces - Fref, axis=1).max() / np.linalg.norm(Fref, axis=1).max():10.2e}"
            else:
                err = f"{'-':>10}"
            if m == "multipole":
                base[N] = (tc, tw)
                ratio = f"{'':>13} {'':>13}"
            else:
                bc, bw = base.get(N, (np.nan, np.nan))
                ratio = f"{bc / tc:13.3f} {bw / tw:13.3f}"
            itw_s = f"{int(np.median(itw))} ({min(itw)}-{max(itw)})"
            print(f"{N:>5} {m:>10} {tc:9.3f} {tw:9.3f} {int(np.median(itc)):>8} {itw_s:>12} "
                  f"{err} {ratio}", flush=True)
    ns = [N for N in sizes if N >= 50 and N in base]
    if len(ns) >= 2:
        for a, b in zip(ns, ns[1:]):
            ec = np.log(base[b][0] / base[a][0]) / np.log(b / a)
            ew = np.log(base[b][1] / base[a][1]) / np.log(b / a)
            print(f"scaling exponent (multipole) {a} -> {b}: cold {ec:.2f}, warm {ew:.2f}")

    if not args.treecode:
        return
    print()
    print("Table 2: field of 19,600 sphere nodes (50 spheres x 392), treecode vs direct")
    c, q = system(50)
    g = sphere_grid(13)
    X = np.ascontiguousarray((c[:, None, :] + RP * g.nodes[None]).reshape(-1, 3))
    rng = np.random.default_rng(2)
    w = (RP ** 2 * g.weights)[None, :]
    qq = ((q[:, None] / (4 * np.pi * RP ** 2)) * (1 + 0.5 * g.nodes[None, :, 0]
          * rng.standard_normal((50, 1))) * w).ravel()
    treecode_field(np.random.rand(100, 3), np.ones(100))
    ts = []
    for _ in range(3):
        t = time.perf_counter()
        Ed = direct_field(X, qq)
        ts.append(time.perf_counter() - t)
    td = np.median(ts)
    print(f"{'tol':>8} {'time [s]':>10} {'speed-up':>9} {'rel L2 err':>11}")
    print(f"{'direct':>8} {td:10.3f} {1.0:9.2f} {0.0:11.1e}")
    for tol in [1e-2, 1e-3, 1e-4, 1e-6]:
        ts = []
        for _ in range(3):
            t = time.perf_counter()
            Et = treecode_field(X, qq, tol=tol)
            ts.append(time.perf_counter() - t)
        tt = np.median(ts)
        err = np.linalg.norm(Et - Ed) / np.linalg.norm(Ed)
        print(f"{tol:8.0e} {tt:10.3f} {td / tt:9.2f} {err:11.1e}", flush=True)


if __name__ == "__main__":
    main()
