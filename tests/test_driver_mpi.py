"""The driver under ``mpirun -np P python3 driver/run.py ...`` (lammps_plugin/parallel.py):
rank 0 writes the run folder and the one error line, a run on 2 ranks reproduces 1 rank to
the chaos floor, a run interrupted on 2 ranks resumes on 1 (and the reverse), charged runs
(Coulomb mode and the BEM) on 2 ranks reproduce 1.

The chaos floor is measured in each test: the deviation of the final positions that a
1e-15 m change of gap0 causes on one rank.  In the 0.5 ms after a 0.25 m/s impact it is
~5e-6 m (the fragmentation amplifies any difference); 2 ranks differ from 1 only by the order
of the force sums (~1e-16 relative, far less than 1e-15 m), so they stay below it."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from conftest import ROOT

BIN = Path(sys.executable).parent
IMPACT = ["inputs/impact.lmp", "-var", "charged", "0", "-var", "tmax", "5e-4", "-var", "dump_every", "8000",
          "-var", "settle_window", "0", "--no-progress"]


def run(ranks, *args, timeout=300, **kw):
    cmd = [str(BIN / "mpirun"), "-np", str(ranks), str(BIN / "python"), str(ROOT / "driver" / "run.py"), *args]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout, **kw)


def final_positions(folder: Path) -> np.ndarray:
    """x, y, z [m] of the last frame of atoms.dump, rows by atom ID."""
    frames = (folder / "atoms.dump").read_text().split("ITEM: TIMESTEP")[1:]
    last = frames[-1].split("ITEM: ATOMS")[1]
    head = last.splitlines()[0].split()
    rows = np.array([[float(v) for v in r.split()] for r in last.strip().splitlines()[1:]])
    rows = rows[np.argsort(rows[:, head.index("id")])]
    return rows[:, [head.index(c) for c in ("x", "y", "z")]]


def deviation(a: Path, b: Path) -> float:
    return float(np.abs(final_positions(a) - final_positions(b)).max())


def test_two_ranks_reproduce_one_below_the_chaos_floor(tmp_path):
    for name, ranks, gap0 in (("one", 1, "1e-7"), ("nudged", 1, "1.00000001e-7"), ("two", 2, "1e-7")):
        res = run(ranks, *IMPACT, "-var", "gap0", gap0, "--out", str(tmp_path / name))
        assert res.returncode == 0, res.stderr
    floor = deviation(tmp_path / "one", tmp_path / "nudged")
    assert floor > 1e-8                      # the impact is chaotic: 1e-15 m grew to > 10 nm
    assert deviation(tmp_path / "one", tmp_path / "two") < floor
    summary = json.loads((tmp_path / "two" / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["steps"] == 200000


FLIGHT = ["inputs/impact.lmp", "-var", "charged", "0", "-var", "tmax", "4e-4", "-var", "gap0", "2e-4",
          "-var", "dump_every", "8000", "-var", "settle_window", "0", "--no-progress"]


def interrupt(folder: Path, ranks: int) -> subprocess.CompletedProcess:
    """Start the free flight on `ranks` ranks, SIGTERM every rank once a checkpoint at >= 30 %
    exists, and return how it ended."""
    cmd = [str(BIN / "mpirun"), "-np", str(ranks), str(BIN / "python"), str(ROOT / "driver" / "run.py"), *FLIGHT,
           "--out", str(folder), "--checkpoint-every", "5"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    t0 = time.time()
    while time.time() - t0 < 120 and proc.poll() is None:
        ck = folder / "checkpoint.json"
        try:
            if ck.exists() and json.loads(ck.read_text())["step"] >= 48000:
                break
        except (ValueError, KeyError):
            pass
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def test_interrupted_on_two_ranks_resumes_on_one_and_the_reverse(tmp_path):
    """Free flight of the agglomerate (smooth dynamics, its contacts held): SIGTERM to every
    rank stops all at the same chunk (one `error: interrupted` line, from rank 0), the
    checkpoint (one LAMMPS restart file) resumes on the other number of ranks and ends where an
    uninterrupted run ends, to 1e-12 m (measured 1e-15 m, the dump's last digit; the resumed
    run's first forces use full-step velocities, a ~1e-14 m effect)."""
    ref = tmp_path / "ref"
    assert run(1, *FLIGHT, "--out", str(ref)).returncode == 0
    for first, second in ((2, 1), (1, 2)):
        cut = tmp_path / f"cut{first}{second}"
        res = interrupt(cut, first)
        assert res.returncode == 130, res.stderr
        lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: interrupted at step"), res.stderr
        assert json.loads((cut / "summary.json").read_text())["status"] == "interrupted"
        res = run(second, "--out", str(cut), "--resume", "--no-progress")
        assert res.returncode == 0, res.stderr
        assert deviation(ref, cut) < 1e-12


def test_charged_impact_on_two_ranks_reproduces_one_below_the_chaos_floor(tmp_path):
    """Coulomb mode (kappa_p = 1) with the adaptive rule: every callback gathers all atoms,
    rank 0 decides and computes, every rank adds its own atoms' forces; 2 ranks against 1
    below the chaos floor, the same number of solves."""
    charged = [a if a != "0" or IMPACT[i - 1] != "charged" else "1" for i, a in enumerate(IMPACT)]
    extra = ["-var", "kappa_p", "1", "-var", "bem_every", "20", "-var", "bem_adapt", "3e-3"]
    for name, ranks, gap0 in (("one", 1, "1e-7"), ("nudged", 1, "1.00000001e-7"), ("two", 2, "1e-7")):
        res = run(ranks, *charged, *extra, "-var", "gap0", gap0, "--out", str(tmp_path / name))
        assert res.returncode == 0, res.stderr
    floor = deviation(tmp_path / "one", tmp_path / "nudged")
    assert floor > 1e-8
    assert deviation(tmp_path / "one", tmp_path / "two") < floor
    one, two = (json.loads((tmp_path / n / "summary.json").read_text()) for n in ("one", "two"))
    assert two["status"] == "ok" and two["bem_mode"] == "coulomb"
    assert abs(two["n_bem_updates"] - one["n_bem_updates"]) <= 0.05 * one["n_bem_updates"]
    assert two["n_bem_updates"] + two["n_bem_skipped"] == one["n_bem_updates"] + one["n_bem_skipped"]


def test_bem_run_on_two_ranks_equals_one(tmp_path):
    """The BEM (kappa_p = 10, 72 patches) on 2 ranks: rank 0 solves, the forces reach every
    rank's atoms; over 8,000 steps before the impact (no chaos yet) the positions equal the
    1-rank run's to 1e-13 m, and the solves' GMRES iterations are the same."""
    args = ["inputs/impact.lmp", "-var", "charged", "1", "-var", "kappa_p", "10", "-var", "npatch", "72",
            "-var", "tmax", "2e-5", "-var", "bem_every", "20", "-var", "bem_adapt", "3e-3",
            "-var", "dump_every", "4000", "-var", "settle_window", "0", "--no-progress"]
    for name, ranks in (("one", 1), ("two", 2)):
        res = run(ranks, *args, "--out", str(tmp_path / name))
        assert res.returncode == 0, res.stderr
    assert deviation(tmp_path / "one", tmp_path / "two") < 1e-13
    one, two = (json.loads((tmp_path / n / "summary.json").read_text()) for n in ("one", "two"))
    assert two["bem_mode"] == "bem" and two["n_bem_updates"] == one["n_bem_updates"] >= 1
    assert two["gmres_iterations_mean"] == one["gmres_iterations_mean"]


def test_plugin_path_prints_the_compiled_plugin():
    res = subprocess.run([sys.executable, str(ROOT / "driver" / "run.py"), "--plugin-path"], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    path = Path(res.stdout.strip())
    assert path.is_absolute() and path.name == "marshallplugin.so" and path.is_file()


def test_mpi_launch_without_a_venv_asks_for_the_set_up_once(tmp_path):
    """P processes must not build one .venv at once: in a checkout without .venv an MPI launch
    stops with one line (from rank 0) naming the one-process set-up, and creates nothing."""
    import shutil

    for part in ("driver", "lammps_plugin"):      # a checkout's code, without its .venv
        shutil.copytree(ROOT / part, tmp_path / part, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    python = shutil.which("python3") or sys.executable
    res = subprocess.run([str(BIN / "mpirun"), "-np", "2", python, str(tmp_path / "driver" / "run.py"),
                          "--plugin-path"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "set it up once in one process: python3 driver/run.py --plugin-path" in lines[0]
    assert not (tmp_path / ".venv").exists()
