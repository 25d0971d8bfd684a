#!/usr/bin/env python3
"""Numerical stability on stiff and extreme cases (issue 6, second half): a Markdown table.

    python benchmarks/extreme_cases.py [--quick] [--out docs/extreme_cases.md]

Each case ends in a result checked against a reference or in a clear error that names the
limit -- never NaN, a hang or a silently wrong number.  Columns: what was run, what
happened, GMRES iterations, error (against the exact multipole reference for the BEM
cases; against theory or a finer run for the DEM cases).  ``--quick`` runs a subset that
takes about a minute (used by the tests); every number in the table comes from the run.
"""
from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

RP, SIGMA0 = 10e-6, 5e-6
Q0 = 4 * math.pi * RP**2 * SIGMA0


def _pair_case(label, gap, s1, s2, kp, n_patches=392):
    """Two spheres: BEM vs exact reference; error relative to max(|F_exact|, |F_Coulomb|)."""
    from lammps_plugin import bem
    from lammps_plugin.bem.reference import EPS0, solve_reference

    c = np.array([[0, 0, 0], [0, 0, (2 + gap) * RP]])
    q = np.array([s1, s2]) * Q0
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        res = bem.solve(c, np.full(2, RP), q, kp, n_patches=n_patches)
        t_bem = time.perf_counter() - t0
        ref = solve_reference(c, RP, q, kp, tol=1e-8, lmax_max=768)
    f_c = q[0] * q[1] / (4 * math.pi * EPS0 * ((2 + gap) * RP) ** 2)
    scale = max(abs(ref.forces[1, 2]), abs(f_c))
    err = abs(res.forces[1, 2] - ref.forces[1, 2]) / scale
    charge_err = abs(res.patch_areas[0] @ (res.sigma_b[0] + q[0] / (4 * math.pi * RP**2)) - q[0]) / abs(q[0])
    finite = bool(np.all(np.isfinite(res.forces)))
    bem_warnings = [x for x in w if issubclass(x.category, (bem.BEMResolutionWarning, bem.BEMConvergenceWarning))]
    note = "; ".join(f"{x.category.__name__}: {str(x.message).splitlines()[0]}" for x in bem_warnings) or "converged"
    # checked = accurate to 5 %, or the solver warned that it is not (never silently wrong)
    return dict(case=label, outcome=f"F = {res.forces[1, 2]:.3e} N (exact {ref.forces[1, 2]:.3e}); {note}",
                iterations=res.iterations, error=f"{err:.1e} (Eq. 12: {charge_err:.0e})",
                time=f"{t_bem:.2f} s", ok=finite and (err < 0.05 or bool(bem_warnings)))


def _error_case(label, fn, expect):
    try:
        fn()
    except Exception as exc:  # noqa: BLE001 -- we report what the user would see
        msg = str(exc).splitlines()[0]
        return dict(case=label, outcome=f"{type(exc).__name__}: {msg[:160]}", iterations="-",
                    error="-", time="-", ok=expect in msg)
    return dict(case=label, outcome="no error raised", iterations="-", error="-", time="-", ok=False)


def bem_cases(quick: bool):
    from lammps_plugin import bem

    rows = [
        _pair_case("κp = 100, gap 0.06 rp, (σ0, −σ0)", 0.06, 1, -1, 100.0),
        _pair_case("κp = 1000, gap 0.06 rp, (σ0, 3σ0)", 0.06, 1, 3, 1000.0),
        _pair_case("κp = 1000, gap 0.06 rp, (σ0, 3σ0), 800 nodes", 0.06, 1, 3, 1000.0, 800),
        _pair_case("gap 0.01 rp, κp = 10, (σ0, −σ0)", 0.01, 1, -1, 10.0),
        _pair_case("charge ratio 100:1, gap 0.06 rp, κp = 10", 0.06, 1, 100, 10.0),
        _pair_case("one particle at 20 σ0 beside a neutral one, gap 0.06 rp, κp = 10", 0.06, 20, 0, 10.0),
    ]
    if not quick:
        rows += [
            _pair_case("gap 0.001 rp, κp = 10, (σ0, −σ0)", 0.001, 1, -1, 10.0),
            _pair_case("gap 0.001 rp, κp = 10, (σ0, −σ0), 1568 nodes", 0.001, 1, -1, 10.0, 1568),
            _pair_case("κp = 1e6 (conductor limit), gap 0.2 rp, (σ0, 3σ0)", 0.2, 1, 3, 1e6),
        ]
    c = np.array([[0, 0, 0], [0, 0, 1.99 * RP]])
    rows.append(_error_case("overlapping patch shells (centre distance 1.99 rp... < 2 rp)",
                            lambda: bem.solve(c, np.full(2, RP), np.array([Q0, Q0]), 10.0), "overlap"))
    rows.append(_error_case("κp = 0", lambda: bem.solve(c * 2, np.full(2, RP), np.array([Q0, Q0]), 0.0), "kappa"))
    return rows


def dem_cases(quick: bool):
    from lammps_plugin.runner import INPUTS_DIR, run_deck

    rows = []
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        rows.append(_error_case("v_im = 2 m/s at dt_C = 2.5e-9 s",
                                lambda: run_deck(INPUTS_DIR / "impact.lmp", {"vim": 2.0, "tmax": 1e-6}, d / "a",
                                                 progress=False), "dtC"))
        for vim, dt in ((2.0, 1.0e-9),) + (((5.0, 5e-10),) if not quick else ()):
            t0 = time.perf_counter()
            run_deck(INPUTS_DIR / "impact.lmp", {"vim": vim, "dtC": dt, "tmax": 6e-6, "gap0": 1e-7,
                                                       "dump_every": 40}, d / f"v{vim}", progress=False)
            ov = _max_overlap(d / f"v{vim}")
            rows.append(dict(case=f"v_im = {vim} m/s, dt_C = {dt:g} s, first 6 µs",
                             outcome=f"max overlap {ov * 1e6:.3f} µm vs buffer 2 δ_bl = 0.6 µm "
                                     f"({'holds' if ov < 0.6e-6 else 'VIOLATED'})",
                             iterations="-", error="-", time=f"{time.perf_counter() - t0:.1f} s", ok=ov < 0.6e-6))
        rows.append(_error_case("E = 1e11 Pa at dt_C = 2.5e-9 s",
                                lambda: run_deck(INPUTS_DIR / "impact.lmp", {"E": 1e11, "tmax": 1e-6}, d / "e",
                                                 progress=False), "dtC"))
        for frac in (0.01, 0.05, 0.2):
            rows.append(_collision_dt_case(d, frac))
        rows.append(_gamma_case(d))
    return rows


def _max_overlap(run: Path) -> float:
    """Largest particle-particle overlap 2 r_pc - d over all dumped frames [m]."""
    from lammps_plugin.postprocess import clusters

    worst = 0.0
    for _, cols, rows in clusters.read_local_dump(run / "contacts.dump"):
        if len(rows):
            worst = max(worst, float((2 * 10.3e-6 - rows[:, 2]).max()))
    return worst


def _collision_dt_case(d: Path, frac: float):
    """Restitution of a 0.25 m/s pair collision with dt = frac * tau_C (the plugin, the default
    contact model), against Marshall's model integrated by the ODE."""
    from lammps_plugin import calibration, collision, collision_runs
    from lammps_plugin.runner import collision_time

    params = dict(rp=10e-6, dbl=0.3e-6, rho=2500.0, E=1e10, nu=0.33)
    tau = collision_time(0.25, params)
    dt = frac * tau
    e = collision_runs.lammps_collision(0.25, "pair", d / f"dt{frac}", dtC=dt, contact="marshall")[0]
    table = dict(params, e_rest=0.7, gamma=0.01)
    (pair, _), _ = calibration.pairs(table)
    e_ode = collision.restitution(0.25, pair, "marshall", calibration.marshall_alpha(table), "marshall")
    return dict(case=f"time step {100 * frac:g} % of τ_C (pair collision, 0.25 m/s)",
                outcome=f"e = {e:.4f} (ODE of the same model {e_ode:.4f}); needs --allow-large-dt above 2 %",
                iterations="-", error=f"{abs(e - e_ode):.1e}", time="-", ok=bool(np.isfinite(e)))


def _gamma_case(d: Path):
    from lammps_plugin import calibration, collision

    p = dict(rp=10e-6, dbl=0.3e-6, rho=2500.0, E=1e10, nu=0.33, e_rest=0.7, gamma=0.1)
    t0 = time.perf_counter()
    eta_pp, eta_pw, alpha = calibration.fit_velocity_damping(p)
    (pair, _), _ = calibration.pairs(p)
    vs_l = collision.sticking_velocity(pair, "velocity", eta_pp, "lammps")
    vs_m = collision.sticking_velocity(pair, "marshall", alpha)
    return dict(case="γ = 100 mJ/m², contact lammps (driver refits its damping)",
                outcome=f"η_pp = {eta_pp:.3g} kg/s; sticking velocity {vs_l:.3f} m/s (Marshall {vs_m:.3f})",
                iterations="-", error=f"{abs(vs_l - vs_m) / vs_m:.1e}", time=f"{time.perf_counter() - t0:.1f} s",
                ok=abs(vs_l - vs_m) / vs_m < 0.2)


def report(quick: bool) -> str:
    rows = bem_cases(quick) + dem_cases(quick)
    lines = ["| case | what happened | GMRES it. | error | time | checked |", "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['outcome']} | {r['iterations']} | {r['error']} | {r['time']} | "
                     f"{'yes' if r['ok'] else '**NO**'} |")
    return "\n".join(lines) + "\n", rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    text, _ = report(a.quick)
    print(text)
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text("# Stiff and extreme cases\n\n" + text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
