#!/usr/bin/env python3
"""Wall time of neutral, kappa_p = 1 and kappa_p = 10 impacts side by side (issue 4 / 7).

    python driver/bench_impact_cost.py [--tmax 1e-5] [--repeats 3]

Same agglomerate (seed 1), v_im = 0.25 m/s, gap0 = 1 um (the impact happens inside the
window), `settle_window 0`.  Prints the median wall time over `--repeats` runs of the
window, the time per DEM step, the BEM time per update, and the extrapolation to the
paper's 0.085 s (34 M steps; 850,000 updates at bem_every = 40).  Runs are interleaved
(neutral, k1, k10, neutral, ...) so that machine noise hits all cases alike.
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

import _bootstrap  # noqa: E402

_bootstrap.reexec_in_venv()


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tmax", type=float, default=1e-5)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    from lammps_plugin.runner import INPUTS_DIR, run_deck

    cases = {"neutral": {"charged": 0}, "kappa_p=1": {"charged": 1, "kappa_p": 1},
             "kappa_p=10": {"charged": 1, "kappa_p": 10}}
    base = {"vim": 0.25, "gap0": 1e-6, "tmax": args.tmax, "settle_window": 0, "dump_every": 100000}
    res = {k: [] for k in cases}
    with tempfile.TemporaryDirectory() as d:
        for rep in range(args.repeats + 1):  # first round warms numba caches, discarded
            for name, extra in cases.items():
                r = run_deck(INPUTS_DIR / "impact.lmp", {**base, **extra}, Path(d) / f"{name}-{rep}",
                             progress=False)
                if rep:
                    res[name].append(r.summary)
    full_steps = round(0.085 / 2.5e-9)
    print(f"window {args.tmax:g} s = {round(args.tmax / 2.5e-9)} steps, median of {args.repeats}")
    print(f"{'case':>11} {'wall [s]':>9} {'us/step':>9} {'BEM s/update':>13} {'updates':>8} "
          f"{'GMRES it':>9} {'-> 0.085 s [h]':>15}")
    for name, runs in res.items():
        wall = statistics.median(r["wall_time_s"] for r in runs)
        steps = runs[0]["steps"]
        n_up = runs[0].get("n_bem_updates", 0)
        bem = statistics.median(r.get("bem_time_s", 0.0) for r in runs)
        per_up = bem / n_up if n_up else 0.0
        it = statistics.median(r.get("gmres_iterations_mean", 0.0) for r in runs)
        lmp_per_step = (wall - bem) / steps
        full = (lmp_per_step * full_steps + per_up * full_steps / 40) / 3600
        print(f"{name:>11} {wall:9.2f} {1e6 * wall / steps:9.1f} {per_up:13.4f} {n_up:8d} {it:9.2f} {full:15.2f}")


if __name__ == "__main__":
    main()
