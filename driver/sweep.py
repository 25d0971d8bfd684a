#!/usr/bin/env python3
"""Parameter sweep of a deck: one folder per run, a results table, resumable, local or Dask.

    python driver/sweep.py SWEEP.json [--workers 2] [--scheduler tcp://HOST:8786] [--plot]

SWEEP.json (see inputs/sweeps/*.json)::

    {"deck": "inputs/impact.lmp", "out": "runs/my_sweep",
     "fixed": {"seed": 1},                        # variables of every run
     "cases": {"neutral": {"charged": 0}, "kp10": {"charged": 1, "kappa_p": 10}},
     "grid":  {"vim": [0.1, 0.25], "rot": [0, 1, 2], "charge_seed": [1, 2, 3]},
     "uncharged_axes": ["charge_seed"]}           # axes dropped for cases with charged = 0

A study that outlives a working session names a results table and a series folder
(both committed)::

     "table": "docs/study/runs.csv", "series": "docs/study/nagg",
     "forces": "docs/study/fn",                       # optional: final F_n/F_C per run (Fig. 9)
     "order": ["charge_seed", "case", "vim", "rot"]   # optional: what runs first

Paths: SWEEP.json and ``--table`` are taken from the working directory, as any path on a
command line; the paths inside a sweep file (deck, out, table, series, forces) from the
repository root (or are absolute), so that a committed study file means the same wherever
it is run from.  A table's folder must exist.

The file is checked before anything runs (lammps_plugin.sweep.SCHEMA): unknown keys, wrong
types, a variable the deck does not have, a value out of range (lammps_plugin/deck_ranges.py),
a grid value listed twice, a variable both set (fixed or a case: a case's value wins over
fixed) and swept (the grid), a case name with '__' (run names are <case>__<values>): each is
one line ``error: sweep file <path>: <key>: <fault>; allowed: ...`` and exit status 2, as is
every other mistake on the command line.

Each finished run's row goes into the table at once, its exact N_agg(t) series into the
series folder, and runs found in the table are skipped: the study resumes from what is
committed even when the run folders are gone (``--only AXIS=V1,V2`` runs only those,
e.g. ``--only case=kp1,kp10 --only charge_seed=2``; ``--limit N`` runs at most N of the pending
runs; ``--retry-failed`` redoes the table's failed rows).  A row (or a finished run folder)
whose variables differ from what the sweep file now says is refused, naming the run, the
variable and both values: use another table or out, or ``--rerun-changed`` (run folders only:
the run is redone into ``<name>.rerun2``, the old folder kept).

A run is finished iff its folder ``<out>/<name>`` holds ``summary.json``: runs are written into
``<name>.partial`` (claimed by ``<name>.partial.claim``) and renamed when complete, so a run
killed half way is detected, removed and redone, never counted.  The sweep removes nothing
but such a claimed ``.partial`` folder holding only a run's files; any other folder in its
way is refused with one line.  A failed run's folder is kept as ``<name>.failed`` and its
row (status failed) says where.  Ctrl-C stops the workers within seconds: ``error:
interrupted; N runs recorded, rerun the same command to continue``, exit status 130.

Runs execute on a local process pool (``--workers``) or, with ``--scheduler``, on a
``dask.distributed`` cluster (the same run function; ``--scheduler local`` starts a
LocalCluster).  Results: ``results.csv`` (one row per run, from analysis/impact_stats.py) and
``theta_fr.csv`` (mean and standard deviation over the parallel runs per (v_im, case) of
Theta_fr, f_C,id, f_C,op, Delta U/U0, D_f of the largest fragment, and DeltaTheta_fr =
Theta_fr,neutral - Theta_fr,case, Eq. 26); ``--plot`` writes the paper's Figs. 6, 7(a)/(b) and
11(a)/(b) as PNGs (lammps_plugin/postprocess/sweep_plots.py).  Exit status: 0, 1 if a run
failed, 2 for a mistake in the input, 130 when interrupted.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

import _bootstrap  # noqa: E402

_bootstrap.reexec_in_venv()

ROOT = _bootstrap.ROOT


def _parser():
    from lammps_plugin.cli import Parser

    p = Parser(prog="sweep.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sweep", help="sweep description (JSON), relative to the working directory")
    p.add_argument("--workers", type=int, default=2, help="local worker processes (>= 1)")
    p.add_argument("--scheduler", help="dask.distributed scheduler address, or 'local' for a LocalCluster")
    p.add_argument("--plot", action="store_true", help="Figs. 6, 7(a,b), 11(a,b) as PNGs in the sweep folder")
    p.add_argument("--fig6-vim", type=float, default=None,
                   help="v_im of the N_agg(t) plot (Fig. 6) [m/s], one of the sweep's (default 0.2 if it has it, "
                        "else its first)")
    p.add_argument("--dry-run", action="store_true", help="list the runs (and which are pending) and exit")
    p.add_argument("--table", help="results table (CSV, relative to the working directory) to resume from and "
                                   "write to; overrides the file's 'table'")
    p.add_argument("--limit", type=int, help="run at most this many pending runs (>= 0)")
    p.add_argument("--only", action="append", default=[], metavar="AXIS=V1,V2",
                   help="run only the runs with these values of an axis (or case=NAME,...); repeatable")
    p.add_argument("--retry-failed", action="store_true", help="redo the runs the table records as failed")
    p.add_argument("--rerun-changed", action="store_true",
                   help="a finished run folder whose variables differ from the sweep file's: keep it and run "
                        "again into <name>.rerun2 (else refused)")
    p.add_argument("--no-progress", action="store_true")
    return p


def _fail(msg: str, status: int = 2) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return status


def _interrupted(n: int) -> int:
    return _fail(f"interrupted; {n} run{'' if n == 1 else 's'} recorded, rerun the same command to continue", 130)


def main(argv=None):
    a = _parser().parse_args(argv)
    if a.workers < 1:
        return _fail(f"--workers: {a.workers}; allowed: >= 1")
    if a.limit is not None and a.limit < 0:
        return _fail(f"--limit: {a.limit}; allowed: >= 0")
    if a.fig6_vim is not None and not a.plot:
        return _fail("--fig6-vim: given without --plot; allowed: with --plot")
    if a.fig6_vim is not None and not (math.isfinite(a.fig6_vim) and a.fig6_vim > 0):
        return _fail(f"--fig6-vim: {a.fig6_vim}; allowed: a v_im of the sweep (> 0 m/s)")
    only = {}
    for item in a.only:
        axis, eq, values = item.partition("=")
        vals = [v for v in values.split(",") if v]
        if not eq or not axis or not vals:
            return _fail(f"--only: {item!r}; allowed: AXIS=V1,V2,... (an axis of the sweep, or case)")
        only.setdefault(axis, []).extend(vals)
    # --table is a command-line path: from the working directory (the file's "table" key is
    # from the repository root, lammps_plugin.sweep.prepare)
    table = os.path.abspath(a.table) if a.table else None
    plan = None
    try:
        from lammps_plugin.sweep import (SweepCrashed, SweepError, SweepInterrupted, failed_runs, load, prepare,
                                         run_sweep)

        try:
            spec = load(a.sweep)
            plan = prepare(spec, a.sweep, table, a.retry_failed, only, a.limit, a.rerun_changed)
            fig6 = _fig6_vim(plan.jobs, a.fig6_vim) if a.plot else None
        except SweepError as exc:
            return _fail(str(exc))
        if a.dry_run:
            return _dry_run(plan)
        if plan.table is not None:
            print(f"results table {plan.table}: {len(plan.jobs) - len(plan.left)} of {len(plan.jobs)} runs recorded, "
                  f"{len(plan.todo)} to run now", flush=True)
        try:
            rows, agg = run_sweep(spec, a.workers, a.scheduler, progress=not a.no_progress, table=table,
                                  retry_failed=a.retry_failed, limit=a.limit, only=only,
                                  rerun_changed=a.rerun_changed, source=a.sweep)
        except SweepInterrupted as exc:
            return _interrupted(exc.recorded)
        except SweepCrashed as exc:
            return _fail(str(exc), 1)
        except SweepError as exc:
            return _fail(str(exc))
    except KeyboardInterrupt:
        return _interrupted(plan.recorded if plan is not None else 0)
    print(f"{'v_im':>6} {'case':>10} {'runs':>4} {'Theta_fr':>15} {'DTheta_fr':>9} {'f_C,id':>7} {'f_C,op':>7} "
          f"{'dU/U0':>15} {'D_f':>5}")
    for r in agg:
        print(f"{r['vim']:6.3f} {r['case']:>10} {r['n_runs']:4d} {r['theta_fr_mean']:6.3f} +- {r['theta_fr_std']:5.3f} "
              f"{r['delta_theta_fr']:9.3f} {r['f_C_id_mean']:7.3f} {r['f_C_op_mean']:7.3f} "
              f"{r['dU_over_U0_mean']:6.2f} +- {r['dU_over_U0_std']:5.2f} {r['df_largest_mean']:5.2f}")
    out = plan.out
    print(f"tables: {out / 'results.csv'}, {out / 'theta_fr.csv'}")
    if a.plot:
        from lammps_plugin.postprocess.sweep_plots import plot, plot_nagg

        paths = plot(agg, out)
        f6 = plot_nagg(out, fig6, runs=[r["run"] for r in rows if r.get("run")]) if fig6 is not None else None
        print("plots:", ", ".join(str(p) for p in paths + ([f6] if f6 else [])))
        if fig6 is not None and f6 is None:
            print(f"note: no finished run at v_im = {fig6:g}, rot 0 (charge_seed 1) here for Fig. 6", file=sys.stderr)
    failed = failed_runs(out)
    for r in failed:
        where = f" (its folder: {r['run']})" if r.get("run") else ""
        print(f"error: run {r['name']} failed, not counted: {r['error']}{where}", file=sys.stderr)
    return 1 if failed else 0


def _fig6_vim(jobs, wanted):
    """The v_im of Fig. 6: ``wanted`` if the sweep runs it (else a SweepError), default 0.2 or the first."""
    from lammps_plugin.sweep import SweepError

    vims = []
    for j in jobs:
        v = j["variables"].get("vim")
        if v is not None and float(v) not in vims:
            vims.append(float(v))
    if wanted is None:
        return 0.2 if 0.2 in vims else (vims[0] if vims else None)
    if not any(math.isclose(wanted, v, rel_tol=1e-12) for v in vims):
        raise SweepError(f"--fig6-vim: {wanted:g} is not a v_im of the sweep; allowed: "
                         + (", ".join(f"{v:g}" for v in sorted(vims)) or "(the sweep sets no vim)"))
    return next(v for v in vims if math.isclose(wanted, v, rel_tol=1e-12))


def _dry_run(plan) -> int:
    todo = {j["name"] for j in plan.todo}
    left = {j["name"] for j in plan.left}
    if plan.table is not None:
        print(f"results table {plan.table}: {len(plan.jobs) - len(plan.left)} of {len(plan.jobs)} runs recorded, "
              f"{len(plan.todo)} to run now")
    for j in plan.jobs:
        if j["name"] in todo:
            state, folder = plan.where[j["name"]]
            state = (f"done ({folder.name})" if state == "done" else
                     "pending" + (f" (into {folder.name})" if folder.name != j["name"] else ""))
        else:
            state = "not selected" if j["name"] in left else "in table"
        print(j["name"], state, j["variables"])
    return 0


if __name__ == "__main__":
    from lammps_plugin.cli import run_main

    sys.exit(run_main(main))
