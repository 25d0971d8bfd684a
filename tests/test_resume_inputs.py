"""`--resume` of a run that cannot be resumed as asked ends in one error line (issue 15, item 4):
a finished run, different variables, another deck, no checkpoint."""
import subprocess
import sys

import pytest

from conftest import INPUTS, ROOT
from lammps_plugin.runner import run_deck

VARS = {"tmax": 4e-6, "vim": 0.25, "dump_every": 400}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("res")
    run_deck(INPUTS / "impact.lmp", VARS, base / "done", progress=False, checkpoint_every=20)
    run_deck(INPUTS / "impact.lmp", VARS, base / "killed", progress=False, checkpoint_every=20)
    (base / "killed" / "summary.json").unlink()           # as if killed after its last checkpoint
    run_deck(INPUTS / "impact.lmp", VARS, base / "extend", progress=False, checkpoint_every=20)
    (base / "extend" / "summary.json").unlink()
    return base


def resume(folder, *extra):
    return subprocess.run([sys.executable, str(ROOT / "driver" / "run.py"), *extra, "--out", str(folder), "--resume",
                           "--no-progress"], capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("folder, extra, message", [
    ("done", (), "resume: the run in {} has finished (summary.json); nothing to resume"),
    ("killed", ("-var", "vim", "0.3"), "resume: vim = 0.3 differs from the checkpoint's vim = 0.25; "
                                      "a resumed run keeps its variables (except tmax)"),
    ("killed", (str(INPUTS / "restructure.lmp"),), "resume: the checkpoint in {} is of deck"),
    ("nothing", (), "resume: no checkpoint.json in {}"),
    ("killed", ("-var", "tmax", "1e-7"), "tmax: 1e-7 s is not after the checkpoint's time"),
])
def test_bad_resume_is_one_error_line(runs, folder, extra, message):
    out = resume(runs / folder, *extra)
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: " + message.format(runs / folder)), out.stderr


def test_a_resume_with_the_same_variables_finishes(runs):
    out = resume(runs / "killed", "-var", "vim", "0.25")
    assert out.returncode == 0, out.stderr
    assert (runs / "killed" / "summary.json").exists()


def test_a_resume_may_move_the_end(runs):
    """`--resume -var tmax T` runs on to T (here twice the first end): the steps are those of a run to T."""
    import json

    ck = json.loads((runs / "extend" / "checkpoint.json").read_text())
    out = resume(runs / "extend", "-var", "tmax", "8e-6")
    assert out.returncode == 0, out.stderr
    s = json.loads((runs / "extend" / "summary.json").read_text())
    assert s["resumed_from_step"] == ck["step"] and s["steps"] == 3200
    assert s["physical_time_s"] == pytest.approx(8e-6, rel=1e-12)
