"""Per-run statistics of an impact from its dump files (paper Sec. III; Eqs. 22, 25, 32).

    python analysis/impact_stats.py RUN_FOLDER... [--csv stats.csv] [--plot nagg.png]

(the command line is analysis/impact_stats.py; this module is its library part, used by
the sweeps and the other analyses as ``lammps_plugin.postprocess.impact_stats``).

Reads only ``summary.json``, ``log.lammps``, ``atoms.dump`` (MDAnalysis) and
``contacts.dump`` of each run folder, never LAMMPS, after checking the folder
(:mod:`runfolder`: a truncated or inconsistent dump, a failed or unfinished run, a damaged
summary end in one ``error:`` line naming the file).  Structure follows MDAnalysis's analysis
classes: an ``AnalysisBase`` subclass (``_prepare`` / ``_single_frame`` / ``_conclude``) over a
Universe of ``atoms.dump`` (``ImpactStats.from_run(run_dir)`` builds it); per-frame data in
``results``, the per-run scalars in ``row()``.

Rules (stated, and tested in tests/test_impact_stats.py):
* bonded = LAMMPS carries a JKR contact (non-zero force in the pair dump), see clusters.py;
* final state = last dumped frame (the driver ends neutral runs once nothing changes);
* N_agg(t) counts connected components incl. singlets; Theta_fr = (N_agg - 1)/(N_p - 1);
* same-/opposite-sign contacts from the per-atom charges q (``atoms.dump``); f_C = (N - N_0)/N_0
  with N_0 at the run's first frame (Eq. 32), whatever frames are analysed (``run(start=k)``);
  undefined (NaN) when N_0 = 0 (neutral runs);
* Delta U / U0, U0 = 2 pi r_p^3 sigma0^2 / eps0 (Fig. 11b), from thermo ``v_uinter`` over the whole
  log (a log.lammps that is missing, unreadable or ends before the dumps is an error);
* R_g (Eq. 22) of the largest fragment at the final frame, in units of r_pc, and its
  mass-radius fractal dimension D_f (lammps_plugin.agglomerate.fractal_dimension) with its
  standard error, only where a mass-radius fit means something: the fragment holds at least
  ``DF_MIN_PARTICLES`` (30) particles, the fit's radius range [r_pc, R_g + r_pc] spans at
  least a factor ``DF_MIN_RANGE`` (3), i.e. R_g >= 2 r_pc, and the fit's standard error is at
  most ``DF_MAX_SE`` (0.05: an elongated fragment whose centre of mass lies in a void gives a
  curved log N(s) and D_f > 3); NaN otherwise (the rejected fit in ``df_largest_fit``);
* readings at fixed times (the paper's time axis, see docs/study.md): N_agg, Theta_fr and
  f_C at t = 0.85 ms, 5 ms and 85 ms after the run's first frame (``READ_TIMES_S``), N_agg at
  ``NAGG_TIMES_S``, and the time of the N_agg peak; a time after the run's end reads the last
  frame if the run was meant to reach it (tmax >= t: the driver's stop rule ended it because
  nothing changed any more), NaN otherwise;
* normal contact forces F_n / F_C at the final frame, F_C = 3 pi gamma R of each pair,
  R = r_i r_j/(r_i + r_j) (r_pc/2 for equal particles);
* the atom count, ids, radii and charges come from the dumps (``atoms.dump``, first frame); ids
  need not be 1..N (atom index k = the k-th smallest id); a summary.json that disagrees is an
  error, as is a contact naming an atom the dumps lack.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from MDAnalysis.analysis.base import AnalysisBase

from ..constants import EPS0
from . import clusters, runfolder

#: a particle touches the wall when its centre is within (1 + WALL_TOUCH) r_pc of the plane z = 0
#: (JKR overlaps are nm: 0.1 um above the plane at the end of a run is a particle held there)
WALL_TOUCH = 0.01
DF_MIN_PARTICLES = 30   # a mass-radius fit needs a fragment of many particles ...
DF_MIN_RANGE = 3.0      # ... and a radius range (R_g + r_pc)/r_pc of at least this factor
DF_MAX_SE = 0.05        # ... and a straight log N - log s (fits of compact fragments: 0.016-0.038)
#: the paper's three candidate time axes (docs/study.md): label -> time after the first frame [s]
READ_TIMES_S = {"850us": 8.5e-4, "5ms": 5e-3, "85ms": 8.5e-2}
#: N_agg(t) is read at these times [s] into the per-run row (n_agg_t<microseconds>us columns)
NAGG_TIMES_S = (1e-4, 2e-4, 5e-4, 8.5e-4, 1e-3, 2e-3, 5e-3, 1e-2, 2e-2, 5e-2, 8.5e-2)


def thermo(run_dir) -> dict[str, np.ndarray]:
    """Thermo columns of a run folder over the whole run: ``log.lammps`` and, for a resumed run,
    each resumed session's own log in order (``log.resume.lammps``, ``log.resume2.lammps``, ...;
    read with the wheel's ``lammps.formats.LogFile``); steps repeated at the driver's chunk
    boundaries are kept once, and each resumed session replaces what the sessions before it
    logged after its checkpoint."""
    cols: dict[str, list] = {}
    last = -1
    import re

    sessions = {}
    for p in Path(run_dir).glob("log.resume*.lammps"):
        m = re.fullmatch(r"log\.resume(\d*)\.lammps", p.name)
        if m:
            sessions[int(m.group(1) or 1)] = p
    resumed = [sessions[k] for k in sorted(sessions)]
    for k_session, path in enumerate([Path(run_dir) / "log.lammps", *resumed]):
        if not path.exists():
            continue
        runs = _complete_lines_log(path)
        if k_session > 0 and runs and runs[0].get("Step"):
            first = runs[0]["Step"][0]        # the checkpoint step: cut the first session there
            keep = [k for k, st in enumerate(cols.get("Step", [])) if st < first]
            cols = {key: [v[k] for k in keep] for key, v in cols.items()}
            last = cols["Step"][-1] if cols.get("Step") else -1
        for run in runs:
            for k, step in enumerate(run.get("Step", [])):
                if step <= last:
                    continue
                last = step
                for key, values in run.items():
                    cols.setdefault(key, []).append(values[k])
    return {k: np.asarray(v, dtype=float) for k, v in cols.items()}


def _complete_lines_log(path: Path) -> list:
    """``LogFile(path).runs``, reading only the log's complete lines: a log cut inside a line
    (a kill while LAMMPS wrote it) ends at its last whole line, so the caller sees where its
    thermo stops, instead of LogFile's float() failing on a number cut in half."""
    from lammps.formats import LogFile

    data = path.read_bytes()
    if not data or data.endswith(b"\n"):
        return LogFile(str(path)).runs
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        whole = Path(tmp) / path.name
        whole.write_bytes(data[: data.rfind(b"\n") + 1])
        return LogFile(str(whole)).runs


def thermo_column(log: Path, name: str) -> np.ndarray:
    """One thermo column of a run folder's log(s) (:func:`thermo`; ``log`` names the folder's
    ``log.lammps``); empty if the run logged no such column."""
    return thermo(Path(log).parent).get(name, np.zeros(0))


def sign_counts(charges: np.ndarray, bond_idx: np.ndarray) -> tuple[int, int]:
    """(N_id, N_op): contacts between like-signed (q_i q_j > 0) and opposite-signed (q_i q_j < 0)
    particles (Eq. 32) of the atom-index pairs ``bond_idx`` (M, 2); ``charges`` [C] by index.
    A contact with a neutral particle counts in neither."""
    b = np.asarray(bond_idx, dtype=np.int64).reshape(-1, 2)
    prod = charges[b[:, 0]] * charges[b[:, 1]]
    return int((prod > 0).sum()), int((prod < 0).sum())


def contact_change(n: float, n0: float) -> float:
    """f_C = (N - N_0)/N_0 (Eq. 32), dimensionless; NaN where N_0 = 0 (e.g. a neutral run)."""
    return (n - n0) / n0 if n0 else float("nan")


def adhesion_force(gamma: float, ri: np.ndarray, rj: np.ndarray) -> np.ndarray:
    """F_C = 3 pi gamma R [N] of pairs of collision radii r_i, r_j [m], R = r_i r_j/(r_i + r_j)
    (Eq. A2; r_pc/2 for equal particles); gamma [J/m^2]."""
    return 3 * math.pi * gamma * ri * rj / (ri + rj)


class ImpactStats(AnalysisBase):
    """Statistics of one impact run, an MDAnalysis ``AnalysisBase`` over the frames of its
    ``atoms.dump`` Universe; each frame is paired with the ``contacts.dump`` frame of the same
    step (the folder's dumps are checked first: :mod:`runfolder`).

        st = ImpactStats.from_run("runs/v01").run()       # or ImpactStats(universe, run_dir=...)
        st.row()            # per-run scalars: theta_fr, f_C_id, ..., one results-table row
        st.results.n_agg    # per analysed frame: steps, n_agg, n_id, n_op (numpy arrays)

    ``run(start, stop, step, frames, verbose)`` selects frames as for any MDAnalysis analysis;
    whatever is analysed, N_0 of f_C (Eq. 32) is the run's first frame's and times are measured
    from the run's first frame (``frame_times``), so ``run(start=k)`` reads the same f_C and
    fixed-time readings at the frames it covers as ``run()``.  The atoms (count, ids, radii,
    charges) are atoms.dump's first frame's; ids need not be 1..N (atom index k = the k-th
    smallest id)."""

    def __init__(self, universe, run_dir=None, summary: dict | None = None, verbose: bool = False, _folder=None):
        """``universe``: an MDAnalysis Universe of the run's atoms.dump (format LAMMPSDUMP, as
        :meth:`from_run` builds it); ``run_dir``: the run folder (default: the dump's folder), whose
        contacts.dump and log.lammps are read; ``summary``: the run's summary dict (default: its
        summary.json)."""
        if isinstance(universe, (str, Path)):
            raise TypeError("ImpactStats takes an MDAnalysis Universe; for a run folder use "
                            "ImpactStats.from_run(run_dir)")
        fname = universe.trajectory.filename
        self.run_dir = Path(run_dir) if run_dir is not None else Path(fname).parent
        folder = _folder or runfolder.load_run(self.run_dir, summary=summary, atoms=fname)
        if "q" not in folder.atoms.columns:
            raise runfolder.AnalysisError(folder.atoms.path, "has no q column (charges)",
                                          "the statistics need id x y z radius q: inputs/observe.lmp's dump")
        ids = np.asarray(universe.atoms.ids, dtype=np.int64)
        if len(ids) != folder.n_atoms or not np.array_equal(ids, folder.ids):
            raise runfolder.AnalysisError(fname, f"the Universe holds {len(ids)} atoms ({runfolder.ids_text(ids)}), "
                                          f"the file {folder.n_atoms}", "build the Universe from the run's own "
                                          "atoms.dump (ImpactStats.from_run does)")
        self.folder, self.universe = folder, universe
        self.summary, v = folder.summary, folder.variables
        self.n = folder.n_atoms
        self.ids = folder.ids                 # sorted atom ids; atom index k <-> ids[k]
        try:
            self.rp = float(v.get("rp", 10e-6))
            self.gamma = float(v["gamma"])
            self.sigma0 = float(v.get("sigma0", 5e-6))
        except (KeyError, TypeError, ValueError) as exc:
            raise runfolder.AnalysisError(self.run_dir / "summary.json", f"variable {exc} is missing or not a number",
                                          "the run's summary is damaged: run the run again") from None
        self.charges = folder.column("q")     # q_i [C] by atom index, first frame
        self.radii = folder.column("radius")  # collision radius r_pc,i [m] by atom index, first frame
        self.rpc = float(self.radii.mean())   # the collision radius (the mean one of a polydisperse run)
        self._u = self._uinter()              # the log checked before any frame is read
        super().__init__(universe.trajectory, verbose=verbose)

    @classmethod
    def from_run(cls, run_dir, verbose: bool = False) -> "ImpactStats":
        """The analysis of a run folder (summary.json, atoms.dump, contacts.dump, log.lammps),
        checked first: a bad folder is a :class:`runfolder.AnalysisError` naming the file and fault."""
        folder = runfolder.load_run(run_dir)
        return cls(runfolder.universe(folder), run_dir=folder.path, summary=folder.summary, verbose=verbose,
                   _folder=folder)

    def run(self, *args, **kwargs):
        """MDAnalysis's ``run`` (frame selection, progress bar); returns self."""
        try:
            return super().run(*args, **kwargs)
        except runfolder.AnalysisError:
            raise
        except ValueError as exc:    # MDAnalysis could not read a frame the scan let through?
            tb = exc.__traceback__
            while tb.tb_next is not None:
                tb = tb.tb_next
            if "MDAnalysis" not in tb.tb_frame.f_code.co_filename:     # not the reader's: a bug, shown as one
                raise
            raise runfolder.AnalysisError(self.folder.atoms.path, f"a frame cannot be read ({exc})",
                                          "the file is damaged: restore it or run the run again") from None

    def _contacts_at(self, k: int):
        """Bonds (atom-index pairs) and rows of contacts.dump frame k."""
        c = self.folder.contacts
        rows = c.rows(k, self._fh)
        cols = list(c.columns)
        where = f"{c.path} (step {c.steps[k]})"
        return clusters.bond_indices(cols, rows, self.ids, where), cols, rows

    def _prepare(self):
        r = self.results
        r.steps, r.n_agg, r.n_id, r.n_op = [], [], [], []
        self._vz = []          # per frame: every particle's v_z [m/s] (the rebound of the largest fragment)
        self._fh = open(self.folder.contacts.path, "rb")
        # the f_C baseline N_0 and the time origin: the run's first frame, whatever is analysed
        b0, _, _ = self._contacts_at(0)
        r.step0 = int(self.folder.atoms.steps[0])
        r.n_id0, r.n_op0 = sign_counts(self.charges, b0)
        r.n_agg0 = clusters.components(b0, self.n)[0]

    def _single_frame(self):
        """One frame of atoms.dump: the contacts.dump frame of its step, counted."""
        k = self._ts.frame
        step = int(self._ts.data["step"])
        if step != self.folder.contacts.steps[k]:    # the scans paired them; MDAnalysis must agree
            raise runfolder.AnalysisError(self.folder.atoms.path, f"frame {k} is step {step} to MDAnalysis, "
                                          f"step {self.folder.contacts.steps[k]} to contacts.dump",
                                          "the dumps do not pair up: run the run again")
        b, cols, rows = self._contacts_at(k)
        n_id, n_op = sign_counts(self.charges, b)
        r = self.results
        r.steps.append(step)
        r.n_agg.append(clusters.components(b, self.n)[0])
        r.n_id.append(n_id)
        r.n_op.append(n_op)
        self._last = (cols, rows, b)
        self._x_last = self._ts.positions.astype(float)  # by atom index (MDAnalysis sorts by id); m
        self._k_last = k
        if self._ts.has_velocities:    # atoms.dump's vz as written, m/s (MDAnalysis converts nothing here)
            self._vz.append(self._ts.velocities[:, 2].astype(float))

    def _conclude(self):
        self._fh.close()
        r = self.results
        for k in ("steps", "n_agg", "n_id", "n_op"):
            r[k] = np.asarray(r[k], dtype=np.int64)
        if not len(r.steps):
            raise runfolder.AnalysisError(self.folder.atoms.path, f"no frame analysed (the run has "
                                          f"{len(self.folder.atoms)} frames)", "choose start/stop/step within them")
        cols, rows, b = self._last
        s, v = self.summary, self.folder.variables
        n_agg, n_id, n_op = r.n_agg.tolist(), r.n_id.tolist(), r.n_op.tolist()
        row = {"run": str(self.run_dir)}
        for k in ("vim", "rot", "seed", "charged", "kappa_p", "charge_seed", "gamma", "wall_kappa", "efield"):
            row[k] = v.get(k)
        row["t_end_s"] = s.get("physical_time_s", float("nan"))
        row["n_agg"] = n_agg[-1]
        row["n_agg_max"] = max(n_agg)
        t = self.frame_times()
        row["t_nagg_max_s"] = float(t[int(np.argmax(n_agg))])
        row["theta_fr"] = clusters.fragmentation_ratio(n_agg[-1], self.n)
        row["f_C_id"], row["f_C_op"] = contact_change(n_id[-1], r.n_id0), contact_change(n_op[-1], r.n_op0)
        nan = float("nan")
        for label, when in READ_TIMES_S.items():
            k = self.frame_at(when)
            ok = k is not None
            row[f"theta_fr_{label}"] = clusters.fragmentation_ratio(n_agg[k], self.n) if ok else nan
            row[f"f_C_id_{label}"] = contact_change(n_id[k], r.n_id0) if ok else nan
            row[f"f_C_op_{label}"] = contact_change(n_op[k], r.n_op0) if ok else nan
        for when in NAGG_TIMES_S:
            k = self.frame_at(when)
            row[f"n_agg_t{round(when * 1e6)}us"] = n_agg[k] if k is not None else nan
        u = self._u
        U0 = 2 * math.pi * self.rp**3 * self.sigma0**2 / EPS0
        row["dU_over_U0"] = float((u[-1] - u[0]) / U0) if len(u) else nan
        labels = clusters.components(b, self.n)[1]
        big = np.bincount(labels).argmax()
        x = self._x_last
        from lammps_plugin.agglomerate import fractal_dimension, radius_of_gyration

        row["largest_fragment"] = int((labels == big).sum())
        row["n_on_wall"], row["v_largest_z"] = self._wall_and_rebound(labels == big)
        row["v_rebound_largest"] = self._rebound(labels == big)
        row["rg_largest_over_rpc"] = radius_of_gyration(x[labels == big]) / self.rpc
        # mass-radius D_f (Sec. II E) of the largest fragment, where the fit means something
        row["df_largest"] = row["df_largest_se"] = row["df_largest_fit"] = nan
        if row["largest_fragment"] >= DF_MIN_PARTICLES and row["rg_largest_over_rpc"] + 1.0 >= DF_MIN_RANGE:
            df, se = fractal_dimension(x[labels == big], self.radii[labels == big])
            row["df_largest_fit"], row["df_largest_se"] = df, se
            if se <= DF_MAX_SE:
                row["df_largest"] = df
        # F_n / F_C of every contact carrying force at the last analysed frame
        live = np.any(rows[:, 3:] != 0.0, axis=1)
        pairs = runfolder.index_of(self.ids, rows[live, :2].astype(np.int64), self.folder.contacts.path)
        fn = rows[live, 3] / adhesion_force(self.gamma, self.radii[pairs[:, 0]], self.radii[pairs[:, 1]])
        self.fn_over_fc = fn
        row["fn_over_fc_median"] = float(np.median(fn)) if fn.size else nan
        self._row = row

    def _wall_and_rebound(self, big: np.ndarray) -> tuple[int, float]:
        """At the last analysed frame: the particles touching the wall plane z = 0 (centre height
        <= (1 + WALL_TOUCH) r_pc,i), and the largest fragment's centre-of-mass velocity normal to
        the wall [m/s] (> 0: rebounding; equal density, masses ~ r^3), from atoms.dump's own
        columns (MDAnalysis shifts positions by the box's lower corner)."""
        A = self.folder.atoms
        a = A.rows(self._k_last)
        a = a[np.argsort(a[:, A.columns.index("id")])]
        z, r = a[:, A.columns.index("z")], a[:, A.columns.index("radius")]
        n_wall = int(np.count_nonzero(z <= (1.0 + WALL_TOUCH) * r))
        if "vz" not in A.columns:
            return n_wall, float("nan")
        m = r[big] ** 3
        return n_wall, float(np.sum(m * a[big, A.columns.index("vz")]) / np.sum(m))

    def _rebound(self, big: np.ndarray) -> float:
        """The largest rebound of the final largest fragment: the maximum over the analysed frames
        of its particles' centre-of-mass velocity normal to the wall [m/s] (<= 0: it never left
        the wall; equal density, masses ~ r^3)."""
        if not self._vz or len(self._vz) != len(self.results.steps):
            return float("nan")
        m = self.radii[big] ** 3
        v = np.array(self._vz)[:, big] @ m / m.sum()
        return float(v.max())

    def _uinter(self) -> np.ndarray:
        """Thermo ``v_uinter`` [J] over the whole run (empty if the deck logs none); a log that is
        missing, unreadable or ends before the dumps' last step is an AnalysisError."""
        log = self.run_dir / "log.lammps"
        redo = "Delta U/U0 needs the run's whole thermo log: restore it or run the run again"
        if not log.is_file():
            raise runfolder.AnalysisError(log, "no such file", redo)
        try:
            t = thermo(self.run_dir)
        except (ValueError, IndexError, KeyError) as exc:       # UnicodeDecodeError is a ValueError
            raise runfolder.AnalysisError(log, f"cannot be read ({type(exc).__name__}: {exc})", redo) from None
        steps = t.get("Step", np.zeros(0))
        last = int(self.folder.atoms.steps[-1])
        if not steps.size or steps[-1] < last:
            ends = f"ends at step {int(steps[-1])}" if steps.size else "holds no thermo output"
            raise runfolder.AnalysisError(log, f"its thermo {ends}, the dumps at step {last}: the log is cut off", redo)
        return t.get("v_uinter", np.zeros(0))

    def row(self) -> dict:
        """The per-run scalar results (one row of a results table): the run's variables, t_end_s,
        N_agg (final, max, at NAGG_TIMES_S), t_nagg_max_s [s], Theta_fr and f_C (final and at
        READ_TIMES_S), dU_over_U0, the largest fragment's size, R_g/r_pc and D_f, the median F_n/F_C."""
        if not hasattr(self, "_row"):
            raise RuntimeError("ImpactStats.row(): call run() first")
        return dict(self._row)

    def frame_times(self) -> np.ndarray:
        """Time of each analysed frame after the run's first frame [s]."""
        steps = np.asarray(self.results.steps, dtype=float)
        return (steps - self.results.step0) * float(self.summary["dt_s"])

    def frame_at(self, when: float):
        """Index (into the analysed frames) of the last frame at or before ``when`` [s after the
        run's first frame]; the last frame for a time after the end of a run whose tmax reached it
        (ended by the stop rule); None if the run was never meant to reach it, or if ``when`` lies
        before the first analysed frame."""
        t = self.frame_times()
        dt = float(self.summary["dt_s"])
        if when < t[0] - 0.5 * dt:
            return None
        if when > t[-1] + 0.5 * dt:
            if len(self.results.steps) and self.results.steps[-1] != self.folder.atoms.steps[-1]:
                return None    # the analysis stops before the run's end: a later reading is not its
            tmax = self.summary["variables"].get("tmax")
            try:
                reached = tmax not in (None, "") and float(tmax) >= when * (1 - 1e-9)
            except ValueError:
                reached = False
            return len(t) - 1 if reached else None
        return int(np.searchsorted(t, when + 0.5 * dt, side="right") - 1)

    def series(self) -> dict:
        """N_agg(t), N_id(t), N_op(t) at the frames where any of them changes (and the first and
        last frame): exact, and a few KB for a whole 0.085 s run of 8,500 frames."""
        r = self.results
        a = np.column_stack([r.n_agg, r.n_id, r.n_op])
        keep = np.ones(len(a), dtype=bool)
        keep[1:] = np.any(a[1:] != a[:-1], axis=1)
        keep[-1] = True
        return {"t_s": self.frame_times()[keep], "n_agg": a[keep, 0], "n_id": a[keep, 1], "n_op": a[keep, 2]}


KEYS = ["vim", "rot", "charged", "kappa_p", "n_agg_max", "n_agg", "theta_fr", "f_C_id", "f_C_op", "dU_over_U0",
        "rg_largest_over_rpc", "df_largest"]


def main(argv=None):
    from . import cli

    p = cli.parser(__doc__, "impact_stats.py")
    p.add_argument("runs", nargs="+", metavar="RUN", help="run folders of driver/run.py")
    p.add_argument("--csv", help="write one row per run to this CSV file")
    p.add_argument("--plot", help="image of N_agg(t) for the given runs (paper Fig. 6): .png, .pdf, .svg ...")
    return cli.guarded(p, argv, _main)


def _main(a):
    from . import cli
    from ..results_table import write_csv

    folders = cli.open_runs(a)
    stats = [ImpactStats(runfolder.universe(f), run_dir=f.path, summary=f.summary, _folder=f) for f in folders]
    rows = [s.run().row() for s in stats]          # every run checked (dumps, summary, log) before any is analysed
    print(" ".join(f"{k:>11}" for k in KEYS))
    for r in rows:
        print(" ".join(f"{r[k]:>11.4g}" if isinstance(r[k], float) else f"{str(r[k]):>11}" for k in KEYS))
    if a.csv:
        write_csv(a.csv, rows)
    if a.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3.5))
        for s, r in zip(stats, rows):
            lab = f"v={r['vim']} charged={r['charged']} kp={r['kappa_p']}"
            ax.plot(s.frame_times(), s.results.n_agg, label=lab)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("$N_{agg}$")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(a.plot, dpi=150)
    return 0
