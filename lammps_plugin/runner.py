"""Run a LAMMPS input deck with LAMMPS-style ``-var`` overrides, into one output folder.

The deck is fed to LAMMPS line by line (``&`` continuations joined); every
top-level ``run N`` is split into chunks so that a progress bar (tqdm) can
follow it, and a slow chunk into pieces of ~``PIECE_SECONDS``, which changes nothing
in the trajectory (``pre no post no`` after the first piece; a ``fix halt`` that
fires ends the chunk loop).  Before the
first run the inputs are checked: unknown variables, missing data files, a
time step above 2 % of the collision time, overlapping particles.
Each run folder receives ``log.lammps``, the deck's dumps and ``summary.json``.
"""
from __future__ import annotations

import json
import math
import os
import re
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import jkr
from .deck import read_commands
from .lammps_loader import new_lammps

INPUTS_DIR = Path(__file__).resolve().parents[1] / "inputs"
#: largest allowed dt_C / tau_C (paper Sec. II F: dt_C/tau_C < 2 %)
MAX_DT_FRACTION = 0.02
#: materials variables that the calibrated damping depends on
MATERIAL_VARS = ("rp", "dbl", "rho", "E", "nu", "e_rest", "gamma")

from .deck_ranges import CHOICES, RANGES, DeckError  # noqa: F401  (the one declared table)
from .deck_ranges import check as check_value

_VAR_RE = re.compile(r"^\s*variable\s+(\S+)\s+index\s+(.*?)\s*(#.*)?$")
_INCLUDE_RE = re.compile(r"^\s*include\s+(\S+)")


def _substitute(s: str, values: dict[str, str]) -> str:
    return re.sub(r"\$\{(\w+)\}", lambda m: values.get(m.group(1), m.group(0)), s)


def deck_variables(deck: Path, inputs_dir: Path = INPUTS_DIR) -> dict[str, str]:
    """``index`` variables a deck (and the files it includes) accepts, with defaults."""
    out: dict[str, str] = {}
    seen: set[Path] = set()

    def scan(path: Path):
        path = path.resolve()
        if path in seen or not path.exists():
            return
        seen.add(path)
        for line in read_commands(path.read_text()):
            m = _VAR_RE.match(line)
            if m and m.group(1) not in out:
                out[m.group(1)] = m.group(2).split()[0] if m.group(2) else ""
            m = _INCLUDE_RE.match(line)
            if m:   # relative names: next to the including file (as lammps_plugin.deck reads them)
                inc = Path(_substitute(m.group(1), {"inputs": str(inputs_dir)}))
                scan(inc if inc.is_absolute() else path.parent / inc)

    scan(deck)
    return out


def collision_time(v: float, params: dict[str, float]) -> float:
    """Hertz duration of a particle-particle collision at relative speed ``v`` [s].

    ``tau_C = 2.87 (M^2 / (R E*^2 v))^(1/5)`` with ``M = m/2``, ``R = r_pc/2``: the
    paper's ``(rho^2/(E^2 v))^(1/5) r_p`` scaling (Sec. II F) with its prefactor.
    """
    rp, rpc = params["rp"], params["rp"] + params["dbl"]
    m = 4.0 / 3.0 * math.pi * rp**3 * params["rho"]
    E_star = jkr.effective_modulus(params["E"], params["nu"])
    return 2.87 * ((m / 2) ** 2 / (rpc / 2 * E_star**2 * v)) ** 0.2


def calibrated_damping(params: dict[str, float]) -> tuple[float, float]:
    """(eta_pp, eta_pw) [kg/s] of LAMMPS ``damping velocity`` fitted to Marshall's e(v)."""
    from .calibration import fit_velocity_damping

    return fit_velocity_damping(params)[:2]


@dataclass
class RunResult:
    out_dir: Path
    summary: dict
    lmp: object = field(repr=False, default=None)
    coupling: object = field(repr=False, default=None)


def _same_value(a, b) -> bool:
    """Two variable values equal as a deck reads them (numbers as numbers)."""
    x, y = _float_or_none(a), _float_or_none(b)
    return x == y if x is not None and y is not None else str(a) == str(b)


def _float_or_none(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return None


def run_deck(deck, variables: dict | None = None, out_dir=None, *, progress: bool = True,
             chunks: int = 100, allow_large_dt: bool = False, keep_open: bool = False,
             inputs_dir: Path = INPUTS_DIR, setup_hook=None, checkpoint_every: int = 0,
             resume: bool = False, handle_signals: bool = True) -> RunResult:
    """Run ``deck`` with ``variables`` (name -> value, like ``-var``) into ``out_dir``.

    ``setup_hook(lmp)`` is called just before the first ``run``.
    ``checkpoint_every`` > 0: every that many chunks write ``checkpoint.<step>.restart`` (LAMMPS),
    ``bem_state.<step>.npz`` (charges, last BEM solution) and then ``checkpoint.json`` (naming
    them) into ``out_dir``.
    ``resume``: continue the run in ``out_dir`` from its checkpoint (its deck when ``deck`` is
    None, its variables: any given one must equal the checkpoint's; the deck must accept
    ``resume``, as ``inputs/impact.lmp`` does); dumps are cut back to the checkpoint step and
    appended to; a finished run is refused.  Returns the folder and the summary; with
    ``keep_open`` the LAMMPS instance stays alive in ``result.lmp`` for inspection.
    ``handle_signals`` (in the main thread): Ctrl-C and SIGTERM stop the run with a checkpoint
    (:class:`StopRequest`); a caller that handles them itself (a sweep's worker) passes False.
    """
    from .parallel import world

    ranks = world()
    held = {}    # rank 0's RunFolder (it holds the lock; not sent to the other ranks)

    def prepare():
        prepared = _prepare(deck, variables, out_dir, progress and ranks.root, inputs_dir, resume, ranks.size)
        folder = RunFolder.claim(prepared["out_dir"], resume)
        held["folder"] = folder
        if prepared["checkpoint"] is not None:
            _truncate_dumps(folder.path, prepared["checkpoint"]["step"])
        prepared["out_dir"] = folder.path
        return prepared

    prepared = ranks.on_root(prepare)
    folder = held.get("folder") or _RankFolder(prepared["out_dir"])
    deck, values, variables, plugin, checkpoint = (prepared[k] for k in ("deck", "values", "variables", "plugin",
                                                                         "checkpoint"))
    stop = StopRequest(active=handle_signals)
    try:
        with stop:
            session = _Session(folder, deck, values, variables, plugin, progress=progress and ranks.root,
                               chunks=chunks, allow_large_dt=allow_large_dt, inputs_dir=inputs_dir,
                               setup_hook=setup_hook, checkpoint_every=checkpoint_every, resume=resume,
                               checkpoint=checkpoint, stop=stop, ranks=ranks)
            return session.run(keep_open)
    except RunInterrupted as exc:
        exc.run_dir = folder.path
        folder.write_status("interrupted", deck, values, variables, f"interrupted at step {exc.step}",
                            step=exc.step, resumable=exc.resumable)
        raise
    except DeckError as exc:   # bad input found once LAMMPS had read the deck: nothing ran
        exc.run_dir = folder.path
        if not folder.stepped:
            if not resume:
                folder.discard()
            exc.run_dir = None
        else:
            folder.write_status("failed", deck, values, variables, f"{type(exc).__name__}: {exc}")
        raise
    except Exception as exc:  # the folder says it failed (summary.json, FAILED); the error goes on up
        exc.run_dir = folder.path
        folder.write_status("failed", deck, values, variables, f"{type(exc).__name__}: {exc}")
        raise
    finally:
        folder.release()


def _prepare(deck, variables, out_dir, progress, inputs_dir, resume, nranks) -> dict:
    """Everything decided before LAMMPS starts (on rank 0): the deck, its variables checked,
    the checkpoint to resume from, the contact plugin, the run folder's path."""
    variables = {k: str(v) for k, v in (variables or {}).items()}
    checkpoint, moved = None, {}
    if deck is None and not resume:
        raise DeckError("deck: no deck given")
    if out_dir is not None:
        RunFolder.refuse_if_live(Path(out_dir))
    if resume:
        if out_dir is None or not (Path(out_dir) / "checkpoint.json").exists():
            raise DeckError(f"resume: no checkpoint.json in {out_dir} (the run wrote none: it was started "
                            "with --checkpoint-every 0, or killed before its first checkpoint)")
        done = Path(out_dir) / "summary.json"
        if done.exists() and json.loads(done.read_text()).get("status") == "ok":
            raise DeckError(f"resume: the run in {out_dir} has finished (summary.json); nothing to resume")
        checkpoint = json.loads((Path(out_dir) / "checkpoint.json").read_text())
        if deck is None:
            deck = checkpoint["deck"]
        elif Path(deck).resolve() != Path(checkpoint["deck"]).resolve():
            raise DeckError(f"resume: the checkpoint in {out_dir} is of deck {checkpoint['deck']}, not {deck}")
        for k, v in variables.items():   # a resumed run keeps its variables: a different one is a mistake
            old = checkpoint["overrides"].get(k)
            if k in RESUME_MAY_CHANGE:
                continue
            if k == "data" and isinstance(v, (str, os.PathLike)):   # recorded absolute (_check_data)
                v = os.path.abspath(v)
            if old is None or not _same_value(old, v):
                raise DeckError(f"resume: {k} = {v} differs from the checkpoint's "
                                f"{k} = {old if old is not None else '(deck default)'}; a resumed run keeps its "
                                f"variables (except {', '.join(RESUME_MAY_CHANGE)})")
        moved = {k: v for k, v in variables.items() if k in RESUME_MAY_CHANGE}
        variables = dict(checkpoint["overrides"])
        variables.update(moved)
        # LAMMPS runs in the run folder: the restart file by its own name (a folder path with
        # a space would split LAMMPS's command line)
        variables["resume"] = checkpoint.get("restart", "checkpoint.restart")
    deck = Path(deck).resolve()
    _check_deck_file(deck)
    accepted = deck_variables(deck, inputs_dir)
    unknown = sorted(set(variables) - set(accepted) - {"inputs"})
    if unknown:
        raise DeckError(
            f"unknown variable(s) {unknown} for deck {deck.name}; it accepts: {', '.join(sorted(accepted))}"
        )
    values = dict(accepted)
    values.update(variables)
    values["inputs"] = str(inputs_dir)
    for name, raw in variables.items():
        if name in RANGES or name in accepted:
            check_value(name, raw)

    if resume and "tmax" in moved and "dtC" in values:     # a new end must lie after the checkpoint
        t_ck = int(checkpoint["step"]) * float(values["dtC"])
        if not float(values["tmax"]) > t_ck:
            raise DeckError(f"tmax: {values['tmax']} s is not after the checkpoint's time {t_ck:.6g} s "
                            f"(step {checkpoint['step']}); allowed on --resume: a tmax > {t_ck:.6g}")
    if "data" in accepted and not resume:
        _check_data(variables, values, accepted)
    plugin = _resolve_contact(variables, values, accepted, verbose=progress)
    _resolve_radii(variables, values, accepted)
    _check_wall_needs_charges(values, accepted)

    # material overrides invalidate the calibrated damping of `contact lammps` unless given
    if any(k in variables for k in MATERIAL_VARS) and not ({"eta_pp", "eta_pw"} & set(variables)) \
            and "eta_pp" in accepted and values.get("contact") == "lammps":
        params = {k: float(values[k]) for k in MATERIAL_VARS}
        eta_pp, eta_pw = calibrated_damping(params)
        variables["eta_pp"], variables["eta_pw"] = f"{eta_pp:.6g}", f"{eta_pw:.6g}"
        values.update(eta_pp=variables["eta_pp"], eta_pw=variables["eta_pw"])

    return {"deck": deck, "values": values, "variables": variables, "plugin": plugin, "checkpoint": checkpoint,
            "out_dir": Path(out_dir) if out_dir else _new_run_dir(deck.stem)}


class RunInterrupted(Exception):
    """Ctrl-C (SIGINT) or SIGTERM stopped the run between two chunks; a checkpoint was written."""

    def __init__(self, step: int, resumable: bool):
        super().__init__(f"interrupted at step {step}")
        self.step, self.resumable = step, resumable


class StopRequest:
    """While active (a ``with`` block, main thread only), SIGINT and SIGTERM only *ask* the run
    to stop: the chunk loop stops at the end of the chunk, and a charged run's callback halts
    LAMMPS at its next update (``Coupling.request_halt``), so that the run stops within a
    chunk, writes a checkpoint and raises :class:`RunInterrupted`.  (An exception raised in a
    ctypes callback is swallowed by ctypes and the run goes on: that is why nothing is raised
    in the handler.)  A second signal raises ``KeyboardInterrupt`` at once."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, active: bool = True):
        self.requested = False
        self.coupling = None
        self.active = active
        self._old = {}

    def _handler(self, signum, frame):
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        if self.coupling is not None:
            self.coupling.request_halt()

    def __enter__(self):
        if self.active and threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()
        return False


class RunFolder:
    """A run's folder, which is the user's: a new run only goes into a folder that does not
    exist or is empty; ``--resume`` only into one that holds a checkpoint.  While the run lives
    it holds an exclusive lock (``run.lock``, flock): a second run into the folder is refused.
    A run that fails writes its failure into its own ``summary.json`` and a ``FAILED`` file and
    touches nothing else (no renaming, no deleting)."""

    LOCK = "run.lock"

    def __init__(self, path: Path, created: bool):
        self.path, self.created = path, created
        self.stepped = False          # set once LAMMPS has taken a step (the run has results)
        self._lock = None

    @classmethod
    def claim(cls, path: Path, resume: bool) -> "RunFolder":
        path = Path(os.path.abspath(path))
        if path.exists() and not path.is_dir():
            raise DeckError(f"out: {path} is a file, not a folder; give --out a new folder")
        created = not path.exists()
        cls.refuse_if_live(path)
        if not resume and not created:
            entries = sorted(p.name for p in path.iterdir())
            if entries:
                what = _describe_folder(path, entries)
                raise DeckError(f"out: {path} already holds {what}; a new run goes into a new or empty folder "
                                "(choose another --out, or --resume to continue a run there)")
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise DeckError(f"out: cannot create the run folder {path}: {exc.strerror}") from None
        folder = cls(path, created)
        folder._acquire()
        return folder

    @classmethod
    def refuse_if_live(cls, path: Path) -> None:
        """A run alive in ``path`` (its lock held) says so before anything else is checked."""
        from .locks import holder

        who = holder(Path(path) / cls.LOCK)
        if who is not None:
            raise DeckError(f"out: another run is writing into {os.path.abspath(path)}"
                            + (f" (pid {who})" if who else "") + "; wait for it to end, or choose another --out")

    def _acquire(self):
        import fcntl

        lock = self.path / self.LOCK
        try:
            fh = open(lock, "a+")
        except OSError as exc:
            raise DeckError(f"out: cannot write into the run folder {self.path}: {exc.strerror}") from None
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.seek(0)
            who = fh.read().strip()
            fh.close()
            raise DeckError(f"out: another run is writing into {self.path}"
                            + (f" (pid {who})" if who else "") + "; wait for it to end, or choose another --out") from None
        self._lock = fh
        fh.seek(0)
        fh.truncate()
        fh.write(str(os.getpid()))
        fh.flush()

    def release(self):
        if self._lock is not None:
            (self.path / self.LOCK).unlink(missing_ok=True)
            self._lock.close()
            self._lock = None

    def discard(self):
        """Remove what this run wrote into the folder it claimed empty (bad input found before
        the first step, so nothing of value): its files, and the folder if the run created it."""
        for p in self.path.iterdir():
            if p.name != self.LOCK and p.is_file():
                p.unlink(missing_ok=True)
        if self.created:
            self.release()
            try:
                self.path.rmdir()
            except OSError:
                pass

    def write_status(self, status: str, deck, values, variables, error: str, **extra):
        """``summary.json`` with ``status`` (failed | interrupted) and the error, and for a failure
        a ``FAILED`` file holding the error line."""
        summary = {"status": status, "error": error, "deck": str(deck), "variables": values,
                   "overrides": variables, **extra}
        try:
            (self.path / "summary.json").write_text(json.dumps(summary, indent=2))
            failed = self.path / "FAILED"
            if status == "failed":
                failed.write_text(error + "\n")
            else:
                failed.unlink(missing_ok=True)
        except OSError:
            pass


class _RankFolder:
    """The run folder as a rank other than 0 sees it: rank 0 owns it (claims, locks, writes
    its status); here only its path and whether the run has stepped."""

    def __init__(self, path: Path):
        self.path, self.stepped = Path(path), False

    def write_status(self, *args, **kwargs):
        pass

    def discard(self):
        pass

    def release(self):
        pass


def _describe_folder(path: Path, entries: list[str]) -> str:
    s = path / "summary.json"
    if s.exists():
        try:
            status = json.loads(s.read_text()).get("status", "?")
        except (OSError, ValueError):
            status = "?"
        return {"ok": "a finished run", "failed": "a failed run", "interrupted": "an interrupted run"}.get(
            status, "a run") + " (summary.json)"
    if "checkpoint.json" in entries:
        return "a killed run (checkpoint.json)"
    shown = ", ".join(entries[:3]) + (f", ... ({len(entries)} entries)" if len(entries) > 3 else "")
    return f"files ({shown})"


def _check_data(variables: dict, values: dict, accepted: dict) -> None:
    """The deck's data file, checked before LAMMPS reads it (:mod:`lammps_plugin.data_file`);
    a relative name given by the user is taken from the working directory (LAMMPS runs in the
    run folder) and recorded as an absolute path."""
    from .data_file import read_checked

    raw = values.get("data")
    if not raw:
        return
    name = _substitute(raw, values)
    if "data" in variables and not os.path.isabs(name):
        name = os.path.abspath(name)
        variables["data"] = values["data"] = name
    if not Path(name).exists():
        raise DeckError(f"data: data file {name} does not exist")
    read_checked(name)


def _check_deck_file(deck: Path) -> None:
    """A deck is an existing text file (LAMMPS input, UTF-8): one line otherwise."""
    if not deck.exists():
        raise DeckError(f"deck: file {deck} does not exist")
    if deck.is_dir():
        raise DeckError(f"deck: {deck} is a folder; give a LAMMPS input file (e.g. inputs/impact.lmp)")
    try:
        deck.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise DeckError(f"deck: {deck} is not a text input file (byte {exc.start} is not UTF-8)") from None
    except OSError as exc:
        raise DeckError(f"deck: cannot read {deck}: {exc.strerror}") from None


def _session_log(out_dir: Path, resume: bool) -> str:
    """The log file of this session: ``log.lammps`` for a fresh run; each resumed session its
    own, ``log.resume.lammps``, ``log.resume2.lammps``, ... (none overwrites another)."""
    if not resume:
        return "log.lammps"
    for k in range(1, 100000):
        name = "log.resume.lammps" if k == 1 else f"log.resume{k}.lammps"
        if not (out_dir / name).exists():
            return name
    raise DeckError(f"resume: {out_dir} holds 100000 resumed sessions' logs already")


class _Session:
    """One session of a run in its folder: the LAMMPS instance on the ranks of ``ranks``
    (lammps_plugin.parallel.World: its communicator, rank 0 writes), the deck read as LAMMPS reads
    it, and what the session has done so far (steps, the set-up check, the electrostatics
    coupling, the step the whole run began at).  LAMMPS runs in the run folder (files by their
    own names: a folder path with a space would split LAMMPS's command line), so the session
    changes the working directory for its duration and puts it back."""

    def __init__(self, folder, deck, values, variables, plugin, *, progress, chunks, allow_large_dt, inputs_dir,
                 setup_hook, checkpoint_every, resume, checkpoint, stop, ranks):
        self.folder, self.out_dir, self.deck = folder, folder.path, deck
        self.values, self.variables, self.plugin = values, variables, plugin
        self.progress, self.chunks, self.allow_large_dt = progress, chunks, allow_large_dt
        self.inputs_dir, self.setup_hook, self.checkpoint_every = inputs_dir, setup_hook, checkpoint_every
        self.resume, self.checkpoint, self.stop, self.ranks = resume, checkpoint, stop, ranks
        self.lmp = None
        self.steps = 0                 # steps run in this session
        self.checked = False           # set-up checks done (before the first run)
        self.coupling = None           # the BEM callback, once the deck declared fix bem
        # a resumed run continues the counts of the session(s) before the checkpoint
        self.start_step = int(checkpoint.get("start_step", 0)) if checkpoint else None
        self.t0 = time.perf_counter()

    def run(self, keep_open: bool) -> RunResult:
        cwd = os.getcwd()
        os.chdir(self.out_dir)
        self.lmp = lmp = new_lammps(log=_session_log(self.out_dir, self.resume), comm=self.ranks.comm)
        try:
            if self.plugin is not None:
                from .contact_plugin import load

                load(lmp, self.plugin)
            for k, v in {**self.variables, "inputs": _lammps_path(self.inputs_dir, self.out_dir, "inputs")}.items():
                lmp.command(f"variable {k} index {_lammps_word(k, v, self.out_dir)}")
            from .deck import DeckSyntaxError, Interpreter

            try:
                Interpreter(lmp, self.on_run).run_file(self.deck)
            except DeckSyntaxError as exc:
                raise DeckError(f"deck {self.deck.name}: {exc}") from None
            if self.checked:
                _dump_final_frame(lmp, self.values)
            summary = self.summary()
            if self.ranks.root:
                (self.out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
        finally:
            os.chdir(cwd)
            if not keep_open:
                lmp.close()
        return RunResult(out_dir=self.out_dir, summary=summary, lmp=lmp if keep_open else None,
                         coupling=self.coupling)

    def on_run(self, n_token: str, extra: str) -> None:
        """Every run of the deck, wherever it sits (lammps_plugin.deck): set-up checks and the
        callback before the first one (and as soon as a run finds fix bem), then the run in
        chunks with progress, stop rule and checkpoints."""
        lmp, checkpoint = self.lmp, self.checkpoint
        nsteps = int(round(float(n_token)))
        first = not self.checked
        if self.start_step is None:
            self.start_step = int(lmp.get_thermo("step"))
        if first:
            _check_setup(lmp, self.values, self.allow_large_dt)
            self.checked = True
        if self.coupling is None and lmp.has_id("fix", "bem"):  # the deck declared the callback
            from .coupling import attach  # neutral scenes never import the BEM

            self.coupling = attach(lmp, "bem", ranks=self.ranks)
            self.stop.coupling = self.coupling
            if self.stop.requested:
                self.coupling.request_halt()
            bem_file = self.out_dir / checkpoint.get("bem_state", "bem_state.npz") if checkpoint else None
            if bem_file is not None and bem_file.exists():
                self.coupling.load_state(bem_file)
        if first and self.setup_hook is not None:
            self.setup_hook(lmp)
        coupling = self.coupling
        # the deck's stop policy: equal-style `settle` [s] if it defines one
        settle = float(lmp.extract_variable("settle")) if lmp.has_id("variable", "settle") else 0.0
        if re.search(r"\bupto\b", extra):  # run N upto: N is a target step
            extra = re.sub(r"\bupto\b", "", extra)
            nsteps -= int(lmp.get_thermo("step"))
        saver = _Checkpointer(lmp, self.out_dir, self.deck, {k: v for k, v in self.variables.items() if k != "resume"},
                              coupling, self.checkpoint_every, self.start_step,
                              self.t0 - (float(checkpoint.get("wall_s", 0.0)) if checkpoint else 0.0),
                              resumable="resume" in self.values, ranks=self.ranks)
        self.folder.stepped = True
        self.steps += _chunked_run(lmp, nsteps, extra, self.chunks, self.progress, settle,
                                   coupling.raise_if_failed if coupling else None, saver, self.stop, self.ranks)

    def summary(self) -> dict:
        """summary.json: the whole run's steps and wall time, those before the checkpoint too."""
        checkpoint, steps_run = self.checkpoint, self.steps
        wall = time.perf_counter() - self.t0
        if checkpoint is not None:
            steps_run += int(checkpoint["step"]) - int(checkpoint.get("start_step", 0))
            wall += float(checkpoint.get("wall_s", 0.0))
        summary = _summary(self.lmp, self.deck, self.values, self.variables, steps_run, wall)
        if checkpoint is not None:
            summary["resumed_from_step"] = int(checkpoint["step"])
        if self.coupling is not None:
            summary.update(self.coupling.stats())
        return summary


CONTACT_MODELS = ("marshall", "lammps")


def data_file_radii(path) -> np.ndarray | None:
    """Particle radii [m] in the Atoms section of a LAMMPS data file of atom_style sphere
    (columns id type diameter density x y z ...), None if the file has another layout."""
    if not Path(path).is_file():
        return None
    lines = Path(path).read_text().splitlines()
    natoms = next((int(ln.split()[0]) for ln in lines[:40] if ln.strip().endswith(" atoms")), None)
    start = next((k for k, ln in enumerate(lines) if ln.split()[:1] == ["Atoms"]), None)
    if natoms is None or start is None:
        return None
    if "#" in lines[start] and lines[start].split("#", 1)[1].strip() not in ("", "sphere"):
        return None
    rows = [ln.split() for ln in lines[start + 1:] if ln.strip()][:natoms]
    try:
        return 0.5 * np.array([float(r[2]) for r in rows])
    except (IndexError, ValueError):
        return None


def _check_wall_needs_charges(values: dict, accepted: dict) -> None:
    """An electrostatic wall or an applied field acts through the electrostatics: with
    ``charged 0`` they would be ignored, so they are refused (one line, naming the variable)."""
    if "charged" not in accepted or _float_or_none(values.get("charged")) != 0.0:
        return
    from .deck_ranges import wall_kappa_value

    if "wall_kappa" in accepted and wall_kappa_value(values.get("wall_kappa", "none")) is not None:
        raise DeckError(f"wall_kappa: {values['wall_kappa']} needs the electrostatics (-var charged 1); "
                        "with charged 0 the wall is inert: allowed there: none")
    if "efield" in accepted and (_float_or_none(values.get("efield")) or 0.0) != 0.0:
        raise DeckError(f"efield: {values['efield']} V/m needs the electrostatics (-var charged 1); "
                        "with charged 0 allowed: 0")


#: impact.lmp's variables "used only when charged = 1" (wall_kappa and efield: checked above)
ELECTROSTATICS_VARS = ("kappa_p", "kappa_0", "npatch", "gmres_tol", "bem_every", "bem_adapt", "bem_local", "sigma0",
                       "charge_seed")


def check_neutral_overrides(deck, variables: dict, given) -> None:
    """A command line that sets (``given``: the names typed) an electrostatics variable of a
    run that is neutral (``charged 0`` in ``variables`` or the deck's default) would be run
    without it: refused, one line naming the variable.  Only for what a user typed
    (driver/run.py): a sweep's ``fixed`` variables reach its neutral cases too, by design.  A
    charged run: ``bem_local 1`` in Coulomb mode is refused the same way (:func:`_check_local_needs_bem`)."""
    accepted = deck_variables(Path(deck).resolve())
    if "charged" not in accepted:
        return
    if _float_or_none(variables.get("charged", accepted["charged"])) != 0.0:
        _check_local_needs_bem(variables, given, accepted)
        return
    for name in ELECTROSTATICS_VARS:
        if name in given and name in accepted:
            how = "-var charged 0" if "charged" in given else "charged 0, the deck's default"
            raise DeckError(f"{name}: {variables[name]} acts only on a charged run and this one is neutral ({how}); "
                            f"add -var charged 1, or leave {name} out")


def _check_local_needs_bem(variables: dict, given, accepted: dict) -> None:
    """``-var bem_local 1`` typed for a charged run in Coulomb mode (kappa_p = kappa_0, no field:
    exact pairwise forces, no surface charge to re-solve) would do nothing: refused, one line.
    Like the neutral check, only for what a user typed."""
    if "bem_local" not in given or not all(k in accepted for k in ("bem_local", "kappa_p", "kappa_0")):
        return
    from .coupling import choose_mode            # the coupling's own rule for Coulomb mode

    def value(k):
        return _float_or_none(variables.get(k, accepted[k]))

    efield = value("efield") if "efield" in accepted else None
    field = [0.0, 0.0, efield] if efield else None
    if value("bem_local") == 1.0 and choose_mode(value("kappa_p"), value("kappa_0"), field) == "coulomb":
        raise DeckError(f"bem_local: 1 re-solves the BEM's surface charges, and with kappa_p = kappa_0 "
                        f"({variables.get('kappa_p', accepted['kappa_p'])}) there are none (Coulomb mode: exact "
                        "pairwise forces at every solve); allowed here: 0")


def _resolve_radii(variables: dict, values: dict, accepted: dict) -> None:
    """Settle ``radii`` (rp|data|auto, inputs/radii.lmp): ``auto`` becomes ``data`` when the
    data file's radii differ from each other (a polydisperse agglomerate: never silently made
    monodisperse) and ``rp`` when they are all equal.  A polydisperse file needs the plugin's
    contact law (``contact lammps`` has one calibrated damping for one radius)."""
    if "radii" not in accepted:
        return
    want = values.get("radii", "auto")
    if want not in ("rp", "data", "auto"):
        raise DeckError(f"radii: value {want!r} is not allowed; allowed: rp, data, auto")
    data = values.get("data")
    r = data_file_radii(_substitute(data, values)) if data else None
    poly = r is not None and r.size > 1 and float(r.max() - r.min()) > 1e-9 * float(r.max())
    if want == "auto":
        want = "data" if poly or r is None else "rp"
    rpc = _float_or_none(values.get("rp")), _float_or_none(values.get("dbl"))
    if want == "rp" and r is not None and None not in rpc and \
            np.any(np.abs(r - (rpc[0] + rpc[1])) > 1e-6 * (rpc[0] + rpc[1])):
        # `set diameter` would resize every particle about its centre: the contacts of the
        # agglomerate (or its overlaps) would be gone before the first step
        sizes = f"radius {r[0]:.4g} m" if not poly else f"radii {r.min():.4g} to {r.max():.4g} m"
        raise DeckError(f"radii: the data file {Path(_substitute(data, values)).name} holds particles of {sizes}, "
                        f"not rp + dbl = {rpc[0] + rpc[1]:.4g} m; resizing them in place would break every "
                        f"contact. Use -var radii data (the file's sizes as they are) or -var rp "
                        f"{float(r.mean()) - rpc[1]:.4g} (r_pc - dbl), or rescale the file")
    if want == "data" and poly and values.get("contact") == "lammps":
        raise DeckError(f"radii: the data file {Path(_substitute(data, values)).name} holds particles of "
                        f"{r.size} radii between {r.min():.4g} and {r.max():.4g} m, which needs contact marshall "
                        "(contact lammps has one damping calibrated for one radius)")
    variables["radii"] = values["radii"] = want


def _resolve_contact(variables: dict, values: dict, accepted: dict, verbose: bool = True):
    """Settle ``contact`` (marshall|lammps) and return the plugin path to load, or None.

    ``marshall`` needs the compiled plugin (built on first use, cached): if it cannot be
    built, a run that asked for ``contact marshall`` explicitly stops with the reason, and
    one that did not falls back to ``contact lammps`` with one line on stderr.  The resolved
    model is recorded in ``variables`` (so a resume uses the same one).
    """
    if "contact" not in accepted:
        return None
    explicit = "contact" in variables
    want = values["contact"]
    if want not in CONTACT_MODELS:
        raise DeckError(f"contact: value {want!r} is not allowed; allowed: marshall, lammps")
    plugin = None
    if want == "marshall":
        from .contact_plugin import PluginBuildError, plugin_path

        try:
            plugin = plugin_path(verbose=verbose)
        except PluginBuildError as exc:
            if explicit:
                raise DeckError(f"contact: marshall needs the compiled contact plugin, which could not "
                                f"be built: {exc}") from None
            print(f"warning: the Marshall-Li contact plugin could not be built ({exc}); "
                  f"this run uses contact lammps", file=sys.stderr, flush=True)
            want = "lammps"
    variables["contact"] = values["contact"] = want
    return plugin


#: the variables a resumed run may change (``--resume -var tmax T``: end the run earlier or later)
RESUME_MAY_CHANGE = ("tmax",)
#: the most steps one LAMMPS `run` command takes (its N is a 32-bit int): longer runs are chunked
MAX_RUN_STEPS = 2**31 - 1
#: the longest one LAMMPS `run` command should take [s, wall]: a chunk whose steps are slow (a
#: BEM-heavy or very large scene: 1 % of a 20 ms run of 1,000 polarizable spheres is ~0.5 h) is
#: run in pieces of about this length, so that a neutral run answers Ctrl-C, the progress bar
#: moves and time-based checkpoints are taken within it.  Pieces change nothing in the trajectory
#: (``pre no post no``); the stop rule still looks only at chunk ends.
PIECE_SECONDS = 30.0
#: steps of a run's first `run` command, which measures how long a step takes
FIRST_PIECE = 1000
#: with checkpoints on, also one whenever this much wall time [s] has passed since the last
#: (a kill loses at most this much of a long run, whatever its chunks cost)
CHECKPOINT_SECONDS = 900.0
SETTLE_KE_RTOL = 1e-3
SETTLE_KE_FLOOR = 1e-9  # relative to the first recorded kinetic energy (a body at rest)


def _settled(history, window: float) -> bool:
    """Nothing changes any more: over the last ``window`` seconds the number of
    contacts is constant and the kinetic energy (translation + rotation) varies by
    less than ``SETTLE_KE_RTOL`` of its value, or less than ``SETTLE_KE_FLOOR`` of the
    run's first kinetic energy (everything at rest, e.g. stuck to the wall)."""
    t_end = history[-1][0]
    if t_end - history[0][0] < window:
        return False
    recent = [h for h in history if h[0] >= t_end - window]
    contacts = {h[1] for h in recent}
    ke = np.array([h[2] for h in recent])
    tol = max(SETTLE_KE_RTOL * ke.max(), SETTLE_KE_FLOOR * history[0][2])
    return len(contacts) == 1 and (ke.max() - ke.min()) <= tol


def _chunked_run(lmp, nsteps: int, extra: str, chunks: int, progress: bool, settle_window: float = 0.0,
                 check=None, saver=None, stop=None, ranks=None) -> int:
    """Run ``nsteps`` in chunks (progress bar), each as LAMMPS `run` commands ("pieces") of
    ~``PIECE_SECONDS`` (at most the chunk, at most twice the piece before); stop early on
    ``fix halt`` or, with
    ``settle_window`` > 0 [s] and a deck that defines ``ncontacts`` and ``erot``, once
    nothing changes any more (:func:`_settled`) — but never before the agglomerate has
    reached the wall, where the deck says where that is (``wall_hit``, an equal-style
    variable > 0 once it has: inputs/impact.lmp).  ``stop`` (:class:`StopRequest`): after a
    signal, write a checkpoint and raise :class:`RunInterrupted`.  On several MPI ranks
    (``ranks``, lammps_plugin.parallel) a signal on any rank stops all, and the stop rule is
    rank 0's decision: every rank issues the same LAMMPS commands."""
    from .parallel import World

    ranks = ranks or World(None)

    def stopping() -> bool:
        return stop is not None and ranks.any(stop.requested)

    if nsteps <= 0:
        lmp.command(f"run {nsteps}{extra}")
        return 0
    from tqdm import tqdm

    size = min(max(1, math.ceil(nsteps / max(1, chunks))), MAX_RUN_STEPS)
    dt = float(lmp.extract_global("dt"))
    if settle_window > 0:
        size = max(1, min(size, int(settle_window / (5 * dt))))
    armed = not lmp.has_id("variable", "wall_hit")
    history = []
    done = 0
    step0 = int(lmp.get_thermo("step"))
    bar = tqdm(total=nsteps, unit="step", disable=not progress, leave=False, mininterval=1.0)
    # steps of one `run` command: the chunk, or less once steps are found slow (the first
    # command measures with at most FIRST_PIECE steps)
    piece = min(size, FIRST_PIECE)
    try:
        while done < nsteps:
            if stopping():
                _interrupt(lmp, saver)
            n = min(size, nsteps - done)
            ran = 0
            while ran < n:
                m = min(piece, n - ran)
                flags = "" if done + ran == 0 else " pre no"
                post = " post no" if done + ran + m < nsteps else ""
                t0 = time.perf_counter()
                lmp.command(f"run {m}{flags}{post}{extra}")
                wall = time.perf_counter() - t0
                if stopping():
                    _interrupt(lmp, saver)
                if check is not None:
                    check()
                advanced = int(lmp.get_thermo("step")) - step0 - done - ran
                ran += advanced
                bar.update(advanced)
                if advanced < m:  # a fix halt fired
                    break
                # the next piece: ~PIECE_SECONDS at this piece's speed, but at most twice this one
                # (a run that slows down, as at an impact after free flight, is caught within a
                # piece); every rank the same (the wall times differ): rank 0's
                fit = int(m * PIECE_SECONDS / wall) if wall > 0 else size
                piece = ranks.bcast(max(1, min(size, 2 * m, fit)))
                if ran < n and saver is not None:
                    saver.if_due()
            done += ran
            if ran < n:
                break
            if saver is not None:
                saver.chunk_done()
            if settle_window > 0:
                if not armed:
                    armed = ranks.bcast(float(lmp.extract_variable("wall_hit")) > 0)
                if armed:
                    history.append((float(lmp.get_thermo("time")), int(round(lmp.extract_variable("ncontacts"))),
                                    float(lmp.get_thermo("ke")) + float(lmp.extract_compute("erot", 0, 0))))
                if ranks.bcast(bool(history) and _settled(history, settle_window)):
                    lmp.command("run 0 post no")
                    break
    finally:
        bar.close()
    return done


def _interrupt(lmp, saver) -> None:
    """A signal asked the run to stop: a checkpoint at this step, then :class:`RunInterrupted`."""
    step = int(lmp.get_thermo("step"))
    if saver is not None:
        saver.write()
    raise RunInterrupted(step, saver is not None and saver.resumable)


def _dump_final_frame(lmp, values: dict) -> None:
    """Every dump gets a frame at the run's last step (``dump_every`` longer than the run, or a
    stop rule that ended it between two dump steps, would leave the last frame older than the
    end; the analysis reads the final state from the last frame).  Done by one ``run 0`` with
    every dump's interval set to 1 (LAMMPS writes no frame twice); the deck has ended."""
    dumps = lmp.available_ids("dump")
    every = _float_or_none(values.get("dump_every"))
    step = int(lmp.get_thermo("step"))
    if not dumps or (every and step % int(every) == 0):
        return
    for d in dumps:
        lmp.command(f"dump_modify {d} every 1")
    lmp.command("run 0 post no")


_UNSAFE = re.compile(r"[\s'\"#$&]|[^\x00-\x7f]")


def _lammps_path(path, out_dir: Path, link_name: str) -> str:
    """A file or folder name that LAMMPS's command line takes as one word: the absolute path,
    or, if that has a space, quote, ``#``, ``$`` or a non-ASCII letter (LAMMPS splits words at
    spaces and substitutes inside ``${...}``), a relative path from the run folder (LAMMPS
    runs there), or else a symbolic link in the run folder named ``link_name``."""
    path = os.path.abspath(path)
    if not _UNSAFE.search(path):
        return path
    rel = os.path.relpath(path, out_dir)
    if not _UNSAFE.search(rel):
        return rel
    link = out_dir / link_name
    if link.is_symlink() and os.readlink(link) == path:
        return link_name
    if link.exists() or link.is_symlink():
        raise DeckError(f"{link_name}: the path {path} has characters LAMMPS cannot take and "
                        f"{link} exists; move the file to a path without spaces")
    os.symlink(path, link)
    return link_name


def _lammps_word(name: str, value: str, out_dir: Path) -> str:
    """The value of ``-var name value`` as LAMMPS reads it: a data file through
    :func:`_lammps_path`; any other value with a space quoted."""
    if name == "data" and value and Path(value).exists():
        return _lammps_path(value, out_dir, "input.data")
    if _UNSAFE.search(value) and not any(c in value for c in "\"'"):
        return f'"{value}"'
    return value


def _check_setup(lmp, values: dict, allow_large_dt: bool) -> None:
    natoms = lmp.get_natoms()
    if natoms == 0:
        return
    x = np.array(lmp.numpy.extract_atom("x")[: lmp.extract_global("nlocal")], dtype=float)
    r = np.array(lmp.numpy.extract_atom("radius")[: lmp.extract_global("nlocal")], dtype=float)
    v = np.array(lmp.numpy.extract_atom("v")[: lmp.extract_global("nlocal")], dtype=float)
    ids = np.array(lmp.numpy.extract_atom("id")[: lmp.extract_global("nlocal")])
    dbl = _float_or_none(values.get("dbl")) or 0.0
    if len(x) > 1:
        from scipy.spatial import cKDTree

        tree = cKDTree(x)
        pairs = tree.query_pairs(2.0 * r.max())
        worst = None
        for i, j in pairs:
            ov = r[i] + r[j] - np.linalg.norm(x[i] - x[j])
            if worst is None or ov > worst[0]:
                worst = (ov, i, j)
        limit = max(dbl, 1e-3 * r.max())
        if worst is not None and worst[0] > limit:
            raise DeckError(
                f"initial structure: atoms {ids[worst[1]]} and {ids[worst[2]]} overlap by "
                f"{worst[0]:.3g} m; allowed overlap <= {limit:.3g} m (buffer dbl)"
            )
    needed = ("rp", "dbl", "rho", "E", "nu")
    if all(_float_or_none(values.get(k)) for k in needed):
        params = {k: float(values[k]) for k in needed}
        if len(r) and r.min() - params["dbl"] > 0:    # the smallest particle collides fastest
            params["rp"] = min(params["rp"], float(r.min()) - params["dbl"])
        vmax = float(np.sqrt((v**2).sum(axis=1)).max()) if len(v) else 0.0
        v_c = max(vmax, 0.1)
        tau = collision_time(v_c, params)
        dt = float(lmp.extract_global("dt"))
        if dt > MAX_DT_FRACTION * tau and not allow_large_dt:
            raise DeckError(
                f"dtC: time step {dt:.3g} s is {100 * dt / tau:.2f} % of the collision time "
                f"tau_C = {tau:.3g} s at v = {v_c:.3g} m/s; allowed dtC <= {MAX_DT_FRACTION * tau:.3g} s "
                f"({100 * MAX_DT_FRACTION:.0f} % of tau_C; pass allow_large_dt / --allow-large-dt to override)"
            )


def _summary(lmp, deck: Path, values: dict, overrides: dict, steps: int, wall: float) -> dict:
    dt = float(lmp.extract_global("dt"))
    return {
        "status": "ok",
        "deck": str(deck),
        "variables": values,
        "overrides": overrides,
        "natoms": int(lmp.get_natoms()),
        "steps": steps,
        "dt_s": dt,
        "physical_time_s": steps * dt,
        "wall_time_s": wall,
        "us_per_step": 1e6 * wall / steps if steps else None,
        "lammps_version": int(lmp.version()),
    }


class _Checkpointer:
    """Writes a restartable checkpoint every ``every`` chunks (0: only when asked, at an
    interrupt); atomic: checkpoint.json last."""

    def __init__(self, lmp, out_dir: Path, deck: Path, overrides: dict, coupling, every: int,
                 start_step: int = 0, t_origin: float | None = None, resumable: bool = True, ranks=None):
        self.root = ranks is None or ranks.root    # LAMMPS writes the restart file from rank 0; JSON too
        self.lmp, self.out_dir, self.deck, self.overrides = lmp, Path(out_dir), deck, overrides
        self.coupling, self.every, self.count = coupling, every, 0
        self.start_step = start_step            # the step the whole run began at
        self.t_origin = time.perf_counter() if t_origin is None else t_origin   # its wall-clock origin
        self.resumable = resumable              # the deck takes `resume` (inputs/impact.lmp does)
        from .parallel import World
        self.ranks = ranks or World(None)
        self.last = time.perf_counter()         # the last checkpoint's wall time (or the start's)

    def chunk_done(self):
        self.count += 1
        if self.every > 0 and self.count % self.every == 0:
            self.write()
        else:
            self.if_due()

    def if_due(self):
        """A checkpoint if checkpoints are on and ``CHECKPOINT_SECONDS`` of wall time have passed
        since the last one (or the start); rank 0's clock decides for all ranks."""
        if self.every > 0 and self.ranks.bcast(time.perf_counter() - self.last >= CHECKPOINT_SECONDS):
            self.write()

    def write(self):
        # every file of a checkpoint is named by its step and written in full before
        # checkpoint.json (replaced atomically) points to them; then the older ones go: a kill
        # at any moment leaves one complete, consistent checkpoint.  LAMMPS runs in the run
        # folder: files by their own names (a folder path with a space would split the command)
        self.last = time.perf_counter()
        step = int(self.lmp.get_thermo("step"))
        restart, bem_state = f"checkpoint.{step}.restart", f"bem_state.{step}.npz"
        self.lmp.command(f"write_restart {restart}")    # collective; one file, any rank count reads it
        if not self.root:
            return
        if self.coupling is not None:
            self.coupling.save_state(self.out_dir / bem_state)
        info = {"step": step, "deck": str(self.deck), "overrides": self.overrides, "start_step": self.start_step,
                "wall_s": time.perf_counter() - self.t_origin, "restart": restart,
                "bem_state": bem_state if self.coupling is not None else None}
        (self.out_dir / "checkpoint.json.tmp").write_text(json.dumps(info, indent=2))
        os.replace(self.out_dir / "checkpoint.json.tmp", self.out_dir / "checkpoint.json")
        for old in [*self.out_dir.glob("checkpoint.*.restart"), *self.out_dir.glob("bem_state.*.npz")]:
            if old.name not in (restart, bem_state):
                old.unlink(missing_ok=True)


def _truncate_dumps(out_dir: Path, step: int) -> None:
    """Cut text dumps back to frames with timestep <= ``step`` (before appending on resume)."""
    for path in out_dir.glob("*.dump"):
        lines = path.read_text().splitlines(keepends=True)
        keep = len(lines)
        for k, line in enumerate(lines):
            if line.startswith("ITEM: TIMESTEP") and k + 1 < len(lines) and int(lines[k + 1]) > step:
                keep = k
                break
        # a frame at exactly `step` is rewritten by the resumed run's setup: drop it too
        for k, line in enumerate(lines[:keep]):
            if line.startswith("ITEM: TIMESTEP") and int(lines[k + 1]) == step:
                keep = k
                break
        path.write_text("".join(lines[:keep]))


def _new_run_dir(stem: str) -> Path:
    base = Path.cwd() / "runs"
    stamp = time.strftime("%Y%m%d-%H%M%S")
    for k in range(1000):
        p = base / f"{stem}-{stamp}" if k == 0 else base / f"{stem}-{stamp}-{k}"
        if not p.exists():
            return p
    raise RuntimeError("could not create a new run folder under runs/")
