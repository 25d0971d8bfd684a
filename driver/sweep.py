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
(both committed; paths relative to the repository root)::

     "table": "docs/study/runs.csv", "series": "docs/study/nagg",
     "forces": "docs/study/fn",                       # optional: final F_n/F_C per run (Fig. 9)
     "order": ["charge_seed", "case", "vim", "rot"]   # optional: what runs first

Each finished run's row goes into the table at once, its exact N_agg(t) series into the
series folder, and runs found in the table are skipped: the study resumes from what is
committed even when the run folders are gone (``--only AXIS=V1,V2`` runs only those,
e.g. ``--only case=kp1,kp10 --only charge_seed=2``; ``--limit N`` runs at most N of the pending
runs; ``--retry-failed`` redoes the table's failed rows).

A run is finished iff its folder holds ``summary.json``: runs are written into
``<name>.partial`` and renamed when complete, so a run killed half way is detected,
removed and redone, never counted.  Runs execute on a local process pool
(``--workers``) or, with ``--scheduler``, on a ``dask.distributed`` cluster (the same
run function; ``--scheduler local`` starts a LocalCluster).  Results:
``results.csv`` (one row per run, from analysis/impact_stats.py) and ``theta_fr.csv``
(mean and standard deviation over the parallel runs per (v_im, case) of Theta_fr,
f_C,id, f_C,op, Delta U/U0, D_f of the largest fragment, and
DeltaTheta_fr = Theta_fr,neutral - Theta_fr,case, Eq. 26); ``--plot`` writes the
paper's Figs. 6, 7(a)/(b) and 11(a)/(b) as PNGs.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import _bootstrap  # noqa: E402

_bootstrap.reexec_in_venv()

ROOT = _bootstrap.ROOT


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sweep", help="sweep description (JSON)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--scheduler", help="dask.distributed scheduler address, or 'local' for a LocalCluster")
    p.add_argument("--plot", action="store_true", help="Figs. 6, 7(a,b), 11(a,b) as PNGs in the sweep folder")
    p.add_argument("--fig6-vim", type=float, default=0.2, help="v_im of the N_agg(t) plot (Fig. 6) [m/s]")
    p.add_argument("--dry-run", action="store_true", help="list the runs (and which are pending) and exit")
    p.add_argument("--table", help="results table (CSV) to resume from and write to; overrides the file's 'table'")
    p.add_argument("--limit", type=int, help="run at most this many pending runs")
    p.add_argument("--only", action="append", default=[], metavar="AXIS=V1,V2",
                   help="run only the runs with these values of an axis (or case=NAME,...); repeatable")
    p.add_argument("--retry-failed", action="store_true", help="redo the runs the table records as failed")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    from lammps_plugin.sweep import (_resolve, failed_runs, pending, plot, plot_nagg, read_table, run_sweep, select,
                                     validate)

    if a.limit is not None and a.limit < 0:
        print(f"error: --limit: {a.limit}; allowed: >= 0", file=sys.stderr)
        return 2
    only = {}
    for item in a.only:
        axis, eq, values = item.partition("=")
        if not eq or not axis or not values:
            print(f"error: --only: {item!r}; allowed: AXIS=V1,V2,... (an axis of the sweep, or case)", file=sys.stderr)
            return 2
        only.setdefault(axis, []).extend(v for v in values.split(",") if v)
    try:
        spec = json.loads(Path(a.sweep).read_text())
        jobs = validate(spec)
        table = a.table or spec.get("table")
        left = pending(jobs, read_table(_resolve(table)), a.retry_failed) if table else jobs
        todo = select(left, spec, only)
    except OSError as exc:
        print(f"error: sweep file {a.sweep}: {exc.strerror}", file=sys.stderr)
        return 2
    except json.JSONDecodeError as exc:
        print(f"error: sweep file {a.sweep}: not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}",
              file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if a.dry_run:
        names, unselected = {j["name"] for j in todo}, {j["name"] for j in left}
        for j in jobs:
            state = "pending" if j["name"] in names else "not selected" if j["name"] in unselected else "in table"
            print(j["name"], state, j["variables"])
        return 0
    if table:
        print(f"results table {table}: {len(jobs) - len(left)} of {len(jobs)} runs recorded, "
              f"{len(todo) if a.limit is None else min(len(todo), a.limit)} to run now")
    rows, agg = run_sweep(spec, a.workers, a.scheduler, progress=not a.no_progress, table=table,
                          retry_failed=a.retry_failed, limit=a.limit, only=only)
    print(f"{'v_im':>6} {'case':>10} {'runs':>4} {'Theta_fr':>15} {'DTheta_fr':>9} {'f_C,id':>7} {'f_C,op':>7} "
          f"{'dU/U0':>15} {'D_f':>5}")
    for r in agg:
        print(f"{r['vim']:6.3f} {r['case']:>10} {r['n_runs']:4d} {r['theta_fr_mean']:6.3f} +- {r['theta_fr_std']:5.3f} "
              f"{r['delta_theta_fr']:9.3f} {r['f_C_id_mean']:7.3f} {r['f_C_op_mean']:7.3f} "
              f"{r['dU_over_U0_mean']:6.2f} +- {r['dU_over_U0_std']:5.2f} {r['df_largest_mean']:5.2f}")
    out = Path(spec["out"]) if Path(spec["out"]).is_absolute() else ROOT / spec["out"]
    print(f"tables: {out / 'results.csv'}, {out / 'theta_fr.csv'}")
    if a.plot:
        paths = plot(agg, out)
        f6 = plot_nagg(out, a.fig6_vim)
        print("plots:", ", ".join(str(p) for p in paths + ([f6] if f6 else [])))
    failed = failed_runs(out)
    for r in failed:
        print(f"error: run {r['name']} failed, not counted: {r['error']}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
