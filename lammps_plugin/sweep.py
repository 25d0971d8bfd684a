"""Parameter sweeps of a deck (library part of ``driver/sweep.py``; see its docstring).

Kept in the package so that ``dask.distributed`` workers can import the run function.
"""
from __future__ import annotations

import csv
import fcntl
import itertools
import shutil
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def expand(spec: dict) -> list[dict]:
    """All runs of a sweep: ``[{"name", "case", "variables"}]`` in a deterministic order:
    case by case, the grid's axes in alphabetical order; with ``"order": [axis, ...]`` (axis
    names or "case") sorted by those axes first, by their position in the sweep file, so that a
    study cut short anywhere holds whole groups (e.g. ``["charge_seed"]``: every first charge
    realization before any second one)."""
    for key in ("deck", "out", "cases", "grid"):
        if key not in spec:
            raise ValueError(f"sweep file: missing key {key!r} (needs deck, out, cases, grid)")
    jobs = []
    for case, cvars in spec["cases"].items():
        axes = dict(spec["grid"])
        if str(cvars.get("charged", spec.get("fixed", {}).get("charged", 0))) == "0":
            for ax in spec.get("uncharged_axes", []):
                axes.pop(ax, None)
        names = sorted(axes)
        for values in itertools.product(*(axes[n] for n in names)):
            v = {**spec.get("fixed", {}), **cvars, **dict(zip(names, values))}
            tag = "_".join(f"{n}{val}" for n, val in zip(names, values))
            jobs.append({"name": f"{case}__{tag}", "case": case, "variables": v})
    order = spec.get("order", [])
    if order:
        cases = list(spec["cases"])
        unknown = [a for a in order if a != "case" and a not in spec["grid"]]
        if unknown:
            raise ValueError(f"sweep file: order names {unknown}, which are not grid axes (axes: {sorted(spec['grid'])})")

        def rank(job):
            key = []
            for a in order:
                if a == "case":
                    key.append(cases.index(job["case"]))
                else:   # an axis dropped for this case (uncharged_axes) ranks first
                    vals = spec["grid"][a]
                    key.append(vals.index(job["variables"][a]) if a in job["variables"] and
                               job["variables"][a] in vals else -1)
            return key

        jobs = sorted(jobs, key=rank)   # stable: ties keep the case-by-case order
    return jobs


def read_table(path) -> dict:
    """A study's per-run table: {run name: row}; {} if there is none yet."""
    path = Path(path)
    if not path.exists():
        return {}
    with open(path) as fh:
        return {r["name"]: r for r in csv.DictReader(fh)}


def pending(jobs: list[dict], table: dict, retry_failed: bool = False) -> list[dict]:
    """The jobs the table does not hold yet (a failed row counts as done unless
    ``retry_failed``).  A row whose variables differ from its job's is an error: the table
    belongs to another sweep description."""
    from .runner import _same_value

    todo = []
    for j in jobs:
        row = table.get(j["name"])
        if row is None or (retry_failed and row.get("status") == "failed"):
            todo.append(j)
            continue
        diff = [k for k, v in j["variables"].items() if k in row and not _same_value(row[k], v)]
        missing = [k for k in j["variables"] if k not in row]
        if diff or missing:
            k = (diff or missing)[0]
            raise ValueError(f"results table: run {j['name']} was run with {k} = {row.get(k, '(not recorded)')}, "
                             f"the sweep file says {j['variables'][k]!r}; use another table or remove that row")
    return todo


def select(jobs: list[dict], spec: dict, only: dict | None) -> list[dict]:
    """The jobs whose variables take one of the listed values on every axis of ``only``
    ({axis or "case": [value, ...]}, e.g. from ``--only case=kp1,kp10 --only vim=0.2``):
    a part of a study run first, without a second sweep file.  An axis the sweep does not
    have, or a value its grid does not list, is an error (a typo would select nothing)."""
    from .runner import _same_value

    if not only:
        return jobs
    for axis, values in only.items():
        if axis == "case":
            listed = list(spec["cases"])
        elif axis in spec["grid"]:
            listed = spec["grid"][axis]
        else:
            raise ValueError(f"--only: {axis!r} is not an axis of the sweep; allowed: case, "
                             + ", ".join(sorted(spec["grid"])))
        bad = [v for v in values if not any(_same_value(v, x) for x in listed)]
        if bad:
            raise ValueError(f"--only: {axis} = {bad[0]} is not in the sweep; allowed: "
                             + ", ".join(str(x) for x in listed))

    def keep(job):
        for axis, values in only.items():
            v = job["case"] if axis == "case" else job["variables"].get(axis)
            if v is None:          # an axis dropped for this case (uncharged_axes): not selected
                return False
            if not any(_same_value(v, x) for x in values):
                return False
        return True

    return [j for j in jobs if keep(j)]


def run_one(deck: str, out: str, job: dict) -> dict:
    """Run one job unless finished; return its row of results (used locally and on Dask):
    the job's variables, the statistics of :class:`ImpactStats`, cost, and under the key
    ``"_series"`` the exact N_agg(t) series (:meth:`ImpactStats.series`)."""
    from .postprocess import impact_stats
    from .runner import run_deck

    final = Path(out) / job["name"]
    if not (final / "summary.json").exists():
        partial = final.with_name(final.name + ".partial")
        if partial.exists():
            shutil.rmtree(partial)
        if final.exists():
            shutil.rmtree(final)
        try:
            run_deck(Path(deck), job["variables"], partial, progress=False, checkpoint_every=0)
        except Exception as exc:  # never counted: a row that says so (its folder is <name>.partial.failed)
            return {"case": job["case"], "name": job["name"], "status": "failed",
                    "error": f"{type(exc).__name__}: {exc}", **job["variables"]}
        partial.rename(final)
    st = impact_stats.ImpactStats(final).run()
    row = {"case": job["case"], "name": job["name"], "status": "ok", **job["variables"], **st.results}
    row.update(wall_time_s=st.summary["wall_time_s"], steps=st.summary["steps"],
               n_bem_updates=st.summary.get("n_bem_updates", 0), _series=st.series(), _fn=st.fn_over_fc)
    return row


#: per-run results averaged per (v_im, case) by :func:`aggregate` (mean, std and standard error)
AGGREGATED = ("theta_fr", "f_C_id", "f_C_op", "dU_over_U0", "df_largest", "n_agg_max",
              "theta_fr_850us", "theta_fr_5ms", "theta_fr_85ms", "t_nagg_max_s")
#: Theta_fr readings with a DeltaTheta_fr (Eq. 26) each
THETA_READINGS = ("theta_fr", "theta_fr_850us", "theta_fr_5ms", "theta_fr_85ms")


def _vim(row) -> float:
    """The row's impact velocity; 0.0 for decks without one (e.g. restructure.lmp)."""
    v = row.get("vim")
    return 0.0 if v in (None, "") else float(v)


def _values(rows, key) -> np.ndarray:
    """The finite values of column ``key`` over rows (missing, empty and NaN entries dropped)."""
    x = np.array([float(v) if (v := r.get(key)) not in (None, "") else np.nan for r in rows], dtype=float)
    return x[np.isfinite(x)]


def aggregate(rows: list[dict]) -> list[dict]:
    """Per (vim, case): mean, std (population, over the parallel runs) and standard error of
    the mean (sample std / sqrt(n); NaN for one run) of each of AGGREGATED (NaN-aware), and
    DeltaTheta_fr = Theta_fr,neutral - Theta_fr,case (Eq. 26) for each of THETA_READINGS
    with its standard error sqrt(se_neutral^2 + se_case^2), against the case named 'neutral'."""
    out = []
    keys = sorted({(_vim(r), r["case"]) for r in rows}, key=lambda k: (k[0], _case_order(k[1])))
    stats = {}
    for v, c in keys:
        sel = [r for r in rows if _vim(r) == v and r["case"] == c]
        row = {"vim": v, "case": c, "n_runs": len(sel)}
        for k in AGGREGATED:
            x = _values(sel, k)
            row[f"{k}_mean"] = float(x.mean()) if x.size else float("nan")
            row[f"{k}_std"] = float(x.std()) if x.size else float("nan")
            row[f"{k}_sem"] = float(x.std(ddof=1) / np.sqrt(x.size)) if x.size > 1 else float("nan")
        stats[(v, c)] = row
        out.append(row)
    for row in out:
        neu = stats.get((row["vim"], "neutral"))
        for k in THETA_READINGS:
            d = "delta_" + k
            if neu is None:
                row[d] = row[d + "_sem"] = float("nan")
                continue
            row[d] = neu[f"{k}_mean"] - row[f"{k}_mean"]
            row[d + "_sem"] = float(np.hypot(neu[f"{k}_sem"], row[f"{k}_sem"]))
    return out


def write_csv(path, rows: list[dict]):
    """Rows (dicts) to CSV, columns = union of keys in first-seen order (also used by analysis/)."""
    with open(path, "w", newline="") as fh:
        fields = list(dict.fromkeys(k for r in rows for k in r))
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)


def validate(spec: dict) -> list[dict]:
    """Check a sweep description before anything runs; return its jobs (:func:`expand`).

    Raises ValueError with one line naming the problem: a missing key, a deck that does not
    exist, a variable the deck does not accept (a typo), an axis of the grid with no values,
    or a run's value out of its allowed range (:mod:`lammps_plugin.deck_ranges`)."""
    from .deck_ranges import problem
    from .runner import deck_variables

    if not isinstance(spec, dict):
        raise ValueError("sweep file: the top level must be an object with deck, out, cases, grid")
    jobs = expand(spec)
    deck = Path(spec["deck"]) if Path(spec["deck"]).is_absolute() else ROOT / spec["deck"]
    if not deck.exists():
        raise ValueError(f"sweep file: deck {spec['deck']} does not exist ({deck})")
    if not isinstance(spec["cases"], dict) or not spec["cases"]:
        raise ValueError("sweep file: 'cases' must name at least one case, e.g. {\"neutral\": {\"charged\": 0}}")
    for axis, values in spec["grid"].items():
        if not isinstance(values, list) or not values:
            raise ValueError(f"sweep file: grid axis {axis!r} has no values (a list of at least one)")
    for key in ("table", "series", "forces"):
        if key in spec and not (isinstance(spec[key], str) and spec[key].strip()):
            raise ValueError(f"sweep file: {key!r} must be a path (a string), got {spec[key]!r}")
    if "order" in spec and not (isinstance(spec["order"], list) and all(isinstance(a, str) for a in spec["order"])):
        raise ValueError(f"sweep file: 'order' must be a list of axis names, got {spec['order']!r}")
    accepted = deck_variables(deck)
    for j in jobs:
        unknown = sorted(set(j["variables"]) - set(accepted) - {"inputs"})
        if unknown:
            raise ValueError(f"sweep file: unknown variable(s) {unknown} for deck {deck.name} (run {j['name']}); "
                             f"it accepts: {', '.join(sorted(accepted))}")
        for name, raw in j["variables"].items():
            msg = problem(name, raw)
            if msg:
                raise ValueError(f"sweep file: run {j['name']}: {msg}")
    return jobs


def _write_series(folder: Path, name: str, series: dict) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    a = np.column_stack([series["t_s"], series["n_agg"], series["n_id"], series["n_op"]])
    np.savetxt(folder / f"{name}.csv", a, fmt=["%.9g", "%d", "%d", "%d"], delimiter=",",
               header="t_s,n_agg,n_id,n_op", comments="")


def _resolve(path) -> Path:
    return Path(path) if Path(path).is_absolute() else ROOT / path


def run_sweep(spec: dict, workers: int = 2, scheduler: str | None = None, progress: bool = True,
              table: str | None = None, retry_failed: bool = False, limit: int | None = None,
              only: dict | None = None):
    """Run (or finish) a sweep; return (rows, aggregate).

    With a results table (``table`` argument or the sweep file's ``"table"`` key, a CSV path
    relative to the repository root, meant to be committed), every finished run's row is
    written to it at once (atomically) and its exact N_agg(t) series to the ``"series"``
    folder; runs found in the table are skipped, so a study resumes across sessions from
    what is committed even when the run folders are gone.  ``limit``: run at most this
    many of the pending runs; ``only``: run only the jobs :func:`select` keeps."""
    from tqdm import tqdm

    jobs = validate(spec)
    deck = str(_resolve(spec["deck"]).resolve())
    out = _resolve(spec["out"])
    out.mkdir(parents=True, exist_ok=True)
    table = table or spec.get("table")
    series_dir = _resolve(spec["series"]) if spec.get("series") else None
    forces_dir = _resolve(spec["forces"]) if spec.get("forces") else None
    done = read_table(_resolve(table)) if table else {}
    todo = select(pending(jobs, done, retry_failed) if table else jobs, spec, only)
    if limit is not None:
        todo = todo[:max(0, limit)]
    rows = {}
    order = {j["name"]: k for k, j in enumerate(jobs)}

    def finished(row):
        series, fn = row.pop("_series", None), row.pop("_fn", None)
        rows[row["name"]] = row
        if table:
            if series is not None and series_dir is not None:
                _write_series(series_dir, row["name"], series)
            if fn is not None and forces_dir is not None:   # F_n/F_C of every final contact (Fig. 9)
                forces_dir.mkdir(parents=True, exist_ok=True)
                np.savetxt(forces_dir / f"{row['name']}.csv", np.sort(fn), fmt="%.6g", header="fn_over_fc",
                           comments="")
            path = _resolve(table)
            path.parent.mkdir(parents=True, exist_ok=True)
            # read-merge-write under a lock: another sweep writing the same table loses nothing
            with open(path.with_suffix(".lock"), "w") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)
                done.update(read_table(path))
                done[row["name"]] = row
                write_csv(path.with_suffix(".tmp"), sorted(done.values(), key=lambda r: order.get(r["name"], 1 << 30)))
                path.with_suffix(".tmp").replace(path)

    if scheduler:
        from dask.distributed import Client, LocalCluster, as_completed

        cluster = LocalCluster(n_workers=workers, threads_per_worker=1) if scheduler == "local" else None
        with Client(cluster if cluster else scheduler) as client:
            futures = client.map(run_one, [deck] * len(todo), [str(out)] * len(todo), todo, pure=False)
            for fut in tqdm(as_completed(futures), total=len(todo), desc="runs", disable=not progress):
                finished(fut.result())
        if cluster:
            cluster.close()
    else:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max(1, workers)) as ex:
            futures = [ex.submit(run_one, deck, str(out), j) for j in todo]
            for fut in tqdm(as_completed(futures), total=len(todo), desc="runs", disable=not progress):
                finished(fut.result())
    if table:   # the whole study so far: this session's runs and the table's earlier ones
        names = {j["name"] for j in jobs}
        all_rows = [r for n, r in done.items() if n in names]
    else:
        all_rows = [rows[j["name"]] for j in todo if j["name"] in rows]
    ok = [r for r in all_rows if r.get("status") != "failed"]
    agg = aggregate(ok)
    write_csv(out / "results.csv", all_rows)
    write_csv(out / "theta_fr.csv", agg)
    return ok, agg


def failed_runs(out) -> list[dict]:
    """Rows of ``results.csv`` whose run failed (status column), for reporting."""
    path = Path(out) / "results.csv"
    if not path.exists():
        return []
    with open(path) as fh:
        return [r for r in csv.DictReader(fh) if r.get("status") == "failed"]


def _label(case: str) -> str:
    """Legend label in the paper's words: 'Neutral', 'kappa_p = 10' for a case named kp10."""
    if case == "neutral":
        return "Neutral"
    return rf"$\kappa_p$ = {case[2:]}" if case.startswith("kp") and case[2:].replace(".", "").isdigit() else case


def _case_order(case: str):
    """Neutral first, then kp cases by kappa_p, then any other name."""
    if case == "neutral":
        return (0, 0.0, case)
    try:
        return (1, float(case[2:]), case) if case.startswith("kp") else (2, 0.0, case)
    except ValueError:
        return (2, 0.0, case)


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
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(paths[2], dpi=150)
    plt.close(fig)
    _errorbar_plot(agg, charged, "dU_over_U0", r"$\Delta U/(2\pi r_p^3\sigma_0^2/\varepsilon_0)$", paths[3],
                   zero=True, colors=colors)
    return paths


def plot_nagg(out: Path, vim: float, rot: int = 0, charge_seed: int = 1) -> Path | None:
    """Fig. 6: N_agg(t) of each case at one (v_im, impact point, charge realization)."""
    import json

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .postprocess import clusters

    out = Path(out)
    fig, ax = plt.subplots(figsize=(4.8, 3.5))
    found = False
    for run in sorted(out.glob("*__*"), key=lambda r: (_case_order(r.name.split("__")[0]), r.name)):
        if run.name.endswith(".partial") or not (run / "summary.json").exists():
            continue
        s = json.loads((run / "summary.json").read_text())
        v = s["variables"]
        if float(v.get("vim", -1)) != vim or int(float(v.get("rot", 0))) != rot or \
                (str(v.get("charged", "0")) != "0" and int(float(v.get("charge_seed", 1))) != charge_seed):
            continue
        h = np.array(clusters.run_history(run, s["natoms"]), dtype=float)
        ax.plot(h[:, 0] * s["dt_s"] * 1e3, h[:, 1], label=_label(run.name.split("__")[0]))
        found = True
    if not found:
        plt.close(fig)
        return None
    ax.set_xlabel("t [ms]")
    ax.set_ylabel("$N_{agg}$")
    ax.set_title(f"$v_{{im}}$ = {vim:g} m/s", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / f"fig6_nagg_v{vim:g}.png"
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path
