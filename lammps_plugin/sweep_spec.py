"""The description of a sweep: reading a sweep file, checking it and expanding it into its runs.

A sweep file is checked against :data:`SCHEMA` (:func:`load`, :func:`check_schema`,
:func:`validate`) before anything runs; every fault is one :class:`SweepError` line ``sweep
file <path>: <key>: <fault>; allowed: ...``.  Paths in a sweep file (``deck``, ``out``,
``table``, ``series``, ``forces``) are relative to the repository root (or absolute).  Its runs
are :func:`expand`'s, a part of them :func:`select`'s; a recorded run is compared with its job
by :func:`changed` (run folders and results-table rows alike, :func:`pending`).

Running a sweep is :mod:`lammps_plugin.sweep`, which re-exports these names.
"""
from __future__ import annotations

import difflib
import itertools
import json
import math
import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


class SweepError(ValueError):
    """A sweep that cannot run as described: the message is the one line to show."""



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


def _resolve(path) -> Path:
    """A path of a sweep file (deck, out, table, series, forces): relative to the repository root."""
    return Path(path) if Path(path).is_absolute() else ROOT / path
