#!/usr/bin/env python3
"""How much of an agglomerate moves between the adaptive rule's solves (prints a table; not a test).

    python3 benchmarks/moved_region.py record OUT.npz [--data FILE] [-var NAME VALUE ...]
    python3 benchmarks/moved_region.py analyse OUT.npz [--eps 3e-3]
    python3 benchmarks/moved_region.py chain OUT.npz [--eps 3e-3] [--limit 60]

``record`` runs the impact deck (default: the 500-primary agglomerate, kappa_p = 10, v_im 0.2 m/s,
gap0 1e-7, bem_every 20, bem_adapt 3e-3, 40 us) and stores the sphere centres [m] at every BEM
solve.  ``analyse`` takes each pair of consecutive solves, fits each fragment's rotation
(update_rule.fit_rotations, fragments as the rule's: components of pairs < 0.5 r_p apart) and
gives each sphere the largest m_ij of the rule over the pairs it belongs to (update_rule.py's
measure, rotations removed inside a fragment).  It prints, per solve, the share of spheres with
m_i >= eps, eps/3, eps/10 and eps/30: the part of the agglomerate that moved.  A re-solve that
costs what moved (issue 22, part 2) would touch those spheres and a halo around them; if the
share is small, such a solve is that much cheaper than a global one.  ``chain`` runs the
coupling's local re-solves (``bem_local 1``) on the recorded configurations, one after the
other, against global solves at the same ones: their force error and cost.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: the halo: spheres closer than this [r_p] surface to surface to a moved one
HALO = 0.5
DEFAULT = {"charged": 1, "kappa_p": 10, "bem_every": 20, "bem_adapt": 3e-3, "vim": 0.2,
           "gap0": 1e-7, "tmax": 4e-5, "dump_every": 40000, "settle_window": 0}


def record(out: Path, variables: dict) -> None:
    import tempfile

    from lammps_plugin.bem import solver as solver_mod
    from lammps_plugin.runner import INPUTS_DIR, run_deck

    centres, steps, radii = [], [], []
    solve = solver_mod.Solver.solve

    def recording(self, centers, external_field=None, t=None):
        centres.append(np.array(centers, float))
        radii[:] = [self.radii, self.charges]
        steps.append(-1 if t is None else int(t))
        return solve(self, centers, external_field=external_field, t=t)

    solver_mod.Solver.solve = recording
    with tempfile.TemporaryDirectory() as tmp:
        res = run_deck(INPUTS_DIR / "impact.lmp", variables, Path(tmp) / "run", progress=True)
    np.savez(out, centres=np.array(centres), steps=np.array(steps), radii=radii[0], charges=radii[1],
             rp=float(variables.get("rp", 10e-6)), dbl=float(variables.get("dbl", 0.3e-6)),
             wall_time_s=res.summary["wall_time_s"], bem_time_s=res.summary["bem_time_s"])
    print(f"{len(steps)} solves recorded into {out} ({res.summary['wall_time_s']:.0f} s wall)")


def per_sphere_motion(x, x_last, radii, rp):
    """m_i = max over pairs (i, j) of update_rule's m_ij between two solves (rotations of the
    fragments at the last one removed inside each fragment; update_rule.sphere_motion); (N,)
    and the fragment labels."""
    from lammps_plugin.update_rule import fit_rotations, fragments, sphere_motion

    labels = fragments(x_last, radii, rp)
    R = np.empty((labels.max() + 1, 3, 3))
    fit_rotations(x, x_last, labels, R)
    m = np.empty(len(x))
    sphere_motion(np.ascontiguousarray(x), np.ascontiguousarray(x_last), np.ascontiguousarray(radii),
                  rp, labels, R, m)
    return m, labels


def analyse(path: Path, eps: float) -> None:
    d = np.load(path)
    C, rp, dbl = d["centres"], float(d["rp"]), float(d["dbl"])
    radii = d["radii"]
    fr = (1.0, 1 / 3, 0.1, 1 / 30)
    from lammps_plugin.update_rule import near_pairs

    rows = []
    for k in range(1, len(C)):
        m, labels = per_sphere_motion(C[k], C[k - 1], radii, rp)
        pairs, _ = near_pairs(C[k - 1], radii, HALO * rp)
        row = []
        for f in fr:
            moved = m >= f * eps
            halo = moved.copy()
            halo[pairs[:, 0][moved[pairs[:, 1]]]] = True
            halo[pairs[:, 1][moved[pairs[:, 0]]]] = True
            row += [moved.mean(), halo.mean()]
        rows.append(row + [labels.max() + 1])
    rows = np.array(rows)
    print(f"{C.shape[1]} spheres, {len(C)} solves, eps = {eps:g}: share of spheres with m_i >= f eps, "
          f"and with their neighbours (surface gap < {HALO:g} r_p)")
    print("| f | moved: mean | median | 90th pct | max | with neighbours: mean | median | 90th pct | max |")
    print("|---|---|---|---|---|---|---|---|---|")
    for c, f in enumerate(fr):
        cells = []
        for s in (rows[:, 2 * c], rows[:, 2 * c + 1]):
            cells += [f"{s.mean():.3f}", f"{np.median(s):.3f}", f"{np.percentile(s, 90):.3f}", f"{s.max():.3f}"]
        print(f"| {f:.3g} | " + " | ".join(cells) + " |")
    print(f"fragments at the solves: {rows[:, -1].min():.0f}-{rows[:, -1].max():.0f}")


def chain(path: Path, eps: float, limit: int) -> None:
    """The coupling's local re-solves (``bem_local 1``: Coupling._local_update's rule, through
    Solver.solve_local) at every recorded solve, one after the other, against global solves
    at the same configurations.  Each sphere carries a_i, the motion it was held through; it is
    re-solved (with its neighbours) when a_i + (1 + LOCAL_AHEAD) m_i >= eps, all of them
    (globally) when that is more than LOCAL_MAX_SHARE.  Forces of the others: their last
    forces turned with their fragments."""
    import time

    from lammps_plugin.bem.solver import Solver
    from lammps_plugin.coupling import LOCAL_AHEAD, LOCAL_MAX_SHARE
    from lammps_plugin.update_rule import fit_rotations, near_pairs

    d = np.load(path)
    C, rp = d["centres"], float(d["rp"])
    radii, q = d["radii"], d["charges"]
    glob, loc = Solver(radii, q, 10.0), Solver(radii, q, 10.0)
    res = glob.solve(C[0])
    F_loc = np.asarray(loc.solve(C[0]).forces).copy()
    debt = np.zeros(len(radii))
    print(f"{len(radii)} spheres, kappa_p = 10, tol {glob.tol:g}, eps {eps:g}, LOCAL_AHEAD {LOCAL_AHEAD:g}: "
          "local re-solves in a chain against global solves at the same configurations "
          "(error = max_i |F_i - F_i,global| / max |F_global|)")
    print("| k | re-solved | max a_i | time local / global [s] | error |")
    print("|---|---|---|---|---|")
    tl = tg = 0.0
    errs, sizes, errs_held = [], [], []
    for k in range(1, min(len(C), limit + 1)):
        m, labels = per_sphere_motion(C[k], C[k - 1], radii, rp)
        R = np.empty((labels.max() + 1, 3, 3))
        fit_rotations(C[k], C[k - 1], labels, R)
        held = np.einsum("iab,ib->ia", R[labels], np.asarray(res.forces))   # the global rule's hold
        t0 = time.perf_counter()
        res = glob.solve(C[k])
        tg += time.perf_counter() - t0
        Fg = np.asarray(res.forces)
        errs_held.append(np.abs(held - Fg).max() / np.abs(Fg).max())
        t0 = time.perf_counter()
        F_loc = np.einsum("iab,ib->ia", R[labels], F_loc)
        loc.rotate_warm_start(R[labels])
        moved = debt + (1.0 + LOCAL_AHEAD) * m >= eps
        pairs, _ = near_pairs(C[k - 1], radii, HALO * rp)
        S = moved.copy()
        S[pairs[:, 0][moved[pairs[:, 1]]]] = True
        S[pairs[:, 1][moved[pairs[:, 0]]]] = True
        S = np.flatnonzero(S)
        debt += m
        if len(S) > LOCAL_MAX_SHARE * len(radii):
            S = np.arange(len(radii))
            F_loc = np.asarray(loc.solve(C[k]).forces).copy()
        elif len(S):
            F_loc[S] = loc.solve_local(C[k], S)[0]
        debt[S] = 0.0
        dt = time.perf_counter() - t0
        tl += dt
        err = np.abs(F_loc - Fg).max() / np.abs(Fg).max()
        errs.append(err)
        sizes.append(len(S))
        print(f"| {k} | {len(S)} | {debt.max():.2e} | {dt:.3f} / {tg:.3f} | {err:.2e} |", flush=True)
    print(f"\n{len(errs)} steps: re-solved {np.mean(sizes) / len(radii):.2f} of the spheres on average; "
          f"time local / global {tl / tg:.3f}; force error median {np.median(errs):.2e}, "
          f"90th pct {np.percentile(errs, 90):.2e}, max {np.max(errs):.2e}, last {errs[-1]:.2e}; the global "
          f"rule's held forces when it re-solves (the bound it keeps): median {np.median(errs_held):.2e}, "
          f"max {np.max(errs_held):.2e}")


def main(argv=None) -> int:
    from lammps_plugin.cli import Parser

    p = Parser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("out", type=Path)
    r.add_argument("--data", default=str(ROOT / "inputs/agglomerates/agglomerate_np500_seed1.data"))
    r.add_argument("-var", nargs=2, action="append", default=[], metavar=("NAME", "VALUE"))
    a = sub.add_parser("analyse")
    a.add_argument("path", type=Path)
    a.add_argument("--eps", type=float, default=3e-3)
    h = sub.add_parser("chain")
    h.add_argument("path", type=Path)
    h.add_argument("--eps", type=float, default=3e-3)
    h.add_argument("--limit", type=int, default=60)
    args = p.parse_args(argv)
    if args.cmd == "record":
        if args.out.exists():
            p.error(f"{args.out} exists: give a new file")
        if not args.out.parent.is_dir():
            p.error(f"{args.out}: its folder {args.out.parent} does not exist")
        if args.out.suffix != ".npz":
            p.error(f"{args.out}: allowed: a file name ending in .npz (numpy adds it otherwise)")
        from lammps_plugin.deck_ranges import DeckError

        v = dict(DEFAULT, data=args.data)
        v.update({k: val for k, val in args.var})
        try:
            record(args.out, v)
        except DeckError as exc:                    # a bad -var: the deck's one line
            p.error(str(exc))
    else:
        if not args.path.is_file():
            p.error(f"{args.path}: no such file")
        if not 0 < args.eps < 1:
            p.error(f"--eps: {args.eps} is out of range; allowed: 0 < eps < 1")
        if args.cmd == "analyse":
            analyse(args.path, args.eps)
        else:
            chain(args.path, args.eps, max(1, args.limit))
    return 0


if __name__ == "__main__":
    from lammps_plugin.cli import interruptible
    sys.exit(interruptible(main))
