#!/usr/bin/env python3
"""Cost of a held-force callback: compiled (held_callback.py) against the Python callback.

    python3 benchmarks/bench_callback.py [--steps 100000] [--repeats 3] [--every 1]

Workload: the 50-sphere charged agglomerate at rest (inputs/restructure.lmp, kappa_p = 1,
``bem_adapt 3e-3``, callback every ``--every`` steps): after the first solve nothing
deforms, so every callback holds the forces -- what 1.7 M of the 1.7 M + 7 k callbacks of a
full impact do.  Three runs per round, interleaved: neutral (no callback), the compiled
callback, the all-Python callback (``Coupling.compiled_hold = False``).  A callback's cost =
(us/step charged - us/step neutral) * every; medians over the rounds; the first round
(numba caches loading) is not counted.  Ctrl-C stops with one line (exit 130).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def one(case, steps, every, folder):
    from lammps_plugin import coupling
    from lammps_plugin.runner import run_deck

    coupling.Coupling.compiled_hold = case != "python"
    dt = 2.5e-9
    v = {"tmax": steps * dt, "dump_every": 10 ** 9, "thermo_every": 10 ** 9, "bem_every": every,
         "bem_adapt": 3e-3, "charged": int(case != "neutral"), "kappa_p": 1}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = run_deck(ROOT / "inputs" / "restructure.lmp", v, folder, progress=False).summary
    return s["us_per_step"], s.get("n_bem_skipped", 0)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=100000)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--every", type=int, default=1)
    a = p.parse_args(argv)
    for name in ("steps", "repeats", "every"):
        if getattr(a, name) < 1:
            raise SystemExit(f"error: --{name} must be >= 1, got {getattr(a, name)}")
    cases = ("neutral", "compiled", "python")
    us = {c: [] for c in cases}
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for r in range(a.repeats + 1):
                for c in cases:
                    t, held = one(c, a.steps, a.every, Path(tmp) / f"{c}{r}")
                    if r:
                        us[c].append(t)
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    med = {c: statistics.median(v) for c, v in us.items()}
    print(f"50 spheres at rest, callback every {a.every} step(s), {a.steps} steps, medians of {a.repeats}:")
    print("| case | us/step | us per held callback | 1.7 M callbacks [s] |")
    print("|---|---|---|---|")
    for c in cases:
        cb = (med[c] - med["neutral"]) * a.every
        extra = "-" if c == "neutral" else f"{cb:.1f}"
        total = "-" if c == "neutral" else f"{1.7e6 * cb * 1e-6:.1f}"
        print(f"| {c} | {med[c]:.2f} | {extra} | {total} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
