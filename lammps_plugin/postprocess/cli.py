"""The analyses' command lines: every mistake ends in one line on stderr, exit status 2, no traceback.

    error: <file or option>: <fault>; <what is allowed or what to do>

:func:`parser` is an ``argparse`` parser whose own errors (an unknown option, a missing run
folder, a value that is not a number) come out in that form; :func:`guarded` runs a command's
body and turns :class:`runfolder.AnalysisError` (a bad run folder or option) and ``OSError`` (a
file that cannot be read or written) into that line.  Anything else is a bug of the analysis:
one line too, exit status 1, and ``--debug`` shows its traceback.  :func:`check_output` checks
an output path (``--csv``, ``--plot``, ...) before any work is done.
"""
from __future__ import annotations

import argparse
import math
import os
import tempfile
from pathlib import Path

from ..cli import Parser, say  # noqa: F401  (the one-line convention of every command)
from .runfolder import AnalysisError

#: a run folder's own files, never overwritten by an analysis's output
RUN_DATA_SUFFIXES = (".json", ".dump", ".lammps", ".restart", ".npz", ".data", ".lmp")


def parser(doc: str, prog: str) -> Parser:
    p = Parser(prog=prog, description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--debug", action="store_true", help="show the traceback of an error")
    return p


def guarded(p: Parser, argv, body) -> int:
    """Parse ``argv`` and run ``body(args)``; a mistake is one ``error:`` line and exit status 2."""
    args = p.parse_args(argv)
    try:
        return body(args)
    except AnalysisError as exc:
        if args.debug:
            raise
        say(str(exc))
        return 2
    except OSError as exc:
        if args.debug:
            raise
        where = exc.filename if exc.filename else "file"
        say(f"{where}: {exc.strerror or exc}; check the path and its permissions")
        return 2
    except Exception as exc:    # a bug, not a mistake of the user: say so, in one line
        if args.debug:
            raise
        say(f"{type(exc).__name__}: {exc}; this is a bug of {p.prog}: rerun with --debug and report the traceback")
        return 1


def seconds(text: str) -> float:
    """argparse type: a time [s] >= 0."""
    try:
        t = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number; give times in seconds, e.g. 0 1e-4 5e-3") from None
    if not math.isfinite(t):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite time; give times in seconds, e.g. 0 1e-4 5e-3")
    if t < 0:
        raise argparse.ArgumentTypeError(f"{text} s is negative; times are seconds after the run's start, >= 0")
    return t


def one_of(*names: str):
    """argparse type: one of ``names`` (a one-line message naming them otherwise)."""
    def pick(text: str) -> str:
        if text not in names:
            raise argparse.ArgumentTypeError(f"{text!r} is not one of them; allowed: {', '.join(names)}")
        return text

    pick.__name__ = "choice"
    return pick


def plot_suffixes() -> tuple[str, ...]:
    """The file endings matplotlib can write ('.png', '.pdf', ...)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backend_bases import FigureCanvasBase

    return tuple("." + k for k in FigureCanvasBase.get_supported_filetypes())


def check_output(path, option: str, inputs=(), suffixes: tuple[str, ...] | None = None) -> Path:
    """Check that the file ``path`` (given with ``option``) can be written, before any work: its
    folder exists and is writable, it is not a folder, it has one of ``suffixes`` (if given), and
    it is none of the run data of the run folders ``inputs`` (summary.json, the dumps, logs...)."""
    p = Path(path)
    where = f"{option} {path}"
    if str(path) == "":
        raise AnalysisError(option, "the file name is empty", "give a file name")
    if p.is_dir():
        raise AnalysisError(where, "is a folder", f"give a file name, e.g. {p / ('out' + (suffixes or ('.csv',))[0])}")
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise AnalysisError(where, f"has the ending {p.suffix or '(none)'!r}",
                            f"allowed: {', '.join(suffixes)}")
    for f in inputs:
        run = Path(getattr(f, "path", f)).resolve()
        if p.resolve().parent == run and p.suffix.lower() in RUN_DATA_SUFFIXES and p.exists():
            raise AnalysisError(where, f"is a file of the run folder {f.path if hasattr(f, 'path') else f}: writing "
                                "it would destroy the run's data", "give another file name")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.exists():
        raise AnalysisError(where, f"the folder {parent} does not exist", "create it first, or give a path in an "
                            "existing folder")
    if not parent.is_dir():
        raise AnalysisError(where, f"{parent} is a file, not a folder", "give a path in an existing folder")
    try:
        fd, probe = tempfile.mkstemp(dir=parent, prefix=".write-check-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise AnalysisError(where, f"cannot write in the folder {parent} ({exc.strerror})",
                            "give a path in a folder you can write") from None
    if p.exists() and not os.access(p, os.W_OK):
        raise AnalysisError(where, "exists and cannot be written", "give another file name")
    return p


def open_runs(a) -> list:
    """The run folders ``a.runs``, every one checked (:func:`runfolder.load_run`) before any work,
    and the outputs ``a.csv`` / ``a.plot`` (where the command has them) checked writable and none
    of the runs' own files (:func:`check_output`)."""
    from . import runfolder

    folders = [runfolder.load_run(r) for r in a.runs]
    if getattr(a, "csv", None):
        check_output(a.csv, "--csv", inputs=folders)
    if getattr(a, "plot", None):
        check_output(a.plot, "--plot", inputs=folders, suffixes=plot_suffixes())
    return folders

