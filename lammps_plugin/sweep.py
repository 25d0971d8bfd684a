"""Running a parameter sweep of a deck (library part of ``driver/sweep.py``; see its docstring).

Everything is checked before anything runs (:func:`prepare`, :class:`Plan`); :func:`run_sweep`
runs the pending runs in local worker processes or on a ``dask.distributed`` cluster, writes
each finished run to the results table (and its N_agg(t) series and forces) and the per
(v_im, case) averages of :func:`aggregate`; :func:`failed_runs` reads back the failed ones.

The sweep description (the sweep file, :data:`SCHEMA`, :class:`SweepError`) is
:mod:`lammps_plugin.sweep_spec`, the run folders (:func:`locate`, :func:`run_one`) are
:mod:`lammps_plugin.sweep_folders`; their names are re-exported here, so that callers (and
``dask.distributed`` workers, for the run function) keep importing them from this module.
"""
from __future__ import annotations

import fcntl
import os
import signal
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from .results_table import case_order as _case_order

# the one reader and writer of results tables; read_table and write_csv are re-exported here
# only because driver/study_report.py (read_table) and benchmarks/two_sphere_energy.py
# (write_csv) still import them from this module
from .results_table import read_table, write_csv  # noqa: F401
# the sweep description and the run folders, re-exported: callers import these from here
from .sweep_folders import RUN_FILES, _claim, locate, run_one  # noqa: F401
from .sweep_spec import (REQUIRED, RESOLVED, ROOT, SCHEMA, SweepError, _deck_path, _resolve,  # noqa: F401
                         changed, check_schema, expand, load, pending, select, validate)


class SweepCrashed(SweepError):
    """A worker process died (a crash in LAMMPS, out of memory): the sweep stopped, its finished runs recorded."""


class SweepInterrupted(Exception):
    """Ctrl-C (or SIGTERM) stopped the sweep; ``recorded`` runs of it are in its table or folders."""

    def __init__(self, recorded: int):
        super().__init__(f"interrupted; {recorded} run{'' if recorded == 1 else 's'} recorded")
        self.recorded = recorded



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



def _write_series(folder: Path, name: str, series: dict) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    a = np.column_stack([series["t_s"], series["n_agg"], series["n_id"], series["n_op"]])
    np.savetxt(folder / f"{name}.csv", a, fmt=["%.9g", "%d", "%d", "%d"], delimiter=",",
               header="t_s,n_agg,n_id,n_op", comments="")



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


def _worker_init(threads: int):
    """A pool worker: numba threads = this machine's cores / the workers (set before numba is
    imported: spawned workers import it with their first run), and the signals of _ignore_sigint."""
    n = max(1, int(threads))
    os.environ["NUMBA_NUM_THREADS"] = str(n)
    if "numba" in sys.modules:          # imported already: its pool is sized, use n of it
        import numba
        numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
    _ignore_sigint()


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):   # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _ignore_sigint():
    """Pool workers leave Ctrl-C to the sweep (which stops them), so that none prints a traceback;
    SIGTERM (the sweep stopping them) ends them at once.  They are started with both signals
    blocked (:class:`_Deferred` around the pool's start), so that none arrives before this runs."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})


def _quiet_resource_tracker() -> None:
    """Start multiprocessing's resource tracker (if it is not running) with its "leaked semaphore"
    warning off: a stopped sweep kills its workers, whose pool locks the tracker then removes with
    a warning that would follow the sweep's one interrupt line (the tracker takes -W options from
    sys.warnoptions)."""
    from multiprocessing import resource_tracker

    opt = "ignore:resource_tracker:UserWarning"
    sys.warnoptions.append(opt)
    try:
        resource_tracker.ensure_running()
    finally:
        sys.warnoptions.remove(opt)


def _stop_pool(ex) -> None:
    """Cancel what has not started and stop the workers (SIGTERM, then SIGKILL after 3 s):
    the runs in flight stay in their ``.partial`` folders, which the next sweep continues from
    their last checkpoint (:func:`.sweep_folders._resumed`)."""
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

            import multiprocessing

            # fresh interpreters, not forks: a fork of a process whose numba (or BLAS) threads are
            # running can deadlock in the child on a lock one of them held (it did, under pytest);
            # the blocked signal mask survives the exec
            _quiet_resource_tracker()
            with _Deferred():   # the workers start with SIGINT/SIGTERM blocked (see _ignore_sigint)
                ex = ProcessPoolExecutor(max(1, workers), mp_context=multiprocessing.get_context("spawn"),
                                         initializer=_worker_init, initargs=(_cores() // max(1, workers),))
                futures = {ex.submit(run_one, deck, str(out), j, rerun_changed): j for j in todo}
            try:
                for fut in tqdm(as_completed(futures), total=len(todo), desc="runs", disable=not progress):
                    try:
                        _take(fut, futures[fut], finished, failed_row, skipped)
                    except BrokenProcessPool:
                        busy = [j["name"] for j in todo if j["name"] not in rows and plan.where[j["name"]][0] == "new"
                                and _claim(plan.where[j["name"]][1]).exists()]   # a dead run leaves its claim
                        _stop_pool(ex)
                        raise SweepCrashed("a worker process died abruptly (a crash or out of memory) while running "
                                         + (", ".join(busy) or "a run") + f"; {recorded()} runs recorded; rerun the "
                                         "same command to continue (with --workers 1 to see which run)") from None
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


def _take(fut, job, finished, failed_row, skipped) -> None:
    """One finished run (a pool's or Dask's future): its row recorded (``finished``); a run that
    raised recorded as a failed row; a folder in the way found late (another sweep) not run but
    said at the end (``skipped``); an interrupted run a KeyboardInterrupt; a dead worker pool's
    error passed on."""
    from concurrent.futures.process import BrokenProcessPool

    try:
        row = fut.result()
    except BrokenProcessPool:
        raise
    except SweepError as exc:
        skipped.append(str(exc))
        return
    except Exception as exc:
        if type(exc).__name__ == "RunInterrupted":
            raise KeyboardInterrupt from None
        row = failed_row(job, exc)
    finished(row)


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
            _take(fut, futures[fut], finished, failed_row, skipped)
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
