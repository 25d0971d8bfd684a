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

The atoms (count, ids, radii) are atoms.dump's first frame's, as in ImpactStats; every folder is
checked first (lammps_plugin.postprocess.runfolder): a bad one ends in one ``error:`` line.
"""
from __future__ import annotations

import numpy as np

from . import runfolder
from .impact_stats import ImpactStats


def case_label(summary: dict) -> str:
    """'neutral', or 'kappa_p = <kappa_p>' of a charged run."""
    v = summary["variables"]
    if str(v.get("charged", "0")) in ("0", "0.0"):
        return "neutral"
    try:
        return f"kappa_p = {float(v.get('kappa_p', 10.0)):g}"
    except (TypeError, ValueError):
        return f"kappa_p = {v.get('kappa_p')}"


def _order(item):
    case = item[0]
    try:    # 'kappa_p = 4' by kappa_p; other labels after them, in the order given (stable sort)
        return (case != "neutral", float(case.split("=")[1]) if "=" in case else 0.0)
    except ValueError:
        return (True, float("inf"))


def collect(runs) -> dict[str, np.ndarray]:
    """{case: pooled F_n/F_C (dimensionless) at the final frames} of run folders (paths, or
    :class:`runfolder.RunFolder` already checked); only each run's last frame is analysed."""
    out: dict[str, list] = {}
    folders = [r if isinstance(r, runfolder.RunFolder) else runfolder.load_run(r) for r in runs]
    stats = [ImpactStats(runfolder.universe(f), run_dir=f.path, summary=f.summary, _folder=f) for f in folders]
    for f, s in zip(folders, stats):          # every run checked before any is analysed
        s.run(start=len(f.atoms) - 1)
        out.setdefault(case_label(s.summary), []).append(s.fn_over_fc)
    return {k: np.concatenate(v) for k, v in out.items()}


def summarize(pooled: dict[str, np.ndarray]) -> list[dict]:
    """Per case: contacts, mean and std of F_n/F_C, compressive fraction, 95th percentile of
    |F_n|/F_C (NaN for a case without contacts)."""
    rows = []
    nan = float("nan")
    for case, fn in sorted(pooled.items(), key=_order):
        some = fn.size > 0
        rows.append(dict(case=case, contacts=int(fn.size), mean=float(fn.mean()) if some else nan,
                         std=float(fn.std()) if some else nan,
                         compressive_fraction=float((fn > 0).mean()) if some else nan,
                         abs_p95=float(np.percentile(np.abs(fn), 95)) if some else nan))
    return rows


def plot(pooled: dict[str, np.ndarray], path, bins: int = 40):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lim = max((np.percentile(np.abs(f), 99.5) for f in pooled.values() if f.size), default=1.0) or 1.0
    edges = np.linspace(-lim, lim, bins + 1)
    fig, ax = plt.subplots(figsize=(4.8, 3.6))
    for case, fn in sorted(pooled.items(), key=_order):
        if not fn.size:                  # no contact at the final frames: nothing to draw
            ax.plot([], [], label=f"{case} (0 contacts)")
            continue
        h, e = np.histogram(fn, bins=edges, density=True)
        ax.plot(0.5 * (e[1:] + e[:-1]), h, marker=".", label=f"{case} ({fn.size} contacts)")
    ax.axvline(0, color="grey", lw=0.6)
    ax.set_xlabel("$F_n/F_C$ (compressive > 0)")
    ax.set_ylabel("PDF")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=150)


def main(argv=None):
    from . import cli

    p = cli.parser(__doc__, "contact_force_pdf.py")
    p.add_argument("runs", nargs="+", metavar="RUN", help="run folders of driver/run.py")
    p.add_argument("--csv", help="write the table to this CSV file")
    p.add_argument("--plot", help="image of the PDFs (paper Fig. 9): .png, .pdf, .svg ...")
    return cli.guarded(p, argv, _main)


def _main(a):
    from . import cli
    from ..results_table import write_csv

    folders = cli.open_runs(a)
    pooled = collect(folders)
    rows = summarize(pooled)
    print(f"{'case':>14} {'contacts':>8} {'mean Fn/FC':>11} {'std':>9} {'compressive':>11} {'|Fn|/FC p95':>11}")
    for r in rows:
        print(f"{r['case']:>14} {r['contacts']:8d} {r['mean']:11.3e} {r['std']:9.2e} {r['compressive_fraction']:11.2f} "
              f"{r['abs_p95']:11.2e}")
    if a.csv:
        write_csv(a.csv, rows)
    if a.plot:
        plot(pooled, a.plot)
    return 0
