#!/usr/bin/env python3
"""Cost of the contact model: the compiled Marshall-Li plugin against LAMMPS's granular jkr.

    python driver/bench_contact.py [--tmax 5e-4] [--repeats 3] [--full]

Side by side in one run, interleaved (marshall, lammps, marshall, ...) so that machine noise
hits both alike, on the same scene: the neutral 50-particle impact (seed 1, 0.25 m/s,
gap0 1 um) through its contact-rich phase (the first `--tmax` seconds: the impact, the
fragmentation).  Printed per model: median wall time per step of the whole run and of the
LAMMPS loop, and LAMMPS's own timing breakdown (Pair, Modify = wall + nve/sphere, Other)
from one run with a single `run` command (no progress chunks).  Also a Coulomb-mode
(kappa_p = kappa_0 = 1) impact of the same window against the neutral one, per step, with the
deck's bem_every = 40 (the paper's dt_E = 40 dt_C).

`--full` adds the whole-length runs (one each): neutral 0.085 s with settle_window 0 with both
models, and kappa_p = 10 0.085 s (392 patches, bem_every 20, bem_adapt 3e-3) with the plugin
(`--full-native` also with LAMMPS's jkr: ~7 min more).
"""
from __future__ import annotations

import argparse
import re
import statistics
import tempfile
from pathlib import Path

import _bootstrap  # noqa: E402

_bootstrap.reexec_in_venv()

MODELS = ("marshall", "lammps")


def breakdown(log: Path) -> dict:
    """LAMMPS's `MPI task timing breakdown` of the last run in a log: section -> seconds."""
    text = log.read_text()
    out = {}
    block = text.rsplit("Section |", 1)[-1]
    for name in ("Pair", "Neigh", "Comm", "Output", "Modify"):
        m = re.search(rf"^{name}\s*\|\s*([0-9.eE+-]+)", block, re.M)
        if m:
            out[name] = float(m.group(1))
    m = re.search(r"^Other\s*\|\s*\|\s*([0-9.eE+-]+)", block, re.M)
    if m:
        out["Other"] = float(m.group(1))
    loops = [float(x) for x in re.findall(r"^Loop time of ([0-9.eE+-]+)", text, re.M)]
    out["loop"] = sum(loops)
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tmax", type=float, default=5e-4)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--full", action="store_true")
    p.add_argument("--full-native", action="store_true")
    args = p.parse_args(argv)
    from lammps_plugin.runner import INPUTS_DIR, run_deck

    deck = INPUTS_DIR / "impact.lmp"
    base = {"vim": 0.25, "gap0": 1e-6, "tmax": args.tmax, "settle_window": 0, "dump_every": 100000,
            "thermo_every": 100000, "charged": 0}
    coul = {"charged": 1, "kappa_p": 1.0, "kappa_0": 1.0}
    walls = {m: [] for m in MODELS}
    coulomb = {m: [] for m in MODELS}
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        for rep in range(args.repeats + 1):  # round 0 warms caches (plugin build, numba), discarded
            for m in MODELS:
                r = run_deck(deck, {**base, "contact": m}, d / f"{m}-{rep}", progress=False)
                c = run_deck(deck, {**base, **coul, "contact": m}, d / f"c{m}-{rep}", progress=False)
                if rep:
                    walls[m].append(r.summary["wall_time_s"] / r.summary["steps"])
                    coulomb[m].append(c.summary["wall_time_s"] / c.summary["steps"])
        prof = {}
        for m in MODELS:
            run_deck(deck, {**base, "contact": m}, d / f"prof-{m}", progress=False, chunks=1)
            prof[m] = breakdown(d / f"prof-{m}" / "log.lammps")
        steps = round(args.tmax / 2.5e-9)
        print(f"neutral impact, seed 1, 0.25 m/s, first {args.tmax:g} s = {steps} steps; median of "
              f"{args.repeats}, interleaved")
        print(f"{'model':>9} {'us/step':>8} {'loop us/step':>13} {'Pair':>6} {'Modify':>7} {'Neigh':>6} "
              f"{'Other':>6} {'Coulomb us/step':>16} {'Coulomb/neutral':>16}")
        for m in MODELS:
            w = 1e6 * statistics.median(walls[m])
            c = 1e6 * statistics.median(coulomb[m])
            b = prof[m]
            per = {k: 1e6 * b.get(k, 0.0) / steps for k in ("loop", "Pair", "Modify", "Neigh", "Other")}
            print(f"{m:>9} {w:8.2f} {per['loop']:13.2f} {per['Pair']:6.2f} {per['Modify']:7.2f} "
                  f"{per['Neigh']:6.2f} {per['Other']:6.2f} {c:16.2f} {c / w:16.2f}")
        ratio = statistics.median(walls["marshall"]) / statistics.median(walls["lammps"])
        print(f"plugin / native per step (whole run): {ratio:.3f}; LAMMPS loop only: "
              f"{prof['marshall']['loop'] / prof['lammps']['loop']:.3f}; "
              f"pair style only: {prof['marshall']['Pair'] / prof['lammps']['Pair']:.3f}")

        if args.full:
            print("\nwhole 0.085 s runs (one each)")
            print(f"{'case':>22} {'model':>9} {'wall [s]':>9} {'us/step':>8} {'solves':>7} {'BEM+callback [s]':>17}")
            full = {"neutral, settle 0": {"charged": 0},
                    "kappa_p=10 adaptive": {"charged": 1, "kappa_p": 10, "bem_every": 20, "bem_adapt": 3e-3}}
            for name, extra in full.items():
                for m in MODELS if (name.startswith("neutral") or args.full_native) else ("marshall",):
                    r = run_deck(deck, {**base, "tmax": 0.085, **extra, "contact": m,
                                        "dump_every": 400000, "thermo_every": 400000}, d / f"full-{name}-{m}",
                                 progress=False)
                    s = r.summary
                    print(f"{name:>22} {m:>9} {s['wall_time_s']:9.1f} {s['us_per_step']:8.2f} "
                          f"{s.get('n_bem_updates', 0):7d} {s.get('bem_time_s', 0.0):17.1f}",
                          flush=True)


if __name__ == "__main__":
    main()
