#!/usr/bin/env python3
"""Cost of the contact styles at scale: pair_style marshall (the plugin) against LAMMPS's
granular jkr on a packed bed of touching spheres, over N and MPI ranks.

    python3 benchmarks/bench_contact_scale.py [--sizes 100 1000 10000 100000] [--ranks 1 2]
                                              [--repeats 3] [--seconds 2] [--against OLD.so]

The scene is benchmarks/contact_bed.lmp: a simple-cubic bed, nx x nx x nz Table I spheres at
the JKR zero-load spacing (every neighbour a contact), on the wall z = 0, periodic in x and y,
velocities uniform in [-0.05, 0.05] m/s per component, `neighbor 2e-6 bin`.  nz = 10 (fewer
for small N), nx = round(sqrt(N / nz)).  Each case runs in its own `.venv/bin/lmp` process
(`mpirun -np P` for P > 1), the styles interleaved (marshall, jkr, marshall, ...) so that the
machine's noise hits both alike; the median of `--repeats` runs is printed.  The step count
is chosen so that a run takes about `--seconds`.

Printed per case: us/step (LAMMPS's loop time / steps), ns per neighbour pair and step (loop
time / steps / "Total # of neighbors"), the share of Pair, LAMMPS's own memory report per
rank (max, MB), and for one rank the peak resident memory of the process (MB); and the
speedups marshall/jkr and 2 ranks / 1 rank.

`--against OLD.so` times another build of the plugin in the place of granular jkr (for
before/after tables of the plugin itself).
"""
from __future__ import annotations

import os
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DECK = ROOT / "benchmarks" / "contact_bed.lmp"
BIN = Path(sys.prefix) / "bin"


def geometry(n: int) -> tuple[int, int]:
    nz = max(2, min(10, round(n ** (1 / 3))))
    nx = max(2, round((n / nz) ** 0.5))
    return nx, nz


def run_case(style: str, plugin: str, n: int, ranks: int, steps: int, folder: Path) -> dict:
    nx, nz = geometry(n)
    log = folder / f"log.{style}.{n}.{ranks}"
    contact = "lammps" if style == "jkr" else "marshall"
    cmd = [str(BIN / "lmp"), "-in", str(DECK), "-log", str(log), "-screen", "none", "-var", "plugin", plugin,
           "-var", "contact", contact, "-var", "nx", str(nx), "-var", "nz", str(nz), "-var", "steps", str(steps),
           "-var", "inputs", str(ROOT / "inputs")]
    if ranks > 1:
        cmd = [str(BIN / "mpirun"), "-np", str(ranks), *cmd]
    proc = subprocess.Popen(cmd, cwd=folder, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read()
    text = log.read_text() if log.exists() else ""
    if proc.returncode != 0:
        line = next((ln for ln in text.splitlines()[::-1] if ln.startswith("ERROR")), err.strip()[-300:])
        raise SystemExit(f"error: {style} N={n} P={ranks}: {line}")
    loop = float(re.search(r"Loop time of (\S+) on \d+ procs for (\d+) steps", text).group(1))
    natoms = int(re.search(r"with (\d+) atoms", text.split("Loop time of")[1]).group(1))
    pairs = int(re.search(r"Total # of neighbors = (\d+)", text).group(1))
    pair_pct = float(re.search(r"^Pair\s*\|.*\|\s*(\S+)\s*$", text, re.M).group(1))
    mem = float(re.search(r"memory allocation \(min/avg/max\) = \S+ \| \S+ \| (\S+) Mbytes", text).group(1))
    return {"us_step": 1e6 * loop / steps, "ns_pair": 1e9 * loop / steps / max(pairs, 1), "pair_pct": pair_pct,
            "mem_mb": mem, "rss_mb": usage.ru_maxrss / 1024 if ranks == 1 else float("nan"), "atoms": natoms,
            "pairs": pairs}


def main() -> None:
    from lammps_plugin.cli import Parser

    ap = Parser(prog="bench_contact_scale.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 10000, 100000])
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=2.0, help="about this long per run [s]")
    ap.add_argument("--against", help="another build of the plugin instead of granular jkr")
    args = ap.parse_args()
    for name, values, lo in (("--sizes", args.sizes, 8), ("--ranks", args.ranks, 1), ("--repeats", [args.repeats], 1)):
        if min(values) < lo:
            ap.error(f"argument {name}: {min(values)}; allowed: integers >= {lo}")
    if not args.seconds > 0:
        ap.error(f"argument --seconds: {args.seconds}; allowed: > 0 s")
    if args.against and not Path(args.against).is_file():
        ap.error(f"argument --against: {args.against} is not a file; allowed: a built marshallplugin.so")
    from lammps_plugin.contact_plugin import plugin_path

    plugin = str(plugin_path(verbose=True))
    other = ("old", args.against) if args.against else ("jkr", plugin)
    styles = [("marshall", plugin), other]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for n in args.sizes:
            for p in args.ranks:
                # ~0.6 us per particle and step for jkr on one rank: steps for ~`seconds`
                steps = max(10, int(args.seconds / (0.6e-6 * n / p)))
                got = {s: [] for s, _ in styles}
                for _ in range(args.repeats):
                    for s, so in styles:
                        got[s].append(run_case(s if s != "old" else "marshall", so, n, p, steps, folder))
                med = {s: {k: statistics.median(r[k] for r in got[s]) for k in got[s][0]} for s in got}
                rows.append((n, p, med))
                a, b = med["marshall"], med[other[0]]
                print(f"N={a['atoms']:>6} P={p} steps={steps:>5}  marshall {a['us_step']:9.1f} us/step "
                      f"{a['ns_pair']:6.1f} ns/pair  {other[0]} {b['us_step']:9.1f} us/step {b['ns_pair']:6.1f} "
                      f"ns/pair  speedup {b['us_step'] / a['us_step']:.2f}x", flush=True)
    name = other[0]
    print(f"\n| N | ranks | pairs | marshall us/step | ns/pair | Pair % | mem/rank MB | RSS MB | "
          f"{name} us/step | ns/pair | mem/rank MB | RSS MB | speedup |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for n, p, med in rows:
        a, b = med["marshall"], med[name]
        print(f"| {a['atoms']} | {p} | {a['pairs']} | {a['us_step']:.1f} | {a['ns_pair']:.1f} | {a['pair_pct']:.0f} | "
              f"{a['mem_mb']:.1f} | {a['rss_mb']:.0f} | {b['us_step']:.1f} | {b['ns_pair']:.1f} | {b['mem_mb']:.1f} | "
              f"{b['rss_mb']:.0f} | {b['us_step'] / a['us_step']:.2f}x |")
    if 1 in args.ranks and len(args.ranks) > 1:
        print("\n| N | style | " + " | ".join(f"{p} ranks / 1" for p in args.ranks if p != 1) + " |")
        print("|---|---|" + "---|" * (len(args.ranks) - 1))
        by = {(n, p): med for n, p, med in rows}
        for n in args.sizes:
            for s in ("marshall", name):
                one = by[n, 1][s]["us_step"]
                print(f"| {by[n, 1][s]['atoms']} | {s} | " + " | ".join(
                    f"{one / by[n, p][s]['us_step']:.2f}x" for p in args.ranks if p != 1) + " |")


if __name__ == "__main__":
    try:
        main()
    except KeyboardInterrupt:    # the cases in flight got the signal too; nothing to resume
        print("error: interrupted; the tables above are the cases finished", file=sys.stderr)
        sys.exit(130)
