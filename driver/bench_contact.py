#!/usr/bin/env python3
"""Cost of the contact model: the compiled Marshall-Li plugin against LAMMPS's granular jkr.

    python driver/bench_contact.py [--tmax 5e-4] [--repeats 3] [--full]
    python driver/bench_contact.py --against OTHER.so [--repeats 3] [--full]
    python driver/bench_contact.py --late-ab 40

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

`--against OTHER.so` instead times two builds of the plugin, the current sources' and OTHER.so
(an older build: the cache keeps every one under .venv/share/marshall_plugin/<hash>/), on the
neutral impact, each run in a process of its own, the two of a round at the same time on two
CPUs (swapped every round): `--repeats` rounds of the first `--tmax` seconds, and with `--full`
also `--repeats` rounds of whole 0.085 s runs (settle_window 0), followed by 400,000 more steps
timed on their own: late in the run particles rest and their velocities decay toward the
denormal range.
`--late-ab N` measures, in one process, what flushing denormals on the whole thread (instead of
inside the plugin's calls only) would save at the end of that run: N interleaved pairs of
segments with and without FTZ+DAZ around LAMMPS's run.
"""
from __future__ import annotations

import argparse
import re
import statistics
import tempfile
import time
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
    p.add_argument("--against", type=Path, metavar="OTHER.so",
                   help="time the current build of the plugin against this one instead")
    p.add_argument("--late-ab", type=int, metavar="N", default=0,
                   help="instead: after a whole neutral run, N pairs of 10,000-step segments with the "
                        "host's MXCSR as it is and with FTZ+DAZ set for the whole segment")
    args = p.parse_args(argv)
    if args.against:
        return against(args)
    if args.late_ab:
        return late_ab(args.late_ab)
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


# one run with a given build, in a process of its own: LAMMPS loads plugins RTLD_GLOBAL, so in one
# process the first build loaded would also serve every later one's styles.  Prints us/step of
# LAMMPS's loop (wall) and of the process's CPU time; with `late` > 0 also of `late` steps run
# after the deck's end, and how many per-atom values are denormal (|x| < DBL_MIN), or tiny
# enough that nve/sphere's dt*v is
_ONE_RUN = """
import json, re, sys, time
from pathlib import Path
import numpy as np
from lammps_plugin import contact_plugin
from lammps_plugin.runner import INPUTS_DIR, run_deck
so, variables, out, late = Path(sys.argv[1]), json.loads(sys.argv[2]), Path(sys.argv[3]), int(sys.argv[4])
contact_plugin.plugin_path = lambda verbose=False: so
c0 = time.process_time()
r = run_deck(INPUTS_DIR / "impact.lmp", variables, out, progress=False, keep_open=bool(late))
cpu, steps = time.process_time() - c0, r.summary["steps"]
loop = sum(float(t) for t in re.findall(r"^Loop time of ([0-9.eE+-]+)", (out / "log.lammps").read_text(), re.M))
res = {"loop": 1e6 * loop / steps, "cpu": 1e6 * cpu / steps}
if late:
    L, tiny = r.lmp, np.finfo(float).tiny
    n, dt = L.get_natoms(), L.extract_global("dt")
    for name in ("v", "omega", "f", "torque"):
        a = np.array(L.numpy.extract_atom(name)[:n]).ravel()
        res[name + " denormal"] = int(((a != 0) & (np.abs(a) < tiny)).sum())
    v = np.array(L.numpy.extract_atom("v")[:n]).ravel()
    res["dt*v denormal"] = int(((v != 0) & (np.abs(v * dt) < tiny)).sum())
    w0, c0 = time.perf_counter(), time.process_time()
    L.command(f"run {late} post no")
    res["late loop"], res["late cpu"] = (1e6 * (time.perf_counter() - w0) / late,
                                         1e6 * (time.process_time() - c0) / late)
    L.close()
print(json.dumps(res))
"""


def against(args):
    """us/step of the neutral impact with the current plugin build and with ``args.against``:
    the two runs of a round at the same time, each pinned to a CPU of its own and the CPUs
    swapped every round, so that other work on a shared machine slows both alike (one after
    the other where fewer than 2 CPUs are available); the ratio is taken per round."""
    import json
    import os
    import subprocess
    import sys

    from lammps_plugin import contact_plugin

    other = args.against.resolve()
    if not other.is_file():
        raise SystemExit(f"--against: no file {other}")
    builds = {"current": contact_plugin.plugin_path().resolve(), "other": other}
    cpus = sorted(os.sched_getaffinity(0))[:2]
    base = {"vim": 0.25, "gap0": 1e-6, "settle_window": 0, "charged": 0, "contact": "marshall"}
    cases = {f"first {args.tmax:g} s": ({"tmax": args.tmax, "dump_every": 100000, "thermo_every": 100000}, 0)}
    if args.full:
        cases["whole 0.085 s"] = ({"tmax": 0.085, "dump_every": 400000, "thermo_every": 400000}, 400000)
    got = {(c, b): [] for c in cases for b in builds}

    def start(so, variables, out, late, cpu):
        pin = (lambda: os.sched_setaffinity(0, {cpu})) if cpu is not None else None
        return subprocess.Popen([sys.executable, "-c", _ONE_RUN, str(so), json.dumps(variables), str(out), str(late)],
                                stdout=subprocess.PIPE, text=True, preexec_fn=pin)

    with tempfile.TemporaryDirectory() as d:
        for k, (case, (extra, late)) in enumerate(cases.items()):
            warm = k == 0    # round 0 warms the caches (numba, page cache), discarded
            for rep in range(args.repeats + warm):
                runs = {}
                for j, (name, so) in enumerate(builds.items()):
                    cpu = cpus[(j + rep) % 2] if len(cpus) == 2 else None
                    runs[name] = start(so, {**base, **extra}, Path(d) / f"{name}-{k}-{rep}", late, cpu)
                    if cpu is None:
                        runs[name].wait()
                for name, proc in runs.items():
                    out, _ = proc.communicate()
                    if proc.returncode:
                        raise SystemExit(f"the {name} run failed (exit {proc.returncode})")
                    if rep or not warm:
                        got[case, name].append(json.loads(out.strip().splitlines()[-1]))
    for name, so in builds.items():
        print(f"{name:>8}: {so}")
    how = f"at once on CPUs {cpus[0]} and {cpus[1]}, swapped each round" if len(cpus) == 2 else "one after the other"
    print(f"neutral impact, seed 1, 0.25 m/s, contact marshall; {args.repeats} rounds, the two runs of a round {how}; "
          "us/step of LAMMPS's loop, median over rounds, and the ratio current/other per round")
    print(f"{'case':>26} {'current':>8} {'other':>8} {'ratio: median':>14} {'min':>6} {'max':>6}")

    def line(label, key, rows_c, rows_o):
        ratios = [c[key] / o[key] for c, o in zip(rows_c, rows_o)]
        print(f"{label:>26} {statistics.median(r[key] for r in rows_c):8.3f} "
              f"{statistics.median(r[key] for r in rows_o):8.3f} {statistics.median(ratios):14.3f} "
              f"{min(ratios):6.3f} {max(ratios):6.3f}", flush=True)

    for case, (_, late) in cases.items():
        line(case, "loop", got[case, "current"], got[case, "other"])
        if late:
            line(f"{late} steps after 0.085 s", "late loop", got[case, "current"], got[case, "other"])
            for name in builds:
                r = got[case, name][-1]
                print(f"{'':>26} {name} at 0.085 s: denormal v/omega/f/torque components "
                      f"{r['v denormal']}/{r['omega denormal']}/{r['f denormal']}/{r['torque denormal']}, "
                      f"velocity components with dt*v denormal {r['dt*v denormal']}")


def late_ab(pairs: int, segment: int = 10000):
    """What flushing denormals everywhere on the thread (as the plugin did before it scoped the
    mode to its own functions) would save late in a run: the neutral impact run to 0.085 s
    (settle_window 0) with the current build, then `pairs` pairs of segments, one with the
    host's MXCSR as it is (IEEE: the plugin flushes inside its own calls only), one with FTZ +
    DAZ set around the whole LAMMPS run (nve/sphere and LAMMPS's bookkeeping flushed too), in
    alternating order, in one process: us/step of each (CPU time), and their ratio per pair."""
    import ctypes
    import subprocess

    import numpy as np

    from lammps_plugin import contact_plugin
    from lammps_plugin.runner import INPUTS_DIR, run_deck

    variables = {"vim": 0.25, "gap0": 1e-6, "settle_window": 0, "charged": 0, "contact": "marshall",
                 "tmax": 0.085, "dump_every": 400000, "thermo_every": 400000}
    with tempfile.TemporaryDirectory() as d:
        src, lib = Path(d) / "csr.c", Path(d) / "libcsr.so"
        src.write_text('#include <xmmintrin.h>\nextern "C" unsigned get_csr(void) { return _mm_getcsr(); }\n'
                       'extern "C" void set_csr(unsigned v) { _mm_setcsr(v); }\n')
        subprocess.run([contact_plugin._compiler(), "-O2", "-shared", "-fPIC", "-x", "c++", str(src), "-o",
                        str(lib)], check=True)
        csr = ctypes.CDLL(str(lib))
        csr.get_csr.restype = ctypes.c_uint
        csr.get_csr.argtypes, csr.set_csr.argtypes = [], [ctypes.c_uint]
        r = run_deck(INPUTS_DIR / "impact.lmp", variables, Path(d) / "run", progress=False, keep_open=True)
        L = r.lmp
        n, dt, tiny = L.get_natoms(), L.extract_global("dt"), np.finfo(float).tiny
        v = np.array(L.numpy.extract_atom("v")[:n]).ravel()
        host = csr.get_csr()
        per = {"ieee": [], "ftz": []}
        L.command(f"run {segment} post no")
        for k in range(pairs):
            for mode in ("ieee", "ftz") if k % 2 == 0 else ("ftz", "ieee"):
                csr.set_csr(host | 0x8040 if mode == "ftz" else host)
                c0 = time.process_time()
                L.command(f"run {segment} post no")
                per[mode].append(1e6 * (time.process_time() - c0) / segment)
                csr.set_csr(host)
        L.close()
    ratios = [a / b for a, b in zip(per["ieee"], per["ftz"])]
    print(f"neutral impact at 0.085 s, current build; {int(((v != 0) & (np.abs(v * dt) < tiny)).sum())} of "
          f"{v.size} velocity components have a denormal dt*v; {pairs} pairs of {segment}-step segments, "
          "CPU us/step:")
    print(f"  host IEEE (plugin flushes inside its calls only): median {statistics.median(per['ieee']):.3f}")
    print(f"  FTZ+DAZ around the whole run (the old behaviour): median {statistics.median(per['ftz']):.3f}")
    q = statistics.quantiles(ratios, n=4)
    print(f"  ratio IEEE/FTZ per pair: median {statistics.median(ratios):.3f}, quartiles {q[0]:.3f}-{q[2]:.3f}")


if __name__ == "__main__":
    main()
