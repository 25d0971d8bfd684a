"""Every mistake around a sweep, run as a user runs it (``driver/sweep.py`` in a subprocess):
exactly one ``error:`` line on stderr, no traceback, exit status 2 (130 for Ctrl-C); nothing
of the user's removed or overwritten; no old run reported under new variables.

Real runs only where a finished run is needed (a stale folder, Ctrl-C): the impact deck for
3e-4 s of physical time, a few seconds each.
"""
import fcntl
import json
import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import ROOT

SWEEP = str(ROOT / "driver" / "sweep.py")
FIXED = {"tmax": 3e-4, "gap0": 1e-6, "dump_every": 10000}


def cli(args, cwd, timeout=300, script=SWEEP):
    return subprocess.run([sys.executable, script, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout)


def one_error(p, status=2) -> str:
    """The one ``error:`` line of a run that must fail with ``status``."""
    assert "Traceback" not in p.stderr, p.stderr
    errors = [ln for ln in p.stderr.splitlines() if ln.startswith("error:")]
    assert p.returncode == status and len(errors) == 1, (p.returncode, p.stderr)
    return errors[0]


def spec(out, **kw):
    s = {"deck": "inputs/impact.lmp", "out": str(out), "fixed": dict(FIXED),
         "cases": {"neutral": {"charged": 0}}, "grid": {"vim": [0.2]}}
    s.update(kw)
    return s


def write(path, s):
    path.write_text(s if isinstance(s, str) else json.dumps(s))
    return path


def snapshot(folder):
    """{relative path: bytes} of every file under ``folder``."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# --- 1. the sweep file's schema: each fault one line naming the key, before anything runs -----

TWO = {"neutral": {"charged": 0}, "kp1": {"charged": 1, "kappa_p": 1}}
SCHEMA_FAULTS = [
    (dict(fixd={"seed": 1}), "fixd: not a key of a sweep file (did you mean 'fixed'?); allowed: deck, out, cases,"),
    (dict(grid={"vim": 0.2}), "grid.vim: 0.2 is a number, not a list; allowed: a list of values, e.g. [0.2]"),
    (dict(cases=[{"charged": 0}]), 'cases: [{"charged": 0}] is a list, not an object; allowed: an object {case name'),
    (dict(cases={"kp1": 1}), "cases.kp1: 1 is a number, not an object; allowed: {variable: value}"),
    (dict(fixed=[3e-4]), "fixed: [0.0003] is a list, not an object; allowed: an object {variable: value}"),
    (dict(fixed={"tmax": [3e-4]}), "fixed.tmax: [0.0003] is a list; allowed: a number or a non-empty string"),
    (dict(fixed={"gmres_tol": True}), "fixed.gmres_tol: true is a boolean; allowed: a number or a non-empty string"),
    (dict(fixed={"data": " "}), "fixed.data: an empty string; allowed: a number or a non-empty string"),
    (dict(grid={"vim": [0.2, "0.20"]}), 'grid.vim: "0.20" is listed twice (as 0.2 and "0.20"); allowed: distinct values'),
    (dict(fixed={**FIXED, "vim": 0.3}), "fixed.vim: also a grid axis (of case neutral), whose values would replace it"),
    (dict(cases={"neutral": {"charged": 0, "vim": 0.1}}), "cases.neutral.vim: also a grid axis, whose values would"),
    (dict(cases={"kp__1": {"charged": 1}}), "cases.kp__1: a case name with '__' makes ambiguous or nested run names"),
    (dict(cases={"a/b": {"charged": 0}}), "cases.a/b: a case name with '/' makes ambiguous or nested run names"),
    (dict(cases=TWO, grid={"vim": [0.2], "charge_seed": [1, 2]}, uncharged_axes=["charge_sed"]),
     'uncharged_axes: "charge_sed" is not a grid axis; allowed: vim, charge_seed'),
    (dict(order=["vim", "vim"]), 'order: "vim" is listed twice; allowed: each axis once'),
    (dict(grid={"vim": [0.2], "rott": [0]}), "grid.rott: not a variable of deck impact.lmp (did you mean 'rot'?)"),
    (dict(fixed={"inputs": "/elsewhere"}), "fixed.inputs: inputs is set by the driver, not by a sweep; allowed: E,"),
    (dict(grid={"vim": [-1]}), "grid.vim: value '-1' is out of range; allowed: > 0 m/s"),
    (dict(table=3), "table: 3 is a number, not a string; allowed: a results table (CSV) path"),
    (dict(deck="inputs"), "deck: inputs is a folder ("),
]


@pytest.mark.parametrize("change, message", SCHEMA_FAULTS, ids=[m.split(":")[0] for _, m in SCHEMA_FAULTS])
def test_schema_faults_are_one_line_naming_the_key(tmp_path, change, message):
    write(tmp_path / "s.json", spec(tmp_path / "out", **change))
    line = one_error(cli(["s.json", "--dry-run"], tmp_path))
    assert line.startswith("error: sweep file s.json: ") and message in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.json"]      # nothing created


@pytest.mark.parametrize("text, message", [
    ('{"deck": "inputs/impact.lmp", "out": "o", "cases": {"n": {"charged": 0}, "n": {"charged": 1}}, "grid": {}}',
     "cases.n: given twice in one object (JSON keeps only the last); allowed: each key once"),
    ('{"deck": "inputs/impact.lmp", "out": "o", "cases": {"n": {}}, "grid": {"vim": [NaN]}}',
     "grid.vim: NaN is not a finite number; allowed: a number or a non-empty string"),
    ('[1, 2]', "(top level): a list, not an object; allowed: an object with deck, out, cases, grid"),
])
def test_what_json_readers_let_through_is_refused(tmp_path, text, message):
    write(tmp_path / "s.json", text)
    assert message in one_error(cli(["s.json", "--dry-run"], tmp_path))


def test_uncharged_axes_follow_the_value_of_charged_not_its_spelling(tmp_path):
    """``"charged": 0.0`` is a neutral case (its charge_seed axis is dropped: one run, not three);
    a restructure case that leaves charged at the deck's default (1) keeps the axis."""
    write(tmp_path / "s.json", spec(tmp_path / "out", cases={"neutral": {"charged": 0.0}},
                                    grid={"vim": [0.2], "charge_seed": [1, 2, 3]}, uncharged_axes=["charge_seed"]))
    p = cli(["s.json", "--dry-run"], tmp_path)
    assert p.returncode == 0 and [ln.split()[0] for ln in p.stdout.splitlines()] == ["neutral__vim0.2"]
    write(tmp_path / "r.json", {"deck": "inputs/restructure.lmp", "out": str(tmp_path / "out"),
                                "cases": {"kp1": {"kappa_p": 1}}, "grid": {"charge_seed": [1, 2]},
                                "uncharged_axes": ["charge_seed"]})
    p = cli(["r.json", "--dry-run"], tmp_path)
    assert p.returncode == 0 and [ln.split()[0] for ln in p.stdout.splitlines()] == ["kp1__charge_seed1",
                                                                                       "kp1__charge_seed2"]


# --- 2. the command line ----------------------------------------------------------------------

@pytest.mark.parametrize("args, message", [
    (["nope.json"], "error: sweep file nope.json: No such file or directory; allowed: a readable sweep file"),
    (["."], "error: sweep file .: is a folder; allowed: a sweep file (JSON)"),
    (["latin1.json"], "error: sweep file latin1.json: not UTF-8 text (byte 0xe9 at offset"),
    (["s.json", "--only", "vim"], "error: --only: 'vim'; allowed: AXIS=V1,V2,..."),
    (["s.json", "--only", "case=,"], "error: --only: 'case=,'; allowed: AXIS=V1,V2,..."),
    (["s.json", "--only", "rott=0"], "error: --only: 'rott' is not an axis of the sweep; allowed: case, vim"),
    (["s.json", "--only", "vim=0.25"], "error: --only: vim = 0.25 is not in the sweep; allowed: 0.2"),
    (["s.json", "--workers", "-1"], "error: --workers: -1; allowed: >= 1"),
    (["s.json", "--workers", "0"], "error: --workers: 0; allowed: >= 1"),
    (["s.json", "--workers", "two"], "error: --workers: invalid int value: 'two'; see sweep.py --help"),
    (["s.json", "--limit", "-1"], "error: --limit: -1; allowed: >= 0"),
    (["s.json", "--table", "nodir/t.csv"], "nodir/t.csv: its folder "),
    (["s.json", "--table", "s.json/t.csv"], "s.json/t.csv: its folder "),
    (["s.json", "--table", "."], ": is a folder, not a file; allowed: a results table"),
    (["s.json", "--table", "notes.csv"], "notes.csv: not a results table (no name column)"),
    (["s.json", "--table", "latin1.json"], "latin1.json: not UTF-8 text; allowed: a results table"),
    (["s.json", "--plot", "--fig6-vim", "0.3"], "error: --fig6-vim: 0.3 is not a v_im of the sweep; allowed: 0.2"),
    (["s.json", "--fig6-vim", "0.2"], "error: --fig6-vim: given without --plot; allowed: with --plot"),
    (["s.json", "--bogus"], "error: --bogus: not an option or argument of sweep.py; see sweep.py --help"),
])
def test_command_line_mistakes_are_one_line(tmp_path, args, message):
    write(tmp_path / "s.json", spec(tmp_path / "out"))
    (tmp_path / "latin1.json").write_bytes(json.dumps(spec(tmp_path / "out")).replace("neutral", "neutr\u00e9")
                                           .encode("latin-1"))
    (tmp_path / "notes.csv").write_text("my,own\n1,2\n")
    before = snapshot(tmp_path)
    line = one_error(cli([*args, "--dry-run"] if "--bogus" not in args else args, tmp_path))
    assert message in line, line
    assert snapshot(tmp_path) == before                                   # nothing written, nothing touched


def test_table_is_taken_from_the_working_directory(tmp_path):
    """``--table t.csv`` is the working directory's t.csv (as the sweep file argument is); a
    row in it counts as recorded."""
    write(tmp_path / "s.json", spec(tmp_path / "out"))
    row = {"case": "neutral", "name": "neutral__vim0.2", "status": "ok", **FIXED, "charged": 0, "vim": 0.2}
    (tmp_path / "t.csv").write_text(",".join(row) + "\n" + ",".join(str(v) for v in row.values()) + "\n")
    p = cli(["s.json", "--table", "t.csv", "--dry-run"], tmp_path)
    assert p.returncode == 0, p.stderr
    assert p.stdout.splitlines()[0] == f"results table {tmp_path / 't.csv'}: 1 of 1 runs recorded, 0 to run now"
    assert p.stdout.splitlines()[1].startswith("neutral__vim0.2 in table")


def test_compare_sweeps_mistakes_are_one_line(tmp_path):
    compare = str(ROOT / "driver" / "compare_sweeps.py")
    good = tmp_path / "theta_fr.csv"
    good.write_text("vim,case,n_runs,theta_fr_mean,theta_fr_std\n0.2,neutral,3,0.5,0.1\n0.2,kp10,3,0.3,0.1\n")
    (tmp_path / "results.csv").write_text("case,name,status\nneutral,neutral__vim0.2,ok\n")
    for args, message in [(["nope.csv", "theta_fr.csv"], "error: nope.csv: No such file or directory"),
                          (["results.csv", "theta_fr.csv"], "error: results.csv: no column vim, n_runs, theta_fr_mean"),
                          (["theta_fr.csv", "theta_fr.csv", "--labels", "A"], "error: --labels: 'A'; allowed: two"),
                          (["theta_fr.csv"], "error: the following arguments are required: b")]:
        assert message in one_error(cli(args, tmp_path, script=compare))
    p = cli(["theta_fr.csv", "theta_fr.csv"], tmp_path, script=compare)
    assert p.returncode == 0 and "| 0.2 | 0.50 ± 0.07 (0.50) | 0.30 ± 0.07 (0.30) | 0.20 ± 0.10 (0.20) |" in p.stdout


# --- 3. nothing lost: what the sweep did not make, it never removes or overwrites ---------------

def files(out, *names, claim=False):
    """Files (name, or "folder/name") under ``out``; with ``claim`` the sweep's claim on the
    ``neutral__vim0.2.partial`` folder, as a killed sweep leaves it."""
    for n in names:
        (out / n).parent.mkdir(parents=True, exist_ok=True)
        (out / n).write_text("mine")
    if claim:
        (out / "neutral__vim0.2.partial.claim").write_text('{"made_by": "lammps_plugin.sweep", "pid": 1}')


@pytest.mark.parametrize("names, claim, message", [
    (["neutral__vim0.2/notes.txt"], False,
     "run folder {out}/neutral__vim0.2 exists but holds no summary.json: not a finished run of this sweep"),
    (["neutral__vim0.2.partial/a.dump"], False,
     "run folder {out}/neutral__vim0.2.partial exists but carries no claim of this sweep"),
    (["neutral__vim0.2.partial/log.lammps", "neutral__vim0.2.partial/notes.txt"], True,
     "run folder {out}/neutral__vim0.2.partial holds notes.txt, which a run does not write"),
    (["neutral__vim0.2"], False, "run folder {out}/neutral__vim0.2 is not a folder"),
    (["results.csv"], False, "out: {out}/results.csv is not a table this sweep wrote (the sweep rewrites it)"),
])
def test_a_folder_or_file_in_the_way_is_refused_not_removed(tmp_path, names, claim, message):
    out = tmp_path / "out"
    out.mkdir()
    files(out, *names, claim=claim)
    write(tmp_path / "s.json", spec(out))
    before = snapshot(out)
    line = one_error(cli(["s.json", "--workers", "1", "--no-progress"], tmp_path))
    assert message.format(out=out) in line, line
    assert snapshot(out) == before


def test_a_partial_folder_in_use_by_another_sweep_is_refused(tmp_path):
    out = tmp_path / "out"
    (out / "neutral__vim0.2.partial").mkdir(parents=True)
    claim = out / "neutral__vim0.2.partial.claim"
    claim.write_text(json.dumps({"made_by": "lammps_plugin.sweep", "pid": os.getpid()}))
    write(tmp_path / "s.json", spec(out))
    with open(claim) as fh:          # held as a live sweep holds it
        fcntl.flock(fh, fcntl.LOCK_EX)
        line = one_error(cli(["s.json", "--workers", "1", "--no-progress"], tmp_path))
    assert f"is being written by process {os.getpid()} (another sweep)" in line
    assert (out / "neutral__vim0.2.partial").is_dir()


# --- 4. nothing silently wrong: an old run is never reported under new variables ----------------

def test_a_run_folder_of_other_variables_is_refused_or_rerun_beside_it(tmp_path):
    """A finished run folder whose variables differ from the sweep file's (fixed tmax changed,
    or removed: the deck's default) is refused, naming run, variable and both values; with
    --rerun-changed it is kept and the run redone into <name>.rerun2; a results table's row
    is checked the same way."""
    out = tmp_path / "out"
    write(tmp_path / "s.json", spec(out))
    p = cli(["s.json", "--workers", "1", "--no-progress"], tmp_path)
    assert p.returncode == 0, p.stderr
    first = snapshot(out / "neutral__vim0.2")

    s2 = spec(out)
    s2["fixed"]["tmax"] = 2e-4
    write(tmp_path / "s2.json", s2)
    line = one_error(cli(["s2.json", "--workers", "1", "--no-progress"], tmp_path))
    assert line == (f"error: run folder {out}/neutral__vim0.2: run neutral__vim0.2 was run with tmax = 0.0003, the "
                    "sweep file says 0.0002; pass --rerun-changed to run it again into a new folder (that one is kept), "
                    "or give the sweep another out")
    s3 = spec(out)
    del s3["fixed"]["tmax"]
    write(tmp_path / "s3.json", s3)
    assert ("was run with tmax = 0.0003, the sweep file does not set tmax (the deck's default is 0.085)"
            in one_error(cli(["s3.json", "--dry-run"], tmp_path)))
    write(tmp_path / "same.json", spec(out, fixed={"dump_every": "1e4", "gap0": "0.000001", "tmax": 0.0003}))
    p = cli(["same.json", "--dry-run"], tmp_path)                         # numbers compare as numbers
    assert p.returncode == 0 and p.stdout.startswith("neutral__vim0.2 done (neutral__vim0.2)"), p.stderr

    p = cli(["s2.json", "--workers", "1", "--no-progress", "--rerun-changed", "--plot"], tmp_path)
    assert p.returncode == 0 and p.stderr == "", p.stderr
    assert f"{out / 'fig6_nagg_v0.2.png'}" in p.stdout.splitlines()[-1]   # Fig. 6 of this sweep's run
    assert snapshot(out / "neutral__vim0.2") == first                     # the old run kept as it was
    summary = json.loads((out / "neutral__vim0.2.rerun2" / "summary.json").read_text())
    assert float(summary["variables"]["tmax"]) == 2e-4
    p = cli(["s2.json", "--dry-run"], tmp_path)
    assert p.returncode == 0 and p.stdout.startswith("neutral__vim0.2 done (neutral__vim0.2.rerun2)")
    # a table's row: the same check, the same words
    (tmp_path / "t.csv").write_text(f"case,name,status,tmax,gap0,dump_every,charged,vim\n"
                                    f"neutral,neutral__vim0.2,ok,0.0003,1e-06,10000,0,0.2\n")
    line = one_error(cli(["s2.json", "--table", "t.csv", "--dry-run"], tmp_path))
    assert line == (f"error: results table {tmp_path / 't.csv'}: run neutral__vim0.2 was run with tmax = 0.0003, "
                    "the sweep file says 0.0002; use another table or remove that row")


# --- 5. Ctrl-C: the workers stop, the finished runs stay recorded, the same command continues -----

def test_ctrl_c_stops_the_sweep_and_the_same_command_continues(tmp_path):
    """SIGINT to the process group of a real two-run sweep (1 worker) while its second run is in
    flight: exit 130 within seconds with one line, the first run in the table, no worker left;
    the same command again (a folder with a space and a non-ASCII letter, relative paths from
    there) discards the cut-short run and finishes the sweep."""
    d = tmp_path / "my stüdy"
    d.mkdir()
    write(d / "s.json", spec(d / "out", fixed={**FIXED, "settle_window": 0, "charged": 0}, cases={
        "a": {}, "b": {"tmax": 2e-3}}))
    cmd = [sys.executable, SWEEP, "s.json", "--workers", "1", "--no-progress", "--table", "t.csv"]
    # SIGINT as a terminal gives it, whatever this test runs under (a shell's background job
    # starts with SIGINT ignored, and a Python started so installs no KeyboardInterrupt)
    p = subprocess.Popen(cmd, cwd=d, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 120 and p.poll() is None:
            if (d / "t.csv").exists() and len((d / "t.csv").read_text().splitlines()) == 2:
                break
            time.sleep(0.05)
        assert p.poll() is None, p.communicate()
        time.sleep(0.3)
        t1 = time.monotonic()
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert time.monotonic() - t1 < 10
    assert one_error(subprocess.CompletedProcess(cmd, p.returncode, "", err), 130) == \
        "error: interrupted; 1 run recorded, rerun the same command to continue"
    assert [ln.split(",")[1] for ln in (d / "t.csv").read_text().splitlines()[1:]] == ["a__vim0.2"]
    claim = d / "out" / "b__vim0.2.partial.claim"
    worker = json.loads(claim.read_text())["pid"]                         # the cut-short run's worker is gone
    state = open(f"/proc/{worker}/status").read() if os.path.exists(f"/proc/{worker}/status") else "State: gone"
    assert "State:\tZ" in state or state == "State: gone"
    assert not (d / "out" / "b__vim0.2").exists()

    p = subprocess.run(cmd, cwd=d, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0 and "Traceback" not in p.stderr, p.stderr
    assert p.stdout.splitlines()[0] == f"results table {d / 't.csv'}: 1 of 2 runs recorded, 1 to run now"
    assert [ln.split(",")[1] for ln in (d / "t.csv").read_text().splitlines()[1:]] == ["a__vim0.2", "b__vim0.2"]
    assert sorted(x.name for x in (d / "out").iterdir()) == ["a__vim0.2", "b__vim0.2", "results.csv", "theta_fr.csv"]
