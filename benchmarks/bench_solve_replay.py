#!/usr/bin/env python3
"""Cost of the BEM re-solves of a real run: its solves replayed, this tree against another revision.

    python3 benchmarks/bench_solve_replay.py [--scene paper|np500] [--calls FILE] [--tmax T]
                                             [--against REV] [--skip 100]

A run's solves are not a random walk: the predictor, the warm start turned with spinning
fragments, the adaptive rule's timing and its local re-solves all shape what one costs.  This
records the solver calls of a scene's first ``--tmax`` seconds -- every ``Solver.solve``
(positions, time), ``Solver.solve_local`` (positions, spheres, time) and
``Solver.rotate_warm_start`` (rotations) the coupling made, in order -- into ``--calls`` (an
.npz, recorded by running the scene when the file does not exist; an existing file is read,
never overwritten), then replays them through a fresh ``Solver`` of this tree and, with
``--against REV`` (a git revision of this repository, extracted by ``git archive`` and
imported under another name), through REV's, the two interleaved call by call in this
process, each with its own warm state.  The first ``--skip`` solves (compilation, cold
start) are replayed but not timed.  Scenes (``inputs/impact.lmp``, kappa_p = 10, bem_every
20, bem_adapt 3e-3):

- ``paper`` (default): the paper scene, 50 primaries, vim 0.25 m/s (docs/performance.md;
  about three quarters of a full run's solves fall in its first 5 ms); default ``--tmax``
  0.002 s, ``--calls runs/solve_calls.npz``;
- ``np500``: the 500-primary impact of issue 22, vim 0.2 m/s, gap0 1e-7, ``bem_local 1``;
  default ``--tmax`` 2e-4 s, ``--calls runs/solve_calls_np500.npz``.

Prints ms per solve (global and local re-solves apart), GMRES iterations per solve, the
largest difference of the two versions' forces over the timed solves (a local re-solve: its
spheres' forces), relative to the largest force of that solve, and each version's own error:
at every ``--check-every``-th timed global solve its forces against a cold solve of the same
positions at tol 1e-9 (the iteration's error alone; the discretisation's, ~1e-3 at contact
with 392 patches, is the same for all).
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
_COMMON = {"kappa_p": "10", "bem_every": "20", "bem_adapt": "3e-3", "settle_window": "0", "charged": "1"}
#: scene -> (deck variables, default --tmax [s], default --calls)
SCENES = {
    "paper": (dict(_COMMON, vim="0.25"), 0.002, ROOT / "runs" / "solve_calls.npz"),
    "np500": (dict(_COMMON, vim="0.2", gap0="1e-7", bem_local="1",
                   data=str(ROOT / "inputs" / "agglomerates" / "agglomerate_np500_seed1.data")),
              2e-4, ROOT / "runs" / "solve_calls_np500.npz"),
}
KINDS = ("solve", "rotate", "local")


def record(path: Path, scene: str, tmax: float) -> None:
    """Run ``scene`` to ``tmax`` [s] and write its solver calls to ``path`` (.npz)."""
    from lammps_plugin.bem import solver
    from lammps_plugin.runner import run_deck

    calls, init = [], {}
    cls = solver.Solver
    orig_init, orig_solve, orig_rot, orig_local = cls.__init__, cls.solve, cls.rotate_warm_start, cls.solve_local

    def __init__(self, radii, charges, kappa_p, kappa_0=1.0, **kw):
        init.update(radii=np.array(radii, float), charges=np.array(charges, float),
                    kappa_p=float(kappa_p), kappa_0=float(kappa_0),
                    n_patches=int(kw.get("n_patches", 392)), tol=float(kw.get("tol", 1e-4)))
        orig_init(self, radii, charges, kappa_p, kappa_0, **kw)

    def solve(self, centers, external_field=None, t=None):
        calls.append(("solve", np.array(centers, float), np.nan if t is None else float(t), None))
        return orig_solve(self, centers, external_field, t)

    def rotate(self, rotations):
        calls.append(("rotate", np.array(rotations, float), np.nan, None))
        return orig_rot(self, rotations)

    def solve_local(self, centers, spheres, t=None):
        calls.append(("local", np.array(centers, float), np.nan if t is None else float(t),
                      np.array(spheres, np.int64)))
        return orig_local(self, centers, spheres, t)

    cls.__init__, cls.solve, cls.rotate_warm_start, cls.solve_local = __init__, solve, rotate, solve_local
    try:
        with tempfile.TemporaryDirectory() as tmp:
            run_deck(ROOT / "inputs" / "impact.lmp", dict(SCENES[scene][0], tmax=repr(tmax)), Path(tmp) / "run",
                     progress=True)
    finally:
        cls.__init__, cls.solve, cls.rotate_warm_start, cls.solve_local = orig_init, orig_solve, orig_rot, orig_local
    if not calls:
        raise ValueError(f"--tmax {tmax}: the scene made no solve in that time")
    positioned = [c for c in calls if c[0] != "rotate"]
    spheres = [c[3] for c in calls if c[0] == "local"]
    tmp_path = path.with_name(path.name + ".part")
    with open(tmp_path, "wb") as f:
        np.savez(f, kind=np.array([KINDS.index(c[0]) for c in calls], np.int8),
                 centers=np.array([c[1] for c in positioned]),
                 t=np.array([c[2] for c in positioned]),
                 rotations=np.array([c[1] for c in calls if c[0] == "rotate"]).reshape(-1, len(init["radii"]), 3, 3),
                 spheres=np.concatenate(spheres) if spheres else np.zeros(0, np.int64),
                 counts=np.array([len(v) for v in spheres], np.int64),
                 init=json.dumps({k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in init.items()}))
    os.replace(tmp_path, path)


def load(path: Path):
    """(init dict, list of (kind, array, t, spheres)) from a recording (``spheres``: a local
    re-solve's, else None); ValueError (one line) if unreadable."""
    try:
        with np.load(path, allow_pickle=False) as z:
            init = json.loads(str(z["init"]))
            if "kind" in z:
                kind, spheres, counts = z["kind"], z["spheres"], z["counts"]
            else:                            # recorded before local re-solves were: solves and rotations
                kind, spheres, counts = np.where(z["is_solve"], 0, 1), np.zeros(0, np.int64), np.zeros(0, np.int64)
            centers, t, rot = z["centers"], z["t"], z["rotations"]
    except Exception as e:  # noqa: BLE001  any unreadable file: one line
        raise ValueError(f"--calls {path}: not a recording of this benchmark ({type(e).__name__}: {e})") from None
    n_rot, n_local = int((kind == 1).sum()), int((kind == 2).sum())
    if (len(kind) - n_rot != len(centers) or n_rot != len(rot) or len(t) != len(centers)
            or len(counts) != n_local or counts.sum() != len(spheres) or np.any((kind < 0) | (kind > 2))):
        raise ValueError(f"--calls {path}: its arrays do not agree (truncated?)")
    calls, kp, kr, kl = [], 0, 0, 0
    ends = np.cumsum(counts)
    for k in kind:
        if k == 1:
            calls.append(("rotate", rot[kr], None, None))
            kr += 1
            continue
        S = None
        if k == 2:
            S = spheres[ends[kl] - counts[kl]:ends[kl]]
            kl += 1
        calls.append((KINDS[k], centers[kp], None if np.isnan(t[kp]) else float(t[kp]), S))
        kp += 1
    return init, calls


def make_solver(module, init):
    return module.Solver(np.array(init["radii"]), np.array(init["charges"]), init["kappa_p"], init["kappa_0"],
                         n_patches=init["n_patches"], tol=init["tol"])


def replay(solvers, calls, skip, reference, check_every):
    """Replay ``calls`` through every solver in turn (the order alternating call by call);
    returns per solver and per kind (0: global solve, 1: local re-solve) the seconds and the
    GMRES iterations over the solves after the first ``skip``, the number of such solves per
    kind, the largest relative force difference of each solver against the first, and the
    largest error of each against ``reference(centers)`` (forces of a tight solve) at every
    ``check_every``-th timed global solve."""
    n = len(solvers)
    sec, its = np.zeros((n, 2)), np.zeros((n, 2), int)
    count = np.zeros(2, int)
    dmax, emax = np.zeros(n), np.zeros(n)
    k_solve = k_global = 0
    for c, (kind, a, t, S) in enumerate(calls):
        order = range(n) if c % 2 == 0 else range(n - 1, -1, -1)
        if kind == "rotate":
            for v in order:
                solvers[v].rotate_warm_start(a)
            continue
        j = int(kind == "local")
        forces = [None] * n
        for v in order:
            t0 = time.perf_counter()
            if j:
                F, _, it, _ = solvers[v].solve_local(a, S, t=t)
            else:
                r = solvers[v].solve(a, t=t)
                F, it = r.forces, r.iterations
            dt = time.perf_counter() - t0
            forces[v] = F
            if k_solve >= skip:
                sec[v, j] += dt
                its[v, j] += it
        if k_solve >= skip:
            count[j] += 1
            fmax = np.abs(forces[0]).max()
            for v in range(1, n):
                dmax[v] = max(dmax[v], np.abs(forces[v] - forces[0]).max() / fmax)
            if not j:
                if k_global % check_every == 0:
                    ref = reference(a)
                    for v in range(n):
                        emax[v] = max(emax[v], np.abs(forces[v] - ref).max() / np.abs(ref).max())
                k_global += 1
        k_solve += 1
    return sec, its, count, dmax, emax


def main(argv=None) -> int:
    p = Parser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", choices=sorted(SCENES), default="paper",
                   help="the scene recorded (default paper: 50 primaries; np500: 500 primaries, bem_local 1)")
    p.add_argument("--calls", type=Path, default=None,
                   help="recording of the solver calls (.npz); made by running the scene if it does not exist "
                        "(default runs/solve_calls.npz, np500: runs/solve_calls_np500.npz)")
    p.add_argument("--tmax", type=float, default=None,
                   help="physical time [s] of the recorded scene, when recording (default 0.002, np500: 2e-4)")
    p.add_argument("--against", default=None, help="a git revision of this repository to time beside this tree")
    p.add_argument("--skip", type=int, default=100, help="solves replayed but not timed (default 100)")
    p.add_argument("--check-every", type=int, default=250,
                   help="every this many timed solves, the forces against a tight cold solve (default 250)")
    a = p.parse_args(argv)
    _, tmax, default_calls = SCENES[a.scene]
    a.tmax = tmax if a.tmax is None else a.tmax
    a.calls = default_calls if a.calls is None else a.calls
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
            if a.calls == default_calls:
                default_calls.parent.mkdir(exist_ok=True)      # the project's own runs/ folder
            if not a.calls.parent.is_dir():
                p.error(f"--calls {a.calls}: folder {a.calls.parent} does not exist")
            print(f"recording the {a.scene} scene's solver calls to t = {a.tmax} s into {a.calls}", flush=True)
            record(a.calls, a.scene, a.tmax)
        try:
            init, calls = load(a.calls)
        except ValueError as e:
            p.error(str(e))
        n_solves = sum(c[0] != "rotate" for c in calls)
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

            sec, its, count, dmax, emax = replay(solvers, calls, a.skip, reference, a.check_every)
    print(f"{count.sum()} solves timed (of {n_solves}: {count[0]} global, {count[1]} local re-solves), "
          f"{len(init['radii'])} spheres, kappa_p = {init['kappa_p']}, {init['n_patches']} patches, one thread")
    print(f"{'version':>12} | {'s in all':>8} | {'ms/global':>9} | {'it./global':>10} | {'ms/local':>8} | "
          f"{'it./local':>9} | {'max |dF|/max |F|':>16} | {'error, max/max':>14}")

    def per(x, j):
        return f"{x / count[j]:.2f}" if count[j] else "-"

    for v, name in enumerate(names):
        diff = "-" if v == 0 else f"{dmax[v]:.1e}"
        print(f"{name:>12} | {sec[v].sum():8.2f} | {per(sec[v, 0] * 1e3, 0):>9} | {per(its[v, 0], 0):>10} | "
              f"{per(sec[v, 1] * 1e3, 1):>8} | {per(its[v, 1], 1):>9} | {diff:>16} | {emax[v]:14.1e}")
    print(f"(error: against a cold solve at tol {REF_TOL:g}, every {a.check_every}th timed global solve; "
          f"|dF|: against this tree, every timed solve)")
    if len(names) > 1:
        print(f"ratio {names[1]} / this tree: {sec[1].sum() / sec[0].sum():.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(interruptible(main))
