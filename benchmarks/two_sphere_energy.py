#!/usr/bin/env python3
"""U_inter/U0 of two charged dielectric spheres against the gap d/r_p (paper Fig. 2b, Fig. 15).

    python benchmarks/two_sphere_energy.py [--n-patches 392] [--csv out.csv] [--plot fig2b.png]

For kappa_p in {1, 4, 10}, like (sigma0, sigma0) and opposite (sigma0, -sigma0) charges,
U0 = 2 pi r_p^3 sigma0^2 / eps0: the BEM (lammps_plugin.bem, default settings) beside the
exact multipole reference (lammps_plugin.bem.reference), and their relative difference.
"""
from __future__ import annotations

import argparse
import math
import warnings

import numpy as np

GAPS = (0.01, 0.03, 0.06, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0)


def table(n_patches=392, rp=10e-6, sigma0=5e-6, kappas=(1.0, 4.0, 10.0)):
    from lammps_plugin import bem
    from lammps_plugin.bem.reference import EPS0, solve_reference

    U0 = 2 * math.pi * rp**3 * sigma0**2 / EPS0
    q = 4 * math.pi * rp**2 * sigma0
    rows = []
    for kp in kappas:
        for sign in (+1, -1):
            for g in GAPS:
                c = np.array([[0, 0, 0], [0, 0, (2 + g) * rp]])
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    ref = solve_reference(c, rp, [q, sign * q], kp, tol=1e-8).interaction_energy / U0
                b = bem.solve(c, np.full(2, rp), np.array([q, sign * q]), kp, n_patches=n_patches).interaction_energy / U0
                rows.append(dict(kappa_p=kp, charges="like" if sign > 0 else "opposite", gap=g,
                                 bem=b, reference=ref, rel_diff=abs(b - ref) / abs(ref)))
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n-patches", type=int, default=392)
    p.add_argument("--csv")
    p.add_argument("--plot")
    a = p.parse_args(argv)
    rows = table(a.n_patches)
    print(f"U_inter/U0, BEM ({a.n_patches} patches) / exact reference")
    print(f"{'case':>16} " + " ".join(f"{g:>15g}" for g in GAPS))
    for kp in (1.0, 4.0, 10.0):
        for ch in ("like", "opposite"):
            sel = [r for r in rows if r["kappa_p"] == kp and r["charges"] == ch]
            print(f"{f'kp={kp:g} {ch}':>16} " + " ".join(f"{r['bem']:7.4f}/{r['reference']:7.4f}" for r in sel))
    print(f"max relative difference BEM vs reference: {max(r['rel_diff'] for r in rows):.2e}")
    if a.csv:
        from lammps_plugin.results_table import write_csv

        write_csv(a.csv, rows)
    if a.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 4))
        for kp, col in zip((1.0, 4.0, 10.0), ("k", "b", "r")):
            for ch, ls in (("like", "-"), ("opposite", "--")):
                sel = [r for r in rows if r["kappa_p"] == kp and r["charges"] == ch]
                ax.plot([r["gap"] for r in sel], [r["reference"] for r in sel], ls, color=col,
                        label=f"$\\kappa_p$={kp:g}, {ch} (exact)")
                ax.plot([r["gap"] for r in sel], [r["bem"] for r in sel], "o", color=col, mfc="none", ms=4)
        ax.axvline(0.06, color="grey", lw=0.8, ls=":")
        ax.set_xscale("log")
        ax.set_xlabel("$d/r_p$")
        ax.set_ylabel("$U_{inter}/U_0$")
        ax.legend(fontsize=6)
        fig.tight_layout()
        fig.savefig(a.plot, dpi=150)


if __name__ == "__main__":
    main()
