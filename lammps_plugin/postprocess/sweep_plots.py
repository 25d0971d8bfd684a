"""The sweep's figures from its aggregate and run folders: the paper's Figs. 6, 7(a)/(b) and
11(a)/(b) (``driver/sweep.py --plot``; driver/study_report.py for a study's table)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..results_table import case_order as _case_order


def _label(case: str) -> str:
    """Legend label in the paper's words: 'Neutral', 'kappa_p = 10' for a case named kp10."""
    if case == "neutral":
        return "Neutral"
    return rf"$\kappa_p$ = {case[2:]}" if case.startswith("kp") and case[2:].replace(".", "").isdigit() else case


def _errorbar_plot(agg, cases, key, ylabel, path, std=True, zero=False, colors=None, err=None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.5, 3.5))
    for c in cases:
        sel = [a for a in agg if a["case"] == c]
        ax.errorbar([a["vim"] for a in sel], [a[f"{key}_mean"] if f"{key}_mean" in a else a[key] for a in sel],
                    yerr=[a[err] for a in sel] if err else ([a[f"{key}_std"] for a in sel] if std else None),
                    marker="o", capsize=3, label=_label(c),
                    color=(colors or {}).get(c))
    if zero:
        ax.axhline(0, color="grey", lw=0.8)
    ax.set_xlabel("$v_{im}$ [m/s]")
    ax.set_ylabel(ylabel)
    if ax.get_legend_handles_labels()[0]:   # a figure of no case (e.g. charged ones of a neutral sweep)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def plot(agg: list[dict], out: Path) -> list[Path]:
    """The paper's Fig. 7(a)/(b) and Fig. 11(a)/(b) from :func:`aggregate`'s rows (error
    bars: standard deviation over the parallel runs; Fig. 11a without, as in the paper)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    cases = sorted({a["case"] for a in agg}, key=_case_order)
    charged = [c for c in cases if c != "neutral"]
    colors = {c: f"C{k}" for k, c in enumerate(cases)}   # one colour per case in every figure
    paths = [out / n for n in ("fig7a_theta_fr.png", "fig7b_delta_theta_fr.png", "fig11a_f_C.png",
                               "fig11b_delta_U.png")]
    _errorbar_plot(agg, cases, "theta_fr", r"$\Theta_{fr}$", paths[0], colors=colors)
    _errorbar_plot(agg, charged, "delta_theta_fr", r"$\Delta\Theta_{fr} = \Theta_{fr,Neu} - \Theta_{fr,Ch}$",
                   paths[1], std=False, zero=True, colors=colors, err="delta_theta_fr_sem")   # ± standard error
    fig, ax = plt.subplots(figsize=(4.5, 3.5))
    for c in charged:
        sel = [a for a in agg if a["case"] == c]
        v = [a["vim"] for a in sel]
        ax.plot(v, [a["f_C_id_mean"] for a in sel], marker="o", ls="-", color=colors[c], label=f"{_label(c)}: same sign")
        ax.plot(v, [a["f_C_op_mean"] for a in sel], marker="s", ls="--", color=colors[c],
                label=f"{_label(c)}: opposite sign")
    ax.axhline(0, color="grey", lw=0.8)
    ax.set_xlabel("$v_{im}$ [m/s]")
    ax.set_ylabel("$f_{C,id}$, $f_{C,op}$")
    if ax.get_legend_handles_labels()[0]:   # a figure of no case (e.g. charged ones of a neutral sweep)
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(paths[2], dpi=150)
    plt.close(fig)
    _errorbar_plot(agg, charged, "dU_over_U0", r"$\Delta U/(2\pi r_p^3\sigma_0^2/\varepsilon_0)$", paths[3],
                   zero=True, colors=colors)
    return paths


def plot_nagg(out: Path, vim: float, rot: int = 0, charge_seed: int = 1, runs=None) -> Path | None:
    """Fig. 6: N_agg(t) of each case at one (v_im, impact point, charge realization), into
    ``out``; ``runs``: the run folders to draw from (a sweep's rows' ``run``), default every
    finished ``<case>__...`` folder in ``out``.  None if no run matches."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from . import clusters

    out = Path(out)
    folders = [Path(r) for r in runs] if runs is not None else list(out.glob("*__*"))
    fig, ax = plt.subplots(figsize=(4.8, 3.5))
    found = False
    for run in sorted(folders, key=lambda r: (_case_order(r.name.split("__")[0]), r.name)):
        if run.name.endswith(".partial") or not (run / "summary.json").is_file():
            continue
        s = json.loads((run / "summary.json").read_text())
        v = s.get("variables", {})
        if s.get("status") != "ok" or float(v.get("vim", -1)) != vim or int(float(v.get("rot", 0))) != rot or \
                (str(v.get("charged", "0")) != "0" and int(float(v.get("charge_seed", 1))) != charge_seed):
            continue
        h = np.array(clusters.run_history(run), dtype=float)   # the atom count from the dumps
        ax.plot(h[:, 0] * s["dt_s"] * 1e3, h[:, 1], label=_label(run.name.split("__")[0]))
        found = True
    if not found:
        plt.close(fig)
        return None
    ax.set_xlabel("t [ms]")
    ax.set_ylabel("$N_{agg}$")
    ax.set_title(f"$v_{{im}}$ = {vim:g} m/s", fontsize=9)
    if ax.get_legend_handles_labels()[0]:   # a figure of no case (e.g. charged ones of a neutral sweep)
        ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / f"fig6_nagg_v{vim:g}.png"
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path
