"""Before/after of driver/run.py on bad inputs: prints markdown rows."""
import hashlib, json, os, shutil, signal, subprocess, sys, time
from pathlib import Path

SEED1 = Path("/work/main/inputs/agglomerates/agglomerate_seed1.data")
VARIANTS = {"before": ("/tmp/before", {"PYTHONPATH": "/tmp/before"}), "now": ("/work/main", {})}
SHORT = ["-var", "tmax", "1e-5", "-var", "gap0", "1e-6", "--no-progress"]

def digest(p):
    p = Path(p)
    return {str(f.relative_to(p)): hashlib.sha256(f.read_bytes()).hexdigest() for f in sorted(p.rglob("*")) if f.is_file()} if p.exists() else None

def run(variant, args, cwd, timeout=600):
    root, env = VARIANTS[variant]
    e = dict(os.environ, **env)
    cmd = ["/work/main/.venv/bin/python", f"{root}/driver/run.py", *map(str, args)]
    p = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=e)
    return p.returncode, p.stderr, p.stdout

def gist(rc, err):
    lines = [l for l in err.splitlines() if l.strip()]
    if "Traceback" in err:
        return f"traceback, {lines[-1][:110]} ({rc})"
    if not lines:
        return f"no message ({rc})"
    text = lines[0] if lines[0].startswith("error") else lines[-1]
    more = f", {len(lines)} lines" if len(lines) > 1 else ""
    return f"`{text[:160]}`{more} ({rc})"

def data(base, name, edit):
    L = SEED1.read_text().splitlines()
    p = Path(base) / name
    p.write_text("\n".join(edit(L)) + "\n")
    return p

def rowedit(col, val, row=0):
    def e(L):
        a = L.index("Atoms # sphere") + 2 + row; w = L[a].split(); w[col] = val
        return L[:a] + [" ".join(w)] + L[a + 1:]
    return e

def double(L):
    a = L.index("Atoms # sphere"); out = list(L)
    for k in range(a + 2, a + 52):
        w = out[k].split(); w[2] = "4.12e-05"; out[k] = " ".join(w)
    return out

CASES = []
def case(cls, label):
    def deco(f):
        CASES.append((cls, label, f)); return f
    return deco

@case("data loss", "second run with `--out X`, X holds a finished run")
def _(v, base):
    run(v, [*SHORT, "--out", base / "X"], base)
    d = digest(base / "X")
    rc, err, _ = run(v, [*SHORT, "-var", "vim", "0.1", "--out", base / "X"], base)
    return rc, err, "" if digest(base / "X") == d else "; X overwritten"

@case("data loss", "a failing run into X, X holds a finished run")
def _(v, base):
    run(v, [*SHORT, "--out", base / "X"], base)
    rc, err, _ = run(v, ["-var", "charged", "1", "-var", "sigma0", "1e-2", "-var", "tmax", "1e-5", "--no-progress", "--out", base / "X"], base)
    gone = not (base / "X").exists() or json.loads((base / "X" / "summary.json").read_text()).get("status") != "ok" if (base/"X/summary.json").exists() else True
    return rc, err, "; finished run renamed to X.failed, its summary replaced" if gone else ""

@case("data loss", "second failure beside a user's `X.failed/keep.txt`")
def _(v, base):
    (base / "X.failed").mkdir(); (base / "X.failed" / "keep.txt").write_text("mine")
    rc, err, _ = run(v, ["-var", "charged", "1", "-var", "sigma0", "1e-2", "-var", "tmax", "1e-5", "--no-progress", "--out", base / "X"], base)
    return rc, err, "" if (base / "X.failed" / "keep.txt").exists() else "; keep.txt deleted (rmtree)"

@case("data loss", "`--out .` in a folder of the user's, failing run")
def _(v, base):
    w = base / "work"; w.mkdir(); (w / "thesis.tex").write_text("x")
    rc, err, _ = run(v, ["-var", "charged", "1", "-var", "sigma0", "1e-2", "-var", "tmax", "1e-5", "--no-progress", "--out", "."], w)
    return rc, err, "" if (w / "thesis.tex").exists() else "; the working directory renamed to work.failed"

@case("data loss", "`--out X`, X holds the user's files")
def _(v, base):
    (base / "X").mkdir(); (base / "X" / "notes.txt").write_text("x")
    rc, err, _ = run(v, [*SHORT, "--out", base / "X"], base)
    return rc, err, "" if len(list((base / "X").iterdir())) == 1 else "; run written among the user's files"

@case("data loss", "kill, resume, kill, resume: the middle session's log")
def _(v, base):
    root, env = VARIANTS[v]; e = dict(os.environ, **env); out = base / "R"
    def start(args, log):
        p = subprocess.Popen(["/work/main/.venv/bin/python", f"{root}/driver/run.py", *args], cwd=base, env=e, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        t0 = time.time()
        while time.time() - t0 < 120 and not (log.exists() and log.read_text(errors="replace").count("Loop time") >= 12):
            time.sleep(0.2)
        p.send_signal(signal.SIGKILL); p.communicate()
    start(["-var", "tmax", "0.085", "--no-progress", "--checkpoint-every", "1", "--out", str(out), "-var", "charged", "0"], out / "log.lammps")
    start(["--out", str(out), "--resume", "--no-progress", "--checkpoint-every", "1"], out / "log.resume.lammps")
    first = (out / "log.resume.lammps").read_text()
    start(["--out", str(out), "--resume", "--no-progress", "--checkpoint-every", "1"], out / "log.resume2.lammps" if v == "now" else out / "log.resume.lammps")
    kept = any(p.read_text() == first for p in out.glob("log.resume*.lammps"))
    return 0, "", "kept (log.resume.lammps, log.resume2.lammps)" if kept else "overwritten (one log.resume.lammps)"

@case("silently wrong", "neutral run from 1 mm above the wall (`-var gap0 1e-3 -var vim 0.25`)")
def _(v, base):
    rc, err, out = run(v, ["-var", "gap0", "1e-3", "-var", "charged", "0", "-var", "tmax", "0.085", "-var", "vim", "0.25", "--no-progress", "--out", base / "G"], base)
    s = json.loads((base / "G" / "summary.json").read_text())
    return rc, "", f"ends at t = {s['physical_time_s'] * 1e3:.2f} ms (wall reached at 4 ms)"

@case("silently wrong", "`-var dump_every 10000000` (longer than the run)")
def _(v, base):
    rc, err, out = run(v, ["-var", "dump_every", "10000000", "-var", "tmax", "2e-4", "-var", "gap0", "1e-6", "-var", "vim", "0.5", "--no-progress", "--out", base / "D"], base)
    steps = [int(f.split("\n", 1)[0]) for f in (base / "D" / "atoms.dump").read_text().split("ITEM: TIMESTEP\n")[1:]]
    return rc, "", f"frames at steps {steps}"

DATA = {
    "duplicate atom id": rowedit(0, "16"),
    "header says 51 atoms, 50 rows": lambda L: [l.replace("50 atoms", "51 atoms") for l in L],
    "a radius-0 particle": rowedit(2, "0"),
    "an atom outside the box": rowedit(6, "0.5"),
    "a Velocities row missing": lambda L: [l for k, l in enumerate(L) if k != L.index("Velocities") + 2],
    "file cut off in Atoms": lambda L: L[: L.index("Atoms # sphere") + 20],
    "a non-number in Atoms": rowedit(5, "abc"),
    "uniform file at twice the radius": double,
    "a negative density": rowedit(3, "-2500"),
    "atom type 2 of 1 types": rowedit(1, "2"),
}
for name, edit in DATA.items():
    cls = "silently wrong" if name in ("duplicate atom id", "uniform file at twice the radius") else "unclear"
    def f(v, base, edit=edit):
        p = data(base, "bad.data", edit)
        rc, err, _ = run(v, ["-var", "data", p, *SHORT, "--out", base / "o"], base)
        return rc, err, ""
    CASES.append((cls, f"data file: {name}", f))

for cls, label, args in [
    ("unclear", "`-var gap0 -2e-5`", ["-var", "gap0", "-2e-5"]),
    ("unclear", "`-var vim` (no value)", ["-var", "vim"]),
    ("unclear", "`--checkpoint-every -1`", ["--checkpoint-every", "-1"]),
    ("unclear", "`--frobnicate`", ["--frobnicate"]),
    ("unclear", "`--list-vars` of a missing deck", ["nodeck.lmp", "--list-vars"]),
    ("unclear", "`--resume` of a folder without a checkpoint", ["--resume", "--out", "/tmp"]),
    ("unclear", "`-var data` a folder", ["-var", "data", "/tmp", *SHORT]),
    ("unclear", "`--out` an existing file", [*SHORT, "--out", "/etc/hostname"]),
]:
    def f(v, base, args=args):
        rc, err, _ = run(v, args, base)
        return rc, err, ""
    CASES.append((cls, label, f))

@case("unclear", "`-var data` relative, from another working directory")
def _(v, base):
    (base / "sub").mkdir(); shutil.copy(SEED1, base / "sub" / "a.data")
    rc, err, _ = run(v, ["-var", "data", "a.data", *SHORT, "--out", base / "o"], base / "sub")
    return rc, err, ""

@case("unclear", "data file and `--out` with a space and a non-ASCII letter")
def _(v, base):
    (base / "Mes données").mkdir(); shutil.copy(SEED1, base / "Mes données" / "agg 1.data")
    rc, err, _ = run(v, ["-var", "data", base / "Mes données" / "agg 1.data", *SHORT, "--checkpoint-every", "1", "--out", base / "Mes données" / "run é"], base)
    return rc, err, ""

def interrupt(v, base, charged):
    root, env = VARIANTS[v]; e = dict(os.environ, **env); out = base / "C"
    p = subprocess.Popen(["/work/main/.venv/bin/python", f"{root}/driver/run.py", "-var", "charged", str(charged), "-var", "kappa_p", "1", "-var", "tmax", "0.085", "--no-progress", "--out", str(out)], cwd=base, env=e, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    while time.time() - t0 < 120 and not ((out / "log.lammps").exists() and "Step" in (out / "log.lammps").read_text(errors="replace")):
        time.sleep(0.2)
    time.sleep(1); p.send_signal(signal.SIGINT); t1 = time.time()
    try:
        _, err = p.communicate(timeout=30); note = f"; stopped {time.time() - t1:.1f} s after Ctrl-C"
    except subprocess.TimeoutExpired:
        p.kill(); _, err = p.communicate(); note = "; still running 30 s after Ctrl-C (killed)"
    return p.returncode, err, note

CASES.append(("traceback", "Ctrl-C during a charged run", lambda v, b: interrupt(v, b, 1)))
CASES.append(("traceback", "Ctrl-C during a neutral run", lambda v, b: interrupt(v, b, 0)))

if __name__ == "__main__":
    only = sys.argv[1:]
    for k, (cls, label, f) in enumerate(CASES):
        if only and str(k) not in only:
            continue
        cells = []
        for v in ("before", "now"):
            base = Path(f"/tmp/probe/case{k}_{v}")
            shutil.rmtree(base, ignore_errors=True); base.mkdir(parents=True)
            try:
                rc, err, note = f(v, base)
                cells.append((gist(rc, err) if err or not note else f"({rc})") + (f" {note}" if note else ""))
            except Exception as exc:
                cells.append(f"probe failed: {exc!r}"[:150])
        print(f"| {cls} | {label} | {cells[0]} | {cells[1]} |", flush=True)
