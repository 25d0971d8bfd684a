#!/usr/bin/env python3
"""Cost of a held-force callback over a whole run: the compiled kernel on frames of a real run.

    python3 benchmarks/bench_held_frames.py RUN_FOLDER [--against REV] [--frames 40] [--repeats 7] [--debt F]

What 1.7 M held callbacks of a full impact cost depends on what the run looks like at each of
them: one agglomerate, fragments flying apart, fragments resting on the wall.  This takes
``--frames`` frames spread evenly over RUN_FOLDER's atoms.dump (a charged run with
``bem_adapt`` > 0, e.g. the paper scene of docs/performance.md), makes each the last solve
(:class:`lammps_plugin.update_rule.HoldState` of its positions; patch radii as the coupling
takes them) and times one held callback a while later: the positions moved on their dumped
velocities by j callbacks (``bem_every`` steps each), j log-uniform in 1..200 (seeded), the
range between two solves of such a run.  The kernel timed is the compiled callback's own,
``coupling.gather_and_hold`` (gather by id, fit the fragments' rotations, measure m, write the
forces), in a numba loop, median of ``--repeats`` rounds of ~20 ms.  ``--against REV`` (a git
revision of this repository) times REV's kernel on the same states, the two interleaved round
by round in this process (REV's package extracted by ``git archive`` and imported under another
name), and counts the states where the two decide differently (hold or re-solve).  ``--debt F``
(0 <= F < 1) gives every sphere a held motion a_i drawn uniformly from [0, F eps) (seeded), as
local re-solves (``bem_local 1``) leave them: each pair then holds only below eps - max(a_i, a_j).

The mean over the frames is the run-average cost of a held callback, inside the callback (as
the callback's own time-stamp counter measures it: no LAMMPS overhead), one thread; times the
run's ``n_bem_skipped`` it is what its held callbacks cost.  Ctrl-C stops with one line (exit 130).
"""
from __future__ import annotations

import argparse
import inspect
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from lammps_plugin.cli import Parser, interruptible  # noqa: E402  one-line errors, exit 2


def import_coupling(rev: str, where: Path):
    """REV's coupling and update_rule modules (:func:`revision.import_revision`)."""
    from revision import import_revision

    return import_revision(rev, where, "coupling", "update_rule")


def kernel(coupling, update_rule):
    """(make_args(x, x_last, radii, rp, eps, forces, debt=None) -> args, loop(k, *args) -> m) for one version
    of the held kernel; versions before the grouped fragments take no members/first."""
    from numba import njit

    gh = coupling.gather_and_hold
    grouped = "members" in inspect.signature(gh.py_func).parameters

    def make_args(x, x_last, radii, rp, eps, forces, debt=None):
        n = len(x)
        st = update_rule.HoldState(x_last, forces, radii, rp, eps, debt=debt)
        ids = np.arange(1, n + 1, dtype=np.int64)
        common = (x, ids.copy(), np.arange(n, dtype=np.int64), ids, np.empty((n, 3)), st.pos_last,
                  st.forces_last, st.pi, st.pj, st.inv_d2, st.gfar, st.labels)
        groups = (st.members, st.first) if grouped else ()
        return common + groups + (st.R, st.params, radii, np.zeros((n, 3)), st.debt), st

    if grouped:
        @njit
        def loop(k, x, tag, order, ids, pos, pl, fl, pi, pj, inv, gfar, lab, mem, fst, R, params, radii, f, debt):
            m = 0.0
            for _ in range(k):
                m = gh(x, tag, order, ids, pos, pl, fl, pi, pj, inv, gfar, lab, mem, fst, R, params, radii, f, debt)[4]
            return m
    else:
        @njit
        def loop(k, x, tag, order, ids, pos, pl, fl, pi, pj, inv, gfar, lab, R, params, radii, f, debt):
            m = 0.0
            for _ in range(k):
                m = gh(x, tag, order, ids, pos, pl, fl, pi, pj, inv, gfar, lab, R, params, radii, f, debt)[4]
            return m
    return make_args, loop


def states(run_dir: Path, frames: int, seed: int):
    """Yield (frame index, t [s], x_last, x, patch radii, rp, eps) for ``frames`` frames of the run."""
    from lammps_plugin.coupling import BEMSettings, patch_shell_radii
    from lammps_plugin.postprocess.runfolder import load_run

    run = load_run(run_dir, need_contacts=False)
    var = run.variables
    eps, every = float(var.get("bem_adapt", 0) or 0), int(float(var.get("bem_every", 40)))
    if not (float(var.get("charged", 0) or 0) == 1 and eps > 0):
        raise ValueError(f"{run_dir}: not a charged run with the adaptive rule (charged {var.get('charged')}, "
                         f"bem_adapt {var.get('bem_adapt')}); the held callbacks need both")
    cols = run.atoms.columns
    for c in ("vx", "vy", "vz"):
        if c not in cols:
            raise ValueError(f"{run_dir / 'atoms.dump'}: has no {c} column; the states need the velocities")
    settings = BEMSettings()
    settings.rp = float(var.get("rp", settings.rp))
    settings.dbl = float(var.get("dbl", settings.dbl))
    rng = np.random.default_rng(seed)
    picks = np.unique(np.linspace(0, len(run.atoms) - 1, frames).round().astype(int))
    dt = run.dt_s
    for k in picks:
        rows = run.atoms.rows(int(k))
        rows = rows[np.argsort(rows[:, cols.index("id")])]
        ids = rows[:, cols.index("id")].astype(np.int64)
        x_last = np.ascontiguousarray(rows[:, [cols.index(c) for c in ("x", "y", "z")]])
        v = rows[:, [cols.index(c) for c in ("vx", "vy", "vz")]]
        radii = patch_shell_radii(rows[:, cols.index("radius")], settings, ids)
        j = float(np.exp(rng.uniform(0.0, np.log(200.0))))
        x = np.ascontiguousarray(x_last + v * dt * every * j)
        yield int(k), float(run.atoms.steps[k]) * dt, x_last, x, radii, settings.rp, eps


def timed(loop, args, k):
    t = time.perf_counter()
    loop(k, *args)
    return (time.perf_counter() - t) / k


def table(run_dir, frames, repeats, against, seed, debt_frac=0.0):
    from lammps_plugin import coupling, update_rule
    from lammps_plugin.postprocess.runfolder import load_summary

    new = kernel(coupling, update_rule)
    old = kernel(*against) if against is not None else None
    head = "| frame | t [ms] | fragments | far pairs measured | held | this tree [us] |"
    print(head + (" REV [us] | REV / this |" if old else ""))
    print("|---" * (6 + (2 if old else 0)) + "|")
    rng = np.random.default_rng(seed + 1)
    t_new, t_old, differ = [], [], 0
    for k, t, x_last, x, radii, rp, eps in states(run_dir, frames, seed):
        forces = rng.standard_normal(x.shape)
        debt = rng.uniform(0.0, debt_frac * eps, len(x)) if debt_frac > 0 else None
        a_new, st = new[0](x, x_last, radii, rp, eps, forces, debt)
        r = coupling.gather_and_hold(*a_new)
        held, status = r[4] < eps and r[3] >= 0.0, r[5]
        versions = [(new[1], a_new)]
        if old:
            a_old, _ = old[0](x, x_last, radii, rp, eps, forces, debt)
            r_old = against[0].gather_and_hold(*a_old)
            differ += (r_old[4] < eps and r_old[3] >= 0.0) != held
            versions.append((old[1], a_old))
        for loop, args in versions:
            loop(1, *args)                              # compile
        kk = max(1, int(0.02 / max(timed(new[1], a_new, 10), 1e-9)))
        runs = [[] for _ in versions]
        for _ in range(repeats):
            for i, (loop, args) in enumerate(versions):
                runs[i].append(timed(loop, args, kk))
        tn = statistics.median(runs[0])
        t_new.append(tn)
        row = (f"| {k} | {1e3 * t:.2f} | {st.R.shape[0]} | {'yes' if status else 'no'} | "
               f"{'yes' if held else 'no'} | {1e6 * tn:.2f} |")
        if old:
            to = statistics.median(runs[1])
            t_old.append(to)
            row += f" {1e6 * to:.2f} | {to / tn:.2f} |"
        print(row, flush=True)
    s = load_summary(Path(run_dir))
    n = int(s.get("n_bem_skipped", 0))
    print(f"\nmean over {len(t_new)} frames: this tree {1e6 * np.mean(t_new):.2f} us a held callback"
          f" -> {n:,} held callbacks of the run: {n * np.mean(t_new):.1f} s", end="")
    if old:
        print(f"; REV {1e6 * np.mean(t_old):.2f} us -> {n * np.mean(t_old):.1f} s "
              f"(ratio of means {np.mean(t_old) / np.mean(t_new):.2f}); decisions differing: {differ}", end="")
    print(f" (the run's own bem_held_time_s: {s.get('bem_held_time_s', 'not recorded')})")


def main(argv=None):
    p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", metavar="RUN_FOLDER")
    p.add_argument("--against", metavar="REV")
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--debt", type=float, default=0.0, metavar="F")
    a = p.parse_args(argv)
    for name in ("frames", "repeats"):
        if getattr(a, name) < 1:
            p.error(f"argument --{name}: {getattr(a, name)}; allowed: integers >= 1")
    if not 0.0 <= a.debt < 1.0:
        p.error(f"argument --debt: {a.debt}; allowed: 0 <= F < 1")
    if not Path(a.run).is_dir():
        p.error(f"RUN_FOLDER {a.run!r}: no such folder; allowed: a run folder (driver/run.py --out)")
    from lammps_plugin.postprocess.runfolder import AnalysisError

    with tempfile.TemporaryDirectory() as tmp:
        against = None
        try:
            if a.against:
                against = import_coupling(a.against, Path(tmp))
            next(iter(states(Path(a.run), 1, a.seed)))         # the folder's faults before any timing
        except (ValueError, AnalysisError) as exc:
            p.error(str(exc))
        return interruptible(lambda: table(Path(a.run), a.frames, a.repeats, against, a.seed, a.debt))


if __name__ == "__main__":
    sys.exit(main())
