#!/usr/bin/env python3
"""Cost of the BEM re-solves of a real run: its solves replayed, this tree against another revision.

    python3 benchmarks/bench_solve_replay.py [--calls FILE] [--tmax 0.002] [--against REV] [--skip 100]

A run's solves are not a random walk: the predictor, the warm start turned with spinning
fragments and the adaptive rule's timing all shape what one costs.  This records the solver
calls of the paper scene's first ``--tmax`` seconds (``inputs/impact.lmp``, vim 0.25 m/s,
kappa_p = 10, bem_every 20, bem_adapt 3e-3: the settings of docs/performance.md, where about
three quarters of a full run's solves fall in its first 5 ms) -- every ``Solver.solve``
(positions, time) and ``Solver.rotate_warm_start`` (rotations) the coupling made, in order --
into ``--calls`` (an .npz, recorded by running the scene when the file does not exist; an
existing file is read, never overwritten), then replays them through a fresh ``Solver`` of
this tree and, with ``--against REV`` (a git revision of this repository, extracted by ``git
archive`` and imported under another name), through REV's, the two interleaved call by call
in this process, each with its own warm state.  The first ``--skip`` solves (compilation,
cold start) are replayed but not timed.

Prints ms per solve, GMRES iterations per solve, the largest difference of the two versions'
forces over the timed solves, relative to the largest force of that solve, and each
version's own error: at every ``--check-every``-th timed solve its forces against a cold solve
of the same positions at tol 1e-9 (the iteration's error alone; the discretisation's, ~1e-3
at contact with 392 patches, is the same for all).
One thread (``NUMBA_NUM_THREADS=1`` is set here).  Ctrl-C stops with one line (exit 130).
"""
from __future__ import annotations

import json
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from lammps_plugin.cli import Parser, interruptible  # noqa: E402  one-line errors, exit 2

REF_TOL = 1e-9
DEFAULT_CALLS = ROOT / "runs" / "solve_calls.npz"
SCENE = {"vim": "0.25", "kappa_p": "10", "bem_every": "20", "bem_adapt": "3e-3",
         "settle_window": "0", "charged": "1"}


def record(path: Path, tmax: float) -> None:
    """Run the scene to ``tmax`` [s] and write its solver calls to ``path`` (.npz)."""
    from lammps_plugin.bem import solver
    from lammps_plugin.runner import run_deck

    calls, init = [], {}
    cls = solver.Solver
    orig_init, orig_solve, orig_rot = cls.__init__, cls.solve, cls.rotate_warm_start

    def __init__(self, radii, charges, kappa_p, kappa_0=1.0, **kw):
        init.update(radii=np.array(radii, float), charges=np.array(charges, float),
                    kappa_p=float(kappa_p), kappa_0=float(kappa_0),
                    n_patches=int(kw.get("n_patches", 392)), tol=float(kw.get("tol", 1e-4)))
        orig_init(self, radii, charges, kappa_p, kappa_0, **kw)

    def solve(self, centers, external_field=None, t=None):
        calls.append(("solve", np.array(centers, float), np.nan if t is None else float(t)))
        return orig_solve(self, centers, external_field, t)

    def rotate(self, rotations):
        calls.append(("rotate", np.array(rotations, float), np.nan))
        return orig_rot(self, rotations)

    cls.__init__, cls.solve, cls.rotate_warm_start = __init__, solve, rotate
    try:
        with tempfile.TemporaryDirectory() as tmp:
            run_deck(ROOT / "inputs" / "impact.lmp", dict(SCENE, tmax=repr(tmax)), Path(tmp) / "run",
                     progress=True)
    finally:
        cls.__init__, cls.solve, cls.rotate_warm_start = orig_init, orig_solve, orig_rot
    if not calls:
        raise ValueError(f"--tmax {tmax}: the scene made no solve in that time")
    kinds = np.array([k == "solve" for k, _, _ in calls])
    tmp_path = path.with_name(path.name + ".part")
    with open(tmp_path, "wb") as f:
        np.savez(f, is_solve=kinds,
                 centers=np.array([a for k, a, _ in calls if k == "solve"]),
                 t=np.array([t for k, _, t in calls if k == "solve"]),
                 rotations=np.array([a for k, a, _ in calls if k == "rotate"]).reshape(-1, len(init["radii"]), 3, 3),
                 init=json.dumps({k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in init.items()}))
    os.replace(tmp_path, path)


def load(path: Path):
    """(init dict, list of (kind, array, t)) from a recording; ValueError (one line) if unreadable."""
    try:
        with np.load(path, allow_pickle=False) as z:
            init = json.loads(str(z["init"]))
            is_solve, centers, t, rot = z["is_solve"], z["centers"], z["t"], z["rotations"]
    except Exception as e:  # noqa: BLE001  any unreadable file: one line
        raise ValueError(f"--calls {path}: not a recording of this benchmark ({type(e).__name__}: {e})") from None
    if is_solve.sum() != len(centers) or (~is_solve).sum() != len(rot) or len(t) != len(centers):
        raise ValueError(f"--calls {path}: its arrays do not agree (truncated?)")
    calls, ks, kr = [], 0, 0
    for s in is_solve:
        if s:
            calls.append(("solve", centers[ks], None if np.isnan(t[ks]) else float(t[ks])))
            ks += 1
        else:
            calls.append(("rotate", rot[kr], None))
            kr += 1
    return init, calls


def make_solver(module, init):
    return module.Solver(np.array(init["radii"]), np.array(init["charges"]), init["kappa_p"], init["kappa_0"],
                         n_patches=init["n_patches"], tol=init["tol"])


def replay(solvers, calls, skip, reference, check_every):
    """Replay ``calls`` through every solver in turn (the order alternating call by call);
    returns per solver (seconds, iterations) over the solves after the first ``skip``, the
    largest relative force difference of each solver against the first, and the largest error
    of each against ``reference(centers)`` (forces of a tight solve) at every ``check_every``-th
    timed solve."""
    n = len(solvers)
    sec, its = np.zeros(n), np.zeros(n, int)
    dmax, emax = np.zeros(n), np.zeros(n)
    k_solve = 0
    for c, (kind, a, t) in enumerate(calls):
        order = range(n) if c % 2 == 0 else range(n - 1, -1, -1)
        if kind == "rotate":
            for v in order:
                solvers[v].rotate_warm_start(a)
            continue
        forces = [None] * n
        for v in order:
            t0 = time.perf_counter()
            r = solvers[v].solve(a, t=t)
            dt = time.perf_counter() - t0
            forces[v] = r.forces
            if k_solve >= skip:
                sec[v] += dt
                its[v] += r.iterations
        if k_solve >= skip:
            fmax = np.abs(forces[0]).max()
            for v in range(1, n):
                dmax[v] = max(dmax[v], np.abs(forces[v] - forces[0]).max() / fmax)
            if (k_solve - skip) % check_every == 0:
                ref = reference(a)
                for v in range(n):
                    emax[v] = max(emax[v], np.abs(forces[v] - ref).max() / np.abs(ref).max())
        k_solve += 1
    return sec, its, dmax, emax, max(k_solve - skip, 0)


def main(argv=None) -> int:
    p = Parser(description=__doc__.split("\n\n")[0])
    p.add_argument("--calls", type=Path, default=DEFAULT_CALLS,
                   help="recording of the solver calls (.npz); made by running the scene if it does not exist "
                        "(default runs/solve_calls.npz)")
    p.add_argument("--tmax", type=float, default=0.002,
                   help="physical time [s] of the recorded scene, when recording (default 0.002)")
    p.add_argument("--against", default=None, help="a git revision of this repository to time beside this tree")
    p.add_argument("--skip", type=int, default=100, help="solves replayed but not timed (default 100)")
    p.add_argument("--check-every", type=int, default=250,
                   help="every this many timed solves, the forces against a tight cold solve (default 250)")
    a = p.parse_args(argv)
    if not (np.isfinite(a.tmax) and 0.0 < a.tmax <= 0.085):
        p.error(f"--tmax must be in (0, 0.085] s, got {a.tmax}")
    if a.skip < 0:
        p.error(f"--skip must be >= 0, got {a.skip}")
    if a.check_every < 1:
        p.error(f"--check-every must be >= 1, got {a.check_every}")
    if a.calls.exists() and not a.calls.is_file():
        p.error(f"--calls {a.calls}: not a file")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if not a.calls.exists():
            if a.calls == DEFAULT_CALLS:
                DEFAULT_CALLS.parent.mkdir(exist_ok=True)      # the project's own runs/ folder
            if not a.calls.parent.is_dir():
                p.error(f"--calls {a.calls}: folder {a.calls.parent} does not exist")
            print(f"recording the scene's solver calls to t = {a.tmax} s into {a.calls}", flush=True)
            record(a.calls, a.tmax)
        try:
            init, calls = load(a.calls)
        except ValueError as e:
            p.error(str(e))
        n_solves = sum(k == "solve" for k, _, _ in calls)
        if a.skip >= n_solves:
            p.error(f"--skip {a.skip}: the recording has only {n_solves} solves")
        from lammps_plugin.bem import solver as this

        modules, names = [this], ["this tree"]
        with tempfile.TemporaryDirectory() as tmp:
            if a.against is not None:
                from revision import import_revision

                try:
                    modules += list(import_revision(a.against, Path(tmp), "bem.solver"))
                except ValueError as e:
                    p.error(str(e))
                names.append(a.against)
            solvers = [make_solver(m, init) for m in modules]

            def reference(centers):          # a cold solve far tighter than the runs' 1e-4
                return this.Solver(np.array(init["radii"]), np.array(init["charges"]), init["kappa_p"],
                                   init["kappa_0"], n_patches=init["n_patches"], tol=REF_TOL).solve(centers).forces

            sec, its, dmax, emax, n = replay(solvers, calls, a.skip, reference, a.check_every)
    print(f"{n} solves timed (of {n + a.skip}), {len(init['radii'])} spheres, kappa_p = {init['kappa_p']}, "
          f"{init['n_patches']} patches, one thread")
    print(f"{'version':>12} | {'ms/solve':>9} | {'GMRES it./solve':>15} | {'max |dF|/max |F|':>16} | "
          f"{'error, max/max':>14}")
    for v, name in enumerate(names):
        diff = "-" if v == 0 else f"{dmax[v]:.1e}"
        print(f"{name:>12} | {sec[v] / n * 1e3:9.2f} | {its[v] / n:15.2f} | {diff:>16} | {emax[v]:14.1e}")
    print(f"(error: against a cold solve at tol {REF_TOL:g}, every {a.check_every}th timed solve; "
          f"|dF|: against this tree, every timed solve)")
    if len(names) > 1:
        print(f"ratio {names[1]} / this tree: {sec[1] / sec[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(interruptible(main))
