#!/usr/bin/env python3
"""Run a LAMMPS deck: ``python driver/run.py [DECK] [-var NAME VALUE ...] [--out DIR]``.

With no DECK it runs the default scene: a charged wall impact of a 50-particle
agglomerate at 0.25 m/s (exponential charges, kappa_p = 1, 10 ms of physical time).  ``-var`` works as in LAMMPS; every deck variable
is listed by ``--list-vars``.  Results go to one folder (``--out``, default a
new folder under ``runs/``): ``log.lammps``, dumps and ``summary.json``.
On first use it creates ``.venv/`` in the repository root and installs there.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import _bootstrap  # noqa: E402

_bootstrap.reexec_in_venv()

DEFAULT_DECK = _bootstrap.ROOT / "inputs" / "impact.lmp"
DEFAULT_VARS = {"vim": "0.25", "rot": "0", "seed": "1", "charged": "1", "kappa_p": "1", "tmax": "0.01"}


def split_vars(argv: list[str]) -> tuple[list[str], list[tuple[str, str]]]:
    """Take every ``-var NAME VALUE`` (or ``--var``) out of ``argv`` before argparse sees it, so
    that a VALUE that starts with a minus sign (``-var gap0 -2e-5``) is read as a value, as
    LAMMPS's own command line does."""
    rest, pairs, k = [], [], 0
    while k < len(argv):
        if argv[k] in ("-var", "--var"):
            if len(argv) - k < 3:
                raise SystemExit(_one_line(f"{argv[k]} needs NAME VALUE (e.g. -var vim 0.2)"))
            pairs.append((argv[k + 1], argv[k + 2]))
            k += 3
        else:
            rest.append(argv[k])
            k += 1
    return rest, pairs


def _one_line(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return 2


def parse(argv):
    from lammps_plugin.cli import Parser

    p = Parser(prog="run.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("deck", nargs="?", help="LAMMPS input deck (default: inputs/impact.lmp)")
    p.add_argument("-var", "--var", nargs=2, action="append", metavar=("NAME", "VALUE"), default=[],
                   help="set a deck variable, as LAMMPS's -var (a VALUE may start with a minus sign)")
    p.add_argument("--out", help="output folder, new or empty (default: runs/<deck>-<time>); "
                                 "a folder that holds anything is refused unless --resume")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--allow-large-dt", action="store_true",
                   help="allow a time step above 2%% of the collision time")
    p.add_argument("--list-vars", action="store_true", help="print the deck's variables and exit")
    p.add_argument("--checkpoint-every", type=int, default=10, metavar="CHUNKS",
                   help="write a restartable checkpoint every CHUNKS progress chunks (1 %% of the run "
                        "each) and every 15 min of wall time; 0 = only at Ctrl-C; default 10")
    p.add_argument("--resume", action="store_true",
                   help="continue the killed or interrupted run in --out from its last checkpoint, with its "
                        "variables (-var tmax T may move its end)")
    p.add_argument("--debug", action="store_true", help="show the traceback of a failed run")
    p.add_argument("--plugin-path", action="store_true",
                   help="print the absolute path of the compiled contact plugin (building it if needed), "
                        "for `plugin load` in your own decks, and exit")
    rest, pairs = split_vars(list(argv))
    args = p.parse_args(rest)
    args.var = [list(x) for x in pairs]
    if args.checkpoint_every < 0:
        p.error(f"argument --checkpoint-every: {args.checkpoint_every}; allowed: >= 0 (0: only at Ctrl-C)")
    return args


def _warning_line(message, category, filename, lineno, file=None, line=None):
    """A warning on one line, ``warning: ...`` (no source line, no file position)."""
    print(f"warning: {message}", file=sys.stderr if file is None else file, flush=True)


def main(argv=None) -> int:
    import os
    import warnings

    from lammps_plugin.parallel import world

    if not world().root:    # under mpirun: rank 0 prints (progress, results, the error line)
        sys.stdout = sys.stderr = open(os.devnull, "w")
    warnings.showwarning = _warning_line
    try:
        args = parse(argv if argv is not None else sys.argv[1:])
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 2
    from lammps_plugin.runner import DeckError, RunInterrupted, check_neutral_overrides, deck_variables, run_deck

    if args.plugin_path:
        from lammps_plugin.contact_plugin import PluginBuildError, plugin_path

        try:
            print(world().on_root(plugin_path, verbose=False))
        except PluginBuildError as exc:
            return _one_line(str(exc))
        return 0

    deck = Path(args.deck) if args.deck else DEFAULT_DECK
    variables = {} if args.deck or args.resume else dict(DEFAULT_VARS)
    variables.update({k: v for k, v in args.var})
    if args.resume and not args.deck:
        deck = None            # the checkpoint's own deck
    if args.list_vars:
        if deck is None or not deck.is_file():
            return _one_line(f"deck: file {deck} does not exist")
        for k, v in sorted(deck_variables(deck.resolve()).items()):
            print(f"{k:14s} {v}")
        return 0
    out = Path(args.out) if args.out else None
    if args.resume and out is None:
        return _one_line("--resume needs --out RUN_FOLDER")
    try:
        if not args.resume and deck.is_file():
            check_neutral_overrides(deck, variables, {k for k, _ in args.var})
        res = run_deck(deck, variables, out, progress=not args.no_progress,
                       allow_large_dt=args.allow_large_dt, checkpoint_every=args.checkpoint_every,
                       resume=args.resume)
    except RunInterrupted as exc:
        where = exc.run_dir
        how = (f"resume with: python3 driver/run.py --out {_quoted(where)} --resume" if exc.resumable
               else "this deck cannot resume (it declares no `resume` variable)")
        print(f"error: interrupted at step {exc.step}; {how}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:   # before LAMMPS ran, or a second Ctrl-C
        print("error: interrupted; the run folder, if any, says where it stopped", file=sys.stderr)
        return 130
    except DeckError as exc:
        if args.debug:
            raise
        return _one_line(str(exc))
    except Exception as exc:  # the run started and failed: one line, the folder says so too
        if args.debug:
            raise
        where = getattr(exc, "run_dir", None)
        print(f"error: the run failed: {one_line(exc)}" + (f" (run folder: {where})" if where else ""),
              file=sys.stderr)
        return 1
    s = res.summary
    print(f"{Path(s['deck']).name}: {s['steps']} steps, {s['physical_time_s']:.4g} s physical, "
          f"{s['wall_time_s']:.1f} s wall ({s['us_per_step'] or 0:.2f} us/step)")
    print(f"results in {res.out_dir}")
    return 0


def one_line(exc: BaseException) -> str:
    """An error message on one line: LAMMPS's ``ERROR: ... (src/...)`` with its ``Last input
    line:`` and caret lines folded in as ``; last input line: ...``."""
    parts = [ln.strip() for ln in str(exc).splitlines() if ln.strip() and set(ln.strip()) - set("^ ")]
    text = "; ".join(parts) if parts else type(exc).__name__
    return text.replace("; Last input line:", "; last input line:")


def _quoted(path) -> str:
    import shlex

    return shlex.quote(str(path))


if __name__ == "__main__":
    from lammps_plugin.cli import run_main

    sys.exit(run_main(main))
