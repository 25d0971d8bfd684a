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
from types import SimpleNamespace

import numpy as np

# the one reader and writer of results tables; read_table and write_csv are re-exported here
# only because driver/study_report.py (read_table) and benchmarks/two_sphere_energy.py
# (write_csv) still import them from this module
from .results_table import read_table, write_csv  # noqa: F401

ROOT = Path(__file__).resolve().parents[1]


class SweepError(ValueError):
    """A sweep that cannot run as described: the message is the one line to show."""


class SweepCrashed(SweepError):
    """A worker process died (a crash in LAMMPS, out of memory): the sweep stopped, its finished runs recorded."""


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

    class _Obj(dict):
        twice = ()

    def pairs(items):
        out = _Obj()
        for k, v in items:
            if k in out and k not in out.twice:
                out.twice = (*out.twice, k)
            out[k] = v
        return out

    def twice(obj, key=""):   # the first key given twice in one object, as a dotted path
        if isinstance(obj, _Obj):
            if obj.twice:
                return (key + "." if key else "") + obj.twice[0]
            for k, v in obj.items():
                found = twice(v, (key + "." if key else "") + k)
                if found:
                    return found
        elif isinstance(obj, list):
            for v in obj:
                found = twice(v, key)
                if found:
                    return found
        return None

    try:
        spec = json.loads(text.lstrip("\ufeff"), object_pairs_hook=pairs)
    except json.JSONDecodeError as exc:
        raise SweepError(f"sweep file {path}: not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}; "
                         "allowed: a JSON object") from None
    dup = twice(spec)
    if dup:
        raise SweepError(f"sweep file {path}: {dup}: given twice in one object (JSON keeps only the last); "
                         "allowed: each key once")
    if not isinstance(spec, dict):
        raise _fault(path, "(top level)", f"{_word(spec)}, not an object", "an object with deck, out, cases, grid")
    return spec


def _check_value(source, key: str, v) -> None:
    """One variable value: a finite number or a non-empty string (LAMMPS reads either as text)."""
    allowed = "a number or a non-empty string"
    if isinstance(v, bool) or v is None or isinstance(v, (list, dict)):
        raise _fault(source, key, f"{_show(v)} is {_word(v)}", allowed)
    if isinstance(v, float) and not math.isfinite(v):
        raise _fault(source, key, f"{_show(v)} is not a finite number", allowed)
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
            raise SweepError(f"--only: {axis!r} is not an axis of the sweep; allowed: case, "
                             + ", ".join(sorted(spec["grid"])))
        bad = [v for v in values if not any(_same_value(v, x) for x in listed)]
        if bad:
            raise SweepError(f"--only: {axis} = {bad[0]} is not in the sweep; allowed: "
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


# ---------------------------------------------------------------------------------------------
# run folders: what the sweep made, and nothing else, it may remove

#: the files a run writes into its folder (lammps_plugin.runner, the decks' dumps): a ``.partial``
#: folder holding anything else holds something of the user's and is never removed
RUN_FILES = ("log*.lammps", "log.cite", "*.dump", "summary.json", "summary.json.tmp", "FAILED", "run.lock",
             "checkpoint.json", "checkpoint.json.tmp", "checkpoint*.restart", "bem_state*.npz")


def _partial(folder: Path) -> Path:
    return folder.with_name(folder.name + ".partial")


def _claim(folder: Path) -> Path:
    """The sweep's claim on ``<folder>.partial``: written (and locked while the run lives)
    before run_deck creates the folder."""
    return folder.with_name(folder.name + ".partial.claim")


def _claim_holder(claim: Path) -> str | None:
    """Who holds the lock on a claim (a live run), or None."""
    try:
        fh = open(claim, "r")
    except OSError:
        return None
    with fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            try:
                who = json.loads(fh.read() or "{}").get("pid")
            except ValueError:
                who = None
            return f"process {who}" if who else "another process"
        fcntl.flock(fh, fcntl.LOCK_UN)
    return None


def _partial_fault(folder: Path, holding_claim: bool = False) -> str | None:
    """Why ``<folder>.partial`` (a run cut short) may not be removed to redo the run, or None:
    it must carry the sweep's claim, no live process may hold that claim, and it may hold only
    a run's own files (:data:`RUN_FILES`)."""
    part, claim = _partial(folder), _claim(folder)
    if not part.exists() and not part.is_symlink():
        return None
    if part.is_symlink() or not part.is_dir():
        return f"run folder {part} is not a folder the sweep made; move it away (the sweep removes only what it made)"
    if not claim.exists():
        return (f"run folder {part} exists but carries no claim of this sweep ({claim.name}): not made by it; "
                "move it away (the sweep removes only what it made)")
    who = None if holding_claim else _claim_holder(claim)
    if who:
        return f"run folder {part} is being written by {who} (another sweep); wait for it to end or give this sweep another out"
    foreign = sorted(p.name for p in part.iterdir()
                     if p.is_symlink() or not p.is_file() or not any(fnmatch.fnmatch(p.name, f) for f in RUN_FILES))
    if foreign:
        shown = ", ".join(foreign[:3]) + (f", ... ({len(foreign)})" if len(foreign) > 3 else "")
        return (f"run folder {part} holds {shown}, which a run does not write; move it away or remove those "
                "(the sweep removes only what it made)")
    return None


def _folder_fault(folder: Path, job: dict, defaults: dict, deck: Path) -> tuple[str, str] | None:
    """None if ``folder`` holds this job's finished run; else ("foreign", why) for a folder
    that is not a finished run, or ("changed", why) for a run with other variables."""
    if folder.is_symlink() or not folder.is_dir():
        return "foreign", f"run folder {folder} is not a folder; move it away (the sweep never overwrites it)"
    s = folder / "summary.json"
    try:
        summary = json.loads(s.read_text())
        status = summary.get("status", "?")
    except FileNotFoundError:
        return "foreign", (f"run folder {folder} exists but holds no summary.json: not a finished run of this sweep; "
                           "move it away or give the sweep another out (the sweep never removes what it did not make)")
    except (OSError, ValueError, AttributeError):
        return "foreign", f"run folder {folder}: its summary.json cannot be read; move the folder away"
    if status != "ok":
        return "foreign", (f"run folder {folder} holds a run whose status is {status!r}, not a finished run of this "
                           "sweep; move it away")
    ran = Path(str(summary.get("deck", ""))).name
    if ran != deck.name:
        return "changed", (f"run folder {folder}: run {job['name']} was run with deck {ran}, the sweep file says "
                           f"{deck.name}")
    diff = changed(job["variables"], summary.get("variables", {}), defaults, summary.get("overrides", {}))
    if diff:
        k, old, says = diff
        return "changed", f"run folder {folder}: run {job['name']} was run with {k} = {old}, the sweep file {says}"
    return None


def locate(out, job: dict, defaults: dict, deck, rerun_changed: bool = False) -> tuple[str, Path]:
    """Where a job's run is: ``("done", folder)`` for its finished run (``<out>/<name>``, or a
    rerun ``<name>.rerun<k>``), else ``("new", folder)`` for the folder to run it into.
    Refused (:class:`SweepError`): a folder in the way that is not a finished run of the sweep,
    a finished run with other variables (unless ``rerun_changed``: a new ``.rerun<k>`` folder,
    the old one kept), or a ``.partial`` folder the sweep may not remove (:func:`_partial_fault`)."""
    out, deck = Path(out), Path(deck)
    first, k = None, 1
    while True:
        folder = out / (job["name"] if k == 1 else f"{job['name']}.rerun{k}")
        if not folder.exists() and not folder.is_symlink():
            break
        fault = _folder_fault(folder, job, defaults, deck)
        if fault is None:
            return "done", folder
        kind, why = fault
        if kind == "foreign":
            raise SweepError(why)
        first = first or why
        k += 1
    if first and not rerun_changed:
        raise SweepError(f"{first}; pass --rerun-changed to run it again into a new folder (that one is kept), "
                         "or give the sweep another out")
    why = _partial_fault(folder)
    if why:
        raise SweepError(why)
    return "new", folder


def _free(path: Path) -> Path:
    """``path``, or ``path2``, ``path3``, ... : the first that does not exist."""
    k = 1
    while True:
        p = path if k == 1 else path.with_name(f"{path.name}{k}")
        if not p.exists() and not p.is_symlink():
            return p
        k += 1


def _keep_failed(folder: Path, left) -> Path | None:
    """Move what a failed run left (its ``.partial`` folder, or the ``.partial.failed`` one of
    an older runner) to ``<folder>.failed`` (``.failed2``, ...: none replaced); return where it is."""
    for src in [Path(left)] if left else [_partial(folder), folder.with_name(folder.name + ".partial.failed")]:
        if src.is_dir() and src.parent == folder.parent and src.name.startswith(folder.name + ".partial"):
            dst = _free(folder.with_name(folder.name + ".failed"))
            try:
                os.rename(src, dst)
                return dst
            except OSError:
                return src
    return None


def _run_into(deck: Path, job: dict, folder: Path) -> dict | None:
    """Run a job into ``<folder>.partial`` under the sweep's claim and rename it ``folder``; a
    failed run's row (its folder kept as ``<folder>.failed``), or None when it finished."""
    from .runner import run_deck

    part, claim = _partial(folder), _claim(folder)
    if (part.exists() or part.is_symlink()) and not claim.exists():   # before a claim is written: never ours
        raise SweepError(_partial_fault(folder) or f"run folder {part} exists; move it away")
    fh = open(claim, "a+")
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise SweepError(f"run folder {part} is being written by another process (another sweep); wait for it "
                             "to end or give this sweep another out") from None
        why = _partial_fault(folder, holding_claim=True)
        if why:
            raise SweepError(why)
        fh.seek(0)
        fh.truncate()
        fh.write(json.dumps({"made_by": "lammps_plugin.sweep", "run": job["name"], "pid": os.getpid(),
                             "started": time.strftime("%Y-%m-%dT%H:%M:%S")}))
        fh.flush()
        if part.exists():          # a run cut short (killed, interrupted): the sweep's own, redone
            shutil.rmtree(part)
        legacy = folder.with_name(folder.name + ".partial.failed")
        if legacy.is_dir():        # an older runner replaced this name on every failure: keep it
            os.rename(legacy, _free(folder.with_name(folder.name + ".failed")))
        try:
            run_deck(deck, job["variables"], part, progress=False, checkpoint_every=0)
        except Exception as exc:
            if type(exc).__name__ == "RunInterrupted":     # Ctrl-C / SIGTERM: not a failure, not recorded
                raise
            where = _keep_failed(folder, getattr(exc, "run_dir", part))
            if not part.exists():
                claim.unlink(missing_ok=True)
            return {"case": job["case"], "name": job["name"], "status": "failed",
                    "error": f"{type(exc).__name__}: {exc}", **job["variables"], "run": str(where or "")}
        if folder.exists() or folder.is_symlink():
            raise SweepError(f"run folder {folder} appeared while its run was written to {part.name}; "
                             f"the finished run stays in {part.name}")
        os.rename(part, folder)
        claim.unlink(missing_ok=True)
        return None
    finally:
        fh.close()


def run_one(deck: str, out: str, job: dict, rerun_changed: bool = False) -> dict:
    """Run one job unless finished; return its row of results (used locally and on Dask):
    the job's variables, the statistics of :class:`ImpactStats`, cost, and under the key
    ``"_series"`` the exact N_agg(t) series (:meth:`ImpactStats.series`).  Where the run goes
    and what is refused: :func:`locate`; a failed run's row has ``status`` failed, the
    ``error`` and, under ``run``, its folder (empty when bad input stopped it before one)."""
    from .postprocess import impact_stats
    from .runner import deck_variables

    state, final = locate(out, job, deck_variables(Path(deck)), deck, rerun_changed)
    if state == "new":
        failed = _run_into(Path(deck), job, final)
        if failed:
            return failed
    st = impact_stats.ImpactStats.from_run(final).run()
    row = {"case": job["case"], "name": job["name"], "status": "ok", **job["variables"], **st.row()}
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


def validate(spec: dict, source=None) -> list[dict]:
    """Check a sweep description before anything runs; return its jobs (:func:`expand`).

    Raises :class:`SweepError` with one line ``sweep file <source>: <key>: <fault>; allowed:
    ...``: the shape (:func:`check_schema`: unknown or missing keys, wrong types, duplicate
    grid values, a variable both set and swept, a case name that makes ambiguous run names),
    a deck that does not exist, a variable the deck does not accept (a typo), or a value out
    of its allowed range (:mod:`lammps_plugin.deck_ranges`), each named where the file sets it
    (``fixed.<name>``, ``cases.<case>.<name>``, ``grid.<name>``)."""
    from .deck_ranges import problem
    from .runner import deck_variables

    check_schema(spec, source)
    deck = _deck_path(spec)
    if not deck.is_file():
        raise _fault(source, "deck", f"{spec['deck']} " + ("is a folder" if deck.is_dir() else "does not exist")
                     + f" ({deck})", "a deck file, relative to the repository root or absolute")
    for key in ("out", "series", "forces"):
        if key in spec and _resolve(spec[key]).exists() and not _resolve(spec[key]).is_dir():
            raise _fault(source, key, f"{spec[key]} is a file" + ("" if Path(spec[key]).is_absolute() else
                                                                  f" ({_resolve(spec[key])})"),
                         "a folder, relative to the repository root or absolute")
    try:
        accepted = deck_variables(deck)
    except (OSError, ValueError) as exc:
        raise _fault(source, "deck", f"{spec['deck']} cannot be read ({exc})", "a LAMMPS deck") from None
    settable = sorted(set(accepted) - {"inputs", "resume"})
    where = [(f"fixed.{k}", k, v) for k, v in spec.get("fixed", {}).items()]
    where += [(f"cases.{c}.{k}", k, v) for c, cv in spec["cases"].items() for k, v in cv.items()]
    where += [(f"grid.{k}", k, v) for k, vals in spec["grid"].items() for v in vals]
    for key, name, raw in where:
        if name in ("inputs", "resume"):
            raise _fault(source, key, f"{name} is set by the driver, not by a sweep", ", ".join(settable))
        if name not in accepted:
            near = difflib.get_close_matches(name, settable, n=1)
            raise _fault(source, key, f"not a variable of deck {deck.name}"
                         + (f" (did you mean {near[0]!r}?)" if near else ""), ", ".join(settable))
        msg = problem(name, raw)
        if msg:   # "<name>: <fault>; allowed: <range>", named here where the file sets it
            fault, _, allowed = (msg[len(name) + 2:] if msg.startswith(name + ": ") else msg).partition("; allowed: ")
            raise _fault(source, key, fault, allowed or "see lammps_plugin/deck_ranges.py")
    jobs = expand(spec, accepted)
    seen = {}
    for j in jobs:
        if j["name"] in seen:
            raise _fault(source, "grid", f"runs {seen[j['name']]} and {j['variables']} would share the run name "
                         f"{j['name']}", "grid values whose names differ")
        seen[j["name"]] = j["variables"]
    return jobs


def _write_series(folder: Path, name: str, series: dict) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    a = np.column_stack([series["t_s"], series["n_agg"], series["n_id"], series["n_op"]])
    np.savetxt(folder / f"{name}.csv", a, fmt=["%.9g", "%d", "%d", "%d"], delimiter=",",
               header="t_s,n_agg,n_id,n_op", comments="")


def _resolve(path) -> Path:
    """A path of a sweep file (deck, out, table, series, forces): relative to the repository root."""
    return Path(path) if Path(path).is_absolute() else ROOT / path


def read_results_table(path) -> dict:
    """:func:`read_table`, refusing in one line what is not a results table of a sweep (the
    sweep would overwrite it): a folder, not UTF-8, no ``name`` column."""
    import csv

    path = Path(path)
    allowed = "a results table (CSV with a name column) written by a sweep, or a new file"
    if path.exists() and not path.is_file():
        raise SweepError(f"results table {path}: is a folder, not a file; allowed: {allowed}")
    try:
        return read_table(path)
    except UnicodeDecodeError:
        raise SweepError(f"results table {path}: not UTF-8 text; allowed: {allowed}") from None
    except (KeyError, csv.Error):
        raise SweepError(f"results table {path}: not a results table (no name column); allowed: {allowed}") from None
    except OSError as exc:
        raise SweepError(f"results table {path}: {exc.strerror or exc}; allowed: {allowed}") from None


def _check_writable_folder(path: Path, what: str) -> None:
    parent = path.parent
    if not parent.is_dir():
        raise SweepError(f"{what} {path}: its folder {parent} " + ("is a file" if parent.exists() else "does not exist")
                         + "; allowed: a file in an existing folder (create the folder first: a mistyped one would "
                         "start the study afresh)")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise SweepError(f"{what} {path}: its folder {parent} is not writable; allowed: a file in a writable folder")


#: what the sweep writes into ``out`` besides run folders, with the first column of each:
#: an existing file of that name with another header is not the sweep's and is refused
_OUT_TABLES = {"results.csv": "case", "theta_fr.csv": "vim"}


class Plan(SimpleNamespace):
    """What a sweep would do now (:func:`prepare`): ``jobs`` (all), ``left`` (not in the
    table), ``todo`` (to run, after ``only`` and ``limit``), ``where`` ({name: (state,
    folder)} for ``todo``: "done" or "new", :func:`locate`), ``table`` (Path or None),
    ``recorded`` (the jobs the table holds, or whose finished folders exist), ``deck``,
    ``out``, ``defaults`` (the deck's variables)."""


def prepare(spec: dict, source=None, table=None, retry_failed: bool = False, only: dict | None = None,
            limit: int | None = None, rerun_changed: bool = False) -> Plan:
    """Check everything a sweep needs before anything runs (:func:`validate`, the results
    table, ``only``, the run folders and ``out``'s tables) and say what it would run; every
    refusal is one :class:`SweepError` line.  ``table``: a path relative to the repository
    root unless absolute (driver/sweep.py passes ``--table`` made absolute from the working
    directory); default: the sweep file's ``"table"`` key."""
    from .runner import deck_variables

    jobs = validate(spec, source)
    deck = _deck_path(spec).resolve()
    defaults = deck_variables(deck)
    out = _resolve(spec["out"])
    table = table or spec.get("table")
    tpath = _resolve(table) if table else None
    if tpath is not None:
        _check_writable_folder(tpath, "results table")
        done = read_results_table(tpath)
        left = pending(jobs, done, retry_failed, defaults, tpath)
    else:
        done, left = {}, jobs
    todo = select(left, spec, only)
    if limit is not None:
        if limit < 0:
            raise SweepError(f"--limit: {limit}; allowed: >= 0")
        todo = todo[:limit]
    for name, first in _OUT_TABLES.items():
        f = out / name
        if f.exists() or f.is_symlink():
            try:
                with open(f, encoding="utf-8", newline="") as fh:
                    head = fh.readline().strip()
            except (OSError, UnicodeDecodeError):
                head = "?"
            if f.is_symlink() or not f.is_file() or (head and not head.startswith(first + ",")):
                raise SweepError(f"out: {f} is not a table this sweep wrote (the sweep rewrites it); move it away "
                                 "or give the sweep another out")
    where = {j["name"]: locate(out, j, defaults, deck, rerun_changed) for j in todo}
    names = {j["name"] for j in jobs}
    recorded = len(names & set(done)) if tpath is not None else sum(1 for s, _ in where.values() if s == "done")
    return Plan(jobs=jobs, left=left, todo=todo, where=where, table=tpath, recorded=recorded, deck=deck, out=out,
                defaults=defaults)


def _ignore_sigint():
    """Pool workers leave Ctrl-C to the sweep (which stops them), so that none prints a traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop_pool(ex) -> None:
    """Cancel what has not started and stop the workers (SIGTERM, then SIGKILL after 3 s):
    the runs in flight are discarded (they were in ``.partial`` folders)."""
    procs = list((getattr(ex, "_processes", None) or {}).values())
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    deadline = time.monotonic() + 3.0
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
    for p in procs:
        if p.is_alive():
            p.kill()
            p.join(1.0)


class _Deferred:
    """SIGINT and SIGTERM held back while a row is written (a table is never half updated)."""

    SIGNALS = {signal.SIGINT, signal.SIGTERM}

    def __enter__(self):
        signal.pthread_sigmask(signal.SIG_BLOCK, self.SIGNALS)

    def __exit__(self, *exc):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, self.SIGNALS)
        return False


def run_sweep(spec: dict, workers: int = 2, scheduler: str | None = None, progress: bool = True,
              table: str | None = None, retry_failed: bool = False, limit: int | None = None,
              only: dict | None = None, rerun_changed: bool = False, source=None):
    """Run (or finish) a sweep; return (rows, aggregate).

    With a results table (``table`` argument or the sweep file's ``"table"`` key, a CSV path
    relative to the repository root, meant to be committed, in an existing folder), every
    finished run's row is written to it at once (atomically) and its exact N_agg(t) series to
    the ``"series"`` folder; runs found in the table are skipped, so a study resumes across
    sessions from what is committed even when the run folders are gone.  ``limit``: run at
    most this many of the pending runs; ``only``: run only the jobs :func:`select` keeps;
    ``rerun_changed``: a finished run folder with other variables than its job is kept and the
    run redone into a new folder (else refused, :func:`locate`).  Everything is checked first
    (:func:`prepare`, :class:`SweepError`).  Ctrl-C or SIGTERM stops the workers within a few
    seconds and raises :class:`SweepInterrupted`: the finished runs stay recorded, the runs in
    flight are discarded."""
    from tqdm import tqdm

    plan = prepare(spec, source, table, retry_failed, only, limit, rerun_changed)
    jobs, todo, out, path = plan.jobs, plan.todo, plan.out, plan.table
    deck = str(plan.deck)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SweepError(f"out: cannot create {out}: {exc.strerror}") from None
    series_dir = _resolve(spec["series"]) if spec.get("series") else None
    forces_dir = _resolve(spec["forces"]) if spec.get("forces") else None
    done = read_results_table(path) if path is not None else {}
    rows = {}
    order = {j["name"]: k for k, j in enumerate(jobs)}
    names = {j["name"] for j in jobs}
    recorded = lambda: (len(names & set(done)) if path is not None  # noqa: E731
                        else plan.recorded + sum(1 for n in rows if plan.where.get(n, ("",))[0] != "done"))

    def finished(row):
        series, fn = row.pop("_series", None), row.pop("_fn", None)
        with _Deferred():
            rows[row["name"]] = row
            if path is None:
                return
            if series is not None and series_dir is not None:
                _write_series(series_dir, row["name"], series)
            if fn is not None and forces_dir is not None:   # F_n/F_C of every final contact (Fig. 9)
                forces_dir.mkdir(parents=True, exist_ok=True)
                np.savetxt(forces_dir / f"{row['name']}.csv", np.sort(fn), fmt="%.6g", header="fn_over_fc",
                           comments="")
            # read-merge-write under a lock: another sweep writing the same table loses nothing
            with open(path.with_suffix(".lock"), "a") as lock:   # the lock's name as older sweeps take it
                fcntl.flock(lock, fcntl.LOCK_EX)
                done.update(read_results_table(path))
                done[row["name"]] = row
                write_csv(path, sorted(done.values(), key=lambda r: order.get(r["name"], 1 << 30)))

    def failed_row(job, exc):
        """A run whose worker raised (analysis of a finished run, or a folder refused late)."""
        folder = plan.where.get(job["name"], (None, None))[1]
        return {"case": job["case"], "name": job["name"], "status": "failed", "error": f"{type(exc).__name__}: {exc}",
                **job["variables"], "run": str(folder) if folder is not None and folder.exists() else ""}

    skipped = []
    old_term = None
    if signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None):   # SIGTERM stops a sweep as Ctrl-C does
        def _term(signum, frame):
            raise KeyboardInterrupt
        try:
            old_term = signal.signal(signal.SIGTERM, _term)
        except ValueError:   # not the main thread
            old_term = None
    try:
        if scheduler and todo:
            _run_dask(scheduler, workers, deck, out, todo, rerun_changed, progress, finished, failed_row, recorded,
                      skipped)
        elif todo:
            from concurrent.futures import ProcessPoolExecutor, as_completed
            from concurrent.futures.process import BrokenProcessPool

            ex = ProcessPoolExecutor(max(1, workers), initializer=_ignore_sigint)
            try:
                futures = {ex.submit(run_one, deck, str(out), j, rerun_changed): j for j in todo}
                for fut in tqdm(as_completed(futures), total=len(todo), desc="runs", disable=not progress):
                    try:
                        row = fut.result()
                    except BrokenProcessPool:
                        busy = [j["name"] for j in todo if j["name"] not in rows and plan.where[j["name"]][0] == "new"
                                and _claim(plan.where[j["name"]][1]).exists()]   # a dead run leaves its claim
                        _stop_pool(ex)
                        raise SweepCrashed("a worker process died abruptly (a crash or out of memory) while running "
                                         + (", ".join(busy) or "a run") + f"; {recorded()} runs recorded; rerun the "
                                         "same command to continue (with --workers 1 to see which run)") from None
                    except SweepError as exc:   # a folder in the way found late (another sweep): not run
                        skipped.append(str(exc))
                        continue
                    except Exception as exc:
                        if type(exc).__name__ == "RunInterrupted":
                            raise KeyboardInterrupt from None
                        row = failed_row(futures[fut], exc)
                    finished(row)
                ex.shutdown(wait=True)
            except KeyboardInterrupt:
                _stop_pool(ex)
                raise SweepInterrupted(recorded()) from None
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
    if path is not None:   # the whole study so far: this session's runs and the table's earlier ones
        all_rows = [r for n, r in done.items() if n in names]
    else:
        all_rows = [rows[j["name"]] for j in todo if j["name"] in rows]
    ok = [r for r in all_rows if r.get("status") != "failed"]
    agg = aggregate(ok)
    write_csv(out / "results.csv", all_rows)
    write_csv(out / "theta_fr.csv", agg)
    if skipped:
        raise SweepError(skipped[0] + (f" ({len(skipped) - 1} more runs not run for the same kind of reason)"
                                       if len(skipped) > 1 else ""))
    return ok, agg


def _run_dask(scheduler, workers, deck, out, todo, rerun_changed, progress, finished, failed_row, recorded, skipped):
    """The runs on a ``dask.distributed`` cluster (``local``: a LocalCluster of ``workers``)."""
    from dask.distributed import Client, LocalCluster, as_completed
    from tqdm import tqdm

    cluster = None
    try:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1) if scheduler == "local" else None
        client = Client(cluster if cluster else scheduler, timeout=20)
    except (OSError, ValueError, TimeoutError) as exc:
        if cluster is not None:
            cluster.close()
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise SweepError(f"--scheduler: cannot connect to {scheduler} ({first}); allowed: local, or the address "
                         "of a running dask scheduler (tcp://HOST:PORT)") from None
    futures = {}
    try:
        n = len(todo)
        fl = client.map(run_one, [deck] * n, [str(out)] * n, todo, [rerun_changed] * n, pure=False)
        futures = dict(zip(fl, todo))
        for fut in tqdm(as_completed(fl), total=n, desc="runs", disable=not progress):
            try:
                row = fut.result()
            except SweepError as exc:
                skipped.append(str(exc))
                continue
            except Exception as exc:
                if type(exc).__name__ == "RunInterrupted":
                    raise KeyboardInterrupt from None
                row = failed_row(futures[fut], exc)
            finished(row)
    except KeyboardInterrupt:
        client.cancel(list(futures))
        raise SweepInterrupted(recorded()) from None
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def failed_runs(out) -> list[dict]:
    """Rows of ``results.csv`` whose run failed (status column), for reporting."""
    from .results_table import read_rows

    return [r for r in read_rows(Path(out) / "results.csv") if r.get("status") == "failed"]


def _case_order(case: str):
    """Neutral first, then kp cases by kappa_p, then any other name."""
    if case == "neutral":
        return (0, 0.0, case)
    try:
        return (1, float(case[2:]), case) if case.startswith("kp") else (2, 0.0, case)
    except ValueError:
        return (2, 0.0, case)


def __getattr__(name):
    """The plots moved to :mod:`lammps_plugin.postprocess.sweep_plots`; ``plot`` is still
    imported from here by driver/study_report.py."""
    if name in ("plot", "plot_nagg", "_label", "_errorbar_plot"):
        from .postprocess import sweep_plots

        return getattr(sweep_plots, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
