"""Per-run statistics of an impact from its dump files (paper Sec. III; Eqs. 22, 25, 32).

    python analysis/impact_stats.py RUN_FOLDER... [--csv stats.csv] [--plot nagg.png]

(the command line is analysis/impact_stats.py; this module is its library part, used by
the sweeps and the other analyses as ``lammps_plugin.postprocess.impact_stats``).

Reads only ``summary.json``, ``log.lammps``, ``atoms.dump`` (MDAnalysis) and
``contacts.dump`` of each run folder, never LAMMPS.  Structure follows MDAnalysis's
analysis classes: an ``AnalysisBase`` subclass (``_prepare`` / ``_single_frame`` / ``_conclude``),

Rules (stated, and tested in tests/test_impact_stats.py):
* bonded = LAMMPS carries a JKR contact (non-zero force in the pair dump), see clusters.py;
* final state = last dumped frame (the driver ends neutral runs once nothing changes);
* N_agg(t) counts connected components incl. singlets; Theta_fr = (N_agg - 1)/(N_p - 1);
* same-/opposite-sign contacts from the per-atom charges q (``atoms.dump``); f_C = (N - N_0)/N_0
  with N_0 at the first frame (Eq. 32); undefined (NaN) when N_0 = 0 (neutral runs);
* Delta U / U0, U0 = 2 pi r_p^3 sigma0^2 / eps0 (Fig. 11b), from thermo ``v_uinter``;
* R_g (Eq. 22) of the largest fragment at the final frame, in units of r_pc, and its
  mass-radius fractal dimension D_f (lammps_plugin.agglomerate.fractal_dimension) with its
  standard error, only where a mass-radius fit means something: the fragment holds at least
  ``DF_MIN_PARTICLES`` (30) particles, the fit's radius range [r_pc, R_g + r_pc] spans at
  least a factor ``DF_MIN_RANGE`` (3), i.e. R_g >= 2 r_pc, and the fit's standard error is at
  most ``DF_MAX_SE`` (0.05: an elongated fragment whose centre of mass lies in a void gives a
  curved log N(s) and D_f > 3); NaN otherwise (the rejected fit in ``df_largest_fit``);
* readings at fixed times (the paper's time axis, see docs/study.md): N_agg, Theta_fr and
  f_C at t = 0.85 ms, 5 ms and 85 ms after the first frame (``READ_TIMES_S``), N_agg at
  ``NAGG_TIMES_S``, and the time of the N_agg peak; a time after the run's end reads the last
  frame if the run was meant to reach it (tmax >= t: the driver's stop rule ended it because
  nothing changed any more), NaN otherwise;
* normal contact forces F_n / F_C at the final frame, F_C = 3 pi gamma R of each pair,
  R = r_i r_j/(r_i + r_j) (r_pc/2 for equal particles);
* the atom count, radii and charges come from the dumps (``atoms.dump``, first frame); a
  summary.json that disagrees is an error, as is a contact naming an atom the dumps lack.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from MDAnalysis.analysis.base import AnalysisBase

from ..constants import EPS0
from . import clusters

DF_MIN_PARTICLES = 30   # a mass-radius fit needs a fragment of many particles ...
DF_MIN_RANGE = 3.0      # ... and a radius range (R_g + r_pc)/r_pc of at least this factor
DF_MAX_SE = 0.05        # ... and a straight log N - log s (fits of compact fragments: 0.016-0.038)
#: the paper's three candidate time axes (docs/study.md): label -> time after the first frame [s]
READ_TIMES_S = {"850us": 8.5e-4, "5ms": 5e-3, "85ms": 8.5e-2}
#: N_agg(t) is read at these times [s] into the per-run row (n_agg_t<microseconds>us columns)
NAGG_TIMES_S = (1e-4, 2e-4, 5e-4, 8.5e-4, 1e-3, 2e-3, 5e-3, 1e-2, 2e-2, 5e-2, 8.5e-2)


def thermo(run_dir) -> dict[str, np.ndarray]:
    """Thermo columns of a run folder over the whole run: ``log.lammps`` and, for a resumed run,
    ``log.resume.lammps`` (read with the wheel's ``lammps.formats.LogFile``); steps repeated at
    the driver's chunk boundaries are kept once, and a resumed session replaces what the first
    one logged after its checkpoint."""
    from lammps.formats import LogFile

    cols: dict[str, list] = {}
    last = -1
    for name in ("log.lammps", "log.resume.lammps"):
        path = Path(run_dir) / name
        if not path.exists():
            continue
        runs = LogFile(str(path)).runs
        if name == "log.resume.lammps" and runs and runs[0].get("Step"):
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


def thermo_column(log: Path, name: str) -> np.ndarray:
    """One thermo column of a run folder's log(s) (:func:`thermo`; ``log`` names the folder's
    ``log.lammps``); empty if the run logged no such column."""
    return thermo(Path(log).parent).get(name, np.zeros(0))


class ImpactStats(AnalysisBase):
    """Analysis of one run folder, an MDAnalysis ``AnalysisBase`` over the frames of
    ``atoms.dump`` (``run(start, stop, step, verbose=True)`` as for any MDAnalysis analysis:
    frame slicing and a progress bar); each frame is paired with the ``contacts.dump`` frame
    of the same step.  ``run()`` fills ``results``."""

    def __init__(self, run_dir, verbose: bool = False):
        import warnings

        import MDAnalysis as mda

        self.run_dir = Path(run_dir)
        s = json.loads((self.run_dir / "summary.json").read_text())
        if s.get("status") == "failed":
            raise ValueError(f"run folder {self.run_dir} holds a failed run ({s.get('error')}); not analysed")
        self.summary, v = s, s["variables"]
        self.n = s["natoms"]
        self.rp = float(v["rp"])
        self.gamma = float(v["gamma"])
        self.sigma0 = float(v.get("sigma0", 5e-6))
        # the frame interval in MDAnalysis's unit (ps), so that its reader need not guess it;
        # its LAMMPS dump parser always "guesses" masses (a dump has none) and types (when the
        # dump has no type column): those warnings are expected, masses and types never used
        dt_ps = float(v.get("dump_every", 1)) * float(s.get("dt_s", 1e-12)) * 1e12
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Guessed all Masses to 1.0", category=UserWarning)
            warnings.filterwarnings("ignore", message="Set all atom types to 1", category=UserWarning)
            u = mda.Universe(str(self.run_dir / "atoms.dump"), format="LAMMPSDUMP",
                             additional_columns=["q", "radius"], lammps_coordinate_convention="unscaled", dt=dt_ps)
        self.universe = u
        super().__init__(u.trajectory, verbose=verbose)
        self.charges = self._atoms()

    def _atoms(self):
        """Charges q_i [C] and collision radii r_pc,i [m] by id from the first frame; the atom
        count must be the summary's."""
        u = self.universe
        ts = u.trajectory[0]
        ids = np.asarray(u.atoms.ids, dtype=np.int64)
        # the atoms are what the dumps hold; a summary that disagrees belongs to another run
        if len(ids) != self.n or set(ids.tolist()) != set(range(1, self.n + 1)):
            raise ValueError(f"run folder {self.run_dir}: summary.json says {self.n} atoms (ids 1..{self.n}), "
                             f"atoms.dump holds {len(ids)} (ids {ids.min()}..{ids.max()}); the summary does not "
                             "belong to these dumps")
        q = np.zeros(self.n)
        q[ids - 1] = ts.data["q"]
        self.radii = np.zeros(self.n)        # collision radius r_pc,i of each atom [m], by id
        self.radii[ids - 1] = ts.data["radius"]
        self.rpc = float(self.radii.mean())  # the collision radius (the mean one of a polydisperse run)
        self._by_id = np.argsort(ids)
        return q

    def _prepare(self):
        self.steps, self.n_agg, self.n_id, self.n_op = [], [], [], []
        self._contacts = clusters.read_local_dump(self.run_dir / "contacts.dump")

    def _single_frame(self):
        """One frame of atoms.dump: the contacts.dump frame of its step, counted by :meth:`count`."""
        step = int(self._ts.data["step"])
        for cstep, cols, rows in self._contacts:
            if cstep == step:
                break
            if cstep > step:
                raise ValueError(f"run folder {self.run_dir}: contacts.dump has no frame at step {step} "
                                 f"(atoms.dump has one)")
        else:
            raise ValueError(f"run folder {self.run_dir}: contacts.dump ends before step {step} of atoms.dump")
        self.count(step, cols, rows)
        self._x_last = self._ts.positions[self._by_id].astype(float)  # dump units (m), shifted by the box origin

    def count(self, step, cols, rows):
        """Bonds, N_agg and same-/opposite-sign contacts of one contacts.dump frame."""
        if rows.size and rows[:, :2].max() > self.n:
            raise ValueError(f"run folder {self.run_dir}: contacts.dump at step {step} names atom "
                             f"{int(rows[:, :2].max())}, but atoms.dump holds {self.n} atoms")
        b = clusters.bonds(cols, rows)
        self.steps.append(step)
        self.n_agg.append(clusters.n_clusters(b, self.n)[0])
        prod = self.charges[b[:, 0] - 1] * self.charges[b[:, 1] - 1]
        self.n_id.append(int((prod > 0).sum()))
        self.n_op.append(int((prod < 0).sum()))
        self._last = (cols, rows, b)

    def _conclude(self):
        cols, rows, b = self._last
        r = self.results
        r["run"] = str(self.run_dir)
        for k in ("vim", "rot", "seed", "charged", "kappa_p", "charge_seed", "gamma"):
            r[k] = self.summary["variables"].get(k)
        r["t_end_s"] = self.summary["physical_time_s"]
        r["n_agg"] = self.n_agg[-1]
        r["n_agg_max"] = max(self.n_agg)
        t = self.frame_times()
        r["t_nagg_max_s"] = float(t[int(np.argmax(self.n_agg))])
        r["theta_fr"] = clusters.fragmentation_ratio(self.n_agg[-1], self.n)
        f = lambda n, k=-1: (n[k] - n[0]) / n[0] if n[0] else float("nan")  # noqa: E731
        r["f_C_id"], r["f_C_op"] = f(self.n_id), f(self.n_op)
        for label, when in READ_TIMES_S.items():
            k = self.frame_at(when)
            ok = k is not None
            r[f"theta_fr_{label}"] = clusters.fragmentation_ratio(self.n_agg[k], self.n) if ok else float("nan")
            r[f"f_C_id_{label}"] = f(self.n_id, k) if ok else float("nan")
            r[f"f_C_op_{label}"] = f(self.n_op, k) if ok else float("nan")
        for when in NAGG_TIMES_S:
            k = self.frame_at(when)
            r[f"n_agg_t{round(when * 1e6)}us"] = self.n_agg[k] if k is not None else float("nan")
        u = thermo_column(self.run_dir / "log.lammps", "v_uinter")
        U0 = 2 * math.pi * self.rp**3 * self.sigma0**2 / EPS0
        r["dU_over_U0"] = float((u[-1] - u[0]) / U0) if len(u) else float("nan")
        labels = clusters.n_clusters(b, self.n)[1]
        big = np.bincount(labels).argmax()
        x = self._x_last
        from lammps_plugin.agglomerate import fractal_dimension, radius_of_gyration

        r["largest_fragment"] = int((labels == big).sum())
        r["rg_largest_over_rpc"] = radius_of_gyration(x[labels == big]) / self.rpc
        # mass-radius D_f (Sec. II E) of the largest fragment, where the fit means something
        r["df_largest"] = r["df_largest_se"] = r["df_largest_fit"] = float("nan")
        if r["largest_fragment"] >= DF_MIN_PARTICLES and r["rg_largest_over_rpc"] + 1.0 >= DF_MIN_RANGE:
            df, se = fractal_dimension(x[labels == big], self.radii[labels == big])
            r["df_largest_fit"], r["df_largest_se"] = df, se
            if se <= DF_MAX_SE:
                r["df_largest"] = df
        # F_C = 3 pi gamma R of each pair, R = r_i r_j / (r_i + r_j) (r_pc / 2 for equal particles)
        live = np.any(rows[:, 3:] != 0.0, axis=1)
        ri, rj = self.radii[rows[live, 0].astype(int) - 1], self.radii[rows[live, 1].astype(int) - 1]
        fn = rows[live, 3] / (3 * math.pi * self.gamma * ri * rj / (ri + rj))
        self.fn_over_fc = fn
        r["fn_over_fc_median"] = float(np.median(fn)) if fn.size else float("nan")

    def frame_times(self) -> np.ndarray:
        """Time of each contact-dump frame after the first one [s]."""
        steps = np.asarray(self.steps, dtype=float)
        return (steps - steps[0]) * float(self.summary["dt_s"])

    def frame_at(self, when: float):
        """Index of the last frame at or before ``when`` [s after the first frame]; the last
        frame for a time after the end of a run whose tmax reached it (ended by the stop rule);
        None if the run was never meant to reach it."""
        t = self.frame_times()
        dt = float(self.summary["dt_s"])
        if when > t[-1] + 0.5 * dt:
            tmax = self.summary["variables"].get("tmax")
            return len(t) - 1 if tmax not in (None, "") and float(tmax) >= when * (1 - 1e-9) else None
        return int(np.searchsorted(t, when + 0.5 * dt, side="right") - 1)

    def series(self) -> dict:
        """N_agg(t), N_id(t), N_op(t) at the frames where any of them changes (and the first and
        last frame): exact, and a few KB for a whole 0.085 s run of 8,500 frames."""
        a = np.column_stack([self.n_agg, self.n_id, self.n_op])
        keep = np.ones(len(a), dtype=bool)
        keep[1:] = np.any(a[1:] != a[:-1], axis=1)
        keep[-1] = True
        return {"t_s": self.frame_times()[keep], "n_agg": a[keep, 0], "n_id": a[keep, 1], "n_op": a[keep, 2]}



def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+")
    p.add_argument("--csv")
    p.add_argument("--plot", help="PNG of N_agg(t) for the given runs (paper Fig. 6)")
    a = p.parse_args(argv)
    try:
        stats = [ImpactStats(r).run() for r in a.runs]
    except (OSError, ValueError, KeyError) as exc:    # a bad or foreign run folder: one line
        msg = f"{exc.filename}: {exc.strerror}" if isinstance(exc, OSError) and exc.filename else str(exc)
        print(f"error: {msg}", file=sys.stderr)
        return 2
    keys = ["vim", "rot", "charged", "kappa_p", "n_agg_max", "n_agg", "theta_fr", "f_C_id", "f_C_op", "dU_over_U0",
            "rg_largest_over_rpc", "df_largest"]
    print(" ".join(f"{k:>11}" for k in keys))
    for s in stats:
        print(" ".join(f"{s.results[k]:>11.4g}" if isinstance(s.results[k], float) else f"{str(s.results[k]):>11}"
                       for k in keys))
    if a.csv:
        from ..sweep import write_csv

        write_csv(a.csv, [dict(s.results) for s in stats])
    if a.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3.5))
        for s in stats:
            t = np.array(s.steps) * s.summary["dt_s"]
            lab = f"v={s.results['vim']} charged={s.results['charged']} kp={s.results['kappa_p']}"
            ax.plot(t, s.n_agg, label=lab)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("$N_{agg}$")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(a.plot, dpi=150)
    return 0

