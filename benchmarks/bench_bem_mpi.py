#!/usr/bin/env python3
"""The distributed BEM evaluation (bem/partition.py) on 1 and P MPI ranks (prints a table).

    python3 benchmarks/bench_bem_mpi.py [--sizes 1000,4000] [--ranks 2] [--far-field auto] [--repeats 2]

Workload as benchmarks/bench_bem_scale.py (packed ball, kappa_p = 10, 392 nodes, tol 1e-4,
one warm update after a 0.35 % r_p move).  Per size, interleaved, ``--repeats`` times: one
rank with one numba thread, P ranks with one thread each (``mpirun -np P``: every rank
computes its share of each far-field evaluation, rows allgathered), and one rank with P
threads (numba's parallel loops: the same cores, no MPI).  Medians; the P-rank forces are
checked against the 1-rank ones (identical: the same rows, computed by the same kernels).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from lammps_plugin.cli import Parser  # noqa: E402  one-line errors, exit 2
BIN = Path(sys.executable).parent

CHILD = r"""
import json, sys, time, warnings
import numpy as np
sys.path.insert(0, {root!r})
warnings.simplefilter("ignore")
from lammps_plugin.parallel import world
W = world()
from lammps_plugin.bem import Solver
from lammps_plugin.bem.testing import packed_ball
from lammps_plugin.charges import exponential_surface_charges, net_charges
N = {n}
x = packed_ball(N, 10e-6, seed=1)
q = net_charges(exponential_surface_charges(N, 5e-6, 1), 10e-6)
S = Solver(np.full(N, 10e-6), q, 10.0, far_field={ff!r}, comm=W.comm)
S.solve(x)
y = x + 0.035e-6 * np.random.default_rng(3).standard_normal(x.shape)
if W.comm is not None:
    W.comm.Barrier()
t = time.perf_counter(); r = S.solve(y); t = time.perf_counter() - t
if W.root:
    np.save({out!r}, r.forces)
    print(json.dumps(dict(warm_s=t, iterations=r.iterations)))
"""


def child(n, ff, ranks, threads, out):
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads))
    code = CHILD.format(root=str(ROOT), n=n, ff=ff, out=str(out))
    cmd = [sys.executable, "-c", code]
    if ranks > 1:
        cmd = [str(BIN / "mpirun"), "-np", str(ranks), *cmd]
    res = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if res.returncode != 0:
        tail = (res.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise SystemExit(f"error: N = {n}, {ranks} rank(s), {threads} thread(s): {tail}")
    return json.loads(res.stdout.strip().splitlines()[-1])["warm_s"]


def main(argv=None):
    p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", default="1000,4000")
    p.add_argument("--ranks", type=int, default=2)
    p.add_argument("--far-field", default="auto", choices=("auto", "fmm", "tree"))
    p.add_argument("--repeats", type=int, default=2)
    a = p.parse_args(argv)
    try:
        sizes = [int(v) for v in a.sizes.split(",")]
    except ValueError:
        p.error(f"argument --sizes: {a.sizes!r}; allowed: comma-separated integers >= 200")
    if min(sizes) < 200:
        p.error(f"argument --sizes: {min(sizes)}; allowed: integers >= 200 (smaller sets have no far field)")
    if a.ranks < 2:
        p.error(f"argument --ranks: {a.ranks}; allowed: integers >= 2")
    if a.repeats < 1:
        p.error(f"argument --repeats: {a.repeats}; allowed: integers >= 1")
    import numpy as np

    P = a.ranks
    print(f"| N | 1 rank, 1 thread [s] | {P} ranks, 1 thread each [s] | 1 rank, {P} threads [s] "
          f"| {P} ranks / 1 rank | max force difference |")
    print("|---|---|---|---|---|---|")
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for n in sizes:
                t = {"one": [], "mpi": [], "threads": []}
                for _ in range(a.repeats):
                    t["one"].append(child(n, a.far_field, 1, 1, Path(tmp) / "one.npy"))
                    t["mpi"].append(child(n, a.far_field, P, 1, Path(tmp) / "mpi.npy"))
                    t["threads"].append(child(n, a.far_field, 1, P, Path(tmp) / "thr.npy"))
                m = {k: statistics.median(v) for k, v in t.items()}
                F1, FP = np.load(Path(tmp) / "one.npy"), np.load(Path(tmp) / "mpi.npy")
                diff = float(np.abs(FP - F1).max() / np.abs(F1).max())
                print(f"| {n:,} | {m['one']:.2f} | {m['mpi']:.2f} | {m['threads']:.2f} | "
                      f"{m['one'] / m['mpi']:.2f}x | {diff:.1e} |", flush=True)
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
