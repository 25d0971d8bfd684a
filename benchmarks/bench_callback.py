#!/usr/bin/env python3
"""Cost of a held-force callback: compiled (held_callback.py) against the Python callback.

    python3 benchmarks/bench_callback.py [--steps 400000] [--repeats 3] [--every 20]

Workload: the 50-sphere charged agglomerate at rest (inputs/restructure.lmp, kappa_p = 1,
``bem_adapt 3e-3``, callback every ``--every`` steps, the paper scene's 20): after the first
solve nothing deforms, so every callback holds the forces -- what 1.7 M of the 1.7 M + 7 k
callbacks of a full impact do.  Four runs per round, interleaved: neutral (no fix
external), "fix only" (charged, callback every 10^5 steps: fix external adding the held
forces on every step, almost no callbacks), the compiled callback, the all-Python callback
(``Coupling.compiled_hold = False``).  A held callback's cost two ways: the run's
``bem_held_time_s`` per held callback (``n_bem_skipped``; the compiled callback times itself with
the time-stamp counter, the Python one with perf_counter; the 11 Coulomb solves of the 20,000
callbacks not included), and (us/step -
us/step of "fix only") * every from the wall times (noisy: +-0.1 us/step between runs);
medians over the rounds; the first round (numba caches loading) is not counted.
Ctrl-C stops with one line (exit 130).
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
from lammps_plugin.cli import Parser  # noqa: E402  one-line errors, exit 2
sys.path.insert(0, str(ROOT))


def one(case, steps, every, folder):
    from lammps_plugin import coupling
    from lammps_plugin.runner import run_deck

    coupling.Coupling.compiled_hold = case != "python"
    if case == "fix only":
        every = 10 ** 5
    dt = 2.5e-9
    v = {"tmax": steps * dt, "dump_every": 10 ** 9, "thermo_every": 10 ** 9, "bem_every": every,
         "bem_adapt": 3e-3, "charged": int(case != "neutral"), "kappa_p": 1}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = run_deck(ROOT / "inputs" / "restructure.lmp", v, folder, progress=False).summary
    held = s.get("n_bem_skipped", 0)
    return s["us_per_step"], (1e6 * s["bem_held_time_s"] / held if held else float("nan"))


def main(argv=None):
    p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=400000)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--every", type=int, default=20)
    a = p.parse_args(argv)
    for name in ("steps", "repeats", "every"):
        if getattr(a, name) < 1:
            p.error(f"argument --{name}: {getattr(a, name)}; allowed: integers >= 1")
    cases = ("neutral", "fix only", "compiled", "python")
    us = {c: [] for c in cases}
    mod = {c: [] for c in cases}      # us per held callback, timed inside (summary bem_held_time_s)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for r in range(a.repeats + 1):
                for c in cases:
                    t, m = one(c, a.steps, a.every, Path(tmp) / f"{c}{r}")
                    if r:
                        us[c].append(t)
                        mod[c].append(m)
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:                      # run_deck's own Ctrl-C handling: RunInterrupted
        from lammps_plugin.runner import RunInterrupted
        if isinstance(exc, RunInterrupted):
            print("error: interrupted", file=sys.stderr)
            return 130
        raise
    med = {c: statistics.median(v) for c, v in us.items()}
    cmed = {c: statistics.median(v) for c, v in mod.items()}
    ncb = a.steps // a.every
    print(f"50 spheres at rest, callback every {a.every} step(s), {a.steps} steps ({ncb} callbacks), "
          f"medians of {a.repeats}:")
    print("| case | us/step | us per callback, from the wall time | us per held callback, timed inside (bem_held_time_s) "
          "| 1.7 M callbacks [s] (timed inside) |")
    print("|---|---|---|---|---|")
    for c in cases:
        if c in ("neutral", "fix only"):
            print(f"| {c} | {med[c]:.3f} | - | - | - |")
            continue
        wall = (med[c] - med["fix only"]) * a.every
        print(f"| {c} | {med[c]:.3f} | {wall:.1f} | {cmed[c]:.2f} | {1.7 * cmed[c]:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
