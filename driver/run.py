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


def parse(argv):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("deck", nargs="?", help="LAMMPS input deck (default: inputs/impact.lmp)")
    p.add_argument("-var", "--var", nargs=2, action="append", metavar=("NAME", "VALUE"), default=[],
                   help="set a deck variable, as LAMMPS's -var")
    p.add_argument("--out", help="output folder (default: runs/<deck>-<time>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--allow-large-dt", action="store_true",
                   help="allow a time step above 2%% of the collision time")
    p.add_argument("--list-vars", action="store_true", help="print the deck's variables and exit")
    p.add_argument("--checkpoint-every", type=int, default=10, metavar="CHUNKS",
                   help="write a restartable checkpoint every CHUNKS progress chunks (1 %% of the run "
                        "each; 0 = never; default 10)")
    p.add_argument("--resume", action="store_true",
                   help="continue the killed run in --out from its last checkpoint")
    p.add_argument("--debug", action="store_true", help="show the traceback of a failed run")
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse(argv if argv is not None else sys.argv[1:])
    from lammps_plugin.runner import DeckError, deck_variables, run_deck

    deck = Path(args.deck) if args.deck else DEFAULT_DECK
    variables = {} if args.deck or args.resume else dict(DEFAULT_VARS)
    variables.update({k: v for k, v in args.var})
    if args.resume and not args.deck:
        deck = None            # the checkpoint's own deck
    if args.list_vars:
        for k, v in sorted(deck_variables(deck.resolve()).items()):
            print(f"{k:14s} {v}")
        return 0
    out = Path(args.out) if args.out else None
    if args.resume and out is None:
        print("error: --resume needs --out RUN_FOLDER", file=sys.stderr)
        return 2
    try:
        res = run_deck(deck, variables, out, progress=not args.no_progress,
                       allow_large_dt=args.allow_large_dt, checkpoint_every=args.checkpoint_every,
                       resume=args.resume)
    except DeckError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # the run started and failed: one line, the folder says so too
        if args.debug:
            raise
        where = getattr(exc, "run_dir", None)
        print(f"error: the run failed: {exc}" + (f" (run folder: {where})" if where else ""), file=sys.stderr)
        return 1
    s = res.summary
    print(f"{Path(s['deck']).name}: {s['steps']} steps, {s['physical_time_s']:.4g} s physical, "
          f"{s['wall_time_s']:.1f} s wall ({s['us_per_step'] or 0:.2f} us/step)")
    print(f"results in {res.out_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
