import fcntl, json, os, subprocess, sys, shutil
from pathlib import Path
sys.path.insert(0, "/tmp/ae")
from damage import copy, edit, frames, renumber, summary

PY = "/work/main/.venv/bin/python"
RUN = Path("/tmp/ae/run")
BASE = Path("/tmp/ae/cases/Läufe mit Leerzeichen")
if BASE.exists():
    shutil.rmtree(BASE)
BASE.mkdir(parents=True)
STUDY = Path("/work/main/docs/study")

def d(name, fn=None):
    k = 1
    while (BASE / (name if k == 1 else f"{name} {k}")).exists():
        k += 1
    r = copy(RUN, BASE / (name if k == 1 else f"{name} {k}"))
    if fn:
        fn(r)
    return r

def cut_atoms_half(r):
    t = (r / "atoms.dump").read_text(); fr = frames(t)
    last = fr[-1]; (r / "atoms.dump").write_text("".join(fr[:-1]) + last[: len(last) // 2])
def cut_atoms_line(r):
    t = (r / "atoms.dump").read_text(); (r / "atoms.dump").write_text(t[:-7])
def drop_row(r, name, k=5):
    fr = frames((r / name).read_text()); lines = fr[k].splitlines(keepends=True); del lines[12]; fr[k] = "".join(lines)
    (r / name).write_text("".join(fr))
def missing_col(r):
    fr = frames((r / "atoms.dump").read_text()); lines = fr[4].splitlines(keepends=True)
    lines[20] = " ".join(lines[20].split()[:-2]) + "\n"; fr[4] = "".join(lines); (r / "atoms.dump").write_text("".join(fr))
def drop_contact_frame(r):
    fr = frames((r / "contacts.dump").read_text()); del fr[6]; (r / "contacts.dump").write_text("".join(fr))
def dup_frame(r):
    fr = frames((r / "atoms.dump").read_text()); fr.insert(3, fr[3]); (r / "atoms.dump").write_text("".join(fr))
def nan_value(r):
    fr = frames((r / "atoms.dump").read_text()); lines = fr[7].splitlines(keepends=True)
    f = lines[15].split(); f[2] = "nan"; lines[15] = " ".join(f) + "\n"; fr[7] = "".join(lines); (r / "atoms.dump").write_text("".join(fr))
def dup_id(r):
    fr = frames((r / "atoms.dump").read_text()); lines = fr[0].splitlines(keepends=True)
    f = lines[10].split(" ", 1); lines[10] = "1 " + f[1]; fr[0] = "".join(lines); (r / "atoms.dump").write_text("".join(fr))

cases = []
def case(cls, short, args, script="clusters"):
    cases.append((cls, short, script, args))

def R(name, fn=None):
    return lambda tag: [str(d(f"{name} {tag}", fn))]
def F(name, fn, *extra):
    def make(tag):
        r = d(f"{name} {tag}", fn)
        return [str(r), *[x.format(R=str(r)) for x in extra]]
    return make
def fixed(*a):
    return lambda tag: [str(x) for x in a]

def failed(r):
    (r / "summary.json").write_text(json.dumps({"status": "failed", "error": "PatchIntersectionError: patch shells of atoms 3 and 7 intersect", "variables": {}}))
def killed(r):
    (r / "summary.json").unlink(); cut_atoms_half(r)
def cut_contacts_rows(r):
    fr = frames((r / "contacts.dump").read_text()); lines = fr[-1].splitlines(keepends=True)
    (r / "contacts.dump").write_text("".join(fr[:-1]) + "".join(lines[:12]))
def log_cut(r):
    t = (r / "log.lammps").read_text(); (r / "log.lammps").write_text(t[: len(t) // 2])
def no_contacts_end(r):
    fr = frames((r / "contacts.dump").read_text()); lines = fr[-1].splitlines(keepends=True); lines[3] = "0\n"
    fr[-1] = "".join(lines[:9]); (r / "contacts.dump").write_text("".join(fr))
def bad_number(r):
    t = (r / "atoms.dump").read_text(); i = t.rfind("1.03e-05"); (r / "atoms.dump").write_text(t[:i] + "1.0.3e-05" + t[i + 8:])
def swapped(r):
    shutil.copy(r / "contacts.dump", r / "atoms.dump")

e = BASE / "empty"; e.mkdir()
case("traceback", "clusters.py MISSING_FOLDER", fixed(BASE / "nothing"))
case("unclear", "impact_stats.py EMPTY_FOLDER", fixed(e), "impact_stats")
case("traceback", "clusters.py FAILED_RUN (status failed)", R("failed", failed))
case("unclear", "impact_stats.py FAILED_RUN (status failed)", R("failed", failed), "impact_stats")
case("traceback", "clusters.py KILLED (no summary.json, last frame cut)", R("killed", killed))
case("unclear", "impact_stats.py KILLED (no summary.json, last frame cut)", R("killed", killed), "impact_stats")
case("silently wrong", "impact_stats.py RUNNING (run.lock held by a live process)", R("running"), "impact_stats")
case("silently wrong", "impact_stats.py INTERRUPTED (status interrupted)", R("interrupted", lambda r: summary(r, status="interrupted", error="RunInterrupted: SIGTERM at step 40000")), "impact_stats")
case("silently wrong", "impact_stats.py RUN (last atoms.dump frame cut half way)", R("cut_half", cut_atoms_half), "impact_stats")
case("silently wrong", "clusters.py RUN (last atoms.dump frame cut half way)", R("cut_half", cut_atoms_half))
case("traceback", "clusters.py RUN (last contacts.dump frame cut at a row)", R("cut_rows", cut_contacts_rows))
case("unclear", "impact_stats.py RUN (a frame 1 row short of NUMBER OF ATOMS)", R("short_atoms", lambda r: drop_row(r, "atoms.dump")), "impact_stats")
case("traceback", "clusters.py RUN (a frame 1 row short of NUMBER OF ENTRIES)", R("short_contacts", lambda r: drop_row(r, "contacts.dump")))
case("traceback", "impact_stats.py RUN (a row with 2 columns missing)", R("missing_col", missing_col), "impact_stats")
case("silently wrong", "clusters.py RUN (contacts.dump lacks a frame)", R("drop_cframe", drop_contact_frame))
case("unclear", "impact_stats.py RUN (atoms.dump frame repeated)", R("dup_frame", dup_frame), "impact_stats")
case("silently wrong", "impact_stats.py RUN (nan in atoms.dump)", R("nan", nan_value), "impact_stats")
case("unclear", "impact_stats.py RUN (atom id 1 twice)", R("dup_id", dup_id), "impact_stats")
case("unclear", "impact_stats.py RUN ('1.0.3e-05' in atoms.dump)", R("badnum", bad_number), "impact_stats")
case("unclear", "impact_stats.py RUN (atoms.dump is a copy of contacts.dump)", R("swapped", swapped), "impact_stats")
case("traceback", "clusters.py RUN (summary.json not JSON)", R("badjson", lambda r: (r / "summary.json").write_text('{"status": "ok", "natoms": 5')))
case("unclear", "snapshots.py RUN (summary.json not JSON)", R("badjson", lambda r: (r / "summary.json").write_text('{"status": "ok", "natoms": 5')), "snapshots")
case("silently wrong", "clusters.py RUN (summary natoms 47, dumps 50)", R("natoms47", lambda r: summary(r, natoms=47)))
case("traceback", "clusters.py RUN (no contacts.dump)", R("nocontacts", lambda r: (r / "contacts.dump").unlink()))
case("silently wrong", "impact_stats.py RUN (log.lammps cut half way)", R("logcut", log_cut), "impact_stats")
case("traceback", "contact_force_pdf.py RUN (no contact at the last frame)", R("nocon", no_contacts_end), "contact_force_pdf")
case("traceback", "clusters.py RUN (ids 101..150)", R("ids101", lambda r: renumber(r, lambda i: i + 100)))
case("unclear", "impact_stats.py RUN (ids 101..150)", R("ids101", lambda r: renumber(r, lambda i: i + 100)), "impact_stats")
case("traceback", "contact_force_pdf.py RUN (ids 101..150)", R("ids101", lambda r: renumber(r, lambda i: i + 100)), "contact_force_pdf")
case("unclear", "snapshots.py RUN --color fragment (ids 101..150)", F("ids101f", lambda r: renumber(r, lambda i: i + 100), "--times", "0", "3e-4", "--color", "fragment", "--out", "{R}/s.png"), "snapshots")
case("unclear", "impact_stats.py RUN (ids with gaps, 2i+5)", R("idsgap", lambda r: renumber(r, lambda i: 2 * i + 5)), "impact_stats")
case("silently wrong", "snapshots.py RUN --times 5e-3 (after the run's end)", fixed(RUN, "--times", "5e-3", "--out", BASE / "s.png"), "snapshots")
case("unclear", "snapshots.py RUN --times -1e-4", fixed(RUN, "--times", "-1e-4", "--out", BASE / "s.png"), "snapshots")
case("unclear", "snapshots.py RUN --times abc", fixed(RUN, "--times", "abc"), "snapshots")
case("unclear", "snapshots.py RUN --color foo", fixed(RUN, "--color", "foo"), "snapshots")
case("traceback", "snapshots.py RUN --gif run.mp4", fixed(RUN, "--times", "0", "--out", BASE / "g.png", "--gif", BASE / "run.mp4"), "snapshots")
case("traceback", "impact_stats.py RUN --csv /sys/x.csv (unwritable)", fixed(RUN, "--csv", "/sys/x.csv"), "impact_stats")
case("traceback", "clusters.py RUN --csv NO_SUCH_FOLDER/x.csv", fixed(RUN, "--csv", BASE / "no folder" / "x.csv"))
case("data loss", "clusters.py RUN --csv RUN/summary.json", F("overwrite", None, "--csv", "{R}/summary.json"))
case("traceback", "impact_stats.py RUN --plot nagg.xyz", fixed(RUN, "--plot", BASE / "nagg.xyz"), "impact_stats")
case("traceback", "contact_force_pdf.py RUN --plot /sys/fig9.png", fixed(RUN, "--plot", "/sys/fig9.png"), "contact_force_pdf")
case("unclear", "impact_stats.py (no run folder)", fixed(), "impact_stats")
case("unclear", "clusters.py RUN --foo", fixed(RUN, "--foo"))
case("traceback", "study_report.py --out MISSING_FOLDER", fixed("--out", BASE / "study missing"), "study_report")
se = BASE / "study empty"
case("silently wrong", "study_report.py --out EMPTY_FOLDER", lambda tag: (se.mkdir(exist_ok=True), ["--out", str(se)])[1], "study_report")
def study_bad(tag):
    sb = BASE / f"study bad {tag}"; sb.mkdir(); (sb / "runs.csv").write_text("this is not\x00 a table\n"); return ["--out", str(sb)]
case("silently wrong", "study_report.py --out DIR (runs.csv not a results table)", study_bad, "study_report")
def study_cut(tag):
    st = BASE / f"study cut {tag}"; st.mkdir(); txt = (STUDY / "adapt_check.csv").read_text(); (st / "adapt_check.csv").write_text(txt[: len(txt) // 2]); return ["--out", str(st)]
case("traceback", "study_report.py --out DIR (adapt_check.csv cut half way)", study_cut, "study_report")

def run(root, script, args, pp):
    path = f"{root}/driver/study_report.py" if script == "study_report" else f"{root}/analysis/{script}.py"
    env = dict(os.environ)
    if pp:
        env["PYTHONPATH"] = root
    p = subprocess.run([PY, path, *args], capture_output=True, text=True, env=env, timeout=600, cwd="/tmp")
    return p

def summ(p):
    err = p.stderr.strip().splitlines()
    if "Traceback" in p.stderr:
        last = [l for l in err if l and not l.startswith(" ")][-1]
        return f"{last.split(':')[0]} traceback ({p.returncode})", last
    if err:
        return f"{err[-1][:150]} ({p.returncode})", err[-1]
    out = p.stdout.strip().splitlines()
    return f"exit {p.returncode}, stdout: {out[-1][:110] if out else ''}", ""

rows = []
for cls, short, script, args in cases:
    ab, an = args("before"), args("now")
    locks = []
    if "RUNNING" in short:
        for a in (ab, an):
            fh = open(Path(a[0]) / "run.lock", "w"); fh.write("4242"); fh.flush(); fcntl.flock(fh, fcntl.LOCK_EX); locks.append(fh)
    b = run("/tmp/before", script, ab, True)
    n = run("/work/main", script, an, False)
    for fh in locks:
        fh.close()
    bs, _ = summ(b)
    ns = n.stderr.strip()
    nn = ns if ns else ("exit 0, stdout: " + (n.stdout.strip().splitlines() or [""])[-1][:110])
    rows.append((cls, short, bs, f"{nn} ({n.returncode})", b, n))
    print(f"| {cls} | {short} | {bs} | {nn} ({n.returncode}) |", flush=True)
json.dump([(r[0], r[1], r[2], r[3], r[4].stderr[-3000:], r[4].stdout[-500:], r[5].stderr, r[5].stdout[-500:]) for r in rows], open("/tmp/ae/cases.json", "w"), indent=1)
