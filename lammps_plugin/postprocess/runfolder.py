"""Run folders and their text dumps, checked before anything reads them.

Every reader of this package (ImpactStats, clusters, contact_force_pdf, snapshots) opens a run
folder through :func:`load_run`, which refuses, with one :class:`AnalysisError` naming the file
and the fault, what would otherwise be read wrongly or end in a traceback:

* a folder that is missing, empty, or not a run folder of ``driver/run.py``;
* a run still running (its ``run.lock`` held), killed (no ``summary.json``) or interrupted
  (status 'interrupted'): an unfinished run is refused, not analysed in part — its readings at
  fixed times, its final state and Theta_fr would be those of wherever it stopped,
  indistinguishable in a results table from a finished run's;
* a ``summary.json`` that is not JSON, lacks what the analyses need, or says the run failed;
* a text dump (``atoms.dump``, ``contacts.dump``) that is cut off (a last frame or last line
  written half way), whose frame holds more or fewer rows than its ``NUMBER OF ATOMS`` /
  ``NUMBER OF ENTRIES``, a row with missing or extra columns, a value that is not a finite
  number, steps that do not increase, columns or atoms that change between frames, duplicate ids;
* dumps that do not pair up (atoms.dump and contacts.dump must hold the same steps), and a
  summary whose atom count is not the dumps'.

Atom ids need not be 1..N (a data file numbered 101..150, or with gaps): the atoms are those of
atoms.dump's first frame, and atom index k is the k-th smallest id (MDAnalysis's order);
:func:`index_of` maps ids to indices.

:func:`scan_dump` is one fast pass over a dump (a few C-level byte operations per frame: ~1.5 s
for the 68 MB atoms.dump of a whole 0.085 s run of 8,500 frames, ~5 % of the time MDAnalysis
takes to read it); it keeps each frame's byte span, so :meth:`DumpScan.rows` reads any frame
without another scan.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: what to do with a folder that is not a run folder
RUN_HINT = "give a run folder written by driver/run.py (it holds summary.json, atoms.dump, contacts.dump)"
#: the characters a numeric dump row may hold (anything else, e.g. 'nan', 'inf', is refused)
_NUMERIC = b"0123456789.eE+- \t\r\n"


class AnalysisError(ValueError):
    """A bad input of an analysis, said in one line: ``<where>: <fault>; <what to do>``."""

    def __init__(self, where, fault: str, hint: str):
        self.where, self.fault, self.hint = str(where), fault, hint
        super().__init__(f"{where}: {fault}; {hint}")


def ids_text(ids: np.ndarray) -> str:
    """'ids 1..50', or 'ids 101..150', or 'ids 1..60 with gaps' for a compact message."""
    ids = np.asarray(ids)
    if ids.size == 0:
        return "no ids"
    lo, hi = int(ids.min()), int(ids.max())
    gaps = "" if hi - lo + 1 == ids.size else " with gaps"
    return f"ids {lo}..{hi}{gaps}"


def index_of(ids: np.ndarray, wanted: np.ndarray, where="", what="names atom") -> np.ndarray:
    """Indices into the sorted id array ``ids`` of the atom ids ``wanted`` (any shape); an id
    that is not among ``ids`` is an AnalysisError at ``where``."""
    wanted = np.asarray(wanted, dtype=np.int64)
    k = np.searchsorted(ids, wanted)
    k = np.clip(k, 0, max(len(ids) - 1, 0))
    bad = (ids[k] != wanted) if len(ids) else np.ones(wanted.shape, dtype=bool)
    if np.any(bad):
        x = int(wanted[bad].flat[0])
        raise AnalysisError(where, f"{what} {x}, which atoms.dump does not hold ({ids_text(ids)})",
                            "the dumps belong to different runs: put the run's own atoms.dump and contacts.dump "
                            "together")
    return k


@dataclass
class DumpScan:
    """What one pass over a LAMMPS text dump found: its kind (``ATOMS`` per-atom, ``ENTRIES``
    local), columns, steps and row counts per frame, and for per-atom dumps the first frame's
    rows sorted by id and its sorted ids."""

    path: Path
    kind: str
    columns: tuple
    steps: np.ndarray                 # int64, one per frame, strictly increasing
    counts: np.ndarray                # rows per frame
    spans: list = field(repr=False)   # (first byte, end byte) of each frame's rows
    ids: np.ndarray | None = None     # per-atom dumps: sorted atom ids (the same in every frame)
    first: np.ndarray | None = None   # per-atom dumps: first frame's rows, sorted by id

    def __len__(self):
        return len(self.steps)

    def rows(self, k: int, fh=None) -> np.ndarray:
        """Rows of frame k as a float array (counts[k], len(columns)); ``fh`` an open binary
        handle of the file to reuse."""
        a, b = self.spans[k]
        own = fh is None
        fh = open(self.path, "rb") if own else fh
        try:
            fh.seek(a)
            block = fh.read(b - a)
        finally:
            if own:
                fh.close()
        return _parse(block, self, k)

    def frames(self):
        """Yield ``(step, columns, rows)`` of every frame (rows as in the file)."""
        cols = list(self.columns)
        with open(self.path, "rb") as fh:
            for k in range(len(self)):
                yield int(self.steps[k]), cols, self.rows(k, fh)


def _parse(block: bytes, scan: DumpScan, k: int) -> np.ndarray:
    n, m = int(scan.counts[k]), len(scan.columns)
    try:
        return np.array(block.split(), dtype=float).reshape(n, m)
    except ValueError:
        bad = next((t for t in block.split() if not _is_float(t)), b"?")
        raise AnalysisError(scan.path, f"the frame of step {scan.steps[k]} holds {bad.decode(errors='replace')!r}, "
                            "which is not a number", "the file is damaged: restore it or run the run again") from None


def _is_float(t: bytes) -> bool:
    try:
        float(t)
        return True
    except ValueError:
        return False


def _short(line: bytes, n: int = 40) -> str:
    s = line.decode("utf-8", errors="replace").strip()
    return repr(s if len(s) <= n else s[:n] + "...")


def scan_dump(path, kind: str | None = None) -> DumpScan:
    """Check a LAMMPS text dump (per-atom ``ITEM: ATOMS`` or local ``ITEM: ENTRIES``) in one
    pass and return its :class:`DumpScan`; ``kind`` ('ATOMS' or 'ENTRIES') is the one the
    caller needs.  Any fault is an :class:`AnalysisError` naming the file, the line and the step."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise AnalysisError(path, "no such file", "the run's deck must write it (inputs/observe.lmp); "
                            + RUN_HINT) from None
    except IsADirectoryError:
        raise AnalysisError(path, "is a folder, not a dump file", RUN_HINT) from None
    return _scan(data, path, kind)


def _scan(data: bytes, path: Path, want: str | None) -> DumpScan:
    damaged = "the file is damaged: restore it or run the run again"
    if not data.strip():
        raise AnalysisError(path, "is empty: it holds no frame", "the run wrote nothing into it; run it again")
    size = len(data)
    pos, line_no = 0, 1
    kind = columns = None
    steps, counts, spans = [], [], []
    ids = first = None
    idcol = None

    def line():
        nonlocal pos, line_no
        if pos >= size:
            return None
        e = data.find(b"\n", pos)
        if e < 0:           # the file's last line has no end of line: written half way
            ln, pos = data[pos:], size
            cut = True
        else:
            ln, pos = data[pos:e], e + 1
            cut = False
        line_no += 1
        return ln, cut

    def cut_off(step, what):
        return AnalysisError(path, f"its last frame (step {step}) is cut off {what}: the file is truncated",
                             "the run was killed while writing it, or the file was cut: run it again "
                             "(or resume it: driver/run.py DECK --out RUN --resume)")

    while pos < size:
        start_line = line_no
        got = line()
        if got is None:
            break
        ln, cut = got
        if not ln.strip() and pos >= size:
            break
        if ln.rstrip() != b"ITEM: TIMESTEP":
            if not steps:
                raise AnalysisError(path, f"line {start_line} is {_short(ln)}, not 'ITEM: TIMESTEP': this is not a "
                                    "LAMMPS text dump", RUN_HINT)
            raise AnalysisError(path, f"line {start_line} is {_short(ln)} where the frame after step {steps[-1]} "
                                "should begin with 'ITEM: TIMESTEP'", damaged)
        header = []
        for _ in range(8):
            got = line()
            if got is None or got[1]:
                step = header[0].decode(errors="replace").strip() if header else "?"
                raise cut_off(step, "in its header")
            header.append(got[0])
        try:
            step = int(header[0])
        except ValueError:
            raise AnalysisError(path, f"line {start_line + 1} is {_short(header[0])}, not a step number",
                                damaged) from None
        if not header[1].startswith(b"ITEM: NUMBER OF "):
            raise AnalysisError(path, f"line {start_line + 2} (step {step}) is {_short(header[1])}, not "
                                "'ITEM: NUMBER OF ATOMS' or 'ITEM: NUMBER OF ENTRIES'", damaged)
        k = header[1][len(b"ITEM: NUMBER OF "):].strip().decode(errors="replace")
        try:
            n = int(header[2])
            if n < 0:
                raise ValueError
        except ValueError:
            raise AnalysisError(path, f"line {start_line + 3} (step {step}) is {_short(header[2])}, not a count of "
                                "rows", damaged) from None
        if not header[3].startswith(b"ITEM: BOX BOUNDS"):
            raise AnalysisError(path, f"line {start_line + 4} (step {step}) is {_short(header[3])}, not "
                                "'ITEM: BOX BOUNDS'", damaged)
        for j in (4, 5, 6):
            b = header[j].split()
            if len(b) not in (2, 3) or header[j].translate(None, _NUMERIC):
                raise AnalysisError(path, f"line {start_line + j + 1} (step {step}) is {_short(header[j])}, not a "
                                    "box bound", damaged)
        if not header[7].startswith(b"ITEM: " + k.encode()):
            raise AnalysisError(path, f"line {start_line + 8} (step {step}) is {_short(header[7])}, not 'ITEM: {k} "
                                "<columns>'", damaged)
        cols = tuple(c.decode(errors="replace") for c in header[7].split()[2:])
        if kind is None:
            kind, columns = k, cols
            if want and kind != want:
                what = {"ATOMS": "a per-atom dump (ITEM: NUMBER OF ATOMS)",
                        "ENTRIES": "a local dump (ITEM: NUMBER OF ENTRIES)"}
                raise AnalysisError(path, f"is {what.get(kind, kind)}, not {what.get(want, want)}",
                                    "the file is not the run's own; " + RUN_HINT)
            if not columns:
                raise AnalysisError(path, f"line {start_line + 8} names no columns", damaged)
            if kind == "ATOMS":
                if "id" not in columns:
                    raise AnalysisError(path, "has no id column", "the atoms need ids (dump ... custom ... id ...)")
                idcol = columns.index("id")
        elif k != kind:
            raise AnalysisError(path, f"the frame of step {step} (line {start_line}) is an ITEM: NUMBER OF {k} frame, "
                                f"the first one an ITEM: NUMBER OF {kind} frame", damaged)
        elif cols != columns:
            raise AnalysisError(path, f"the frame of step {step} (line {start_line + 8}) has columns {' '.join(cols)}, "
                                f"the first frame {' '.join(columns)}", damaged)
        if steps and step <= steps[-1]:
            raise AnalysisError(path, f"the frame of step {step} (line {start_line}) follows step {steps[-1]}: steps "
                                "must increase", "the file holds frames of two runs or a repeated frame: "
                                "run it again")
        # the rows: up to the next ITEM line (or the end of the file)
        a = pos
        nxt = data.find(b"\nITEM:", a - 1) if a > 0 else data.find(b"\nITEM:")
        b = size if nxt < 0 else nxt + 1
        block = data[a:b]
        nl = block.count(b"\n")
        last_cut = bool(block) and not block.endswith(b"\n")
        nrows = nl + (1 if last_cut else 0)
        if nxt < 0 and not last_cut:     # blank lines at the very end of a file are not rows
            while nrows and block.endswith(b"\n\n"):
                block, nrows, nl = block[:-1], nrows - 1, nl - 1
                b -= 1
        if nrows < n:
            if nxt < 0:
                raise cut_off(step, f"after {nl} of its {n} rows")
            raise AnalysisError(path, f"the frame of step {step} (line {start_line}) holds {nrows} rows, its "
                                f"NUMBER OF {kind} says {n}", damaged)
        if nrows > n:
            raise AnalysisError(path, f"the frame of step {step} (line {start_line}) holds {nrows} rows, its "
                                f"NUMBER OF {kind} says {n}", damaged)
        if last_cut:
            raise cut_off(step, f"in its last line (line {start_line + 9 + n - 1})")
        m = len(columns)
        tokens = block.split()
        if len(tokens) != n * m:
            for j, row in enumerate(block.split(b"\n")[:n]):
                if len(row.split()) != m:
                    raise AnalysisError(path, f"line {start_line + 9 + j} (step {step}) has {len(row.split())} values "
                                        f"for the {m} columns ({' '.join(columns)})", damaged)
        extra = block.translate(None, _NUMERIC)
        if extra:
            for j, row in enumerate(block.split(b"\n")[:n]):
                if row.translate(None, _NUMERIC):
                    bad = next(t for t in row.split() if t.translate(None, _NUMERIC))
                    raise AnalysisError(path, f"line {start_line + 9 + j} (step {step}) holds "
                                        f"{bad.decode(errors='replace')!r}, not a finite number",
                                        "a run whose values became NaN or infinite diverged; its dumps cannot "
                                        "be analysed (or the file is damaged)")
        if kind == "ATOMS":
            try:
                fid = np.array(tokens[idcol::m], dtype=np.int64)
            except (ValueError, OverflowError):
                raise AnalysisError(path, f"the frame of step {step} (line {start_line}) has an id that is not an "
                                    "integer", damaged) from None
            order = np.argsort(fid, kind="stable")
            sid = fid[order]
            if ids is None:
                if np.any(sid[1:] == sid[:-1]):
                    dup = int(sid[1:][sid[1:] == sid[:-1]][0])
                    raise AnalysisError(path, f"the frame of step {step} holds atom id {dup} twice",
                                        "each atom needs its own id: renumber the data file (ids 1..N)")
                if n == 0:
                    raise AnalysisError(path, f"the frame of step {step} holds no atoms", "run a deck with atoms")
                ids = sid
                first = _parse(block, DumpScan(path, kind, columns, np.array([step]), np.array([n]), []), 0)[order]
            elif n != len(ids):
                raise AnalysisError(path, f"the frame of step {step} (line {start_line}) holds {n} atoms, the first "
                                    f"frame {len(ids)}", "atoms were lost or added during the run; a run whose "
                                    "atom count changes is not analysed")
            elif not np.array_equal(sid, ids):
                raise AnalysisError(path, f"the frame of step {step} (line {start_line}) holds other atom ids than the "
                                    f"first frame ({ids_text(sid)} against {ids_text(ids)})", damaged)
        steps.append(step)
        counts.append(n)
        spans.append((a, b))
        pos, line_no = b, start_line + 9 + n
    if not steps:
        raise AnalysisError(path, "holds no frame", "the run wrote nothing into it; run it again")
    return DumpScan(path, kind, columns, np.array(steps, dtype=np.int64), np.array(counts, dtype=np.int64), spans,
                    ids, first)


def read_frames(path, kind: str | None = None):
    """Check a dump (:func:`scan_dump`) and yield ``(step, columns, rows)`` of each frame."""
    yield from scan_dump(path, kind).frames()


# ---------------------------------------------------------------------------------- run folders
@dataclass
class RunFolder:
    """A checked run folder: its summary, and the scans of its atoms.dump and contacts.dump
    (None where the folder has none and the reader did not need it)."""

    path: Path
    summary: dict
    atoms: DumpScan
    contacts: DumpScan | None

    @property
    def n_atoms(self) -> int:
        return len(self.atoms.ids)

    @property
    def ids(self) -> np.ndarray:
        """The sorted atom ids (index k = the k-th smallest id)."""
        return self.atoms.ids

    @property
    def variables(self) -> dict:
        return self.summary["variables"]

    @property
    def dt_s(self) -> float:
        return float(self.summary["dt_s"])

    def column(self, name: str) -> np.ndarray:
        """One column of atoms.dump's first frame, by atom index (sorted ids)."""
        return self.atoms.first[:, self.atoms.columns.index(name)]


def _frames_count(path: Path) -> int:
    try:
        return path.read_bytes().count(b"ITEM: TIMESTEP")
    except OSError:
        return 0


def running(run_dir) -> str | None:
    """'pid N' (or 'a process') if a live run holds the folder's ``run.lock`` (the runner's
    exclusive flock while it writes the folder), else None.  Only looks: takes no lock it keeps."""
    from ..locks import holder

    who = holder(Path(run_dir) / "run.lock")
    if who is None:
        return None
    return f"pid {who}" if who.isdigit() else "a process"


RESUME = "resume it (python3 driver/run.py DECK --out RUN --resume) or run it again"


def load_summary(run_dir) -> dict:
    """The run folder's ``summary.json``, checked: JSON, an object, status 'ok' (a failed or
    interrupted run is refused, as is a run still writing the folder or one killed before it
    wrote its summary), with natoms, dt_s and variables."""
    run_dir = Path(run_dir)
    path = run_dir / "summary.json"
    if not run_dir.exists():
        raise AnalysisError(run_dir, "no such folder", RUN_HINT)
    if not run_dir.is_dir():
        raise AnalysisError(run_dir, "is a file, not a folder", RUN_HINT)
    who = running(run_dir)
    if who:
        raise AnalysisError(run_dir, f"the run is still running ({who} holds run.lock)",
                            "an unfinished run is not analysed: wait for it to end")
    if not path.exists():
        present = [p.name for p in run_dir.iterdir()]
        if not present:
            raise AnalysisError(run_dir, "the folder is empty", RUN_HINT)
        dumps = [d for d in ("atoms.dump", "contacts.dump") if d in present]
        if dumps:
            n = _frames_count(run_dir / dumps[0])
            raise AnalysisError(path, f"no such file, but {dumps[0]} holds {n} frame{'s' * (n != 1)}: the run was "
                                "killed before its end", "an unfinished run is not analysed: " + RESUME)
        raise AnalysisError(run_dir, "holds no summary.json, atoms.dump or contacts.dump: not a run folder", RUN_HINT)
    try:
        s = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise AnalysisError(path, "is not text (not UTF-8)",
                            "the run's summary is damaged: run the run again") from None
    except json.JSONDecodeError as exc:
        raise AnalysisError(path, f"is not JSON ({exc.msg} at line {exc.lineno} column {exc.colno})",
                            "the run's summary is damaged: run the run again") from None
    except OSError as exc:
        raise AnalysisError(path, f"cannot be read ({exc.strerror})", RUN_HINT) from None
    return check_summary(s, path)


def check_summary(s, path) -> dict:
    """A summary dict (from summary.json or given), checked as :func:`load_summary` says."""
    if not isinstance(s, dict):
        raise AnalysisError(path, f"holds a JSON {type(s).__name__}, not a run summary (an object with status, "
                            "natoms, dt_s, variables)", "the run's summary is damaged: run the run again")
    # drivers before the status field wrote summary.json only at the end of a finished run
    status = s.get("status", "ok")
    err = " ".join(str(s.get("error", "no error recorded")).split())
    if len(err) > 160:
        err = err[:157] + "..."
    if status == "failed":
        raise AnalysisError(path, f"the folder holds a failed run ({err})",
                            "a failed run is not analysed: fix what its error says and run it again")
    if status == "interrupted":
        raise AnalysisError(path, f"the run was interrupted before its end ({err})",
                            "an unfinished run is not analysed: " + RESUME)
    if status != "ok":
        raise AnalysisError(path, f"status is {status!r}, not 'ok'", "only a finished run (status 'ok') is analysed")
    for key, ok in (("natoms", lambda x: isinstance(x, int) and x >= 1),
                    ("dt_s", lambda x: isinstance(x, (int, float)) and math.isfinite(x) and x > 0),
                    ("variables", lambda x: isinstance(x, dict))):
        if key not in s:
            raise AnalysisError(path, f"lacks {key!r}", "the run's summary is damaged or not of driver/run.py: "
                                "run the run again")
        if not ok(s[key]):
            raise AnalysisError(path, f"{key!r} is {s[key]!r}", "the run's summary is damaged: run the run again")
    return s


def load_run(run_dir, summary: dict | None = None, atoms=None, need_contacts: bool = True) -> RunFolder:
    """Check a run folder and return its :class:`RunFolder`: the summary (``summary`` if given,
    else summary.json), atoms.dump (or the file ``atoms``), contacts.dump (required unless
    ``need_contacts`` is False; checked wherever it exists), the summary's atom count against
    the dumps', and that both dumps hold the same steps."""
    run_dir = Path(run_dir)
    if summary is None:
        summary = load_summary(run_dir)
    else:
        check_summary(summary, run_dir / "summary.json")
    apath = Path(atoms) if atoms is not None else run_dir / "atoms.dump"
    a = scan_dump(apath, "ATOMS")
    for c in ("x", "y", "z", "radius"):
        if c not in a.columns:
            raise AnalysisError(apath, f"has no {c} column (columns: {' '.join(a.columns)})",
                                "the analyses need id x y z radius (and q): inputs/observe.lmp's dump")
    if summary["natoms"] != len(a.ids):
        raise AnalysisError(run_dir / "summary.json", f"says {summary['natoms']} atoms, {apath.name} holds "
                            f"{len(a.ids)} ({ids_text(a.ids)})", "the summary and the dumps belong to different runs: "
                            "put the run's own files together")
    cpath = run_dir / "contacts.dump"
    c = None
    if need_contacts or cpath.exists():
        c = scan_dump(cpath, "ENTRIES")
        if len(c.columns) < 4 or sum(x.startswith("c_pforce") for x in c.columns) < 2:
            raise AnalysisError(cpath, f"has columns {' '.join(c.columns)}, not the pair list of inputs/observe.lmp "
                                "(c_pairs[1] c_pairs[2] c_pforce[1] ...)", RUN_HINT)
        if not np.array_equal(a.steps, c.steps):
            only_a = np.setdiff1d(a.steps, c.steps)
            only_c = np.setdiff1d(c.steps, a.steps)
            if only_a.size:
                fault = f"holds no frame of step {only_a[0]}, which {apath.name} holds"
            else:
                fault = f"holds a frame of step {only_c[0]}, which {apath.name} does not"
            raise AnalysisError(cpath, f"{fault} ({len(c)} frames, steps {c.steps[0]}..{c.steps[-1]}; {apath.name}: "
                                f"{len(a)} frames, steps {a.steps[0]}..{a.steps[-1]}): the dumps do not pair up",
                                "both dumps must come from the same run (the same dump_every): put the run's own "
                                "files together or run it again")
    return RunFolder(run_dir, summary, a, c)


def universe(folder: RunFolder):
    """An MDAnalysis Universe over the checked atoms.dump of a run folder (positions in m, the
    q and radius columns in ``ts.data``, the frame interval in MDAnalysis's ps)."""
    import warnings

    import MDAnalysis as mda

    s, v = folder.summary, folder.variables
    try:
        dt_ps = float(v.get("dump_every", 1)) * float(s["dt_s"]) * 1e12
    except (TypeError, ValueError):
        dt_ps = 1.0
    extra = [c for c in ("q", "radius") if c in folder.atoms.columns]
    # MDAnalysis's LAMMPS dump parser always "guesses" masses (a dump has none) and types (when
    # the dump has no type column): expected, masses and types are never used
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Guessed all Masses to 1.0", category=UserWarning)
        warnings.filterwarnings("ignore", message="Set all atom types to 1", category=UserWarning)
        try:
            return mda.Universe(str(folder.atoms.path), format="LAMMPSDUMP", additional_columns=extra,
                                lammps_coordinate_convention="unscaled", dt=dt_ps)
        except (ValueError, IndexError) as exc:
            raise AnalysisError(folder.atoms.path, f"MDAnalysis cannot read it ({exc})",
                                "the file is damaged: restore it or run the run again") from None
