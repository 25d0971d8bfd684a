#!/usr/bin/env python3
"""Calibrate and tabulate the normal damping: e(v) of LAMMPS's model against Marshall's.

    python driver/calibrate_contact.py [--lammps] [-var NAME VALUE ...]

Prints the fitted ``damping velocity`` coefficients (the numbers in
inputs/table1.lmp), Marshall's alpha_n, and a table of the restitution
coefficient over 0.05-2 m/s for particle-particle and particle-wall impacts:
Marshall's model (release at -delta_C), the calibrated LAMMPS model (ODE and,
with --lammps, real LAMMPS runs of inputs/collision.lmp), and the alternative
``viscoelastic`` law fitted the same way; with --lammps also real runs with the
compiled plugin (``contact marshall``: Marshall's model itself, at the deck's
dt_C, 1e-9 s above 1 m/s where the driver's 2 % rule asks for it); then the
sticking velocities.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

import _bootstrap  # noqa: E402

_bootstrap.reexec_in_venv()

import numpy as np  # noqa: E402
from scipy.optimize import minimize_scalar  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--lammps", action="store_true", help="also run LAMMPS for every table entry")
    p.add_argument("-var", nargs=2, action="append", default=[], metavar=("NAME", "VALUE"))
    args = p.parse_args(argv)
    from lammps_plugin import calibration, collision, jkr

    params = dict(rp=10e-6, dbl=0.3e-6, rho=2500.0, E=1e10, nu=0.33, e_rest=0.7, gamma=0.010)
    params.update({k: float(v) for k, v in args.var})
    eta_pp, eta_pw, alpha = calibration.fit_velocity_damping(params)
    print(f"Marshall alpha_n(e={params['e_rest']}) = {alpha:.5f}")
    print(f"LAMMPS damping velocity: eta_pp = {eta_pp:.5g} kg/s, eta_pw = {eta_pw:.5g} kg/s\n")
    v_tab = np.array([0.05, 0.08, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5, 0.75, 1.0, 1.5, 2.0])
    for (pair, _), eta, target in zip(calibration.pairs(params), (eta_pp, eta_pw), ("pair", "wall")):
        e_m = np.array([collision.restitution(v, pair, "marshall", alpha) for v in calibration.V_FIT])
        a0 = jkr.jkr_scales(pair.R, pair.E_star, pair.gamma)[1]
        c0 = collision.eta_of_a("marshall", alpha, pair, a0) / (pair.M * a0)
        loss = lambda lc: float(np.sum((np.array([collision.restitution(v, pair, "viscoelastic", c0 * math.exp(lc), "lammps")
                                                  for v in calibration.V_FIT]) - e_m) ** 2))
        c_ve = c0 * math.exp(minimize_scalar(loss, bounds=(-3, 3), method="bounded").x)
        print(f"{target}: e(v)   [viscoelastic fit: damp = {c_ve:.4g} 1/(m s)]")
        hdr = f"{'v [m/s]':>8} {'Marshall':>9} {'LAMMPS-velocity':>16} {'viscoelastic':>13}"
        print(hdr + (f" {'LAMMPS run':>11} {'plugin run':>11} {'plugin-Marshall':>16}" if args.lammps else ""))
        dev_v, dev_ve = [], []
        for v in v_tab:
            em = collision.restitution(v, pair, "marshall", alpha)
            el = collision.restitution(v, pair, "velocity", eta, "lammps")
            ev = collision.restitution(v, pair, "viscoelastic", c_ve, "lammps")
            dev_v.append(abs(el - em)); dev_ve.append(abs(ev - em))
            row = f"{v:8.3f} {em:9.3f} {el:16.3f} {ev:13.3f}"
            if args.lammps:
                ep = _lammps_e(v, target, "marshall")
                row += f" {_lammps_e(v, target, 'lammps'):11.3f} {ep:11.4f} {ep - em:16.4f}"
            print(row)
        print(f"max |e - e_Marshall|: velocity {max(dev_v):.3f}, viscoelastic {max(dev_ve):.3f}")
        vs_m = collision.sticking_velocity(pair, "marshall", alpha)
        vs_l = collision.sticking_velocity(pair, "velocity", eta, "lammps")
        print(f"sticking velocity: Marshall {vs_m:.4f} m/s, LAMMPS model {vs_l:.4f} m/s, "
              f"elastic JKR (no damping) {collision.elastic_sticking_velocity(pair):.4f} (Marshall release) / "
              f"{collision.elastic_sticking_velocity(pair, 'lammps'):.4f} (LAMMPS release) m/s\n")


def _lammps_e(v, target, contact):
    import tempfile

    from lammps_plugin.collision_runs import lammps_collision

    extra = {"dtC": 1e-9} if v > 1.0 else {}
    with tempfile.TemporaryDirectory() as d:
        return lammps_collision(v, target, Path(d), contact=contact, **extra)[0]


if __name__ == "__main__":
    main()
