"""The run folders of a sweep: where a job's run is, running one job into its folder, and
what the sweep made, and nothing else, it may remove.

A run is written into ``<out>/<name>.partial`` (created by
:func:`lammps_plugin.runner.run_deck`; beside it ``<name>.partial.claim``, written and locked
before the run, says the sweep made it) and renamed ``<out>/<name>`` once finished.  A run
writes a checkpoint every tenth of its length; a ``.partial`` folder of a sweep that was stopped
or killed is continued from its last checkpoint by the next sweep (:func:`_resumed`), or redone
when it has none.  The sweep removes only a ``.partial`` folder whose claim it finds, that no
live process holds and that holds nothing but a run's own files (:data:`RUN_FILES`); any other
folder in its way is refused, never deleted or overwritten.  A failed run's folder is kept as
``<name>.failed`` (``.failed2``, ...).  A finished folder whose run had other variables
than its job (the sweep file changed) is refused, or with ``rerun_changed`` kept and the run
redone into ``<name>.rerun2`` (``.rerun3``, ...).

:func:`run_one` is the function local workers and ``dask.distributed`` workers run; it is
also importable as ``lammps_plugin.sweep.run_one``.
"""
from __future__ import annotations

import fcntl
import fnmatch
import json
import os
import shutil
import time
from pathlib import Path

from .sweep_spec import SweepError, changed

#: the files a run writes into its folder (lammps_plugin.runner, the decks' dumps): a ``.partial``
#: folder holding anything else holds something of the user's and is never removed
RUN_FILES = ("log*.lammps", "log.cite", "*.dump", "summary.json", "summary.json.tmp", "FAILED", "run.lock",
             "checkpoint.json", "checkpoint.json.tmp", "checkpoint*.restart", "bem_state*.npz")


def _partial(folder: Path) -> Path:
    return folder.with_name(folder.name + ".partial")


def _claim(folder: Path) -> Path:
    """The sweep's claim on ``<folder>.partial``: written (and locked while the run lives)
    before run_deck creates the folder."""
    return folder.with_name(folder.name + ".partial.claim")


def _claim_holder(claim: Path) -> str | None:
    """Who holds the lock on a claim (a live run), or None."""
    from .locks import holder

    text = holder(claim)
    if text is None:
        return None
    try:
        who = json.loads(text or "{}").get("pid")
    except (ValueError, AttributeError):
        who = None
    return f"process {who}" if who else "another process"


def _partial_fault(folder: Path, holding_claim: bool = False) -> str | None:
    """Why ``<folder>.partial`` (a run cut short) may not be removed to redo the run, or None:
    it must carry the sweep's claim, no live process may hold that claim, and it may hold only
    a run's own files (:data:`RUN_FILES`)."""
    part, claim = _partial(folder), _claim(folder)
    if not part.exists() and not part.is_symlink():
        return None
    if part.is_symlink() or not part.is_dir():
        return f"run folder {part} is not a folder the sweep made; move it away (the sweep removes only what it made)"
    if not claim.exists():
        return (f"run folder {part} exists but carries no claim of this sweep ({claim.name}): not made by it; "
                "move it away (the sweep removes only what it made)")
    who = None if holding_claim else _claim_holder(claim)
    if who:
        return f"run folder {part} is being written by {who} (another sweep); wait for it to end or give this sweep another out"
    foreign = sorted(p.name for p in part.iterdir()
                     if p.is_symlink() or not p.is_file() or not any(fnmatch.fnmatch(p.name, f) for f in RUN_FILES))
    if foreign:
        shown = ", ".join(foreign[:3]) + (f", ... ({len(foreign)})" if len(foreign) > 3 else "")
        return (f"run folder {part} holds {shown}, which a run does not write; move it away or remove those "
                "(the sweep removes only what it made)")
    return None


def _folder_fault(folder: Path, job: dict, defaults: dict, deck: Path) -> tuple[str, str] | None:
    """None if ``folder`` holds this job's finished run; else ("foreign", why) for a folder
    that is not a finished run, or ("changed", why) for a run with other variables."""
    if folder.is_symlink() or not folder.is_dir():
        return "foreign", f"run folder {folder} is not a folder; move it away (the sweep never overwrites it)"
    s = folder / "summary.json"
    try:
        summary = json.loads(s.read_text())
        status = summary.get("status", "?")
    except FileNotFoundError:
        return "foreign", (f"run folder {folder} exists but holds no summary.json: not a finished run of this sweep; "
                           "move it away or give the sweep another out (the sweep never removes what it did not make)")
    except (OSError, ValueError, AttributeError):
        return "foreign", f"run folder {folder}: its summary.json cannot be read; move the folder away"
    if status != "ok":
        return "foreign", (f"run folder {folder} holds a run whose status is {status!r}, not a finished run of this "
                           "sweep; move it away")
    ran = Path(str(summary.get("deck", ""))).name
    if ran != deck.name:
        return "changed", (f"run folder {folder}: run {job['name']} was run with deck {ran}, the sweep file says "
                           f"{deck.name}")
    diff = changed(job["variables"], summary.get("variables", {}), defaults, summary.get("overrides", {}))
    if diff:
        k, old, says = diff
        return "changed", f"run folder {folder}: run {job['name']} was run with {k} = {old}, the sweep file {says}"
    return None


def locate(out, job: dict, defaults: dict, deck, rerun_changed: bool = False) -> tuple[str, Path]:
    """Where a job's run is: ``("done", folder)`` for its finished run (``<out>/<name>``, or a
    rerun ``<name>.rerun<k>``), else ``("new", folder)`` for the folder to run it into.
    Refused (:class:`SweepError`): a folder in the way that is not a finished run of the sweep,
    a finished run with other variables (unless ``rerun_changed``: a new ``.rerun<k>`` folder,
    the old one kept), or a ``.partial`` folder the sweep may not remove (:func:`_partial_fault`)."""
    out, deck = Path(out), Path(deck)
    first, k = None, 1
    while True:
        folder = out / (job["name"] if k == 1 else f"{job['name']}.rerun{k}")
        if not folder.exists() and not folder.is_symlink():
            break
        fault = _folder_fault(folder, job, defaults, deck)
        if fault is None:
            return "done", folder
        kind, why = fault
        if kind == "foreign":
            raise SweepError(why)
        first = first or why
        k += 1
    if first and not rerun_changed:
        raise SweepError(f"{first}; pass --rerun-changed to run it again into a new folder (that one is kept), "
                         "or give the sweep another out")
    why = _partial_fault(folder)
    if why:
        raise SweepError(why)
    return "new", folder


def _free(path: Path) -> Path:
    """``path``, or ``path2``, ``path3``, ... : the first that does not exist."""
    k = 1
    while True:
        p = path if k == 1 else path.with_name(f"{path.name}{k}")
        if not p.exists() and not p.is_symlink():
            return p
        k += 1


def _keep_failed(folder: Path, left) -> Path | None:
    """Move what a failed run left (its ``.partial`` folder, or the ``.partial.failed`` one of
    an older runner) to ``<folder>.failed`` (``.failed2``, ...: none replaced); return where it is."""
    for src in [Path(left)] if left else [_partial(folder), folder.with_name(folder.name + ".partial.failed")]:
        if src.is_dir() and src.parent == folder.parent and src.name.startswith(folder.name + ".partial"):
            dst = _free(folder.with_name(folder.name + ".failed"))
            try:
                os.rename(src, dst)
                return dst
            except OSError:
                return src
    return None


#: a sweep's run writes a checkpoint every this many of its 100 chunks (runner.run_deck), so that
#: a sweep stopped or killed mid-run continues that run from it (:func:`_resumed`)
CHECKPOINT_EVERY = 10


def _resumed(deck: Path, job: dict, part: Path) -> bool:
    """Continue a run cut short (killed, interrupted: ``part`` with its ``checkpoint.json``) from
    its last checkpoint; False when there is none to continue (no folder, no checkpoint, or one
    the runner refuses before stepping: another job's variables, a damaged file), and the caller
    runs the job afresh.  The summary then counts the steps and wall time of both pieces
    (``resumed_from_step``); the trajectory is another realization than an uninterrupted run's at
    round-off (LAMMPS re-initialises from the restart file), as a resumed run from the command line is."""
    from .runner import run_deck

    if not (part / "checkpoint.json").is_file():
        return False
    try:
        run_deck(deck, job["variables"], part, progress=False, checkpoint_every=CHECKPOINT_EVERY,
                 resume=True, handle_signals=False)
    except (ValueError, KeyError, OSError) as exc:      # DeckError is a ValueError
        if getattr(exc, "run_dir", None) is not None:   # it had stepped: a real failure
            raise
        return False
    return True


def _run_into(deck: Path, job: dict, folder: Path) -> dict | None:
    """Run a job into ``<folder>.partial`` under the sweep's claim and rename it ``folder``; a
    failed run's row (its folder kept as ``<folder>.failed``), or None when it finished."""
    from .runner import run_deck

    part, claim = _partial(folder), _claim(folder)
    if (part.exists() or part.is_symlink()) and not claim.exists():   # before a claim is written: never ours
        raise SweepError(_partial_fault(folder) or f"run folder {part} exists; move it away")
    fh = open(claim, "a+")
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise SweepError(f"run folder {part} is being written by another process (another sweep); wait for it "
                             "to end or give this sweep another out") from None
        why = _partial_fault(folder, holding_claim=True)
        if why:
            raise SweepError(why)
        fh.seek(0)
        fh.truncate()
        fh.write(json.dumps({"made_by": "lammps_plugin.sweep", "run": job["name"], "pid": os.getpid(),
                             "started": time.strftime("%Y-%m-%dT%H:%M:%S")}))
        fh.flush()
        legacy = folder.with_name(folder.name + ".partial.failed")
        if legacy.is_dir():        # an older runner replaced this name on every failure: keep it
            os.rename(legacy, _free(folder.with_name(folder.name + ".failed")))
        try:
            if not _resumed(deck, job, part):
                if part.exists():  # a run cut short before its first checkpoint: the sweep's own, redone
                    shutil.rmtree(part)
                run_deck(deck, job["variables"], part, progress=False, checkpoint_every=CHECKPOINT_EVERY,
                         handle_signals=False)
        except Exception as exc:
            if type(exc).__name__ == "RunInterrupted":     # Ctrl-C / SIGTERM: not a failure, not recorded
                raise
            where = _keep_failed(folder, getattr(exc, "run_dir", part))
            if not part.exists():
                claim.unlink(missing_ok=True)
            return {"case": job["case"], "name": job["name"], "status": "failed",
                    "error": f"{type(exc).__name__}: {exc}", **job["variables"], "run": str(where or "")}
        if folder.exists() or folder.is_symlink():
            raise SweepError(f"run folder {folder} appeared while its run was written to {part.name}; "
                             f"the finished run stays in {part.name}")
        os.rename(part, folder)
        claim.unlink(missing_ok=True)
        return None
    finally:
        fh.close()


def run_one(deck: str, out: str, job: dict, rerun_changed: bool = False) -> dict:
    """Run one job unless finished; return its row of results (used locally and on Dask):
    the job's variables, the statistics of :class:`ImpactStats`, cost, and under the key
    ``"_series"`` the exact N_agg(t) series (:meth:`ImpactStats.series`).  Where the run goes
    and what is refused: :func:`locate`; a failed run's row has ``status`` failed, the
    ``error`` and, under ``run``, its folder (empty when bad input stopped it before one)."""
    from .postprocess import impact_stats
    from .runner import deck_variables

    state, final = locate(out, job, deck_variables(Path(deck)), deck, rerun_changed)
    if state == "new":
        failed = _run_into(Path(deck), job, final)
        if failed:
            return failed
    st = impact_stats.ImpactStats.from_run(final).run()
    row = {"case": job["case"], "name": job["name"], "status": "ok", **job["variables"], **st.row()}
    row.update(wall_time_s=st.summary["wall_time_s"], steps=st.summary["steps"],
               n_bem_updates=st.summary.get("n_bem_updates", 0), _series=st.series(), _fn=st.fn_over_fc)
    return row

