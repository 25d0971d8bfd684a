"""PDF of the normal contact force F_n/F_C in agglomerates (paper Fig. 9).

    python analysis/contact_force_pdf.py RUN_FOLDER... [--csv pdf.csv] [--plot fig9.png]

Each run folder (typically of ``inputs/restructure.lmp``: a charged agglomerate at rest
that settles under its electrostatic forces, Sec. III B) contributes the normal force of
every contact LAMMPS carries at its last dumped frame (``contacts.dump``; compressive
F_n > 0, as in the paper), normalised by F_C = 3 pi gamma R, R = r_pc/2 (Eq. A2).  Runs
are grouped by case (neutral, or charged with their kappa_p); each case's PDF pools all
its runs (the paper pools 10 charge realizations).  The table gives, per case, the number
of contacts, mean and standard deviation of F_n/F_C, the compressive fraction and the
95th percentile of |F_n|/F_C.
"""
from __future__ import annotations

import argparse

import numpy as np

from . import impact_stats


def case_label(summary: dict) -> str:
    v = summary["variables"]
    return "neutral" if str(v.get("charged", "0")) == "0" else f"kappa_p = {float(v['kappa_p']):g}"


def _order(item):
    case = item[0]
    try:    # 'kappa_p = 4' by kappa_p; other labels after them, in the order given (stable sort)
        return (case != "neutral", float(case.split("=")[1]) if "=" in case else 0.0)
    except ValueError:
        return (True, float("inf"))


def collect(runs) -> dict[str, np.ndarray]:
    """{case: pooled F_n/F_C at the final frames}."""
    out: dict[str, list] = {}
    for r in runs:
        s = impact_stats.ImpactStats(r).run()
        out.setdefault(case_label(s.summary), []).append(s.fn_over_fc)
    return {k: np.concatenate(v) for k, v in out.items()}


def summarize(pooled: dict[str, np.ndarray]) -> list[dict]:
    rows = []
    for case, fn in sorted(pooled.items(), key=_order):
        rows.append(dict(case=case, contacts=int(fn.size), mean=float(fn.mean()), std=float(fn.std()),
                         compressive_fraction=float((fn > 0).mean()),
                         abs_p95=float(np.percentile(np.abs(fn), 95))))
    return rows


def plot(pooled: dict[str, np.ndarray], path, bins: int = 40):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lim = max(np.percentile(np.abs(f), 99.5) for f in pooled.values())
    edges = np.linspace(-lim, lim, bins + 1)
    fig, ax = plt.subplots(figsize=(4.8, 3.6))
    for case, fn in sorted(pooled.items(), key=_order):
        h, e = np.histogram(fn, bins=edges, density=True)
        ax.plot(0.5 * (e[1:] + e[:-1]), h, marker=".", label=f"{case} ({fn.size} contacts)")
    ax.axvline(0, color="grey", lw=0.6)
    ax.set_xlabel("$F_n/F_C$ (compressive > 0)")
    ax.set_ylabel("PDF")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=150)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+")
    p.add_argument("--csv")
    p.add_argument("--plot")
    a = p.parse_args(argv)
    pooled = collect(a.runs)
    rows = summarize(pooled)
    print(f"{'case':>14} {'contacts':>8} {'mean Fn/FC':>11} {'std':>9} {'compressive':>11} {'|Fn|/FC p95':>11}")
    for r in rows:
        print(f"{r['case']:>14} {r['contacts']:8d} {r['mean']:11.3e} {r['std']:9.2e} {r['compressive_fraction']:11.2f} "
              f"{r['abs_p95']:11.2e}")
    if a.csv:
        from ..sweep import write_csv

        write_csv(a.csv, rows)
    if a.plot:
        plot(pooled, a.plot)
    return 0

