#!/usr/bin/env python3
"""Error of holding the BEM forces for N DEM steps, measured on the dynamics (issue 6).

    python benchmarks/update_interval.py [--tmax 1e-5] [--kappa-p 10] [--intervals 1,10,20,40,80]

A short charged impact (agglomerate seed 1, v_im = 0.25 m/s, gap0 = 0.1 um so that the
impact happens inside the window, exponential charges seed 1) is run with the BEM updated
every N steps; the error is the final position difference against the run updated every
step (max and RMS over particles, in units of r_p), next to the wall time and the BEM time.
The adaptive rule (``--adaptive``, lammps_plugin/update_rule.py) re-solves only once pairs
have moved by EPS relative to their surface distance + r_p.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np



def final_positions(run: Path) -> np.ndarray:
    text = (run / "atoms.dump").read_text().split("ITEM: TIMESTEP")[-1]
    rows = text.split("ITEM: ATOMS")[1].strip().splitlines()[1:]
    a = np.array([[float(v) for v in r.split()] for r in rows])
    return a[np.argsort(a[:, 0]), 2:5]


def run_rules(rules, tmax=1e-5, kappa_p=10.0):
    """Final positions and costs of a short charged impact under each rule
    ``(label, bem_every, bem_adapt, npatch)``; errors against the first rule (the reference)."""
    from lammps_plugin.runner import INPUTS_DIR, run_deck

    nsteps = round(tmax / 2.5e-9)
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for k, (label, n, eps, npatch) in enumerate(rules):
            r = run_deck(INPUTS_DIR / "impact.lmp", {"charged": 1, "kappa_p": kappa_p, "tmax": tmax, "gap0": 1e-7,
                                                     "bem_every": n, "bem_adapt": eps, "npatch": npatch,
                                                     "dump_every": nsteps},
                         Path(d) / f"r{k}", progress=False)
            rows.append(dict(rule=label, interval=n, adapt=eps, npatch=npatch, x=final_positions(Path(d) / f"r{k}"),
                             wall_s=r.summary["wall_time_s"], bem_s=r.summary["bem_time_s"],
                             updates=r.summary["n_bem_updates"]))
    ref = rows[0]["x"]
    for r in rows:
        dx = np.linalg.norm(r.pop("x") - ref, axis=1) / 10e-6
        r.update(max_dx_over_rp=float(dx.max()), rms_dx_over_rp=float(np.sqrt((dx**2).mean())))
    return rows


def study(tmax=1e-5, kappa_p=10.0, intervals=(1, 10, 20, 40, 80), adaptive=(), adapt_every=20, npatch=392):
    """Rows per update rule: fixed every N steps (``intervals``; the first is the reference)
    and the adaptive rule of lammps_plugin/update_rule.py (``adaptive`` = EPS values,
    callback every ``adapt_every`` steps)."""
    rules = [(f"every {n}", n, 0.0, npatch) for n in intervals] + \
            [(f"adapt {e:g}", adapt_every, e, npatch) for e in adaptive]
    return run_rules(rules, tmax, kappa_p)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tmax", type=float, default=1e-5)
    p.add_argument("--kappa-p", type=float, default=10.0)
    p.add_argument("--intervals", default="1,10,20,40,80")
    p.add_argument("--adaptive", default="1e-3,3e-3,1e-2", help="EPS values of the adaptive rule ('' = none)")
    p.add_argument("--npatch", type=int, default=392)
    a = p.parse_args(argv)
    rows = study(a.tmax, a.kappa_p, tuple(int(x) for x in a.intervals.split(",")),
                 tuple(float(x) for x in a.adaptive.split(",") if x), npatch=a.npatch)
    print(f"window {a.tmax:g} s, kappa_p = {a.kappa_p:g}; error vs update every step")
    print(f"{'rule':>12} {'updates':>8} {'wall [s]':>9} {'BEM [s]':>8} {'max |dx|/rp':>12} {'rms |dx|/rp':>12}")
    for r in rows:
        print(f"{r['rule']:>12} {r['updates']:8d} {r['wall_s']:9.1f} {r['bem_s']:8.1f} "
              f"{r['max_dx_over_rp']:12.2e} {r['rms_dx_over_rp']:12.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
