#!/usr/bin/env python3
"""Error against run time, and stiff/extreme cases: regenerates docs/accuracy_report.md (+ PNGs).

    python benchmarks/accuracy_report.py [--quick] [--out docs]

Every number in the report comes from this run.  Errors are against the exact multipole
re-expansion reference (lammps_plugin.bem.reference) where one exists, otherwise against a
converged fine run (stated per table).  Times are medians of repeated solves measured side by
side in this run (the machine is shared: compare ratios, not absolute seconds).

Covered (issue 6): resolution (patches per particle) on two spheres near contact, a static
50-particle agglomerate and a short 50-particle impact; GMRES tolerance; warm vs cold start;
the method itself (paper's discretization, project default, exact reference as a solver);
treecode knobs; the BEM update interval and the adaptive update rule on the dynamics; energy
conservation; and the extreme-case table of benchmarks/extreme_cases.py.
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np


RP, SIGMA0 = 10e-6, 5e-6
Q0 = 4 * math.pi * RP**2 * SIGMA0
DEFAULT_PATCHES, DEFAULT_TOL = 392, 1e-4


def timed(fn, repeats):
    ts, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def two_sphere_reference(gap, s1, s2, kp):
    from lammps_plugin.bem.reference import EPS0, solve_reference

    c = np.array([[0, 0, 0], [0, 0, (2 + gap) * RP]])
    q = np.array([s1, s2]) * Q0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ref = solve_reference(c, RP, q, kp, tol=1e-9)
    f_c = q[0] * q[1] / (4 * math.pi * EPS0 * ((2 + gap) * RP) ** 2)
    return c, q, ref, max(abs(ref.forces[1, 2]), abs(f_c))


def resolution_table(quick):
    from lammps_plugin import bem

    patches = (72, 200, 392, 800) if quick else (72, 200, 392, 800, 1568)
    rows = []
    for (s1, s2) in ((1, -1), (1, 3)):
        c, q, ref, scale = two_sphere_reference(0.06, s1, s2, 10.0)
        for n in patches:
            t, res = timed(lambda: bem.solve(c, np.full(2, RP), q, 10.0, n_patches=n, tol=1e-8), 3)
            rows.append(dict(workload=f"2 spheres, gap 0.06 rp, κp=10, ({s1}σ0, {s2}σ0)", knob="n_patches", value=n,
                             force_err=abs(res.forces[1, 2] - ref.forces[1, 2]) / scale,
                             u_err=abs(res.interaction_energy - ref.interaction_energy) / abs(ref.interaction_energy),
                             time_s=t, iterations=res.iterations, default=(n == DEFAULT_PATCHES)))
    return rows


def tolerance_table(quick):
    from lammps_plugin import bem

    tols = (1e-2, 1e-4, 1e-6) if quick else (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-8)
    c, q, ref, scale = two_sphere_reference(0.06, 1, 3, 10.0)
    rows = []
    for tol in tols:
        t, res = timed(lambda: bem.solve(c, np.full(2, RP), q, 10.0, n_patches=DEFAULT_PATCHES, tol=tol), 3)
        rows.append(dict(workload="2 spheres, gap 0.06 rp, κp=10, (σ0, 3σ0)", knob="gmres_tol", value=tol,
                         force_err=abs(res.forces[1, 2] - ref.forces[1, 2]) / scale,
                         u_err=abs(res.interaction_energy - ref.interaction_energy) / abs(ref.interaction_energy),
                         time_s=t, iterations=res.iterations, default=(tol == DEFAULT_TOL)))
    return rows


def agglomerate_tables(quick):
    """Static 50-particle agglomerate (seed 1, exponential charges, kappa_p = 10)."""
    from lammps_plugin import bem
    from lammps_plugin.agglomerate import read_data
    from lammps_plugin.charges import exponential_surface_charges, net_charges

    d = read_data(Path(__file__).resolve().parents[1] / "inputs" / "agglomerates" / "agglomerate_seed1.data")
    x = d.positions
    q = net_charges(exponential_surface_charges(50, SIGMA0, 1), RP)
    radii = np.full(50, RP)
    fine_n = 800
    fine = bem.solve(x, radii, q, 10.0, n_patches=fine_n, tol=1e-9)
    fscale = np.abs(fine.forces).max()

    def errs(res):
        e = np.linalg.norm(res.forces - fine.forces, axis=1) / fscale
        return float(e.max()), float(np.sqrt((e**2).mean())), abs(res.interaction_energy - fine.interaction_energy) / abs(
            fine.interaction_energy)

    rows = []
    for n in ((200, 392) if quick else (72, 200, 392)):
        t, res = timed(lambda: bem.solve(x, radii, q, 10.0, n_patches=n, tol=1e-6), 1 if quick else 3)
        emax, erms, eu = errs(res)
        rows.append(dict(workload=f"50-particle agglomerate, κp=10 (fine: {fine_n} nodes, tol 1e-9)",
                         knob="n_patches", value=n, force_err=emax, force_rms=erms, u_err=eu, time_s=t,
                         iterations=res.iterations, default=(n == DEFAULT_PATCHES)))
    # warm vs cold start: move every particle by 0.5 % r_p in a random direction
    rng = np.random.default_rng(0)
    step = rng.normal(size=x.shape)
    x2 = x + 0.005 * RP * step / np.linalg.norm(step, axis=1)[:, None]
    for label in ("cold", "warm"):
        solver = bem.Solver(radii, q, 10.0, n_patches=DEFAULT_PATCHES, tol=DEFAULT_TOL)
        if label == "warm":
            solver.solve(x)
        t0 = time.perf_counter()
        res = solver.solve(x2)
        t = time.perf_counter() - t0
        rows.append(dict(workload="50-particle agglomerate, moved by 0.5 % rp", knob="start", value=label,
                         force_err=float("nan"), force_rms=float("nan"), u_err=float("nan"), time_s=t,
                         iterations=res.iterations, default=(label == "warm")))
    return rows, (x, q, fine)


def interval_rows(quick):
    """BEM update interval and the adaptive rule, error on the dynamics of a short kappa_p = 10
    impact (vs every step)."""
    import update_interval

    tmax = 1e-6 if quick else 4e-6
    rows = update_interval.study(tmax=tmax, kappa_p=10.0, intervals=(1, 10, 40) if quick else (1, 10, 20, 40, 80),
                                 adaptive=(3e-3,) if quick else (1e-3, 3e-3, 1e-2))
    for r in rows:
        r["default"] = r["interval"] == 40 and r["adapt"] == 0
        r["us_per_sim_us"] = r["wall_s"] / (tmax * 1e6)
    return rows, tmax


def impact_resolution_rows(quick):
    """Patches per particle on the 50-particle impact workload (kappa_p = 10, every 40 steps):
    final positions against the same run at 800 nodes."""
    import update_interval

    tmax = 1e-6 if quick else 4e-6
    patches = (72, 392) if quick else (72, 200, 392)
    rows = update_interval.run_rules([("800 nodes", 40, 0.0, 800)] + [(f"{n} nodes", 40, 0.0, n) for n in patches],
                                     tmax=tmax, kappa_p=10.0)[1:]
    for r in rows:
        r["default"] = r["npatch"] == DEFAULT_PATCHES
        r["us_per_sim_us"] = r["wall_s"] / (tmax * 1e6)
        r["bem_per_update_s"] = r["bem_s"] / max(1, r["updates"])
    return rows, tmax


def method_rows(quick):
    """The method itself on two spheres near contact: the paper's discretization (flat
    patches, centroid collocation, I_ii = 0, dense), the project's default, and the exact
    reference (multipole re-expansion) used as a solver at a working tolerance."""
    import paper_bem
    from lammps_plugin import bem
    from lammps_plugin.bem.reference import solve_reference

    rows = []
    for (s1, s2) in ((1, -1), (1, 3)):
        c, q, ref, scale = two_sphere_reference(0.06, s1, s2, 10.0)
        wl = f"2 spheres, gap 0.06 rp, κp=10, ({s1}σ0, {s2}σ0)"
        uref = ref.interaction_energy
        for n in ((392,) if quick else (392, 1568)):
            t, F = timed(lambda: paper_bem.solve(c, RP, q, 10.0, n_patches=n), 1)
            rows.append(dict(workload=wl, knob="method", value=f"paper (flat, I_ii = 0), {n} patches",
                             force_err=abs(F[1, 2] - ref.forces[1, 2]) / scale, u_err=float("nan"), time_s=t,
                             default=False))
        t, res = timed(lambda: bem.solve(c, np.full(2, RP), q, 10.0, n_patches=DEFAULT_PATCHES, tol=DEFAULT_TOL), 3)
        rows.append(dict(workload=wl, knob="method", value=f"project (spectral), {DEFAULT_PATCHES} nodes",
                         force_err=abs(res.forces[1, 2] - ref.forces[1, 2]) / scale,
                         u_err=abs(res.interaction_energy - uref) / abs(uref), time_s=t, default=True))
        for tol in (1e-4, 1e-6):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                t, r2 = timed(lambda: solve_reference(c, RP, q, 10.0, tol=tol), 3)
            rows.append(dict(workload=wl, knob="method", value=f"exact reference, tol {tol:g}",
                             force_err=abs(r2.forces[1, 2] - ref.forces[1, 2]) / scale,
                             u_err=abs(r2.interaction_energy - uref) / abs(uref), time_s=t, default=False))
    return rows


def agglomerate_method_rows(quick, x, q, fine):
    """Project default vs the exact reference as a solver on the static 50-particle agglomerate."""
    from lammps_plugin import bem
    from lammps_plugin.bem.reference import solve_reference

    radii = np.full(len(x), RP)
    fscale = np.abs(fine.forces).max()
    rows = []
    runs = [("project (spectral), 392 nodes, tol 1e-4",
             lambda: bem.solve(x, radii, q, 10.0, n_patches=DEFAULT_PATCHES, tol=DEFAULT_TOL), True)]
    if not quick:   # ~450 s on 2 cores: the reference is not a production method for N = 50
        runs.append(("exact reference, tol 1e-4", lambda: solve_reference(x, radii, q, 10.0, tol=1e-4), False))
    for label, fn, dflt in runs:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            t, res = timed(fn, 1)
        e = np.linalg.norm(res.forces - fine.forces, axis=1) / fscale
        rows.append(dict(workload="50-particle agglomerate, κp=10, cold solve", knob="method", value=label,
                         force_err=float(e.max()), force_rms=float(np.sqrt((e**2).mean())),
                         u_err=abs(res.interaction_energy - fine.interaction_energy) / abs(fine.interaction_energy),
                         time_s=t, default=dflt))
    return rows


def treecode_rows(quick, x):
    """Treecode knobs (opening angle theta, expansion order p, set by its tolerance) on the
    50-particle node set, against the direct sum."""
    from lammps_plugin.bem import direct_field, treecode_field
    from lammps_plugin.bem.mesh import sphere_grid
    from lammps_plugin.bem.treecode import tol_to_params

    g = sphere_grid(13)
    pts = (x[:, None, :] + RP * g.nodes[None]).reshape(-1, 3)
    rng = np.random.default_rng(0)
    w = rng.normal(size=len(pts)) * 1e-15
    t_d, Ed = timed(lambda: direct_field(pts, w), 1 if quick else 3)
    scale = np.linalg.norm(Ed, axis=1).max()
    rows = [dict(workload=f"field of {len(pts)} nodes (50 spheres)", knob="direct sum", value="-", theta="-", order="-",
                 force_err=0.0, time_s=t_d, default=False)]
    for tol in ((1e-2, 1e-4) if quick else (1e-2, 1e-3, 1e-4, 1e-6)):
        th, p = tol_to_params(tol)
        t, E = timed(lambda: treecode_field(pts, w, tol=tol), 1 if quick else 3)
        rows.append(dict(workload=f"field of {len(pts)} nodes (50 spheres)", knob="treecode tol", value=tol, theta=th,
                         order=p, force_err=float(np.linalg.norm(E - Ed, axis=1).max() / scale), time_s=t,
                         default=False))
    return rows


def octree_rows(quick):
    """Far spheres through octree cell multipoles (bem/spheretree.py, used from 200 spheres on),
    as a treecode and by the FMM (bem/fmm.py, the default), against pair-by-pair translations,
    same settings (392 nodes, tol 1e-4), cold solves."""
    import bem_benchmark as B

    from lammps_plugin import bem

    rows = []
    for n in ((200,) if quick else (200, 1000)):
        x, q = B.system(n)
        res = {}
        for label, tree_min, far in (("pair by pair", 10 ** 9, "tree"), ("treecode", 2, "tree"),
                                     ("FMM", 2, "fmm")):
            S = bem.Solver(np.full(n, RP), q, 10.0, far_field=far)
            S.tree_min = tree_min

            def run():
                S.set_warm_state(None)
                return S.solve(x)
            t, res[label] = timed(run, 1)
            r = res[label]
            ref = res["pair by pair"]
            rows.append(dict(workload=f"{n}-particle agglomerate, κp=10, cold solve", knob="far field", value=label,
                             force_err=float(np.abs(r.forces - ref.forces).max() / np.abs(ref.forces).max()),
                             u_err=abs(r.interaction_energy - ref.interaction_energy) / abs(ref.interaction_energy),
                             time_s=t, iterations=r.iterations, default=label == "treecode"))
    return rows


def local_rows(quick):
    """A local re-solve (``bem_local 1``, ``Solver.solve_local``) against a global warm solve and
    against holding every force: an agglomerate solved at x0, then one tenth of it (the spheres
    nearest one surface point) pushed 3e-3 r_p (the adaptive rule's scale, ``bem_adapt 3e-3``)
    and the rest 3e-5 r_p, in random directions; re-solved are the pushed spheres and their
    neighbours (surface gap < 0.5 r_p, the coupling's rule), the others keep their forces of x0.
    Errors against a cold solve at x1, tol 1e-9 (max over spheres of |dF_i| / max |F|)."""
    rows = []
    for n in ((200,) if quick else (200, 500)):
        rows += _local_rows(n)
    return rows


def _local_rows(n):
    import bem_benchmark as B

    from lammps_plugin import bem
    from lammps_plugin.update_rule import LINK_GAP, near_pairs

    x0, q = B.system(n)
    rng = np.random.default_rng(4)
    tip = x0[np.argmax(x0[:, 2])]
    moved = np.argsort(np.linalg.norm(x0 - tip, axis=1))[: n // 10]
    u = rng.standard_normal((n, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    step = np.full(n, 3e-5 * RP)
    step[moved] = 3e-3 * RP
    x1 = x0 + u * step[:, None]
    pairs, _ = near_pairs(x0, np.full(n, RP), LINK_GAP * RP)
    S = np.zeros(n, bool)
    S[moved] = True
    S[pairs[S[pairs[:, 1]], 0]] = True
    S[pairs[S[pairs[:, 0]], 1]] = True
    S = np.flatnonzero(S)
    fine = bem.Solver(np.full(n, RP), q, 10.0, tol=1e-9).solve(x1)
    scale = np.abs(fine.forces).max()
    solver = bem.Solver(np.full(n, RP), q, 10.0)
    first = solver.solve(x0)
    state = solver.warm_state()

    def global_solve():
        solver.set_warm_state(**state)
        r = solver.solve(x1)
        return r.forces, r.interaction_energy, r.iterations

    def local_solve():
        solver.set_warm_state(**state)
        FS, U, it, _ = solver.solve_local(x1, S)
        F = first.forces.copy()
        F[S] = FS
        return F, U, it

    rows = []
    work = f"{n}-particle agglomerate, κp=10, {len(moved)} spheres moved 3e-3 rp, the rest 3e-5 rp"
    for label, fn in (("hold (no solve)", lambda: (first.forces, first.interaction_energy, 0)),
                      ("global warm solve", global_solve),
                      (f"local re-solve ({len(S)} spheres)", local_solve)):
        t, (F, U, it) = timed(fn, 3)
        rows.append(dict(workload=work, knob="update", value=label,
                         force_err=float(np.abs(F - fine.forces).max() / scale),
                         u_err=abs(U - fine.interaction_energy) / abs(fine.interaction_energy),
                         time_s=t, iterations=it, default=False))
    return rows


def wall_rows(quick):
    """The electrostatic wall (bem/wall.py): a grounded plane against the exact mirror system
    (the spheres and mirror spheres carrying -q, bem/reference.py; U_wall = U_mirror / 2), one
    sphere at wall gaps 0.03-2 r_p over the resolution and a 3-sphere cluster; then the cost of
    the wall in a solve of the 50-particle agglomerate resting 0.03 r_p above the plane."""
    import bem_benchmark as B

    from lammps_plugin import bem
    from lammps_plugin.bem.reference import solve_reference

    rows = []

    def mirror(c, q, tol):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return solve_reference(np.concatenate([c, c * [1, 1, -1]]), RP, np.concatenate([q, -q]), 10.0, tol=tol)

    def add(workload, knob, value, c, q, ref, n, dflt):
        t, r = timed(lambda: bem.solve(c, np.full(len(q), RP), q, 10.0, n_patches=n, tol=1e-8,
                                       wall_kappa=math.inf), 3)
        F = ref.forces[:len(q)]
        rows.append(dict(workload=workload, knob=knob, value=value,
                         force_err=float(np.abs(r.forces - F).max() / np.abs(F).max()),
                         u_err=abs(r.interaction_energy - 0.5 * ref.interaction_energy)
                         / abs(0.5 * ref.interaction_energy), time_s=t, iterations=r.iterations, default=dflt))

    for gap in (0.03, 0.5, 2.0):
        c, q = np.array([[0.0, 0.0, (1 + gap) * RP]]), np.array([Q0])
        ref = mirror(c, q, 1e-10)
        for n in ((200, 392, 800) if quick else (72, 200, 392, 800, 1568)):
            add(f"1 sphere over a grounded plane, gap {gap:g} rp, κp=10, σ0", "n_patches", n, c, q, ref, n,
                n == DEFAULT_PATCHES)
    h = 1.5 * RP
    c = np.array([[0, 0, h], [2.1 * RP, 0.3 * RP, h + 0.4 * RP], [0.9 * RP, 1.9 * RP, h + 1.5 * RP]])
    q = Q0 * np.array([1.0, -0.6, 2.0])
    ref = mirror(c, q, 1e-7)
    add("3 spheres (σ0, −0.6σ0, 2σ0) over a grounded plane, lowest gap 0.5 rp", "n_patches", 392, c, q, ref, 392, True)
    x, qq = B.system(50)
    x = x - [0.0, 0.0, x[:, 2].min() - 1.03 * RP]
    for label, kw in (("none", None), ("glass, κ_w = 5", 5.0), ("metal (grounded)", math.inf)):
        S = bem.Solver(np.full(50, RP), qq, 10.0, wall_kappa=kw)

        def run():
            S.set_warm_state(None)
            return S.solve(x)
        t, r = timed(run, 3)
        rows.append(dict(workload="50-particle agglomerate 0.03 rp above the wall, κp=10, cold solve", knob="wall",
                         value=label, force_err=float("nan"), u_err=float("nan"), time_s=t,
                         iterations=r.iterations, default=kw is None))
    return rows


def pareto_plot(rows, path, knob="n_patches"):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.8))
    for wl in sorted({r["workload"] for r in rows if r["knob"] == knob}):
        sel = [r for r in rows if r["workload"] == wl and r["knob"] == knob]
        ax.loglog([r["time_s"] for r in sel], [max(r["force_err"], 1e-12) for r in sel],
                  "o-" if knob == "n_patches" else "o", label=wl, ms=4)
        for r in sel:
            ax.annotate(str(r["value"]) + ("*" if r["default"] else ""), (r["time_s"], max(r["force_err"], 1e-12)),
                        fontsize=5)
    ax.set_xlabel("time per solve [s]")
    ax.set_ylabel("max force error (relative)")
    ax.set_title(f"{'resolution' if knob == 'n_patches' else knob}: error vs run time (* = default)", fontsize=8)
    ax.legend(fontsize=5)
    fig.tight_layout()
    fig.savefig(path, dpi=150)


def fmt_table(rows, cols):
    head = "| " + " | ".join(c for c, _ in cols) + " |\n|" + "---|" * len(cols) + "\n"
    body = ""
    for r in rows:
        cells = []
        for c, key in cols:
            v = r.get(key, "")
            if isinstance(v, float):
                v = "–" if math.isnan(v) else (f"{v:.2e}" if key not in ("time_s", "wall_s", "us_per_sim_us") else f"{v:.3f}")
            if key in ("value", "interval", "rule", "npatch") and r.get("default"):
                v = f"**{v}** (default)"
            cells.append(str(v))
        body += "| " + " | ".join(cells) + " |\n"
    return head + body


#: measured once, before the comparison paths were removed (they cannot be rerun)
RETIRED_PATHS = """Until this revision the solver kept three other ways to evaluate the field of the other spheres,
for comparison only: `sampled` (the previous default: the exterior multipole series sampled on a
product grid on each target sphere and projected, a "discrete M2L", with a nodal force field),
`direct` (the field at every surface node by a direct sum over the other spheres' nodes, exact
multipole series for near spheres) and `tree` (the same with a Barnes–Hut treecode: the
FMM-accelerated Eq. 21 of the paper). They were removed with ~1,000 lines of `bem/` (the
`InteractionField` operator, the nodal energy, the discrete-M2L kernels, the node treecode).
Their last measurement (`python benchmarks/bem_benchmark.py --sizes 2,50 --methods
multipole,sampled,direct,tree --reps 3 --steps 3` at the revision before the removal, one numba
thread, both cores busy with the study — times are for ratios only; κ_p = 10, 392 nodes,
tol 1e-4):

| workload | path | max force error | cold solve [s] | warm update [s] |
|---|---|---|---|---|
| 2 spheres, worst of the 24-case table (gaps 0.06–2 r_p, κ_p 4/10, charges (1,−1), (1,3), (1,10) σ0) vs exact | **rotation M2L (kept)** | 2.0e-03 (gap 0.06, κ_p 10, (1,10)) | 0.010 | 0.002 |
| same | sampled M2L | 5.0e-03 | 0.011 | 0.008 |
| same | nodal, direct sum | 7.6e-03 | 0.025 | 0.014 |
| same | nodal, treecode | 7.6e-03 | 0.457 | 0.386 |
| 50-sphere agglomerate vs 800 nodes, tol 1e-9 | **rotation M2L (kept)** | 1.06e-03 | 0.213 | 0.086 |
| same | sampled M2L | 8.8e-04 | 0.950 | 0.705 |

The kept path is the most accurate on the two-sphere table and 8× faster per warm update than
the sampled one (the nodal paths were slower still; their 50-sphere solves were not completed in
this last run — the earlier report measured the treecode at 2.69 s for a warm 50-sphere update
against 0.66 s for fmm3dpy). The independent checks that used them now use direct sums over
the surface nodes (tests/test_bem_translate.py: the M2L's normal-field projection and local
potential equal direct node sums to 1e-9) and the exact reference solution. `bem.treecode_field`
and `bem.direct_field` (point-charge field sums for users and verification) are kept."""


WALL_SECTION = """## Electrostatic wall (images)

A plane wall below the spheres (lammps_plugin/bem/wall.py, docs/wall.md): every sphere's density is
mirrored with the factor −β, β = (κ_w − κ_0)/(κ_w + κ_0) (1: a grounded conductor), inside the operator.
Errors: a grounded plane against the exact mirror system (the spheres and mirror spheres of the same
κ_p carrying −q, solved by the multipole reference; U_inter of the wall = half the mirror system's),
relative to max |F|; GMRES tol 1e-8. A sphere at wall gap g is 2g from its image, so the resolution
follows the two-sphere table at twice the gap. The last rows: what the images cost in a cold solve of
the 50-particle agglomerate resting 0.03 r_p above the wall (default tol 1e-4; no error column)."""


def build(out: Path, quick: bool, tables: dict | None = None) -> str:
    """Write accuracy_report.md and its PNGs into ``out``; return the report's text.  ``tables``
    (a dict), if given, receives the rows of every table by name, unformatted (for checks)."""
    import extreme_cases

    import os

    out.mkdir(parents=True, exist_ok=True)
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    res_rows = resolution_table(quick)
    tol_rows = tolerance_table(quick)
    agg_rows, (x50, q50, fine50) = agglomerate_tables(quick)
    pareto_plot(res_rows + agg_rows, out / "pareto_resolution.png")
    meth_rows = method_rows(quick)
    meth_rows += agglomerate_method_rows(quick, x50, q50, fine50)
    pareto_plot(meth_rows, out / "pareto_method.png", knob="method")
    tree_rows = treecode_rows(quick, x50)
    oct_rows = octree_rows(quick)
    loc_rows = local_rows(quick)
    w_rows = wall_rows(quick)
    imp_rows, imp_tmax = impact_resolution_rows(quick)
    ext_text, _ = extreme_cases.report(quick)
    int_rows, int_tmax = interval_rows(quick)
    import energy_check

    energy_rows = []
    for kp in ((1.0,) if quick else (1.0, 10.0)):
        drift, _ = energy_check.check(kappa_p=kp, tmax=2e-5)
        energy_rows.append(dict(kappa_p=kp, drift=drift, bound=1e-4, ok="yes" if drift <= 1e-4 else "**NO**"))
    cols = [("workload", "workload"), ("knob", "knob"), ("value", "value"), ("max force error", "force_err"),
            ("U_inter error", "u_err"), ("time [s]", "time_s"), ("GMRES it.", "iterations")]
    md = ["# Accuracy and cost report", "",
          f"Regenerated by `python benchmarks/accuracy_report.py{' --quick' if quick else ''}` "
          f"in {time.perf_counter() - t0:.0f} s on {os.cpu_count()} cores (load average {load0:.1f} at the "
          f"start, {os.getloadavg()[0]:.1f} at the end: compare times within a table, not across machines). Errors: two-sphere cases against the exact multipole "
          "reference, relative to max(|F_exact|, |F_Coulomb|); agglomerate cases against the same BEM at "
          "800 nodes and tol 1e-9 (max and RMS over particles of |ΔF_i|/max|F|).", "",
          "## Resolution (patches per particle)", "",
          "There is no separate near-field quadrature knob (radius, order): sphere–sphere interactions are exact "
          "Galerkin translations of the per-sphere expansions (lammps_plugin/bem/translate.py) whose truncation "
          "degrees follow from the tolerance, so near-contact accuracy is set by the patches per particle alone.", "",
          fmt_table(res_rows, cols),
          "![error vs time](pareto_resolution.png)", "",
          "## GMRES tolerance", "", fmt_table(tol_rows, cols),
          "## 50-particle agglomerate: resolution, warm vs cold start", "",
          fmt_table(agg_rows, cols[:4] + [("RMS force error", "force_rms")] + cols[4:]),
          "## The method itself", "",
          "The paper's discretization (benchmarks/paper_bem.py: flat triangles, centroid collocation, I_ii = 0, "
          "dense solve), the project's spectral default, and the exact multipole reference "
          "(lammps_plugin.bem.reference) used as a solver at a working tolerance. Two-sphere errors against the "
          "reference at tol 1e-9; agglomerate errors against the project at 800 nodes, tol 1e-9.", "",
          fmt_table(meth_rows, [("workload", "workload"), ("method", "value"), ("max force error", "force_err"),
                                ("RMS force error", "force_rms"), ("U_inter error", "u_err"), ("time [s]", "time_s")]),
          "![method: error vs time](pareto_method.png)", "",
          "## Retired far-field paths (recorded before removal)", "", RETIRED_PATHS, "",
          "## Treecode knobs (verification path)", "",
          "Field of unit-weight random charges on the 50-particle node set; the tolerance sets the opening angle θ "
          "and the expansion order p (lammps_plugin.bem.treecode.tol_to_params). Error: max |ΔE| / max |E| "
          "against the direct numba sum. The production BEM path needs no point sums (pair translations instead).",
          "",
          fmt_table(tree_rows, [("workload", "workload"), ("knob", "knob"), ("value", "value"), ("θ", "theta"),
                                ("p", "order"), ("max field error", "force_err"), ("time [s]", "time_s")]),
          "## Far field of many spheres: octree cells (N ≥ 200)", "",
          "From 200 spheres on the solver takes far spheres through the cell multipoles of an octree "
          "(lammps_plugin/bem/spheretree.py). Treecode (the default below 4,000 spheres): a cell enters a sphere's "
          "local expansion whole when (R_cell + a_i)/distance ≤ θ = min(0.7, tol^(1/(L_c+1))), "
          "L_c = max(L, 13) the cells' degree; FMM "
          "(lammps_plugin/bem/fmm.py, the default from 4,000 spheres on): "
          "two cells exchange expansions (M2L, then exact L2L down to the spheres) when "
          "(R_A + R_B)/distance ≤ θ; either way the truncation is bounded by the pair translations' tolerance. "
          "Errors: against the same solve pair by pair. Cost against N: `python3 benchmarks/bench_bem_scale.py` "
          "(docs/performance.md).", "",
          fmt_table(oct_rows, cols),
          "## Local re-solves (`bem_local 1`)", "",
          "An update that costs what moved (lammps_plugin/bem/solver.py `Solver.solve_local`, the coupling's "
          "`bem_local 1`): only the spheres that moved and their neighbours are re-solved, rows S of the system "
          "with the other spheres' densities kept; the others keep their last forces. Here one tenth of an "
          "agglomerate moved by the adaptive rule's bound, the rest a hundred times less; errors against a cold "
          "solve at the new positions, tol 1e-9. The error of a whole run of local re-solves, one after the "
          "other on recorded configurations: `python3 benchmarks/moved_region.py chain` (docs/performance.md).", "",
          fmt_table(loc_rows, cols),
          WALL_SECTION, "", fmt_table(w_rows, cols),
          "## 50-particle impact: patches per particle (error on the dynamics)", "",
          f"Charged impact (κp = 10, seed 1, v_im = 0.25 m/s, {imp_tmax * 1e6:g} µs window containing the impact, "
          "BEM every 40 steps); error = final positions against the same run at 800 nodes.", "",
          fmt_table(imp_rows, [("patches", "npatch"), ("updates", "updates"), ("BEM s per update", "bem_per_update_s"),
                               ("max Δx / r_p", "max_dx_over_rp"), ("RMS Δx / r_p", "rms_dx_over_rp"),
                               ("wall [s]", "wall_s"), ("wall s per simulated µs", "us_per_sim_us")]),
          "## BEM update interval and the adaptive rule (error on the dynamics)", "",
          f"Charged impact (κp = 10, seed 1, v_im = 0.25 m/s, impact inside a {int_tmax * 1e6:g} µs window); "
          "error = final positions against updating every step. `adapt EPS` = callback every 20 steps, re-solve "
          "only once a pair moved by EPS of its surface distance + r_p, each fragment's rigid rotation removed "
          "(lammps_plugin/update_rule.py). This window "
          "is the stiffest phase (all particles decelerating at the wall); the rule saves most where nothing deforms "
          "(free flight, resting or spinning fragments).", "",
          fmt_table(int_rows, [("rule", "rule"), ("updates", "updates"),
                               ("max Δx / r_p", "max_dx_over_rp"), ("RMS Δx / r_p", "rms_dx_over_rp"),
                               ("wall [s]", "wall_s"), ("wall s per simulated µs", "us_per_sim_us")]),
          "## Energy conservation (damping, adhesion, friction off)", "",
          "Charged impact, 20 µs window containing the wall impact; E = KE_trans + KE_rot + Hertz elastic "
          "energy (pairs and wall, from the dumped positions) + U_inter. Stated bound: |E − E0| ≤ 1e-4 KE0.", "",
          fmt_table(energy_rows, [("κp", "kappa_p"), ("max |E − E0| / KE0", "drift"), ("bound", "bound"),
                                  ("met", "ok")]).replace("|E − E0|", "ΔE"),
          "## Stiff and extreme cases", "", ext_text, ""]
    text = "\n".join(md)
    (out / "accuracy_report.md").write_text(text)
    if tables is not None:
        tables.update(resolution=res_rows, tolerance=tol_rows, agglomerate=agg_rows, method=meth_rows,
                      treecode=tree_rows, octree=oct_rows, local=loc_rows, wall=w_rows, impact_resolution=imp_rows, interval=int_rows,
                      energy=energy_rows)
    return text


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "docs"))
    a = p.parse_args(argv)
    print(build(Path(a.out), a.quick))
    return 0


if __name__ == "__main__":
    sys.exit(main())
