#!/usr/bin/env python3
"""Effect of the contact model on the neutral fragmentation curve Theta_fr(v_im).

    python driver/study_release.py [--out runs/release_study] [--workers 2] [--cases a,b]

Cases: ``marshall`` (the plugin: the paper's model, release at -delta_C) and two runs of
LAMMPS's own jkr (``contact lammps``):

LAMMPS's ``jkr`` breaks a contact at -0.48 delta_C (separation work 0.462 F_C delta_C),
Marshall's model at -delta_C (0.936 F_C delta_C).  LAMMPS has no switch for this, so
we bracket the effect with an energy-equivalent surface energy: since
W_sep ~ F_C delta_C ~ gamma^(5/3), ``gamma_eq = gamma (0.936/0.462)^(3/5) = 1.527 gamma``
gives LAMMPS contacts Marshall's separation work (at the price of a 1.53x larger
pull-off force and friction limits).  Damping is held at the Table I calibration.
Runs neutral impacts of agglomerate seed 1 for each v_im and orientation through
lammps_plugin.sweep (resumable, results.csv / theta_fr.csv in --out) and prints Theta_fr
mean +- std over orientations.
"""
from __future__ import annotations

import argparse

import _bootstrap  # noqa: E402

_bootstrap.reexec_in_venv()

import numpy as np  # noqa: E402

VIMS = (0.08, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5)
GAMMA = 0.010


def gamma_equivalent(gamma=GAMMA):
    from lammps_plugin import jkr

    w_m = jkr.separation_work(-1.0)
    w_l = jkr.separation_work(-jkr.LAMMPS_RELEASE_FRACTION)
    return gamma * (w_m / w_l) ** 0.6


def spec(out: str, vims, only=None) -> dict:
    """The study as a sweep: the cases (all, or those in ``only``) x v_im x 3 orientations."""
    cases = {"marshall": {"charged": 0, "contact": "marshall"},
             "lammps_release": {"charged": 0, "gamma": GAMMA, "contact": "lammps"},
             "energy_equivalent": {"charged": 0, "gamma": gamma_equivalent(), "contact": "lammps"}}
    return {"deck": "inputs/impact.lmp", "out": out,
            "fixed": {"seed": 1, "eta_pp": 2.1691e-05, "eta_pw": 3.8023e-05, "dump_every": 40000},
            "cases": {k: v for k, v in cases.items() if k in (only or cases)},
            "grid": {"vim": [float(v) for v in vims], "rot": [0, 1, 2]}}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default=str(_bootstrap.ROOT / "runs" / "release_study"))
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--vims", default=",".join(map(str, VIMS)))
    p.add_argument("--cases", default="marshall,lammps_release,energy_equivalent")
    args = p.parse_args(argv)
    from lammps_plugin.sweep import run_sweep

    only = args.cases.split(",")
    rows, agg = run_sweep(spec(args.out, args.vims.split(","), only), workers=args.workers)
    cases = [c for c in ("marshall", "lammps_release", "energy_equivalent") if c in only]
    print(f"gamma_eq = {gamma_equivalent() * 1e3:.2f} mJ/m^2")
    print(f"{'v_im':>6} " + " ".join(f"{lab:>22}" for lab in cases))
    for v in sorted({a["vim"] for a in agg}):
        cells = [next(f"{a['theta_fr_mean']:10.3f} +- {a['theta_fr_std']:.3f}   " for a in agg
                      if a["vim"] == v and a["case"] == lab) for lab in cases]
        print(f"{v:6.2f} " + " ".join(f"{c:>22}" for c in cells))
    print(f"mean settled at {np.mean([r['t_end_s'] for r in rows]) * 1e3:.2f} ms; tables in {args.out}")


if __name__ == "__main__":
    main()
