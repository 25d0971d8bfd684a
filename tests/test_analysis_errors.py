"""The analyses answer every mistake with one line and never give an answer without its evidence
(issue 20): analysis/clusters.py, impact_stats.py, contact_force_pdf.py, snapshots.py and
driver/study_report.py, run as a user runs them, end a bad input in exactly one stderr line
``error: <file or option>: <fault>; <what to do>``, exit status 2, no traceback.  And the
behaviour behind it: atom ids need not be 1..N, clusters.py and ImpactStats agree, ``run(start=k)``
keeps f_C against the run's first frame.

One real short run (0.3 ms, hitting the wall at once: 13 frames, fragments) is made per module;
every bad input is a damaged copy of it (a small text rewrite) in a folder whose name has spaces
and non-ASCII letters.
"""
import fcntl
import hashlib
import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT

PY = sys.executable


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("analysis_errors") / "run"      # must not exist yet
    p = subprocess.run([PY, str(ROOT / "driver" / "run.py"), "-var", "tmax", "3e-4", "-var", "gap0", "1e-6",
                        "-var", "dump_every", "10000", "--out", str(out), "--no-progress"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    return out


@pytest.fixture
def base(tmp_path):
    b = tmp_path / "Läufe mit Leerzeichen"
    b.mkdir()
    return b


def cli(script, *args, python=PY):
    path = ROOT / ("driver" if script == "study_report" else "analysis") / f"{script}.py"
    return subprocess.run([str(python), str(path), *map(str, args)], capture_output=True, text=True, timeout=600,
                          cwd=str(ROOT))


def one_error(p, *texts):
    """Exit 2, no traceback, exactly one non-empty stderr line, starting 'error: ', holding texts."""
    assert "Traceback" not in p.stderr + p.stdout, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "), (p.returncode, p.stderr)
    for t in texts:
        assert (t.search(lines[0]) if isinstance(t, re.Pattern) else t in lines[0]), lines[0]
    return lines[0]


# ------------------------------------------------------------------ damaged copies of the run
def frames(text):
    return ["ITEM: TIMESTEP\n" + f for f in text.split("ITEM: TIMESTEP\n")[1:]]


def copy(run, dst):
    shutil.copytree(run, dst)
    return dst


def rewrite(path, fn):
    path.write_text(fn(path.read_text()))


def per_frame(path, fn):
    """Rewrite a dump frame by frame: fn(k, lines of frame k) -> lines."""
    rewrite(path, lambda t: "".join("".join(fn(k, f.splitlines(keepends=True))) for k, f in enumerate(frames(t))))


def renumber(folder, new_id):
    """Atom ids of both dumps through new_id (a data file numbered otherwise gives these dumps)."""
    def atoms(k, lines):
        return lines[:9] + [f"{new_id(int(ln.split(' ', 1)[0]))} {ln.split(' ', 1)[1]}" for ln in lines[9:]]

    def contacts(k, lines):
        out = lines[:9]
        for ln in lines[9:]:
            i, j, rest = ln.split(" ", 2)
            out.append(f"{new_id(int(i))} {new_id(int(j))} {rest}")
        return out

    per_frame(folder / "atoms.dump", atoms)
    per_frame(folder / "contacts.dump", contacts)
    return folder


def set_summary(folder, **kw):
    s = json.loads((folder / "summary.json").read_text())
    s.update(kw)
    (folder / "summary.json").write_text(json.dumps(s))
    return folder


def cut_last_frame(folder, name="atoms.dump"):
    """The last frame of a dump cut half way (mid-line), as a kill while writing leaves it."""
    fr = frames((folder / name).read_text())
    (folder / name).write_text("".join(fr[:-1]) + fr[-1][: len(fr[-1]) // 2])
    return folder


# ------------------------------------------------------------------ folders and runs
def test_missing_folder(base):
    one_error(cli("clusters", base / "nothing"), "nothing: no such folder; give a run folder")


def test_empty_folder(base):
    (base / "empty").mkdir()
    one_error(cli("impact_stats", base / "empty"), "empty: the folder is empty")


def test_failed_run(run, base):
    f = copy(run, base / "failed")
    (f / "summary.json").write_text(json.dumps({"status": "failed", "error": "PatchIntersectionError: patch\nshells "
                                                "of atoms 3 and 7 intersect", "variables": {}}))
    one_error(cli("contact_force_pdf", f), "summary.json: the folder holds a failed run (PatchIntersectionError: "
              "patch shells of atoms 3 and 7 intersect); a failed run is not analysed")


def test_killed_run_is_refused_not_analysed_in_part(run, base):
    """No summary.json, a last frame written half way: an unfinished run is refused (its final state
    and fixed-time readings would be wherever it stopped), with the way on: resume it."""
    f = cut_last_frame(copy(run, base / "killed"))
    (f / "summary.json").unlink()
    one_error(cli("impact_stats", f), "summary.json: no such file, but atoms.dump holds 13 frames: the run was killed",
              "--resume")


def test_running_run(run, base):
    """A live run holds run.lock (the runner's flock): refused while it is held, analysed after."""
    f = copy(run, base / "running")
    with open(f / "run.lock", "w") as lock:
        lock.write("4242")
        lock.flush()
        fcntl.flock(lock, fcntl.LOCK_EX)
        one_error(cli("clusters", f), "the run is still running (pid 4242 holds run.lock)", "wait for it to end")
    assert cli("clusters", f).returncode == 0       # the lock released (a stale run.lock is no run)


def test_interrupted_run(run, base):
    f = set_summary(copy(run, base / "interrupted"), status="interrupted",
                    error="RunInterrupted: SIGTERM at step 40000")
    one_error(cli("snapshots", f), "the run was interrupted before its end (RunInterrupted: SIGTERM at step 40000)",
              "--resume")


def test_summary_not_json(run, base):
    f = copy(run, base / "badjson")
    (f / "summary.json").write_text('{"status": "ok", "natoms": 5')
    one_error(cli("clusters", f), "summary.json: is not JSON (Expecting ',' delimiter at line 1 column 29)")


def test_summary_that_disagrees_with_the_dumps(run, base):
    """Before: clusters.py took N_p = 47 from the summary and printed a wrong Theta_fr; the atoms are
    the dumps', and a summary of another run is refused."""
    f = set_summary(copy(run, base / "natoms"), natoms=47)
    one_error(cli("clusters", f), "summary.json: says 47 atoms, atoms.dump holds 50 (ids 1..50)")


# ------------------------------------------------------------------ damaged dumps
@pytest.mark.parametrize("script", ["clusters", "impact_stats", "contact_force_pdf", "snapshots"])
def test_truncated_last_frame(run, base, script):
    """Before: MDAnalysis read a half-written last frame as if whole (impact_stats: Theta_fr 0.71
    instead of 0.65), clusters.py never looked.  Every reader refuses it."""
    f = cut_last_frame(copy(run, base / "cut"))
    one_error(cli(script, f), "atoms.dump: its last frame (step 120000) is cut off after 24 of its 50 rows: the file "
              "is truncated")


def test_last_line_cut(run, base):
    f = copy(run, base / "cutline")
    rewrite(f / "contacts.dump", lambda t: t[:-5])
    one_error(cli("clusters", f), "contacts.dump: its last frame (step 120000) is cut off in its last line")


@pytest.mark.parametrize("dump, item", [("atoms.dump", "ATOMS"), ("contacts.dump", "ENTRIES")])
def test_rows_not_the_header_count(run, base, dump, item):
    f = copy(run, base / "short")
    n = int(frames((f / dump).read_text())[5].splitlines()[3])      # the frame's NUMBER OF ... (>= 4 rows)
    assert n >= 4
    per_frame(f / dump, lambda k, lines: lines[:12] + lines[13:] if k == 5 else lines)
    one_error(cli("impact_stats", f), f"{dump}: the frame of step 50000 (line", f"holds {n - 1} rows, its NUMBER OF "
              f"{item} says {n}")


def test_row_with_missing_columns(run, base):
    f = copy(run, base / "cols")
    per_frame(f / "atoms.dump", lambda k, lines: lines[:20] + [" ".join(lines[20].split()[:-2]) + "\n"] + lines[21:]
              if k == 4 else lines)
    one_error(cli("impact_stats", f), "atoms.dump: line 257 (step 40000) has 11 values for the 13 columns")


def test_dumps_that_do_not_pair_up(run, base):
    f = copy(run, base / "unpaired")
    rewrite(f / "contacts.dump", lambda t: "".join(fr for k, fr in enumerate(frames(t)) if k != 6))
    one_error(cli("clusters", f), "contacts.dump: holds no frame of step 60000, which atoms.dump holds",
              "the dumps do not pair up")


@pytest.mark.parametrize("fault, edit, text", [
    ("nan", lambda k, ln: ln[:15] + [ln[15].replace(ln[15].split()[2], "nan", 1)] + ln[16:] if k == 7 else ln,
     "line 429 (step 70000) holds 'nan', not a finite number"),
    ("repeated frame", lambda k, ln: ln * 2 if k == 3 else ln, "the frame of step 30000 (line 237) follows step 30000"),
    ("duplicate id", lambda k, ln: ln[:10] + ["1 " + ln[10].split(" ", 1)[1]] + ln[11:] if k == 0 else ln,
     "the frame of step 0 holds atom id 1 twice"),
])
def test_inconsistent_atoms_dump(run, base, fault, edit, text):
    f = copy(run, base / "bad")
    per_frame(f / "atoms.dump", edit)
    one_error(cli("impact_stats", f), "atoms.dump: " + text)


def _cut_in_a_number(t):
    """The log cut just after the exponent mark of the last thermo number before its middle."""
    m = [x for x in re.finditer(r"\d\.\d+e(?=[-+]\d)", t) if x.end() < len(t) // 2][-1]
    return t[: m.end()]


_CUT = re.compile(r"log\.lammps: its thermo ends at step \d+, the dumps at step 120000: the log is cut off")


@pytest.mark.parametrize("damage, text", [
    # (where half the log ends depends on how many `run` commands the runner gave: any step)
    ("cut", _CUT),
    ("cut in a number", _CUT),
    ("missing", "log.lammps: no such file; Delta U/U0 needs the run's whole thermo log"),
])
def test_thermo_log_cut_or_missing(run, base, damage, text):
    """Before: a log cut half way gave Delta U/U0 = -14 instead of -63 (the energy at the cut),
    and a log cut inside a number (e.g. after '7.0447093e') 'cannot be read (ValueError)'."""
    f = copy(run, base / "log")
    if damage == "cut":
        rewrite(f / "log.lammps", lambda t: t[: len(t) // 2])
    elif damage == "cut in a number":
        rewrite(f / "log.lammps", _cut_in_a_number)
    else:
        (f / "log.lammps").unlink()
    one_error(cli("impact_stats", f), text)


def test_a_run_without_contacts_at_its_end(run, base):
    """All singlets at the end: no F_n to pool.  Before: an IndexError traceback; now 0 contacts, NaN."""
    f = copy(run, base / "apart")
    last = len(frames((f / "contacts.dump").read_text())) - 1
    per_frame(f / "contacts.dump", lambda k, lines: lines[:3] + ["0\n"] + lines[4:9] if k == last else lines)
    p = cli("contact_force_pdf", f, "--plot", base / "fig9.png")
    assert p.returncode == 0 and p.stderr == "", p.stderr
    assert p.stdout.splitlines()[-1].split() == ["kappa_p", "=", "1", "0", "nan", "nan", "nan", "nan"]
    q = cli("impact_stats", f)
    assert q.returncode == 0 and q.stdout.splitlines()[-1].split()[5:7] == ["50", "1"]   # 50 fragments: Theta_fr 1


def test_a_summary_of_an_older_driver_without_status(run, base):
    """Drivers before the status field wrote summary.json only at the end of a finished run."""
    f = copy(run, base / "old")
    s = json.loads((f / "summary.json").read_text())
    del s["status"]
    (f / "summary.json").write_text(json.dumps(s))
    assert cli("clusters", f).returncode == 0


# ------------------------------------------------------------------ options and outputs
@pytest.mark.parametrize("args, text", [
    (["--times", "0", "5e-3"],
     "error: --times: 0.005 s is after the run's last frame (0.0003 s); allowed: 0 to 0.0003 s"),
    (["--times", "-1e-4"], "error: --times: -1e-4 s is negative"),
    (["--times", "abc"], "error: --times: 'abc' is not a number"),
    (["--color", "foo"], "error: --color: 'foo' is not one of them; allowed: charge, total, fragment"),
    (["--gif", "run.mp4"], "run.mp4: has the ending '.mp4'; allowed: .gif"),
])
def test_snapshot_options(run, args, text):
    one_error(cli("snapshots", run, *args), text)


@pytest.mark.parametrize("script, option, path, text", [
    ("impact_stats", "--csv", "/sys/x.csv", "error: --csv /sys/x.csv: cannot write in the folder /sys"),
    ("clusters", "--csv", "{base}/no folder/x.csv", "no folder does not exist; create it first"),
    ("clusters", "--csv", "{base}", "Leerzeichen: is a folder; give a file name"),
    ("impact_stats", "--plot", "{base}/nagg.xyz", "nagg.xyz: has the ending '.xyz'; allowed: "),
    ("contact_force_pdf", "--plot", "/sys/fig9.png", "error: --plot /sys/fig9.png: cannot write in the folder /sys"),
])
def test_output_that_cannot_be_written(run, base, script, option, path, text):
    """Refused before any work (before: a traceback after the whole analysis)."""
    one_error(cli(script, run, option, path.format(base=base)), text)


def test_output_onto_the_runs_own_files(run, base):
    """Before: --csv RUN/summary.json overwrote the run's summary with the table."""
    f = copy(run, base / "mine")
    before = (f / "summary.json").read_bytes()
    one_error(cli("clusters", f, "--csv", f / "summary.json"), "summary.json: is a file of the run folder",
              "writing it would destroy the run's data")
    assert (f / "summary.json").read_bytes() == before


@pytest.mark.parametrize("args, text", [([], "error: RUN: missing; see impact_stats.py --help"),
                                        (["{run}", "--foo"], "error: --foo: not an option or argument")])
def test_usage(run, args, text):
    one_error(cli("impact_stats", *[a.format(run=run) for a in args]), text)


def _study(base, name, tables):
    d = base / name
    d.mkdir()
    for t, text in tables.items():
        (d / t).write_text(text)
    return d


@pytest.mark.parametrize("case, text", [
    ("missing", "study: no such folder; give the folder of a study's results tables"),
    ("a file", "study: is a file, not a folder"),
    ("empty", "study: holds none of the study's tables (runs.csv, "),
    ("not a table", "runs.csv: is not a results table of the sweeps (no name and status columns)"),
    ("cut", "the table is cut off"),
    ("cut in its last field", "does not end its last row (row "),
    ("a short row", "has 2 fields, the header "),
])
def test_study_report(base, case, text):
    """The study report reads a study folder's tables (never docs/study here: it would rewrite it).
    Before: a traceback (missing folder, cut table) or a tables.md of nothing (empty folder, a
    file that is no table). A table cut inside its last field has every field, but not the line end
    the sweeps' writer ends each row with."""
    real = (ROOT / "docs" / "study" / "adapt_check.csv").read_text()
    short = real.splitlines(keepends=True)
    short = "".join(short[:2] + ["a,b\n"] + short[2:])
    if case == "a file":
        (base / "study").write_text("x")
    out = {"missing": base / "study", "a file": base / "study",
           "empty": _study(base, "study", {}) if case == "empty" else None,
           "not a table": _study(base, "study", {"runs.csv": "this is not\x00 a table\n"}) if case == "not a table"
           else None,
           "cut": _study(base, "study", {"adapt_check.csv": real[: len(real) // 2]}) if case == "cut" else None,
           "cut in its last field": _study(base, "study", {"adapt_check.csv": real.rstrip()[:-1]})
           if case == "cut in its last field" else None,
           "a short row": _study(base, "study", {"adapt_check.csv": short}) if case == "a short row" else None}[case]
    one_error(cli("study_report", "--out", out), text)
    assert not (base / "study" / "tables.md").exists()


# ------------------------------------------------------------------ behaviour
def test_a_good_run_from_a_path_with_spaces_and_plain_python3(run, base):
    """A good run in a folder named with spaces and umlauts is analysed; a stranger's plain python3
    (the interpreter the venv was made from, without the project installed) re-executes into .venv."""
    f = copy(run, base / "gut ä")
    p = cli("impact_stats", f, "--csv", base / "stats ä.csv", "--plot", base / "nagg ä.png")
    assert p.returncode == 0 and p.stderr.strip() == "", p.stderr
    assert (base / "stats ä.csv").read_text().count("\n") == 2 and (base / "nagg ä.png").stat().st_size > 1000
    plain = Path(sys.base_prefix) / "bin" / "python3"
    if not plain.exists() or Path(sys.prefix) == Path(sys.base_prefix):
        pytest.skip("no base interpreter outside the venv")
    stamp = ROOT / ".venv" / ".installed-pyproject-sha256"
    want = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()
    if not stamp.exists() or stamp.read_text().strip() != want:
        pytest.skip("the venv is not up to date: plain python3 would reinstall it (driver/_bootstrap.py)")
    q = cli("clusters", f, python=plain)
    assert q.returncode == 0 and "Traceback" not in q.stderr, q.stderr
    assert q.stdout.splitlines()[-1] == cli("clusters", f).stdout.splitlines()[-1]


def test_renumbered_ids_give_the_same_results(run, tmp_path):
    """Ids 101..150, with gaps (2i + 5), or in reverse order (151 - i) are the same agglomerate: the
    same N_agg(t), Theta_fr, f_C and every other number of the row (floats to 1e-12: the sums of
    R_g run in another order for reversed ids), the same F_n/F_C, the same fragments in snapshots."""
    from lammps_plugin.postprocess import clusters, contact_force_pdf, snapshots
    from lammps_plugin.postprocess.impact_stats import ImpactStats

    ref = ImpactStats.from_run(run).run()
    row0 = ref.row()
    hist0 = clusters.run_history(run)
    snap0 = snapshots.Snapshots(run)
    step, cols, rows = snap0.frames[-1]
    lab0 = snap0.colours(step, cols, rows, "fragment")[0]
    assert row0["theta_fr"] > 0.3                          # it did break up: a test with teeth
    for name, new in (("101", lambda i: i + 100), ("gaps", lambda i: 2 * i + 5), ("reversed", lambda i: 151 - i)):
        f = renumber(copy(run, tmp_path / name), new)
        st = ImpactStats.from_run(f).run()
        row = st.row()
        assert set(row) == set(row0)
        for k, v in row0.items():
            if k == "run":
                continue
            if isinstance(v, float) and math.isnan(v):
                assert math.isnan(row[k]), k
            elif isinstance(v, float):
                assert row[k] == pytest.approx(v, rel=1e-12, abs=1e-15), k
            else:
                assert row[k] == v, k
        for k in ("steps", "n_agg", "n_id", "n_op"):
            np.testing.assert_array_equal(st.results[k], ref.results[k])
        assert clusters.run_history(f) == hist0
        np.testing.assert_allclose(np.sort(contact_force_pdf.collect([f])["kappa_p = 1"]), np.sort(ref.fn_over_fc),
                                   rtol=1e-12)
        s = snapshots.Snapshots(f)
        step, cols, rows = s.frames[-1]
        lab = s.colours(step, cols, rows, "fragment")[0]
        old = {new(i): i for i in range(1, 51)}
        ids = rows[:, cols.index("id")].astype(int)
        # the same partition: atoms together in one are together in the other
        pairs = [(lab[a] == lab[b], lab0[old[ids[a]] - 1] == lab0[old[ids[b]] - 1])
                 for a in range(50) for b in range(a)]
        assert all(x == y for x, y in pairs)
    p = cli("clusters", tmp_path / "101")
    assert p.returncode == 0 and p.stdout.split()[-1] == f"{row0['theta_fr']:.3f}"


def test_clusters_and_impact_stats_agree(run):
    """The command-line clusters.py, clusters.run_history and ImpactStats count the same N_agg(t)."""
    from lammps_plugin.postprocess import clusters
    from lammps_plugin.postprocess.impact_stats import ImpactStats

    st = ImpactStats.from_run(run).run()
    assert clusters.run_history(run) == list(zip(st.results.steps.tolist(), st.results.n_agg.tolist()))
    assert clusters.run_history(run, 50) == clusters.run_history(run)
    with pytest.raises(ValueError, match="holds 50 atoms, the caller said 47"):
        clusters.run_history(run, 47)
    out = cli("clusters", run).stdout.splitlines()[-1].split()
    assert int(out[-3]) == max(st.results.n_agg) and int(out[-2]) == st.row()["n_agg"]
    assert float(out[-1]) == pytest.approx(st.row()["theta_fr"], abs=5e-4)      # printed to 3 decimals


def test_run_from_a_later_frame_keeps_frame_0(run):
    """run(start=k): N_0 of f_C (Eq. 32) and the time origin stay the run's first frame's, so the
    same frames give the same f_C and the same fixed-time readings; a time before the first
    analysed frame reads NaN, not a later frame."""
    from lammps_plugin.postprocess.impact_stats import ImpactStats

    full = ImpactStats.from_run(run).run()
    late = ImpactStats.from_run(run).run(start=3)
    r0, r3 = full.row(), late.row()
    assert (late.results.n_id0, late.results.n_op0) == (full.results.n_id[0], full.results.n_op[0]) != (
        late.results.n_id[0], late.results.n_op[0])
    assert r3["f_C_id"] == r0["f_C_id"] and r3["f_C_op"] == r0["f_C_op"]
    np.testing.assert_array_equal(late.frame_times(), full.frame_times()[3:])
    assert late.frame_times()[0] == pytest.approx(7.5e-5, rel=1e-12)        # 30000 steps x 2.5 ns
    assert r3["n_agg_t100us"] == r0["n_agg_t100us"] == full.results.n_agg[4]
    if int(np.argmax(full.results.n_agg)) >= 3:                              # the peak among the frames analysed
        assert r3["t_nagg_max_s"] == r0["t_nagg_max_s"]
    later = ImpactStats.from_run(run).run(start=5).row()                     # first analysed: 125 us
    assert math.isnan(later["n_agg_t100us"]) and later["n_agg_t200us"] == r0["n_agg_t200us"]
    short = ImpactStats.from_run(run).run(stop=6).row()                      # ends at 125 us
    assert math.isnan(short["n_agg_t200us"])                                 # not the run's end: no reading


def test_library_readers_refuse_a_cut_dump(run, tmp_path):
    """The library calls refuse what the command lines refuse (an AnalysisError, a ValueError)."""
    from lammps_plugin.postprocess import clusters, snapshots
    from lammps_plugin.postprocess.impact_stats import ImpactStats
    from lammps_plugin.postprocess.runfolder import AnalysisError, load_run, universe

    f = cut_last_frame(copy(run, tmp_path / "cut"), "contacts.dump")
    for call in (lambda: list(clusters.read_local_dump(f / "contacts.dump")), lambda: clusters.run_history(f),
                 lambda: ImpactStats.from_run(f), lambda: snapshots.Snapshots(f)):
        with pytest.raises(AnalysisError, match="contacts.dump: its last frame"):
            call()
    g = cut_last_frame(copy(run, tmp_path / "cut atoms"))
    with pytest.raises(AnalysisError, match="atoms.dump: its last frame"):
        ImpactStats.from_run(g)
    with pytest.raises(TypeError, match="from_run"):
        ImpactStats(run)
    good = load_run(run)                                   # a Universe given directly: checked the same way
    assert ImpactStats(universe(good), run_dir=run).run().row()["theta_fr"] == ImpactStats.from_run(run).run().row()[
        "theta_fr"]


# ------------------------------------------------------------------ the scan on hand-written dumps
HEAD = "ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ENTRIES\n{n}\nITEM: BOX BOUNDS mm mm mm\n-1 1\n-1 1\n-1 1\n" \
       "ITEM: ENTRIES c_pairs[1] c_pairs[2] c_pforce[1] c_pforce[2]\n"


def dump(*frames_):
    return "".join(HEAD.format(step=s, n=len(rows)) + "".join(r + "\n" for r in rows) for s, rows in frames_)


@pytest.mark.parametrize("text, fault", [
    (dump((0, ["1 2 0.5 1e-9 "]), (10, [])), None),                             # a frame without contacts is whole
    (dump((0, ["1 2 0.5 1e-9"]), (10, ["1 2 0.5 1e-9"]))[:-3], "cut off in its last line"),
    (dump((0, ["1 2 0.5 1e-9"]), (10, ["1 2 0.5 1e-9", "2 3 0.5 0"])).replace("\n2\nITEM: BOX", "\n3\nITEM: BOX"),
     "its last frame (step 10) is cut off after 2 of its 3 rows"),
    (dump((0, ["1 2 0.5 1e-9", "2 3 0.5 0"])).replace("\n2\nITEM: BOX", "\n1\nITEM: BOX", 1) + dump((10, [])),
     "holds 2 rows, its NUMBER OF ENTRIES says 1"),
    (dump((0, ["1 2 0.5"])), "line 10 (step 0) has 3 values for the 4 columns"),
    (dump((0, []), (0, [])), "follows step 0: steps must increase"),
    (dump((0, ["1 2 0.5 inf"])), "holds 'inf', not a finite number"),
    ("", "is empty"),
    ("hello\n", "line 1 is 'hello', not 'ITEM: TIMESTEP'"),
    (dump((0, []))[:40], "is cut off in its header"),
])
def test_scan_of_hand_written_dumps(tmp_path, text, fault):
    from lammps_plugin.postprocess.runfolder import AnalysisError, scan_dump

    p = tmp_path / "c.dump"
    p.write_text(text)
    if fault is None:
        s = scan_dump(p, "ENTRIES")
        assert s.steps.tolist() == [0, 10] and s.counts.tolist() == [1, 0] and s.rows(0).tolist() == [[1, 2, 0.5, 1e-9]]
    else:
        with pytest.raises(AnalysisError, match=None) as e:
            scan_dump(p)
        assert fault in str(e.value) and str(e.value).startswith(str(p))
