"""Bad run folders given to the analysis end in one `error:` line naming the file or the atoms
(issue 15, items 3-4): a summary that disagrees with the dumps, a truncated dump, a dump from
another deck, a missing folder."""
import json
import shutil
import subprocess
import sys

import pytest

from conftest import INPUTS, ROOT
from lammps_plugin.runner import run_deck


@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("an") / "run"
    run_deck(INPUTS / "impact.lmp", {"tmax": 4e-6, "dump_every": 400}, out, progress=False)
    two = tmp_path_factory.mktemp("an") / "two"
    run_deck(INPUTS / "two_spheres.lmp", {"tmax": 1e-6}, two, progress=False)
    return out, two


def analyse(folder):
    return subprocess.run([sys.executable, str(ROOT / "analysis" / "impact_stats.py"), str(folder)],
                          capture_output=True, text=True, timeout=300)


def one_error(out, text):
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
    lines = [ln for ln in out.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and text in lines[0], out.stderr


def test_a_good_folder_is_analysed(good_run):
    out = analyse(good_run[0])
    assert out.returncode == 0 and "Traceback" not in out.stderr


def test_summary_that_disagrees_with_the_dumps(good_run, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(good_run[0], bad)
    s = json.loads((bad / "summary.json").read_text())
    s["natoms"] = 12
    (bad / "summary.json").write_text(json.dumps(s))
    one_error(analyse(bad), "summary.json: says 12 atoms, atoms.dump holds 50 (ids 1..50)")


def test_truncated_contact_dump(good_run, tmp_path):
    bad = tmp_path / "cut"
    shutil.copytree(good_run[0], bad)
    text = (bad / "contacts.dump").read_text()
    (bad / "contacts.dump").write_text(text[: int(len(text) * 0.7)])
    one_error(analyse(bad), "contacts.dump: its last frame (step")


def test_dump_from_another_deck(good_run, tmp_path):
    bad = tmp_path / "mixed"
    shutil.copytree(good_run[0], bad)
    shutil.copy(good_run[1] / "atoms.dump", bad / "atoms.dump")     # two spheres, not 50
    one_error(analyse(bad), "atoms.dump holds 2")


def test_missing_folder(tmp_path):
    one_error(analyse(tmp_path / "nothing"), "nothing: no such folder")
