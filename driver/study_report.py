#!/usr/bin/env python3
"""Tables and figures of the full-length study (issue 13) from its committed results tables.

    python3 driver/study_report.py [--out docs/study]

Reads only what the sweeps committed (never a run folder): ``docs/study/runs.csv`` (the
paper's study, ``inputs/sweeps/paper_study.json``), ``multipoles.csv`` (κ_p = 10 with the
polarization truncated at L = 1, 2, 5, ``multipoles.json``), ``multipoles_rest.csv`` (the
agglomerate at rest per model, ``multipoles_rest.json``), ``adapt_check.csv`` (the adaptive
rule against the fixed 40-step rule, ``adapt_check.json``), ``wall.csv`` and ``wall_field.csv``
(the electrostatic wall, ``wall_study.json``, ``wall_field.json``), ``big_charged.csv`` (the
1,000-primary agglomerate, neutral against κ_p = 1, ``big_charged.json``), ``big_kp10.csv`` (the same
at κ_p = 10, ``big_kp10.json``), ``big_kp10_l5.csv`` (κ_p = 10 at L = 5 over the first 2 ms,
``big_kp10_l5.json``), the N_agg(t) series in
``nagg/`` and the final contact forces in ``fn/``.  Writes ``tables.md`` and the figures
(Figs. 6, 7a, 7b, 9, 11a, 11b and the multipole figures) into ``--out``; missing tables are
skipped, so it runs on a study in progress (each table says how many runs it holds).

± is the standard error of the mean over the runs of a cell (impact points × charge
realizations); a difference is "resolved" when it exceeds twice its combined standard error, a
paired difference (runs sharing charges and impact point) when it exceeds the 95 % Student-t
interval of its pairs.
"""
from __future__ import annotations

import sys
from functools import lru_cache
from pathlib import Path

import _bootstrap  # noqa: E402

_bootstrap.reexec_in_venv()

import numpy as np  # noqa: E402

ROOT = _bootstrap.ROOT
READINGS = (("850us", "0.85 ms"), ("5ms", "5 ms"), ("85ms", "85 ms"))


def ok_rows(path: Path) -> list[dict]:
    """The table's finished rows; D_f re-judged by the analysis's current criterion (rows written
    before DF_MAX_SE existed carry a fit that the criterion now rejects)."""
    from lammps_plugin.postprocess.impact_stats import DF_MAX_SE
    from lammps_plugin.results_table import read_table

    rows = [r for r in read_table(path).values() if r.get("status") == "ok"] if path.exists() else []
    for r in rows:
        se = r.get("df_largest_se", "")
        if se not in ("", "nan") and float(se) > DF_MAX_SE:
            r["df_largest"] = "nan"
    return rows


def fmt(m, se, digits=2):
    if not np.isfinite(m):
        return "–"
    return f"{m:.{digits}f} ± {se:.{digits}f}" if np.isfinite(se) else f"{m:.{digits}f}"


def vals(rows, key):
    """The finite values of a column (the sweep's own reader)."""
    from lammps_plugin.sweep import _values

    return _values(rows, key)


def mean_se(rows, key):
    x = vals(rows, key)
    if not x.size:
        return np.nan, np.nan
    return float(x.mean()), float(x.std(ddof=1) / np.sqrt(x.size)) if x.size > 1 else np.nan


def t95(dof: int) -> float:
    """Two-sided 95 % quantile of Student's t: a paired mean of n runs is resolved when it exceeds
    t95(n − 1) standard errors (4.30 for 3 pairs, 2.31 for 9)."""
    from scipy.stats import t

    return float(t.ppf(0.975, dof))


def _label(case: str) -> str:
    """Plain-text case label for the markdown tables: 'neutral', 'κp = 10' for kp10."""
    return f"κp = {case[2:]}" if case.startswith("kp") else case


def study_tables(rows, out: Path) -> list[str]:
    from lammps_plugin.postprocess.sweep_plots import plot
    from lammps_plugin.results_table import case_order as _case_order
    from lammps_plugin.sweep import aggregate

    lines = []
    agg = aggregate(rows)
    cases = sorted({r["case"] for r in rows}, key=_case_order)
    vims = sorted({float(r["vim"]) for r in rows})
    lines += [f"## The study at the paper's settings ({len(rows)} runs)", "",
              "Θ_fr at the end of the run (85 ms; neutral runs end earlier by the stop rule, see "
              "docs/output.md), ± standard error over the runs of the cell; in brackets the number of runs; "
              "ΔΘ_fr = Θ_fr,neutral − Θ_fr,case (Eq. 26), `*` where it exceeds twice its standard error.", ""]
    lines.append("| v_im [m/s] | " + " | ".join(f"Θ_fr {_label(c)}" for c in cases) + " | "
                 + " | ".join(f"ΔΘ {_label(c)}" for c in cases if c != "neutral") + " |")
    lines.append("|---|" + "---|" * (2 * len(cases) - 1))
    by = {(a["vim"], a["case"]): a for a in agg}
    for v in vims:
        cells = []
        for c in cases:
            a = by.get((v, c))
            cells.append(f"{fmt(a['theta_fr_mean'], a['theta_fr_sem'])} ({a['n_runs']})" if a else "–")
        for c in cases:
            if c == "neutral":
                continue
            a = by.get((v, c))
            if not a or not np.isfinite(a["delta_theta_fr"]):
                cells.append("–")
                continue
            star = "*" if np.isfinite(a["delta_theta_fr_sem"]) and a["delta_theta_fr"] > 2 * a["delta_theta_fr_sem"] else ""
            cells.append(fmt(a["delta_theta_fr"], a["delta_theta_fr_sem"]) + star)
        lines.append(f"| {v:g} | " + " | ".join(cells) + " |")
    lines += ["", "### The time axis: Θ_fr and ΔΘ_fr read at 0.85 ms, 5 ms and 85 ms", "",
              "| v_im | case | " + " | ".join(f"Θ_fr({t})" for _, t in READINGS) + " | "
              + " | ".join(f"ΔΘ({t})" for _, t in READINGS) + " | N_agg peak time [ms] |",
              "|---|---|" + "---|" * (2 * len(READINGS) + 1)]
    for v in vims:
        for c in cases:
            a = by.get((v, c))
            if not a:
                continue
            th = [fmt(a[f"theta_fr_{k}_mean"], a[f"theta_fr_{k}_sem"]) for k, _ in READINGS]
            dth = ["–" if c == "neutral" else fmt(a[f"delta_theta_fr_{k}"], a[f"delta_theta_fr_{k}_sem"])
                   for k, _ in READINGS]
            lines.append(f"| {v:g} | {_label(c)} | " + " | ".join(th + dth)
                         + f" | {fmt(1e3 * a['t_nagg_max_s_mean'], 1e3 * a['t_nagg_max_s_sem'], 2)} |")
    lines += ["", "### Late changes: how many runs still change N_agg after 0.85 ms and after 5 ms", "",
              "| case | runs | N_agg changes after 0.85 ms | after 5 ms | largest \\|N_agg(85 ms) − N_agg(0.85 ms)\\| | "
              "largest \\|N_agg(85 ms) − N_agg(5 ms)\\| |", "|---|---|---|---|---|---|"]
    for c in cases:
        sel = [r for r in rows if r["case"] == c]
        late1 = late5 = 0
        d1 = d5 = 0
        for r in sel:
            f = out / "nagg" / f"{r['name']}.csv"
            if not f.exists():
                continue
            a = np.loadtxt(f, delimiter=",", skiprows=1, ndmin=2)
            t, n = a[:, 0], a[:, 1]
            at = lambda when: n[np.searchsorted(t, when + 1e-12, side="right") - 1]  # noqa: E731
            late1 += int(np.any(np.diff(n[t > 8.5e-4 - 1e-12]) != 0) or at(8.5e-4) != n[-1])
            late5 += int(at(5e-3) != n[-1])
            d1, d5 = max(d1, abs(n[-1] - at(8.5e-4))), max(d5, abs(n[-1] - at(5e-3)))
        lines.append(f"| {_label(c)} | {len(sel)} | {late1} | {late5} | {d1:.0f} | {d5:.0f} |")
    lines += realization_tables(rows, cases, vims)
    lines += ["", "### Contacts, energy, structure", "",
              "| v_im | case | f_C,id | f_C,op | ΔU/U0 | D_f (runs with a fit) | largest fragment |",
              "|---|---|---|---|---|---|---|"]
    for v in vims:
        for c in cases:
            sel = [r for r in rows if float(r["vim"]) == v and r["case"] == c]
            if not sel:
                continue
            df = vals(sel, "df_largest")
            lines.append(f"| {v:g} | {_label(c)} | {fmt(*mean_se(sel, 'f_C_id'))} | {fmt(*mean_se(sel, 'f_C_op'))} | "
                         f"{fmt(*mean_se(sel, 'dU_over_U0'))} | "
                         f"{fmt(*mean_se([r for r in sel if r.get('df_largest') not in ('', 'nan')], 'df_largest'))} "
                         f"({df.size}) | {fmt(*mean_se(sel, 'largest_fragment'), 1)} |")
    lines += ["", "### Cost of one run (wall time on one core of this 2-core machine, two runs at a time)", "",
              "| case | runs | wall time [s]: mean | min | max | BEM solves: mean |", "|---|---|---|---|---|---|"]
    for c in cases:
        sel = [r for r in rows if r["case"] == c]
        w = vals(sel, "wall_time_s")
        n = vals(sel, "n_bem_updates")
        lines.append(f"| {_label(c)} | {len(sel)} | {w.mean():.0f} | {w.min():.0f} | {w.max():.0f} | {n.mean():.0f} |")
    lines.append(f"| all | {len(rows)} | total {vals(rows, 'wall_time_s').sum() / 3600:.2f} core-h | | | |")
    paths = plot(agg, out)
    lines += ["", "Figures: " + ", ".join(f"`{p.name}`" for p in paths), ""]
    return lines


def _seed(r) -> int:
    return int(float(r.get("charge_seed") or 1))


def _pair(r) -> tuple[int, int]:
    """(charge realization, impact point): runs with the same pair share charges and impact."""
    return _seed(r), int(float(r["rot"]))


def paired_cell(sel, base: dict) -> str:
    """Θ_fr − base Θ_fr over the runs of ``sel`` whose pair ``base`` ({pair: Θ_fr}) holds:
    mean ± standard error (pairs), `*` beyond the 95 % Student-t interval; '–' for none."""
    d = np.array([float(r["theta_fr"]) - base[_pair(r)] for r in sel if _pair(r) in base])
    if d.size < 2:
        return f"{d.mean():+.2f} (1)" if d.size else "–"
    se = d.std(ddof=1) / np.sqrt(d.size)
    return f"{d.mean():+.2f} ± {se:.2f} ({d.size})" + ("*" if abs(d.mean()) > t95(d.size - 1) * se else "")


def realization_tables(rows, cases, vims) -> list[str]:
    """Θ_fr(85 ms) per charge realization (mean over the impact points) next to the spread over
    impact points, and the paired differences between polarizabilities: κ_p = 1 and κ_p = 4/10
    runs of one (charge realization, impact point) share the charges and the impact, so their
    difference carries only what polarization changes (and the chaos after the impact)."""
    charged = [c for c in cases if c != "neutral"]
    seeds = sorted({_seed(r) for r in rows if r["case"] in charged})
    if not charged or not seeds:
        return []
    lines = ["", "### Charge realizations: Θ_fr(85 ms) per realization, and paired differences", "",
             "Per realization: mean over its impact points (in brackets their number). Spread: standard deviation "
             "of the realization means (between) and the pooled standard deviation over impact points within a "
             "realization (within). By realization: the mean of the realization means ± their standard error, "
             "the error bar that treats the charge realization, not the run, as the unit (wider than the "
             "per-run standard error when realizations differ more than impact points). Paired: Θ_fr,κp − Θ_fr,κp=1 over the (realization, impact point) pairs both "
             "cases hold, ± standard error (in brackets the number of pairs), `*` beyond the 95 % Student-t "
             "interval (t95(n − 1) standard errors: 4.30 for 3 pairs, 2.31 for 9).", "",
             "| v_im | case | " + " | ".join(f"realization {k}" for k in seeds) + " | SD between | SD within | "
             "by realization | paired Θ − Θ(κp = 1) |", "|---|---|" + "---|" * (len(seeds) + 4)]

    for v in vims:
        base = {_pair(r): float(r["theta_fr"]) for r in rows if float(r["vim"]) == v and r["case"] == "kp1"}
        for c in charged:
            sel = [r for r in rows if float(r["vim"]) == v and r["case"] == c]
            if not sel:
                continue
            groups = {k: vals([r for r in sel if _seed(r) == k], "theta_fr") for k in seeds}
            cells = [f"{g.mean():.2f} ({g.size})" if g.size else "–" for g in groups.values()]
            means = np.array([g.mean() for g in groups.values() if g.size])
            between = f"{means.std(ddof=1):.2f}" if means.size > 1 else "–"
            by_real = fmt(means.mean(), means.std(ddof=1) / np.sqrt(means.size) if means.size > 1 else np.nan)
            dof = sum(g.size - 1 for g in groups.values() if g.size > 1)
            within = (f"{np.sqrt(sum(((g - g.mean()) ** 2).sum() for g in groups.values() if g.size > 1) / dof):.2f}"
                      if dof else "–")
            paired = paired_cell(sel, base) if c != "kp1" else "–"
            lines.append(f"| {v:g} | {_label(c)} | " + " | ".join(cells) + f" | {between} | {within} | {by_real} | {paired} |")
    return lines


def nagg_figure(out: Path, names: dict[str, str], title: str, path: Path, paper_axis: bool = False) -> Path | None:
    """N_agg(t) of the named runs (label -> run name) from the committed series, log time axis,
    with the three readings marked; ``paper_axis``: a second time axis, t x 100 in seconds, on
    which the paper's Fig. 6 would lie if its T = 0.085 s were the 340,000 steps of 2.5e-9 s."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    found = False
    for label, name in names.items():
        f = out / "nagg" / f"{name}.csv"
        if not f.exists():
            continue
        a = np.loadtxt(f, delimiter=",", skiprows=1, ndmin=2)
        t = np.maximum(a[:, 0], 1e-6)
        ax.step(np.append(t, 0.085) * 1e3, np.append(a[:, 1], a[-1, 1]), where="post", label=label)
        found = True
    if not found:
        plt.close(fig)
        return None
    for t in (0.85, 5, 85):
        ax.axvline(t, color="grey", lw=0.6, ls=":")
    ax.set_xscale("log")
    ax.set_xlim(1e-2, 90)
    ax.set_xlabel("t [ms] (dotted: 0.85, 5, 85 ms)")
    ax.set_ylabel("$N_{agg}$")
    ax.set_title(title, fontsize=9, pad=24 if paper_axis else 6)
    if paper_axis:
        top = ax.secondary_xaxis("top", functions=(lambda t: t * 0.1, lambda t: t / 0.1))
        top.set_xlabel("t × 100 [s]: the paper's Fig. 6 axis if T = 340,000 dt_C", fontsize=7)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def model_runs(mp_rows, rows, case, v):
    """A model's runs at v_im = v, on the charge realizations the truncated models were run
    with (the full model and the point charges come from the study and hold more)."""
    seeds = {_seed(r) for r in mp_rows if float(r["vim"]) == v}
    return [r for r in rows if r["case"] == case and float(r["vim"]) == v and _seed(r) in seeds]


def multipole_tables(main_rows, mp_rows, out: Path) -> list[str]:
    """κ_p = 10 with the polarization truncated at L = 1, 2, 5 against the full L = 13 (the study's
    kp10 runs) and the point-charge model (the study's kp1 runs: κ_p = κ_0, same charges), on
    the same charge realizations and impact points; paired: the difference to the full model on
    each (realization, impact point) both hold."""
    point = [r for r in mp_rows if r["case"] == "point"]      # kappa_p = kappa_0 = 1, the same charges
    models = [("point charges (κp = κ0)", "point" if point else "kp1", mp_rows if point else main_rows),
              ("L = 1 (dipoles)", "L1", mp_rows),
              ("L = 2", "L2", mp_rows), ("L = 5", "L5", mp_rows), ("L = 13 (full)", "kp10", main_rows)]
    if point:   # realizations the multipole sweep has no point-charge runs for: the study's κp = 1 runs
        models[0] = (models[0][0], "point", mp_rows + [dict(r, case="point") for r in main_rows if r["case"] == "kp1"
                                                         and _seed(r) not in {_seed(q) for q in point}])
    vims = sorted({float(r["vim"]) for r in mp_rows})
    seeds = sorted({_seed(r) for r in mp_rows})
    lines = [f"## Truncated multipoles: κ_p = 10, charge realization(s) {', '.join(map(str, seeds))}, "
             "impact points 0–2", "",
             "Paired: Θ_fr − Θ_fr(full) over the (realization, impact point) pairs, ± standard error, `*` beyond "
             "the 95 % Student-t interval (4.30 standard errors for 3 pairs, 2.31 for 9).", "",
             "| v_im | model | runs | Θ_fr | paired Θ − Θ(full) | f_C,id | f_C,op | N_agg(0.85 ms) | N_agg(5 ms) | "
             "N_agg(85 ms) | wall time [s] | BEM solves |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    figures = []
    for v in vims:
        full = {_pair(r): float(r["theta_fr"]) for r in model_runs(mp_rows, main_rows, "kp10", v)}
        for label, case, rows in models:
            sel = model_runs(mp_rows, rows, case, v)
            if not sel:
                continue
            paired = paired_cell(sel, full) if case != "kp10" else "–"
            lines.append(f"| {v:g} | {label} | {len(sel)} | {fmt(*mean_se(sel, 'theta_fr'))} | {paired} | "
                         f"{fmt(*mean_se(sel, 'f_C_id'))} | {fmt(*mean_se(sel, 'f_C_op'))} | "
                         f"{fmt(*mean_se(sel, 'n_agg_t850us'), 1)} | {fmt(*mean_se(sel, 'n_agg_t5000us'), 1)} | "
                         f"{fmt(*mean_se(sel, 'n_agg_t85000us'), 1)} | {vals(sel, 'wall_time_s').mean():.0f} | "
                         f"{vals(sel, 'n_bem_updates').mean():.0f} |")
        names = {}
        for label, case, rows in models:
            name = next((r["name"] for r in rows if r["case"] == case and float(r["vim"]) == v
                         and str(r.get("rot")) in ("0", "0.0") and _seed(r) == 1), None)
            if name:
                names[label] = name
        p = nagg_figure(out, names, f"$\\kappa_p$ = 10 models, $v_{{im}}$ = {v:g} m/s, impact point 0",
                        out / f"multipoles_nagg_v{v:g}.png")
        if p:
            figures.append(f"`{p.name}`")
    if figures:   # after the table: a line between its rows would end it
        lines.append("\nN_agg(t) per model (realization 1): " + ", ".join(figures))
    p = models_figure(models, vims, mp_rows, out / "multipoles_quantities.png")
    if p:
        lines.append(f"\nFigure: `{p.name}` (Θ_fr, f_C,id, f_C,op per model, ± standard error over the runs)")
    lines.append("")
    return lines


def models_figure(models, vims, mp_rows, path: Path) -> Path | None:
    """Θ_fr, f_C,id and f_C,op of each polarization model, one panel per quantity, one line per v_im."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(11, 3.4))
    found = False
    for v in vims:
        for ax, key, ylabel in zip(axes, ("theta_fr", "f_C_id", "f_C_op"), (r"$\Theta_{fr}$", r"$f_{C,id}$", r"$f_{C,op}$")):
            xs, ms, es = [], [], []
            for k, (label, case, rows) in enumerate(models):
                m, e = mean_se(model_runs(mp_rows, rows, case, v), key)
                if np.isfinite(m):
                    xs.append(k), ms.append(m), es.append(e if np.isfinite(e) else 0.0)
            if xs:
                ax.errorbar(xs, ms, yerr=es, marker="o", capsize=3, label=f"$v_{{im}}$ = {v:g} m/s")
                ax.set_ylabel(ylabel)
                found = True
    if not found:
        plt.close(fig)
        return None
    for ax in axes:
        ax.set_xticks(range(len(models)))
        ax.set_xticklabels([m[0].replace(" (", "\n(") for m in models], fontsize=7)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def rest_tables(rows, out: Path) -> list[str]:
    """Fig. 9 per model: the PDF of F_n/F_C of the agglomerate at rest, pooled over the charge
    realizations, from the committed fn/ files."""
    from lammps_plugin.postprocess import contact_force_pdf

    labels = {"point": "point charges (κp = κ0 = 1)", "L1": "κp = 10, L = 1", "L2": "κp = 10, L = 2",
              "L5": "κp = 10, L = 5", "L13": "κp = 10, L = 13 (full)", "kp4": "κp = 4, L = 13"}
    pooled, cost, per_run = {}, {}, {}
    for r in rows:
        f = out / "fn" / f"{r['name']}.csv"
        if f.exists():
            k = labels.get(r["case"], r["case"])
            fn = np.loadtxt(f, skiprows=1, ndmin=1)
            pooled.setdefault(k, []).append(fn)
            cost.setdefault(k, []).append(float(r["wall_time_s"]))
            per_run.setdefault(k, {})[r["charge_seed"]] = (fn.mean(), (fn > 0).mean())
    if not pooled:
        return []
    pooled = {k: np.concatenate(v) for k, v in pooled.items()}
    full = labels["L13"]
    lines = ["## Fig. 9 per model: contact forces of the agglomerate at rest (0.3 ms)", "",
             "Pooled over the charge realizations; ± standard error over the realizations; Δ = paired "
             "difference to the full model (same realization), ± its standard error.", "",
             "| model | runs | contacts | mean F_n/F_C | Δ mean vs full | std | compressive | Δ compressive | "
             "95th pct of \\|F_n\\|/F_C | wall time [s] |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    order = list(labels.values())

    def paired(k, idx):
        seeds = sorted(set(per_run[k]) & set(per_run.get(full, {})))
        d = np.array([per_run[k][s_][idx] - per_run[full][s_][idx] for s_ in seeds])
        return (float(d.mean()), float(d.std(ddof=1) / np.sqrt(d.size))) if d.size > 1 else (np.nan, np.nan)

    for k in sorted(pooled, key=lambda k: order.index(k) if k in order else 99):
        fn = pooled[k]
        m = np.array([v[0] for v in per_run[k].values()])
        c = np.array([v[1] for v in per_run[k].values()])
        dm, dc = paired(k, 0), paired(k, 1)
        lines.append(f"| {k} | {len(m)} | {fn.size} | {m.mean():.2e} ± {m.std(ddof=1) / np.sqrt(m.size):.1e} | "
                     f"{dm[0]:+.1e} ± {dm[1]:.1e} | {fn.std():.2e} | {c.mean():.2f} ± {c.std(ddof=1) / np.sqrt(c.size):.2f} | "
                     f"{dc[0]:+.2f} ± {dc[1]:.2f} | {np.percentile(np.abs(fn), 95):.2e} | {np.mean(cost[k]):.0f} |")
    contact_force_pdf.plot(pooled, out / "fig9_contact_force_pdf_models.png")
    lines += ["", "Figure: `fig9_contact_force_pdf_models.png`", ""]
    return lines


def adapt_tables(rows) -> list[str]:
    """The adaptive rule against the fixed 40-step rule, and against itself with the initial gap
    moved by 1e-15 m (the chaos floor: any change of a trajectory after the impact grows)."""
    if not rows:
        return []
    lines = ["## The adaptive rule against the fixed 40-step rule (κ_p = 10, 392 nodes, first 1 ms)", "",
             "| v_im | rot | Θ_fr adapt | Θ_fr fixed 40 | Θ_fr adapt, gap0 + 1e-15 m | solves adapt | solves fixed | "
             "wall adapt [s] | wall fixed [s] |", "|---|---|---|---|---|---|---|---|---|"]
    key = {(r["vim"], r["rot"], r["case"]): r for r in rows}
    d_rule, d_chaos = [], []
    for v, rot in sorted({(r["vim"], r["rot"]) for r in rows}, key=lambda k: (float(k[0]), k[1])):
        a, f, c = (key.get((v, rot, k)) for k in ("adapt", "fixed40", "adapt_gap0_plus_1fm"))
        g = lambda r, k, d=3: f"{float(r[k]):.{d}f}" if r else "–"  # noqa: E731
        lines.append(f"| {v} | {rot} | {g(a, 'theta_fr')} | {g(f, 'theta_fr')} | {g(c, 'theta_fr')} | "
                     f"{g(a, 'n_bem_updates', 0)} | {g(f, 'n_bem_updates', 0)} | {g(a, 'wall_time_s', 0)} | "
                     f"{g(f, 'wall_time_s', 0)} |")
        if a and f:
            d_rule.append(float(a["theta_fr"]) - float(f["theta_fr"]))
        if a and c:
            d_chaos.append(float(a["theta_fr"]) - float(c["theta_fr"]))
    for name, d in (("adapt − fixed 40", d_rule), ("adapt − adapt with gap0 + 1e-15 m", d_chaos)):
        d = np.array(d)
        if d.size:
            lines.append(f"\nΘ_fr({name}) over {d.size} paired runs: rms {np.sqrt((d ** 2).mean()):.3f}, "
                         f"max |Δ| {np.abs(d).max():.3f}.")
    lines.append("")
    return lines


#: the results tables a study folder may hold (each optional, at least one needed)
TABLES = ("runs.csv", "multipoles.csv", "multipoles_r23.csv", "multipoles_rest.csv", "adapt_check.csv", "wall.csv",
          "wall_field.csv", "big_charged.csv", "big_kp10.csv", "big_kp10_l5.csv")


WALLS = (("inert", "inert (the paper's)"), ("glass", "glass, κ_w = 5"), ("metal", "grounded metal"))


def paired_diff(sel, base_rows, key, ratio=False, digits=2) -> str:
    """Paired (same charges and impact point) difference ``key`` − base (or ratio), mean ± SE
    over the pairs (``digits`` decimals), `*` beyond the 95 % Student-t interval."""
    base = {_pair(r): float(r[key]) for r in base_rows}
    d = np.array([(float(r[key]) / base[_pair(r)] if ratio else float(r[key]) - base[_pair(r)])
                  for r in sel if _pair(r) in base])
    if not d.size:
        return "–"
    sign = "" if ratio else "+"
    if d.size < 2:
        return f"{d.mean():{sign}.{digits}f} (1)"
    se = d.std(ddof=1) / np.sqrt(d.size)
    star = "*" if abs(d.mean() - (1.0 if ratio else 0.0)) > t95(d.size - 1) * se else ""
    return f"{d.mean():{sign}.{digits}f} ± {se:.{digits}f} ({d.size}){star}"


def wall_tables(rows, field_rows) -> list[str]:
    """The electrostatic wall's study (issue 23, ``wall_study.json``): per impact velocity and wall,
    Θ_fr, the particles left on the wall, f_C and the cost, with the paired differences to the inert
    wall; and the short runs in an applied field (``wall_field.json``)."""
    if not rows:
        return []
    vims = sorted({float(r["vim"]) for r in rows})
    lines = ["", f"## An electrostatic wall: κ_p = 10 impacts ({len(rows)} runs of 54)", "",
             "inputs/sweeps/wall_study.json, tmax 85 ms; ± standard error over the runs of a cell; paired: "
             "runs sharing charges and impact point, difference to the inert wall (cost: ratio), `*` beyond "
             "the 95 % Student-t interval. Cost: wall time of runs sharing 2 cores with another run (and at "
             "times the test suite): compare within a row of pairs, not absolutely.", "",
             "| v_im | wall | runs | Θ_fr | paired ΔΘ_fr | on the wall | paired Δ | f_C,id | f_C,op | largest "
             "fragment | its rebound v_z [m/s] | BEM solves | wall time [s] | paired cost ratio |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for v in vims:
        base = [r for r in rows if float(r["vim"]) == v and r["case"] == "inert"]
        for case, label in WALLS:
            sel = [r for r in rows if float(r["vim"]) == v and r["case"] == case]
            if not sel:
                continue
            inert = case == "inert"
            lines.append(
                f"| {v:g} | {label} | {len(sel)} | {fmt(*mean_se(sel, 'theta_fr'))} | "
                f"{'–' if inert else paired_diff(sel, base, 'theta_fr')} | {fmt(*mean_se(sel, 'n_on_wall'), 1)} | "
                f"{'–' if inert else paired_diff(sel, base, 'n_on_wall')} | {fmt(*mean_se(sel, 'f_C_id'))} | "
                f"{fmt(*mean_se(sel, 'f_C_op'))} | {fmt(*mean_se(sel, 'largest_fragment'), 1)} | "
                f"{mean_se(sel, 'v_rebound_largest')[0]:.1e} | {mean_se(sel, 'n_bem_updates')[0]:.0f} | "
                f"{mean_se(sel, 'wall_time_s')[0]:.0f} | {'–' if inert else paired_diff(sel, base, 'wall_time_s', True)} |")
    if field_rows:
        lines += ["", "### In an applied field normal to a grounded wall (inputs/sweeps/wall_field.json)", "",
                  "κ_p = 10, 0.2 m/s, impact point 0, charge realization 1, 3 ms; E > 0 pushes positive charges "
                  "away from the wall.", "",
                  "| E [V/m] | Θ_fr | N_agg | on the wall | largest fragment | its v_z at the end [m/s] | BEM solves | "
                  "wall time [s] |", "|---|---|---|---|---|---|---|---|"]
        for r in sorted(field_rows, key=lambda r: float(r["efield"])):
            lines.append(f"| {float(r['efield']):.0e} | {float(r['theta_fr']):.2f} | {r['n_agg']} | {r['n_on_wall']} | "
                         f"{r['largest_fragment']} | {float(r['v_largest_z']):.2e} | {r['n_bem_updates']} | "
                         f"{float(r['wall_time_s']):.0f} |")
    return lines


BIG_CASES = (("neutral", "neutral"), ("kp1", "κ_p = 1 (charges, no polarization)"),
             ("kp10", "κ_p = 10"))


def big_tables(rows) -> list[str]:
    """Big agglomerates (issue 22 part 5, ``big_charged.json``, ``big_kp10.json``): the 1,000-primary agglomerate,
    neutral against charged, per impact velocity: Θ_fr, N_agg, the largest fragment, the cost,
    and the paired differences to the neutral run of the same impact point."""
    if not rows:
        return []
    vims = sorted({float(r["vim"]) for r in rows})
    lines = ["", f"## Big agglomerates: 1,000 primaries, neutral against charged ({len(rows)} runs)", "",
             "inputs/sweeps/big_charged.json (neutral, κ_p = 1) and big_kp10.json (κ_p = 10, 392 nodes, "
             "`bem_adapt 3e-3`): inputs/agglomerates/agglomerate_np1000_seed1.data, charge "
             "realization 1, callback every 20 steps; neutral runs until the stop rule finds the contacts and "
             "the kinetic energy steady for 2 ms, charged ones to tmax 20 ms (the rule is off for charged "
             "scenes: their fragments can meet again after long quiet spells, `benchmarks/quiet_spells.py`); "
             "± standard error over the impact points; paired: the same impact point, "
             "difference to the neutral run (cost: ratio), `*` beyond the 95 % Student-t interval. Wall "
             "times are of runs sharing the 2 cores with another run: compare within a pair.", "",
             "| v_im | case | runs | Θ_fr | paired ΔΘ_fr | N_agg,max | final N_agg | paired ΔN_agg | largest "
             "fragment | on the wall | end [ms] | wall time [s] | paired cost ratio |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for v in vims:
        base = [r for r in rows if float(r["vim"]) == v and r["case"] == "neutral"]
        for case, label in BIG_CASES:
            sel = [r for r in rows if float(r["vim"]) == v and r["case"] == case]
            if not sel:
                continue
            neutral = case == "neutral"
            lines.append(
                f"| {v:g} | {label} | {len(sel)} | {fmt(*mean_se(sel, 'theta_fr'), 3)} | "
                f"{'–' if neutral else paired_diff(sel, base, 'theta_fr', digits=3)} | {fmt(*mean_se(sel, 'n_agg_max'), 1)} | "
                f"{fmt(*mean_se(sel, 'n_agg'), 1)} | {'–' if neutral else paired_diff(sel, base, 'n_agg', digits=1)} | "
                f"{fmt(*mean_se(sel, 'largest_fragment'), 1)} | {fmt(*mean_se(sel, 'n_on_wall'), 1)} | "
                f"{1e3 * mean_se(sel, 't_end_s')[0]:.1f} | {mean_se(sel, 'wall_time_s')[0]:.0f} | "
                f"{'–' if neutral else paired_diff(sel, base, 'wall_time_s', True)} |")
    return lines


#: the first 2 ms of the 1,000-primary impacts: (case, label), κ_p = 10 at L = 5 (``big_kp10_l5.json``)
EARLY_CASES = (("neutral", "neutral"), ("kp1", "κ_p = 1 (charges, no polarization)"),
               ("kp10_l5", "κ_p = 10, L = 5 (`npatch 72`)"))
EARLY_T = ("500us", "1000us", "2000us")


def big_early_tables(rows) -> list[str]:
    """Big agglomerates over their first 2 ms (issue 22 part 5): N_agg(t) at 0.5, 1 and 2 ms and
    Θ_fr at 2 ms, (N_agg(2 ms) − 1)/(N_p − 1), for neutral, κ_p = 1 and κ_p = 10 with the
    polarization at L = 5 (``big_kp10_l5.json``, runs to 2 ms), with paired differences to the
    neutral and to the κ_p = 1 run of the same impact point."""
    if not any(r["case"] == "kp10_l5" for r in rows):
        return []
    def with_theta(r):
        n = float(r["n_agg_t2000us"]) if r.get("n_agg_t2000us", "") not in ("", "nan") else np.nan
        return {**r, "theta_fr_2ms": str((n - 1.0) / (_primaries(r["data"]) - 1.0))}

    rows = [with_theta(r) for r in rows]   # copies: the caller's rows stay as read
    lines = ["", f"## Big agglomerates, first 2 ms: neutral, κ_p = 1, κ_p = 10 ({len(rows)} runs)", "",
             "inputs/sweeps/big_charged.json (neutral, κ_p = 1, the runs of the table above) and big_kp10_l5.json "
             "(κ_p = 10 with the polarization truncated at L = 5, `npatch 72`, which reproduces the full model's "
             "N_agg(t) and Θ_fr in the 50-primary impacts, [study.md](../study.md) part 4; `bem_adapt 3e-3`, "
             "`bem_local 1`; run to 2 ms, where N_agg of the other two cases is within 2 fragments (0.2 m/s) and 1–6 % (0.5 m/s) "
             "of its final value). Θ_fr(2 ms) = (N_agg(2 ms) − 1)/(N_p − 1); ± standard error over the impact points; "
             "paired: the same impact point, `*` beyond the 95 % Student-t interval. The wall time is the whole "
             "run's (2 ms for κ_p = 10, the full length for the others), on one of the 2 shared cores.", "",
             "| v_im | case | runs | N_agg 0.5 / 1 / 2 ms | Θ_fr(2 ms) | paired vs neutral | paired vs κ_p = 1 | "
             "wall time [s] |",
             "|---|---|---|---|---|---|---|---|"]
    for v in sorted({float(r["vim"]) for r in rows}):
        at = [r for r in rows if float(r["vim"]) == v]
        base = {c: [r for r in at if r["case"] == c] for c, _ in EARLY_CASES}
        for case, label in EARLY_CASES:
            sel = base[case]
            if not sel:
                continue
            nagg = " / ".join(f"{mean_se(sel, 'n_agg_t' + t)[0]:.1f}" for t in EARLY_T)
            vs = ["–" if case == b else paired_diff(sel, base[b], "theta_fr_2ms", digits=3) for b in ("neutral", "kp1")]
            lines.append(f"| {v:g} | {label} | {len(sel)} | {nagg} | {fmt(*mean_se(sel, 'theta_fr_2ms'), 3)} | "
                         f"{vs[0]} | {vs[1] if case == 'kp10_l5' else '–'} | {mean_se(sel, 'wall_time_s')[0]:.0f} |")
    return lines


@lru_cache(maxsize=None)
def _primaries(data: str) -> int:
    """N_p of a run: the atoms of its data file (a path relative to the repository root)."""
    from lammps_plugin.agglomerate import read_data

    return len(read_data(ROOT / data).radii)


def check_study(out: Path) -> None:
    """Refuse, in one line each (AnalysisError), a ``--out`` that is no study folder: missing, a
    file, holding none of TABLES, a table that is not text, not a results table (no ``name`` and
    ``status`` columns) or cut off (a row with fewer fields than the header, or a last row
    without its line end: the sweeps' writer ends every row), or a folder that
    cannot be written (tables.md and the figures go there)."""
    import csv
    import io

    from lammps_plugin.postprocess import cli
    from lammps_plugin.postprocess.runfolder import AnalysisError

    where = f"--out {out}"
    if not out.exists():
        raise AnalysisError(where, "no such folder", "give the folder of a study's results tables (default docs/study)")
    if not out.is_dir():
        raise AnalysisError(where, "is a file, not a folder", "give the folder of a study's results tables")
    present = [t for t in TABLES if (out / t).exists()]
    if not present:
        raise AnalysisError(where, f"holds none of the study's tables ({', '.join(TABLES)})",
                            "give the folder the study's sweeps wrote their tables into (docs/study)")
    for t in present:
        path = out / t
        try:
            with open(path, newline="", encoding="utf-8") as fh:
                text = fh.read()
            rows = list(csv.reader(io.StringIO(text, newline="")))
        except UnicodeDecodeError:
            raise AnalysisError(path, "is not a text CSV file", "restore the table the sweep wrote") from None
        except (OSError, csv.Error) as exc:
            raise AnalysisError(path, f"cannot be read ({exc})", "restore the table the sweep wrote") from None
        if not rows:
            raise AnalysisError(path, "is empty", "restore the table the sweep wrote, or remove it")
        head = rows[0]
        if "name" not in head or "status" not in head:
            raise AnalysisError(path, "is not a results table of the sweeps (no name and status columns)",
                                "restore the table the sweep wrote, or remove it")
        if not text.endswith("\n"):
            raise AnalysisError(path, f"does not end its last row (row {len(rows)}) with a line end: the table is cut "
                                "off", "restore the table the sweep wrote (or rerun its sweep)")
        for k, r in enumerate(rows[1:], start=2):
            if r and len(r) != len(head):
                raise AnalysisError(path, f"row {k} has {len(r)} fields, the header {len(head)}: the table is cut "
                                    "off or damaged", "restore the table the sweep wrote (or rerun its sweep)")
    cli.check_output(out / "tables.md", "--out")


def main(argv=None):
    from lammps_plugin.postprocess import cli

    p = cli.parser(__doc__, "study_report.py")
    p.add_argument("--out", default=str(ROOT / "docs" / "study"),
                   help="the study folder: its tables are read, tables.md and the figures written (default docs/study)")
    return cli.guarded(p, argv, _report)


def _report(a):
    from lammps_plugin.postprocess.runfolder import AnalysisError

    out = Path(a.out)
    check_study(out)
    try:
        lines = _tables(out)
    except (ValueError, TypeError, KeyError, IndexError) as exc:
        if isinstance(exc, AnalysisError) or a.debug:
            raise
        raise AnalysisError(f"--out {out}", f"a table holds a value that cannot be read ({type(exc).__name__}: "
                            f"{exc})", "restore the tables the sweeps wrote; --debug shows where") from None
    (out / "tables.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"written: {out / 'tables.md'}")
    return 0


def _tables(out: Path) -> list[str]:
    main_rows = ok_rows(out / "runs.csv")
    lines = ["# Full-length study: generated tables", "",
             "Generated by `python3 driver/study_report.py` from the committed tables in this folder; "
             "the narrative is in docs/study.md.", ""]
    if main_rows:
        lines += study_tables(main_rows, out)
        p6 = nagg_figure(out, {c: f"{c}__rot0_vim0.2" if c == "neutral" else f"{c}__charge_seed1_rot0_vim0.2"
                               for c in ("neutral", "kp1", "kp4", "kp10")},
                         "Fig. 6: $v_{im}$ = 0.2 m/s, impact point 0, charge realization 1", out / "fig6_nagg_v0.2.png",
                         paper_axis=True)
        if p6:
            lines += [f"Figure: `{p6.name}`", ""]
    mp = ok_rows(out / "multipoles.csv") + ok_rows(out / "multipoles_r23.csv")
    if mp:
        lines += multipole_tables(main_rows, mp, out)
    lines += rest_tables(ok_rows(out / "multipoles_rest.csv"), out)
    lines += adapt_tables(ok_rows(out / "adapt_check.csv"))
    lines += wall_tables(ok_rows(out / "wall.csv"), ok_rows(out / "wall_field.csv"))
    lines += big_tables(ok_rows(out / "big_charged.csv") + ok_rows(out / "big_kp10.csv"))
    lines += big_early_tables(ok_rows(out / "big_charged.csv") + ok_rows(out / "big_kp10_l5.csv"))
    return lines


if __name__ == "__main__":
    from lammps_plugin.cli import run_main

    sys.exit(run_main(main))
