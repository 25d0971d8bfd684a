"""Parameter sweeps of a deck (library part of ``driver/sweep.py``; see its docstring).

Kept in the package so that ``dask.distributed`` workers can import the run function.

A sweep file is checked against :data:`SCHEMA` (:func:`load`, :func:`validate`) before
anything runs; every fault is one :class:`SweepError` line ``sweep file <path>: <key>:
<fault>; allowed: ...``.  Paths in a sweep file (``deck``, ``out``, ``table``, ``series``,
``forces``) are relative to the repository root (or absolute).

Run folders: a run is written into ``<out>/<name>.partial`` (created by
:func:`lammps_plugin.runner.run_deck`; beside it ``<name>.partial.claim``, written and locked
before the run, says the sweep made it) and renamed ``<out>/<name>`` once finished.  The sweep
removes only a ``.partial`` folder whose claim it finds, that no live process holds and that
holds nothing but a run's own files (:data:`RUN_FILES`); any other folder in its way is
refused, never deleted or overwritten.  A failed run's folder is kept as
``<name>.failed`` (``.failed2``, ...).  A finished folder whose run had other variables
than its job (the sweep file changed) is refused, or with ``rerun_changed`` kept and the run
redone into ``<name>.rerun2`` (``.rerun3``, ...).
"""
from __future__ import annotations

import difflib
import fcntl
import fnmatch
import itertools
import json
import math
import os
import shutil
import signal
import time
from pathlib import Path

import numpy as np

# the one reader and writer of results tables; read_table and write_csv are re-exported here
# because driver/study_report.py, benchmarks/ and postprocess/ import them from this module
from .results_table import read_table, write_csv  # noqa: F401

ROOT = Path(__file__).resolve().parents[1]


class SweepError(ValueError):
    """A sweep that cannot run as described: the message is the one line to show."""


class SweepInterrupted(Exception):
    """Ctrl-C (or SIGTERM) stopped the sweep; ``recorded`` runs of it are in its table or folders."""

    def __init__(self, recorded: int):
        super().__init__(f"interrupted; {recorded} run{'' if recorded == 1 else 's'} recorded")
        self.recorded = recorded


# ---------------------------------------------------------------------------------------------
# the sweep file

#: top-level keys of a sweep file: key -> (JSON type, what it holds); deck, out, cases, grid required
SCHEMA = {
    "deck": (str, "the deck, a path relative to the repository root or absolute"),
    "out": (str, "the folder of the run folders, relative to the repository root or absolute"),
    "cases": (dict, 'an object {case name: {variable: value}}, e.g. {"neutral": {"charged": 0}}'),
    "grid": (dict, 'an object {variable: [value, ...]}, e.g. {"vim": [0.1, 0.2]}'),
    "fixed": (dict, 'an object {variable: value}, e.g. {"seed": 1}'),
    "uncharged_axes": (list, 'a list of grid axes dropped for cases with charged = 0, e.g. ["charge_seed"]'),
    "order": (list, 'a list of grid axes or "case", e.g. ["charge_seed", "case"]'),
    "table": (str, "a results table (CSV) path, relative to the repository root or absolute"),
    "series": (str, "a folder for the N_agg(t) series, relative to the repository root or absolute"),
    "forces": (str, "a folder for the final F_n/F_C per run, relative to the repository root or absolute"),
}
REQUIRED = ("deck", "out", "cases", "grid")
_TYPE_WORD = {str: "a string", dict: "an object", list: "a list", bool: "a boolean", int: "a number",
              float: "a number", type(None): "null"}
#: characters a case name may not hold: '__' separates case and grid values in a run name,
#: '/' would nest folders, ',' and '=' could not be given to --only
_BAD_NAME = ("__", "/", "\\", ",", "=")


def _where(source) -> str:
    return f"sweep file {source}" if source is not None else "sweep description"


def _fault(source, key: str, fault: str, allowed: str) -> SweepError:
    return SweepError(f"{_where(source)}: {key}: {fault}; allowed: {allowed}")


def _word(v) -> str:
    return _TYPE_WORD.get(type(v), type(v).__name__)


def _show(v) -> str:
    """A value as the sweep file wrote it (JSON), shortened."""
    try:
        s = json.dumps(v, ensure_ascii=False)
    except (TypeError, ValueError):
        s = repr(v)
    return s if len(s) <= 60 else s[:57] + "..."


def load(path) -> dict:
    """Read a sweep file (UTF-8 JSON); every problem is one :class:`SweepError` line: missing,
    unreadable, a folder, not UTF-8, not JSON, or a key given twice in one object (JSON
    readers silently keep the last one)."""
    path = Path(path)
    try:
        if path.is_dir():
            raise SweepError(f"sweep file {path}: is a folder; allowed: a sweep file (JSON)")
        data = path.read_bytes()
    except OSError as exc:
        raise SweepError(f"sweep file {path}: {exc.strerror or exc}; allowed: a readable sweep file (JSON)") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SweepError(f"sweep file {path}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
                         "allowed: a JSON file in UTF-8") from None

    def pairs(items):
        out = {}
        for k, v in items:
            if k in out:
                raise SweepError(f"sweep file {path}: {k}: given twice in one object (JSON keeps only the last); "
                                 "allowed: each key once")
            out[k] = v
        return out

    try:
        spec = json.loads(text.lstrip("\ufeff"), object_pairs_hook=pairs)
    except json.JSONDecodeError as exc:
        raise SweepError(f"sweep file {path}: not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}; "
                         "allowed: a JSON object") from None
    if not isinstance(spec, dict):
        raise _fault(path, "(top level)", f"{_word(spec)}, not an object", "an object with deck, out, cases, grid")
    return spec


def _check_value(source, key: str, v) -> None:
    """One variable value: a finite number or a non-empty string (LAMMPS reads either as text)."""
    allowed = "a number or a non-empty string"
    if isinstance(v, bool) or v is None or isinstance(v, (list, dict)):
        raise _fault(source, key, f"{_show(v)} is {_word(v)}", allowed)
    if isinstance(v, float) and not math.isfinite(v):
        raise _fault(source, key, f"{v} is not a finite number", allowed)
    if isinstance(v, str) and not v.strip():
        raise _fault(source, key, "an empty string", allowed)


def check_schema(spec, source=None) -> None:
    """The shape of a sweep description (:data:`SCHEMA`): keys, types, names, values; raises
    :class:`SweepError`.  Variable names and value ranges are :func:`validate`'s."""
    from .runner import _same_value

    if not isinstance(spec, dict):
        raise _fault(source, "(top level)", f"{_word(spec)}, not an object", "an object with deck, out, cases, grid")
    for key in spec:
        if key not in SCHEMA:
            near = difflib.get_close_matches(key, SCHEMA, n=1)
            raise _fault(source, key, "not a key of a sweep file" + (f" (did you mean {near[0]!r}?)" if near else ""),
                         ", ".join(SCHEMA))
    for key in REQUIRED:
        if key not in spec:
            raise _fault(source, key, "missing (required: " + ", ".join(REQUIRED) + ")", SCHEMA[key][1])
    for key, (kind, what) in SCHEMA.items():
        if key in spec and not isinstance(spec[key], kind):
            raise _fault(source, key, f"{_show(spec[key])} is {_word(spec[key])}, not {_TYPE_WORD[kind]}", what)
        if kind is str and key in spec and not spec[key].strip():
            raise _fault(source, key, "an empty string", what)
    cases, grid, fixed = spec["cases"], spec["grid"], spec.get("fixed", {})
    if not cases:
        raise _fault(source, "cases", "no case", SCHEMA["cases"][1])
    for name, cvars in cases.items():
        bad = [s for s in _BAD_NAME if s in name]
        if not name.strip() or name.startswith(".") or bad:
            raise _fault(source, f"cases.{name}", "a case name " + (f"with {bad[0]!r} makes ambiguous or nested run "
                         "names (<case>__<grid values>)" if bad else "must be a non-empty folder name"),
                         "names without '__', '/', '\\', ',', '=' that do not start with '.'")
        if not isinstance(cvars, dict):
            raise _fault(source, f"cases.{name}", f"{_show(cvars)} is {_word(cvars)}, not an object",
                         '{variable: value}, e.g. {"charged": 1, "kappa_p": 10}')
        for k, v in cvars.items():
            _check_value(source, f"cases.{name}.{k}", v)
    for k, v in fixed.items():
        _check_value(source, f"fixed.{k}", v)
    for axis, values in grid.items():
        if not isinstance(values, list):
            raise _fault(source, f"grid.{axis}", f"{_show(values)} is {_word(values)}, not a list",
                         f"a list of values, e.g. [{_show(values)}]")
        if not values:
            raise _fault(source, f"grid.{axis}", "no values", "a list of at least one value")
        for k, v in enumerate(values):
            _check_value(source, f"grid.{axis}", v)
            if "/" in str(v) or "__" in str(v):
                raise _fault(source, f"grid.{axis}", f"{_show(v)} would put {'/' if '/' in str(v) else '__'} into a "
                             "run name", "values without '/' and '__' (a case per such value instead)")
            same = [w for w in values[:k] if _same_value(w, v)]
            if same:
                raise _fault(source, f"grid.{axis}", f"{_show(v)} is listed twice"
                             + (f" (as {_show(same[0])} and {_show(v)})" if _show(same[0]) != _show(v) else ""),
                             "distinct values")
    for key, allowed in (("uncharged_axes", list(grid)), ("order", ["case", *grid])):
        seen = []
        for a in spec.get(key, []):
            if not isinstance(a, str) or a not in allowed:
                raise _fault(source, key, f"{_show(a)} is not " + ("a grid axis" if key == "uncharged_axes" else
                             "a grid axis or \"case\""), ", ".join(allowed) if allowed else "(the grid has no axes)")
            if a in seen:
                raise _fault(source, key, f"{_show(a)} is listed twice", "each axis once")
            seen.append(a)
    # a variable both set (fixed, a case) and swept (an axis of that case's grid): the grid's
    # values would silently replace the set one in every run of the case
    for name, cvars in cases.items():
        axes = set(_axes(spec, cvars, {}))
        for k in cvars:
            if k in axes:
                raise _fault(source, f"cases.{name}.{k}", "also a grid axis, whose values would replace it",
                             "a variable set (fixed or a case) or swept (grid), not both")
        for k in fixed:
            if k in axes:
                raise _fault(source, f"fixed.{k}", f"also a grid axis (of case {name}), whose values would replace it",
                             "a variable set (fixed or a case) or swept (grid), not both")


def _axes(spec: dict, cvars: dict, defaults: dict) -> dict:
    """The grid axes of one case: all, less ``uncharged_axes`` when the case's ``charged`` (its
    own, else fixed's, else the deck's default) is 0."""
    from .runner import _same_value

    axes = dict(spec["grid"])
    charged = cvars.get("charged", spec.get("fixed", {}).get("charged", defaults.get("charged", 0)))
    if _same_value(charged, 0):
        for ax in spec.get("uncharged_axes", []):
            axes.pop(ax, None)
    return axes


def _deck_path(spec: dict) -> Path:
    return _resolve(spec["deck"])


def _deck_defaults(spec: dict) -> dict:
    """The deck's variables and defaults, or {} where the deck cannot be read."""
    from .runner import deck_variables

    try:
        return deck_variables(_deck_path(spec))
    except (OSError, ValueError, TypeError, KeyError):
        return {}


def expand(spec: dict, defaults: dict | None = None) -> list[dict]:
    """All runs of a sweep: ``[{"name", "case", "variables"}]`` in a deterministic order:
    case by case, the grid's axes in alphabetical order; with ``"order": [axis, ...]`` (axis
    names or "case") sorted by those axes first, by their position in the sweep file, so that a
    study cut short anywhere holds whole groups (e.g. ``["charge_seed"]``: every first charge
    realization before any second one).  ``defaults``: the deck's variables (read from the
    deck when not given), for a case that leaves ``charged`` at the deck's default."""
    for key in ("deck", "out", "cases", "grid"):
        if key not in spec:
            raise ValueError(f"sweep file: missing key {key!r} (needs deck, out, cases, grid)")
    if defaults is None:
        defaults = _deck_defaults(spec)
    jobs = []
    for case, cvars in spec["cases"].items():
        axes = _axes(spec, cvars, defaults)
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


#: variables the runner settles and records when a run does not give them (contact model,
#: radii, calibrated damping): not compared against the deck's defaults
RESOLVED = ("contact", "radii", "eta_pp", "eta_pw")


def _same(k: str, a, b) -> bool:
    from .runner import _same_value

    if _same_value(a, b):
        return True
    if k == "radii" and str(b) == "auto":          # auto is settled to rp or data by the runner
        return True
    return k == "data" and os.path.abspath(str(a)) == os.path.abspath(str(b))   # the runner records it absolute


def changed(wanted: dict, have: dict, defaults: dict, extra=()) -> tuple | None:
    """The first variable on which a recorded run (``have``: its variables, or a table row)
    differs from its job (``wanted``, the job's variables): ``(name, recorded value, what the
    sweep file says)``, or None.  Numbers compare as numbers (``1e-6`` = ``0.000001``); ``extra``:
    further names the run set (its overrides, or a row's variable columns), which the job must
    leave at the deck's default (``defaults``) when it does not set them.  Used for run folders
    and results-table rows alike."""
    for k, v in wanted.items():
        if have.get(k) in (None, ""):
            return k, "(not recorded)", f"says {v!r}"
        if not _same(k, have[k], v):
            return k, have[k], f"says {v!r}"
    for k in extra:
        if k in wanted or k in RESOLVED or k in ("inputs", "resume") or have.get(k) in (None, ""):
            continue
        if k not in defaults:
            return k, have[k], f"does not set {k} and the deck has no such variable"
        if not _same(k, have[k], defaults[k]):
            return k, have[k], f"does not set {k} (the deck's default is {defaults[k]})"
    return None


def pending(jobs: list[dict], table: dict, retry_failed: bool = False, defaults: dict | None = None,
            source=None) -> list[dict]:
    """The jobs the table does not hold yet (a failed row counts as done unless
    ``retry_failed``).  A row whose variables differ from its job's (:func:`changed`; with
    ``defaults``, the deck's variables, also a variable column the job does not set but the
    row holds at another value than the default) is an error: the table belongs to another
    sweep description."""
    todo = []
    for j in jobs:
        row = table.get(j["name"])
        if row is None or (retry_failed and row.get("status") == "failed"):
            todo.append(j)
            continue
        diff = changed(j["variables"], row, defaults or {}, [k for k in row if k in (defaults or {})])
        if diff:
            k, old, says = diff
            raise SweepError(f"results table{' ' + str(source) if source else ''}: run {j['name']} was run with "
                             f"{k} = {old}, the sweep file {says}; use another table or remove that row")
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
