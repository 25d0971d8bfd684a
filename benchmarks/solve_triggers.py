#!/usr/bin/env python3
"""Which pairs force the adaptive rule's solves late in an impact (prints a table; not a test).

    python3 benchmarks/solve_triggers.py RUN_FOLDER [--from 0.85e-3] [--eps 3e-3]

From the run's atoms.dump frames: per frame interval, the largest relative motion of a pair,
m_ij = |dD_ij| / (D_ij - r_i - r_j + r_p) (the rule's measure between fragments, update_rule.py),
over pairs in different fragments, within fragments and over all pairs, and the same weighted by
the pair's force relative to a contact pair's, w = min(1, (2 r_p / D)^2) (Coulomb/dipole decay).
The sum over the intervals divided by ``bem_adapt`` estimates the solves each class forces (an
estimate: frames are 10 us apart, the rule sees every 20 steps).  Fragments: components of pairs
closer than 0.5 r_p surface to surface (patch shells), as the rule's.  Lengths in m, times in s.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def estimate(run: Path, t_from: float, eps: float, rp: float, dt: float, dbl: float):
    from lammps_plugin.postprocess.snapshots import atom_frames
    from lammps_plugin.update_rule import LINK_GAP, components

    tot = dict.fromkeys(("inter", "intra", "all", "inter_w", "all_w"), 0.0)
    prev = None
    n_frag = 0
    for step, cols, rows in atom_frames(run / "atoms.dump"):
        if step * dt < t_from:
            continue
        x = rows[:, [cols.index(c) for c in ("x", "y", "z")]]
        # the rule's radii are the patch shells' (collision radius - dbl)
        r = rows[:, cols.index("radius")] - dbl if "radius" in cols else np.full(len(x), rp)
        iu = np.triu_indices(len(x), 1)
        D = np.linalg.norm(x[iu[0]] - x[iu[1]], axis=1)
        contact = r[iu[0]] + r[iu[1]]
        if prev is not None:
            Dp, lab = prev
            m = np.abs(D - Dp) / (Dp - contact + rp)
            w = np.minimum(1.0, (2.0 * rp / Dp) ** 2)
            inter = lab[iu[0]] != lab[iu[1]]
            tot["all"] += m.max()
            tot["all_w"] += (m * w).max()
            if inter.any():
                tot["inter"] += m[inter].max()
                tot["inter_w"] += (m * w)[inter].max()
            if (~inter).any():
                tot["intra"] += m[~inter].max()
        near = D - contact < LINK_GAP * rp
        lab = components(np.stack([iu[0][near], iu[1][near]], axis=1), len(x))
        n_frag = int(lab.max()) + 1
        prev = (D, lab)
    return {k: v / eps for k, v in tot.items()}, n_frag


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", type=Path, help="a finished run folder (with atoms.dump)")
    p.add_argument("--from", dest="t_from", type=float, default=0.85e-3, help="start time [s] (default 0.85e-3)")
    p.add_argument("--eps", type=float, default=3e-3, help="the rule's bem_adapt (default 3e-3)")
    p.add_argument("--rp", type=float, default=10e-6, help="patch radius r_p [m] (default 10e-6)")
    p.add_argument("--dt", type=float, default=2.5e-9, help="time step [s] (default 2.5e-9)")
    p.add_argument("--dbl", type=float, default=0.3e-6, help="buffer layer delta_bl [m] (default 0.3e-6)")
    a = p.parse_args(argv)
    if not (a.run / "atoms.dump").is_file():
        p.error(f"{a.run}: no atoms.dump (give a run folder)")
    if not (a.eps > 0 and a.rp > 0 and a.dt > 0 and a.dbl >= 0):
        p.error("--eps, --rp and --dt must be > 0, --dbl >= 0")
    from lammps_plugin.postprocess.runfolder import AnalysisError
    try:
        est, n_frag = estimate(a.run, a.t_from, a.eps, a.rp, a.dt, a.dbl)
    except AnalysisError as exc:          # a truncated or foreign dump: its one line
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted (nothing written)", file=sys.stderr)
        return 130
    print(f"{a.run}: from t = {a.t_from:.3g} s, {n_frag} fragments at the end")
    print(f"{'pairs':>34} {'solves forced (estimate)':>26}")
    names = {"inter": "between fragments", "intra": "within fragments", "all": "all pairs",
             "inter_w": "between fragments, force-weighted", "all_w": "all pairs, force-weighted"}
    for k, label in names.items():
        print(f"{label:>34} {est[k]:26.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
