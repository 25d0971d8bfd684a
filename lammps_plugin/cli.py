"""The command lines' one convention: every mistake is one line on stderr, ``error: ...``.

    error: <option or file>: <fault>; <what is allowed or what to do>

:class:`Parser` is ``argparse`` with its own errors (an unknown option, a missing argument, a
value that is not a number) in that form (exit status 2), and numbers such as ``-2e-5`` taken
as values.  Used by driver/run.py, driver/sweep.py and the analyses
(:mod:`lammps_plugin.postprocess.cli` adds their run-folder checks).
"""
from __future__ import annotations

import argparse
import re
import sys


def run_main(main) -> int:
    """``sys.exit(run_main(main))`` for a command line: a reader of its output that goes away
    (``sweep.py --dry-run | head -2``) ends it quietly, as Unix tools end, instead of with a
    BrokenPipeError traceback (exit 141, 128 + SIGPIPE, what a shell reports for such a tool)."""
    import os

    try:
        rc = main()
        sys.stdout.flush()
        return rc
    except BrokenPipeError:
        # the interpreter flushes stdout once more at exit: point it at /dev/null first
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


def say(line: str) -> None:
    """One error line on stderr (newlines inside a message are folded: one line, always)."""
    print("error: " + " ".join(str(line).split()), file=sys.stderr, flush=True)


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``error: <option>: <fault>; see <prog> --help`` (exit 2),
    and numbers such as ``-1e-4`` taken as values (argparse's own rule knows no exponents, and
    would read ``--times -1e-4`` as a missing value followed by an unknown option)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|nan)$", re.I)

    def error(self, message):
        see = f"see {self.prog} --help"
        m = re.match(r"argument ([^:]+): (.*)", message, re.S)
        if m:
            where, fault = m.group(1).split("/")[-1], m.group(2)
        elif message.startswith("the following arguments are required: "):
            where, fault = message.split(": ", 1)[1], "missing"
        elif message.startswith("unrecognized arguments: "):
            where, fault = message.split(": ", 1)[1], f"not an option or argument of {self.prog}"
        else:
            where, fault = "", message
        text = f"{where}: {fault}" if where else fault
        if ";" not in fault:
            text += f"; {see}"
        say(text)
        self.exit(2)


def interruptible(body) -> int:
    """``return interruptible(lambda: ...)`` in a benchmark's main: 0 when ``body`` ends, and
    Ctrl-C (also inside a numba kernel, :func:`is_interrupt`, or inside a run of
    :func:`lammps_plugin.runner.run_deck`, which stops with RunInterrupted) one line,
    ``error: interrupted``, exit 130; the rows printed so far stay complete."""
    from .runner import RunInterrupted      # a run_deck inside the benchmark stopped by Ctrl-C

    try:
        body()
    except (KeyboardInterrupt, SystemError, RunInterrupted) as exc:
        if not (isinstance(exc, RunInterrupted) or is_interrupt(exc)):
            raise
        print("error: interrupted", file=sys.stderr)
        return 130
    return 0


def is_interrupt(exc: BaseException) -> bool:
    """Ctrl-C, also when it arrived inside a compiled numba call (numba then raises SystemError
    "returned a result with an exception set" with the KeyboardInterrupt as its context)."""
    return isinstance(exc, KeyboardInterrupt) or (isinstance(exc, SystemError)
                                                   and isinstance(exc.__context__, KeyboardInterrupt))
