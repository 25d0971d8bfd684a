#!/usr/bin/env python3
"""Energy conservation of a charged impact with damping, adhesion and friction switched off (issue 6).

    python benchmarks/energy_check.py [--kappa-p 1] [--tmax 2e-5]

The impact deck runs with gamma = 0 (JKR -> Hertz), eta_pp = eta_pw = 0 (no damping),
muF = 0 and theta_crit = 0 (no sliding, rolling or twisting resistance), so the total
energy  E = KE_trans + KE_rot + E_el + U_inter  is conserved by the physics, with
E_el = sum (8/15) E* sqrt(R) delta^(5/2) over particle-particle (R = r_pc/2) and
particle-wall (R = r_pc) overlaps and U_inter from thermo (``v_uinter``).  Positions,
velocities and spins come from ``atoms.dump`` (written with 17 digits).  Reported: the
largest |E(t) - E(0)| relative to the initial kinetic energy.  Sources of drift: velocity
Verlet (O(dt^2) per collision) and the BEM forces held for ``bem_every`` steps.
"""
from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

import numpy as np



def frames(path: Path):
    """Yield (step, array[id x y z vx vy vz radius omegax omegay omegaz q]) sorted by id."""
    for chunk in path.read_text().split("ITEM: TIMESTEP")[1:]:
        step = int(chunk.split()[0])
        rows = chunk.split("ITEM: ATOMS")[1].strip().splitlines()[1:]
        a = np.array([[float(v) for v in r.split()] for r in rows])
        yield step, a[np.argsort(a[:, 0])]


def energies(run: Path, E=1e10, nu=0.33, rho=2500.0, rp=10e-6):
    """[(step, KE_t, KE_r, E_el, U_inter)] for every dumped frame of a run folder."""
    from lammps_plugin.postprocess import impact_stats
    from scipy.spatial import cKDTree

    E_star = E / (2 * (1 - nu * nu))
    m = 4 / 3 * math.pi * rp**3 * rho
    u = impact_stats.thermo_column(run / "log.lammps", "v_uinter")
    steps_t = impact_stats.thermo_column(run / "log.lammps", "Step")
    out = []
    for step, a in frames(run / "atoms.dump"):
        x, v, r, w = a[:, 2:5], a[:, 5:8], a[:, 8], a[:, 9:12]
        ke_t = 0.5 * m * (v**2).sum()
        ke_r = 0.5 * (0.4 * m * r**2 * (w**2).sum(axis=1)).sum()
        el = 0.0
        for i, j in cKDTree(x).query_pairs(2 * r.max()):
            d = r[i] + r[j] - np.linalg.norm(x[i] - x[j])
            if d > 0:
                el += 8 / 15 * E_star * math.sqrt(r[i] * r[j] / (r[i] + r[j])) * d**2.5
        dw = r - x[:, 2]
        el += (8 / 15 * E_star * np.sqrt(r) * np.clip(dw, 0, None) ** 2.5).sum()
        k = np.where(steps_t == step)[0]
        out.append((step, ke_t, ke_r, el, float(u[k[0]]) if len(k) else float("nan")))
    return out


def check(kappa_p=1.0, tmax=2e-5, every=200, bem_every=40, run_dir=None):
    """Run the conservative impact; return (max |E - E0| / KE0, rows)."""
    from lammps_plugin.runner import INPUTS_DIR, run_deck

    with tempfile.TemporaryDirectory() as d:
        run = Path(run_dir or d) / "energy"
        run_deck(INPUTS_DIR / "impact.lmp",
                 {"charged": 1, "kappa_p": kappa_p, "tmax": tmax, "gap0": 1e-7, "gamma": 0.0, "e_rest": 1.0, "eta_pp": 0.0,
                  "eta_pw": 0.0, "muF": 0.0, "theta_crit": 0.0, "dump_every": every, "thermo_every": every,
                  "bem_every": bem_every, "settle_window": 0}, run, progress=False)
        text = (run / "atoms.dump").read_text()
        assert "ITEM: ATOMS" in text
        rows = energies(run)
    tot = np.array([sum(r[1:]) for r in rows])
    drift = float(np.abs(tot - tot[0]).max() / rows[0][1])
    return drift, rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--kappa-p", type=float, default=1.0)
    p.add_argument("--tmax", type=float, default=2e-5)
    p.add_argument("--bem-every", type=int, default=40)
    a = p.parse_args(argv)
    drift, rows = check(a.kappa_p, a.tmax, bem_every=a.bem_every)
    print(f"{'step':>8} {'KE_t [J]':>12} {'KE_r [J]':>12} {'E_el [J]':>12} {'U_inter [J]':>12} {'E_tot [J]':>14}")
    for r in rows[:: max(1, len(rows) // 12)]:
        print(f"{r[0]:8d} {r[1]:12.5e} {r[2]:12.5e} {r[3]:12.5e} {r[4]:12.5e} {sum(r[1:]):14.8e}")
    print(f"max |E - E0| / KE0 = {drift:.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
