"""driver/run.py as a stranger runs it: a run folder is the user's, every mistake is one line.

Each test runs the command line in a subprocess (as a user does) and allows no traceback.
Classes (issue 20): data loss, silently wrong, tracebacks (Ctrl-C), unclear errors.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import INPUTS, ROOT

RUN = [sys.executable, str(ROOT / "driver" / "run.py")]
SEED1 = INPUTS / "agglomerates" / "agglomerate_seed1.data"
SHORT = ["-var", "tmax", "1e-5", "-var", "gap0", "1e-6", "--no-progress"]     # 4,000 steps, neutral


def drive(args, cwd=None, timeout=300):
    proc = subprocess.run(RUN + [str(a) for a in args], capture_output=True, text=True, timeout=timeout, cwd=cwd)
    assert "Traceback" not in proc.stderr + proc.stdout, proc.stderr
    return proc


def one_error_line(proc, code=2) -> str:
    """The run ended with exit ``code`` and exactly one non-empty stderr line, ``error: ...``."""
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == code, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    return lines[0]


def tree_digest(folder: Path) -> dict:
    """{relative path: sha256} of every file under ``folder``: what 'untouched' means."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    out = tmp_path_factory.mktemp("finished") / "run"
    proc = drive(["-var", "charged", "0", *SHORT, "--out", out])
    assert proc.returncode == 0, proc.stderr
    return out


# ---------------------------------------------------------------- data loss
def test_a_finished_run_is_never_overwritten(finished, tmp_path):
    before = tree_digest(finished)
    msg = one_error_line(drive([*SHORT, "--out", finished]))
    assert msg == (f"error: out: {finished} already holds a finished run (summary.json); a new run goes into a "
                   "new or empty folder (choose another --out, or --resume to continue a run there)")
    assert tree_digest(finished) == before
    assert not finished.with_name(finished.name + ".failed").exists()


def test_a_users_folder_and_working_directory_are_refused(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("my own notes\n")
    (mine / "sub").mkdir()
    before = tree_digest(tmp_path)
    assert "already holds files (notes.txt, sub)" in one_error_line(drive([*SHORT, "--out", mine]))
    assert "already holds files" in one_error_line(drive([*SHORT, "--out", "."], cwd=mine))
    assert tree_digest(tmp_path) == before and sorted(p.name for p in tmp_path.iterdir()) == ["mine"]


def test_a_failed_run_marks_only_its_own_folder(tmp_path):
    """Huge charges: the patch shells intersect and the run fails half way (exit 1).  The folder
    keeps its name, says why (summary.json, FAILED); a sibling folder of the user's is untouched."""
    (tmp_path / "run.failed").mkdir()
    (tmp_path / "run.failed" / "keep.txt").write_text("the user's\n")
    before = tree_digest(tmp_path)
    proc = drive(["-var", "charged", "1", "-var", "sigma0", "1e-2", "-var", "tmax", "1e-5", "--no-progress",
                  "--out", tmp_path / "run"])
    assert one_error_line(proc, code=1).startswith("error: the run failed: step")
    assert tree_digest(tmp_path / "run.failed") == {k[len("run.failed/"):]: v for k, v in before.items()}
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["status"] == "failed" and "patch shells" in (tmp_path / "run" / "FAILED").read_text()
    assert not (tmp_path / "run" / "run.lock").exists()


def test_bad_input_leaves_no_folder_behind(tmp_path):
    """A fault found once LAMMPS has read the deck (overlapping particles), before any step: the
    folder the run created is removed again; nothing else is touched."""
    lines = SEED1.read_text().splitlines()
    a = lines.index("Atoms # sphere")
    w = lines[a + 3].split()
    w[4:7] = lines[a + 2].split()[4:7]                          # two atoms at one place
    bad = tmp_path / "overlap.data"
    bad.write_text("\n".join(lines[: a + 3] + [" ".join(w)] + lines[a + 4:]) + "\n")
    msg = one_error_line(drive(["-var", "data", bad, *SHORT, "--out", tmp_path / "run"]))
    assert msg.startswith("error: initial structure: atoms") and "overlap by" in msg
    assert sorted(p.name for p in tmp_path.iterdir()) == ["overlap.data"]


def test_a_second_run_into_a_live_folder_is_refused(tmp_path):
    """A run holds an exclusive lock on its folder; the test holds it as a running driver does."""
    out = tmp_path / "live"
    out.mkdir()
    with open(out / "run.lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        fh.write("12345")
        fh.flush()
        for extra in ([], ["--resume"]):
            msg = one_error_line(drive([*SHORT, "--out", out, *extra]))
            assert msg == (f"error: out: another run is writing into {out} (pid 12345); wait for it to end, "
                           "or choose another --out")
    assert sorted(p.name for p in out.iterdir()) == ["run.lock"]


# ---------------------------------------------------------------- silently wrong
def test_the_stop_rule_waits_for_the_wall_and_the_last_step_is_dumped(tmp_path):
    """Neutral stop rule (nothing changes over settle_window): an agglomerate that starts 100 um
    above the wall at 0.25 m/s (0.4 ms of free flight, nothing changes) must not be stopped
    before it arrives.  dump_every longer than the run: the last step is dumped all the same."""
    out = tmp_path / "far"
    proc = drive(["-var", "gap0", "1e-4", "-var", "settle_window", "1e-4", "-var", "dump_every", "10000000",
                  "-var", "tmax", "2e-3", "--no-progress", "--out", out])
    assert proc.returncode == 0, proc.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["physical_time_s"] > 1e-4 / 0.25                  # it reached the wall (before: stopped at ~0.1 ms)
    frames = (out / "atoms.dump").read_text().split("ITEM: TIMESTEP\n")[1:]
    steps = [int(f.split("\n", 1)[0]) for f in frames]
    assert steps == [0, s["steps"]]                             # first and last step
    rows = np.array([ln.split() for ln in frames[-1].split("ITEM: ATOMS")[1].strip().splitlines()[1:]], float)
    z, r = rows[:, 4], rows[:, 8]
    assert (z - r).min() < 0                                    # a shell on (pressed into) the wall z = 0
    csteps = [int(f.split("\n", 1)[0]) for f in (out / "contacts.dump").read_text().split("ITEM: TIMESTEP\n")[1:]]
    assert csteps == steps


def _data_with(tmp_path, name, edit) -> Path:
    lines = SEED1.read_text().splitlines()
    path = tmp_path / name
    path.write_text("\n".join(edit(lines)) + "\n")
    return path


def _row_edit(col, value, row=0):
    def edit(lines):
        a = lines.index("Atoms # sphere") + 2 + row
        w = lines[a].split()
        w[col] = value
        return lines[:a] + [" ".join(w)] + lines[a + 1:]
    return edit


DATA_FAULTS = {
    "duplicate id": (_row_edit(0, "16"), r"atom id 16 appears 2 times \(lines 12, 13\); ids must be unique"),
    "count": (lambda L: [ln.replace("50 atoms", "51 atoms") for ln in L],
              r"the header says 51 atoms, the Atoms section has 50 rows"),
    "radius 0": (_row_edit(2, "0"), r"line 12: atom 48 has diameter 0 m; allowed: > 0"),
    "outside": (_row_edit(6, "0.5"), r"line 12: atom 48 at \(1.018e-05, -1.991e-05, 0.5\) m lies outside the box"),
    "velocities": (lambda L: [ln for k, ln in enumerate(L) if k != L.index("Velocities") + 2],
                   r"the header says 50 atoms, the Velocities section has 49 rows"),
    "truncated": (lambda L: L[: L.index("Atoms # sphere") + 20], r"the Atoms section has 18 rows"),
    "text": (_row_edit(5, "abc"), r"line 12: a value in Atoms is not a number"),
}


@pytest.mark.parametrize("fault", sorted(DATA_FAULTS))
def test_a_broken_data_file_is_named_with_its_fault(tmp_path, fault):
    edit, message = DATA_FAULTS[fault]
    data = _data_with(tmp_path, "broken.data", edit)
    msg = one_error_line(drive(["-var", "data", data, *SHORT, "--out", tmp_path / "run"]))
    assert msg.startswith(f"error: data: file {data}: ")
    import re

    assert re.search(message, msg), msg
    assert not (tmp_path / "run").exists()


def test_a_uniform_file_at_another_size_is_refused_not_shrunk(tmp_path):
    def double(lines):
        a = lines.index("Atoms # sphere")
        out = list(lines)
        for k in range(a + 2, a + 52):
            w = out[k].split()
            w[2] = "4.12e-05"
            out[k] = " ".join(w)
        return out

    data = _data_with(tmp_path, "big.data", double)
    msg = one_error_line(drive(["-var", "data", data, *SHORT, "--out", tmp_path / "run"]))
    assert msg.startswith("error: radii: the data file big.data holds particles of radius 2.06e-05 m, not "
                          "rp + dbl = 1.03e-05 m; resizing them in place would break every contact")


# ---------------------------------------------------------------- unclear
def test_a_negative_value_after_var_is_a_value(tmp_path):
    msg = one_error_line(drive(["-var", "gap0", "-2e-5", "--no-progress", "--out", tmp_path / "r"]))
    assert msg == "error: gap0: value '-2e-5' is out of range; allowed: >= 0 m"
    msg = one_error_line(drive(["-var", "vim", "-.5", "--out", tmp_path / "r"]))
    assert msg == "error: vim: value '-.5' is out of range; allowed: > 0 m/s"
    assert one_error_line(drive(["-var", "vim"])) == "error: -var needs NAME VALUE (e.g. -var vim 0.2)"
    assert one_error_line(drive(["--frobnicate"])) == ("error: --frobnicate: not an option or argument of run.py; "
                                                       "see run.py --help")
    assert one_error_line(drive(["--checkpoint-every", "x"])) == ("error: --checkpoint-every: invalid int value: "
                                                                 "'x'; see run.py --help")
    assert one_error_line(drive(["--checkpoint-every", "-1"])) == ("error: --checkpoint-every: -1; allowed: >= 0 "
                                                                  "(0: only at Ctrl-C)")


def test_paths_with_spaces_non_ascii_letters_and_another_working_directory(tmp_path):
    """A data file and a run folder whose paths hold a space and a non-ASCII letter, given
    relative to a working directory that is neither the repository nor the run folder."""
    where = tmp_path / "Mes données"
    where.mkdir()
    (where / "agg é 1.data").write_bytes(SEED1.read_bytes())
    proc = drive(["-var", "data", "agg é 1.data", *SHORT, "--out", "runs é/run 1"], cwd=where)
    assert proc.returncode == 0, proc.stderr
    out = where / "runs é" / "run 1"
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "ok" and s["natoms"] == 50 and s["steps"] == 4000
    assert s["overrides"]["data"] == str(where / "agg é 1.data")      # recorded as an absolute path
    assert f"results in {out}" in proc.stdout


# ---------------------------------------------------------------- Ctrl-C
def _start(args, log: Path):
    proc = subprocess.Popen(RUN + [str(a) for a in args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    while time.time() - t0 < 240:             # until LAMMPS is stepping (a thermo header in the log)
        if log.exists() and "Step" in log.read_text(errors="replace"):
            return proc
        if proc.poll() is not None:
            break
        time.sleep(0.2)
    out, err = proc.communicate()
    raise AssertionError(f"the run did not start: {err}")


def _interrupt(proc) -> tuple[int, str]:
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)   # it stops at the end of its chunk (1 % of the run)
    assert "Traceback" not in err and "Exception ignored" not in err, err
    return proc.returncode, err


@pytest.mark.parametrize("charged", [0, 1])
def test_ctrl_c_stops_with_one_line_and_a_checkpoint(tmp_path, charged):
    """Ctrl-C stops the run (inside the fix external callback too), writes a checkpoint, says
    how to resume (exit 130); a resumed session keeps its own log; the run then finishes."""
    out = tmp_path / "run"
    args = ["-var", "charged", charged, *(["-var", "kappa_p", 1] if charged else []),
            "-var", "tmax", "0.085" if not charged else "4e-4",
            "-var", "gap0", "1e-6", "--no-progress", "--checkpoint-every", 0, "--out", out]
    code, err = _interrupt(_start(args, out / "log.lammps"))
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 130 and len(lines) == 1, err
    assert lines[0].startswith("error: interrupted at step ") and lines[0].endswith(
        f"; resume with: python3 driver/run.py --out {out} --resume")
    step = int(lines[0].split("step ")[1].split(";")[0])
    ck = json.loads((out / "checkpoint.json").read_text())
    assert ck["step"] == step and (out / ck["restart"]).exists()
    assert json.loads((out / "summary.json").read_text())["status"] == "interrupted"
    assert not (out / "run.lock").exists()
    if not charged:
        return
    # kill, resume, kill, resume: every session keeps its own log
    code, err = _interrupt(_start(["--out", out, "--resume", "--no-progress", "--checkpoint-every", 0],
                                  out / "log.resume.lammps"))
    assert code == 130, err
    proc = drive(["--out", out, "--resume", "--no-progress"], timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert {"log.lammps", "log.resume.lammps", "log.resume2.lammps"} <= {p.name for p in out.iterdir()}
    from lammps_plugin.postprocess.impact_stats import thermo

    steps = thermo(out)["Step"]
    assert steps[0] == 0 and steps[-1] == 160000 and np.all(np.diff(steps) > 0)
    assert np.diff(steps).max() <= 4000                       # no session's thermo lost (thermo_every)
    assert json.loads((out / "summary.json").read_text())["steps"] == 160000
