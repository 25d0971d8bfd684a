#!/usr/bin/env python3
"""Benchmark table against the performance targets of issue 7 (prints a table; not a test).

    python benchmarks/bench_targets.py [--skip 3,4] [--full-impacts]

1. one warm BEM update of the 50-sphere agglomerate (392 nodes, kappa_p = 10, tol 1e-4):
   median of 20 (5 cold starts x 4 warm updates, benchmarks/bem_benchmark.py's workload);
2. point-field evaluation on the 19,600 nodes at ~1e-4: treecode vs fmm3dpy vs the direct
   numba sum (benchmarks/treecode_vs_fmm3d.py's workload), and the particle-level path the
   solver uses instead (pair translations of the per-sphere expansions, one operator
   application = the field of all other spheres on every sphere);
3. full impacts (0.085 s physical): with ``--full-impacts`` runs neutral (driver's stop
   rule), kappa_p = 1 (Coulomb forces every 20 steps) and kappa_p = 10 (adaptive update
   rule, bem_adapt = 3e-3, callback every 20 steps) into runs/bench_full/ (about 35 min on
   2 cores); otherwise reads the summaries found there (kappa_p = 1 against neutral is a
   per-step ratio, measured side by side by driver/bench_impact_cost.py: the neutral run
   stops at ~5 ms);
4. 1000 spheres (392,000 nodes): warm update time and peak resident memory (a fresh
   subprocess per size, ru_maxrss), and the cost exponent 50 -> 200 -> 1000 -- on the two
   cores (N = 50 runs its pair kernels serially, N >= 200 on numba threads) and on one
   thread (the algorithm's own scaling, independent of the load on the other core);
5. numba compilation caching: a fresh process's first solve minus its second (cold) one.
Each number is measured in this run; ratios are side by side.
"""
from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
HERE = Path(__file__).resolve().parent

CHILD = r"""
import resource, sys, time, warnings, json
import numpy as np
warnings.simplefilter("ignore")
t0 = time.perf_counter()
from lammps_plugin.bem import Solver
import bem_benchmark as B
c, q = B.system({n})
t_imp = time.perf_counter() - t0
S = Solver([B.RP] * len(q), q, 10.0)
t = time.perf_counter(); S.solve(c); first = time.perf_counter() - t
S2 = Solver([B.RP] * len(q), q, 10.0)
t = time.perf_counter(); S2.solve(c); second = time.perf_counter() - t
rng = np.random.default_rng(3); warm = []
x = c.copy()
for _ in range({steps}):
    x = x + 0.002 * B.RP * rng.standard_normal(c.shape)
    t = time.perf_counter(); S2.solve(x); warm.append(time.perf_counter() - t)
print(json.dumps(dict(import_s=t_imp, first=first, second=second, warm=float(np.median(warm)),
                      maxrss_gb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20)))
"""


def child(n, steps, threads=None):
    import os

    env = dict(os.environ)
    if threads:
        env["NUMBA_NUM_THREADS"] = str(threads)
    out = subprocess.run([sys.executable, "-c", CHILD.format(root=str(ROOT), n=n, steps=steps)],
                         capture_output=True, text=True, check=True, env=env, cwd=HERE)  # imports bem_benchmark
    return json.loads(out.stdout.strip().splitlines()[-1])


def target1():
    import bem_benchmark as B

    c, q = B.system(50)
    B.time_solves(c, q, "multipole", 1, 1)  # compile / load caches
    _, warm, *_ = B.time_solves(c, q, "multipole", 5, 4)
    return warm


def target2(repeats=5):
    import treecode_vs_fmm3d as T

    from lammps_plugin.bem import direct_field, treecode_field

    x, q = T.points()
    t_dir, e_ref = T.med(lambda: direct_field(x, q), repeats)
    norm = np.linalg.norm(e_ref)
    t_tree, e = T.med(lambda: treecode_field(x, q, tol=1e-4), repeats)
    rows = {"direct": (t_dir, 0.0), "treecode tol 1e-4": (t_tree, np.linalg.norm(e - e_ref) / norm)}
    try:
        import fmm3dpy

        for eps in (1e-3, 1e-4):
            def f():
                return -np.asarray(fmm3dpy.lfmm3d(eps=eps, sources=x.T.copy(), charges=q, pg=2).grad).T
            t, e = T.med(f, repeats)
            rows[f"fmm3dpy eps {eps:g}"] = (t, np.linalg.norm(e - e_ref) / norm)
    except ImportError:
        pass
    # the solver's own far field: one operator application (all pairs, degree 13, tol 1e-5)
    import bem_benchmark as B
    from lammps_plugin.bem import Solver

    c, qq = B.system(50)
    S = Solver([B.RP] * 50, qq, 10.0)
    r = S.solve(c)
    C = np.asarray(r.coefficients)
    t_pair, _ = T.med(lambda: S._local(c, C, S.L, 1e-5), repeats)
    rows["particle-level expansions (solver)"] = (t_pair, float("nan"))
    return rows


def target3():
    out = {}
    for case in ("neutral", "kp1", "kp10"):
        f = ROOT / "runs" / "bench_full" / case / "summary.json"
        if f.exists():
            out[case] = json.loads(f.read_text())
    return out


def run_full_impacts():
    from lammps_plugin.runner import INPUTS_DIR, run_deck

    base = {"vim": 0.25, "tmax": 0.085, "dump_every": 40000, "thermo_every": 40000}
    cases = {"neutral": {"charged": 0}, "kp1": {"charged": 1, "kappa_p": 1, "bem_every": 20},
             "kp10": {"charged": 1, "kappa_p": 10, "bem_every": 20, "bem_adapt": 3e-3}}
    for name, extra in cases.items():
        run_deck(INPUTS_DIR / "impact.lmp", {**base, **extra}, ROOT / "runs" / "bench_full" / name, progress=True)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--skip", default="", help="comma-separated target numbers to skip")
    p.add_argument("--full-impacts", action="store_true", help="run the three 0.085 s impacts first (~1 h)")
    a = p.parse_args(argv)
    skip = {int(s) for s in a.skip.split(",") if s}
    if a.full_impacts:
        run_full_impacts()
    print(f"{'target':>6} {'what':>52} {'measured':>14} {'goal':>12} {'met':>4}")

    def line(t, what, val, goal, ok):
        print(f"{t:>6} {what:>52} {val:>14} {goal:>12} {'yes' if ok else 'NO':>4}", flush=True)

    if 1 not in skip:
        w = target1()
        line(1, "50 spheres, warm update, median of 20", f"{w:.3f} s", "<= 0.1 s", w <= 0.1)
    if 2 not in skip:
        rows = target2()
        t_dir = rows["direct"][0]
        t_tree, e_tree = rows["treecode tol 1e-4"]
        for k, (t, e) in rows.items():
            err = "" if math.isnan(e) else f", err {e:.1e}"
            line(2, f"{k}{err}", f"{t:.3f} s", "", True)
        fmm = rows.get("fmm3dpy eps 0.0001")
        if fmm:
            line(2, "treecode speed-up vs fmm3dpy (1e-4)", f"{fmm[0] / t_tree:.2f}x", ">= 10x", fmm[0] / t_tree >= 10)
        line(2, "treecode speed-up vs direct (1e-4)", f"{t_dir / t_tree:.2f}x", ">= 20x", t_dir / t_tree >= 20)
        t_pair = rows["particle-level expansions (solver)"][0]
        line(2, "particle-level path vs direct point sum", f"{t_dir / t_pair:.0f}x", "(solver)", True)
    if 3 not in skip:
        full = target3()
        goals = {"neutral": 15.0, "kp10": 900.0}
        for case, s in full.items():
            w = s["wall_time_s"]
            extra = f" ({s['physical_time_s']:.3g} s phys, {s.get('n_bem_updates', 0)} solves, {s['us_per_step']:.1f} us/step)"
            if case in goals:
                line(3, f"full impact {case}{extra}", f"{w:.0f} s", f"<= {goals[case]:.0f} s", w <= goals[case])
            else:   # the neutral run stops at ~5 ms: compare per step, side by side (bench_impact_cost.py)
                line(3, f"full impact {case}{extra}", f"{w:.0f} s", "(per step)", True)
        if not full:
            line(3, "no runs/bench_full/ (use --full-impacts)", "-", "", False)
    if 4 not in skip:
        res = {n: child(n, 2 if n > 200 else 4) for n in (50, 200, 1000)}
        w = {n: r["warm"] for n, r in res.items()}
        line(4, "1000 spheres, warm update", f"{w[1000]:.2f} s", "<= 5 s", w[1000] <= 5)
        line(4, "1000 spheres, peak resident memory", f"{res[1000]['maxrss_gb']:.2f} GB", "<= 4 GB",
             res[1000]["maxrss_gb"] <= 4)
        e = math.log(w[1000] / w[50]) / math.log(1000 / 50)
        line(4, f"cost exponent 50 -> 1000 (200: {w[200]:.2f} s, 50: {w[50]:.3f} s)", f"{e:.2f}", "<= 1.2", e <= 1.2)
        w1 = {n: child(n, 2 if n > 200 else 4, threads=1)["warm"] for n in (50, 1000)}
        e1 = math.log(w1[1000] / w1[50]) / math.log(1000 / 50)
        line(4, f"  same on one thread (1000: {w1[1000]:.2f} s, 50: {w1[50]:.3f} s)", f"{e1:.2f}", "<= 1.2", e1 <= 1.2)
    if 5 not in skip:
        r1, r2 = child(50, 1), child(50, 1)
        comp = r2["first"] - r2["second"]
        line(5, f"compile/load in a fresh process (1st: {r1['first'] - r1['second']:.2f} s)", f"{comp:.2f} s",
             "< 2 s", comp < 2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
