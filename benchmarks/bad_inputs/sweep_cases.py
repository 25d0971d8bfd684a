"""Run each bad input on the original code (/tmp/before) and now (/work/main); print markdown rows."""
import json, os, shutil, subprocess, sys
from pathlib import Path

PY = "/work/main/.venv/bin/python"
BASE = Path("/tmp/errs/cases")
FX = {"tmax": 3e-4, "gap0": 1e-6, "dump_every": 10000}


def spec(D, **kw):
    s = {"deck": "inputs/impact.lmp", "out": str(D / "out"), "fixed": dict(FX),
         "cases": {"neutral": {"charged": 0}}, "grid": {"vim": [0.2]}}
    s.update(kw)
    return s


def w(D, s, name="s.json"):
    (D / name).write_text(json.dumps(s) if not isinstance(s, str) else s)


CASES = []


def case(cls, short, args):
    def deco(setup):
        CASES.append((cls, short, args, setup))
        return setup
    return deco


@case("silently wrong", '`"fixd": {...}` (misspelt key)', ["s.json", "--dry-run"])
def _(D):
    s = spec(D); s["fixd"] = s.pop("fixed"); w(D, s)

@case("traceback", '`"grid": {"vim": 0.2}` (scalar axis)', ["s.json", "--dry-run"])
def _(D):
    w(D, spec(D, grid={"vim": 0.2}))

@case("traceback", '`"cases": [...]` (a list)', ["s.json", "--dry-run"])
def _(D):
    w(D, spec(D, cases=[{"charged": 0}]))

@case("traceback", '`"cases": {"kp1": 1}` (case not an object)', ["s.json", "--dry-run"])
def _(D):
    w(D, spec(D, cases={"kp1": 1}))

@case("traceback", '`"fixed": [1e-4]` (not an object)', ["s.json", "--dry-run"])
def _(D):
    w(D, spec(D, fixed=[1e-4]))

@case("unclear", '`"fixed": {"tmax": [3e-4]}` (non-scalar value)', ["s.json", "--dry-run"])
def _(D):
    w(D, spec(D, fixed={"tmax": [3e-4]}))

@case("silently wrong", '`"fixed": {"charged": true}` (boolean)', ["s.json", "--dry-run"])
def _(D):
    w(D, spec(D, fixed={**FX, "gmres_tol": True}))

@case("silently wrong", '`"grid": {"vim": [0.2, 0.20]}` (duplicate value)', ["s.json", "--dry-run"])
def _(D):
    w(D, '{"deck": "inputs/impact.lmp", "out": "%s", "cases": {"neutral": {"charged": 0}}, "grid": {"vim": [0.2, 0.20]}}' % (D / "out"))

@case("silently wrong", '`"vim"` in fixed and in the grid', ["s.json", "--dry-run"])
def _(D):
    w(D, spec(D, fixed={**FX, "vim": 0.3}))

@case("silently wrong", 'case name `kp__1` (ambiguous run names)', ["s.json", "--dry-run"])
def _(D):
    w(D, spec(D, cases={"kp__1": {"charged": 1, "kappa_p": 1}}))

@case("silently wrong", 'case `neutral` given twice in `cases`', ["s.json", "--dry-run"])
def _(D):
    w(D, '{"deck": "inputs/impact.lmp", "out": "%s", "cases": {"neutral": {"charged": 0}, "neutral": {"charged": 0, "seed": 2}}, "grid": {"vim": [0.2]}}' % (D / "out"))

@case("silently wrong", '`"uncharged_axes": ["charge_sed"]` (typo)', ["s.json", "--dry-run"])
def _(D):
    w(D, spec(D, cases={"neutral": {"charged": 0}, "kp1": {"charged": 1, "kappa_p": 1}},
              grid={"vim": [0.2], "charge_seed": [1, 2]}, uncharged_axes=["charge_sed"]))

@case("silently wrong", '`"charged": 0.0` with `uncharged_axes` (neutral runs x3)', ["s.json", "--dry-run"])
def _(D):
    w(D, spec(D, cases={"neutral": {"charged": 0.0}}, grid={"vim": [0.2], "charge_seed": [1, 2, 3]},
              uncharged_axes=["charge_seed"]))

@case("silently wrong", '`"fixed": {"inputs": ...}` (set by the driver)', ["s.json", "--dry-run"])
def _(D):
    w(D, spec(D, fixed={**FX, "inputs": "/somewhere/else"}))

@case("unclear", '`"grid": {"vim": [-1]}` (out of range)', ["s.json", "--dry-run"])
def _(D):
    w(D, spec(D, grid={"vim": [-1]}))

@case("unclear", '`"grid": {"rott": [0]}` (not a deck variable)', ["s.json", "--dry-run"])
def _(D):
    w(D, spec(D, grid={"vim": [0.2], "rott": [0]}))

@case("traceback", '`"out"` is an existing file', ["s.json"])
def _(D):
    (D / "outfile").write_text("x"); w(D, spec(D, out=str(D / "outfile")))

@case("silently wrong", 'rerun after `fixed` tmax 3e-4 -> 2e-4 (old run reported as new)', ["s2.json", "--workers", "1", "--no-progress"])
def _(D):
    w(D, spec(D)); subprocess.run([PY, f"{ROOT}/driver/sweep.py", "s.json", "--workers", "1", "--no-progress"], cwd=D, capture_output=True, env=ENV)
    s = spec(D); s["fixed"]["tmax"] = 2e-4; w(D, s, "s2.json")

@case("silently wrong", 'rerun after removing `fixed` tmax (deck default 0.085)', ["s2.json", "--workers", "1", "--no-progress"])
def _(D):
    w(D, spec(D)); subprocess.run([PY, f"{ROOT}/driver/sweep.py", "s.json", "--workers", "1", "--no-progress"], cwd=D, capture_output=True, env=ENV)
    s = spec(D); del s["fixed"]["tmax"]; w(D, s, "s2.json")

@case("data loss", "user's folder `out/neutral__vim0.2/` (no summary.json) in the way", ["s.json", "--workers", "1", "--no-progress"])
def _(D):
    (D / "out" / "neutral__vim0.2").mkdir(parents=True); (D / "out" / "neutral__vim0.2" / "notes.txt").write_text("mine")
    w(D, spec(D))

@case("data loss", "user's folder `out/neutral__vim0.2.partial/` in the way", ["s.json", "--workers", "1", "--no-progress"])
def _(D):
    (D / "out" / "neutral__vim0.2.partial").mkdir(parents=True); (D / "out" / "neutral__vim0.2.partial" / "notes.txt").write_text("mine")
    w(D, spec(D))

@case("data loss", "user's own `out/results.csv` (overwritten)", ["s.json", "--workers", "1", "--no-progress"])
def _(D):
    (D / "out").mkdir(); (D / "out" / "results.csv").write_text("my,own\n1,2\n"); w(D, spec(D))

@case("unclear", "sweep file missing", ["nope.json", "--dry-run"])
def _(D):
    pass

@case("unclear", "a folder given as the sweep file", [".", "--dry-run"])
def _(D):
    pass

@case("unclear", "sweep file not UTF-8 (Latin-1)", ["s.json", "--dry-run"])
def _(D):
    (D / "s.json").write_bytes(json.dumps(spec(D, cases={"neutral": {"charged": 0}})).replace("neutral", "neutr\u00e9").encode("latin-1"))

@case("unclear", "sweep file not JSON", ["s.json", "--dry-run"])
def _(D):
    w(D, '{"deck": "inputs/impact.lmp", "out" "x"}')

@case("silently wrong", "`--only case=,` (selects nothing)", ["s.json", "--dry-run", "--only", "case=,"])
def _(D):
    w(D, spec(D))

@case("unclear", "`--only vim=0.25` (not in the grid)", ["s.json", "--dry-run", "--only", "vim=0.25"])
def _(D):
    w(D, spec(D))

@case("silently wrong", "`--workers -1` (silently 1)", ["s.json", "--workers", "-1", "--dry-run"])
def _(D):
    w(D, spec(D))

@case("unclear", "`--workers two`", ["s.json", "--workers", "two", "--dry-run"])
def _(D):
    w(D, spec(D))

@case("unclear", "`--limit -1`", ["s.json", "--limit", "-1", "--dry-run"])
def _(D):
    w(D, spec(D))

@case("silently wrong", "`--table nodir/t.csv` (missing folder: created, study starts afresh)", ["s.json", "--table", "nodir/t.csv", "--workers", "1", "--no-progress"])
def _(D):
    w(D, spec(D))

@case("silently wrong", "`--table t.csv` relative (taken from the repository root, not the cwd)", ["s.json", "--table", "t.csv", "--dry-run"])
def _(D):
    w(D, spec(D)); (D / "t.csv").write_text("case,name,status,tmax,gap0,dump_every,charged,vim\nneutral,neutral__vim0.2,ok,0.0003,1e-06,10000,0,0.2\n")

@case("traceback", "`--table README.md` (not a results table)", ["s.json", "--table", "/work/main/README.md", "--dry-run"])
def _(D):
    w(D, spec(D))

@case("traceback", "`--table` is a folder", ["s.json", "--table", ".", "--dry-run"])
def _(D):
    w(D, spec(D))

@case("silently wrong", "`--fig6-vim 0.3` not in the sweep (Fig. 6 silently missing)", ["s.json", "--plot", "--fig6-vim", "0.3", "--dry-run"])
def _(D):
    w(D, spec(D))

@case("traceback", "`--scheduler tcp://127.0.0.1:9` (no scheduler)", ["s.json", "--scheduler", "tcp://127.0.0.1:9", "--no-progress"])
def _(D):
    w(D, spec(D))


THETA = "vim,case,n_runs,theta_fr_mean,theta_fr_std\n0.2,marshall,3,0.5,0.1\n0.2,lammps_release,3,0.3,0.1\n"


@case("traceback", "compare_sweeps: a table missing", ["COMPARE", "nope.csv", "theta_fr.csv"])
def _(D):
    (D / "theta_fr.csv").write_text(THETA)

@case("traceback", "compare_sweeps: a results.csv given (not a theta_fr table)", ["COMPARE", "results.csv", "theta_fr.csv"])
def _(D):
    (D / "theta_fr.csv").write_text(THETA); (D / "results.csv").write_text("case,name,status\nneutral,neutral__vim0.2,ok\n")

@case("traceback", "compare_sweeps: `--labels A`", ["COMPARE", "theta_fr.csv", "theta_fr.csv", "--labels", "A"])
def _(D):
    (D / "theta_fr.csv").write_text(THETA)

@case("silently wrong", "compare_sweeps: cases not named neutral/kp1/kp4/kp10 (e.g. study_release)", ["COMPARE", "theta_fr.csv", "theta_fr.csv"])
def _(D):
    (D / "theta_fr.csv").write_text(THETA)

@case("traceback", "compare_sweeps: kp10 rows but no neutral row", ["COMPARE", "theta_fr.csv", "theta_fr.csv"])
def _(D):
    (D / "theta_fr.csv").write_text("vim,case,n_runs,theta_fr_mean,theta_fr_std\n0.2,kp10,3,0.5,0.1\n")


def run_case(root, k, cls, short, args, setup):
    global ROOT, ENV
    ROOT = root
    ENV = dict(os.environ, PYTHONPATH=root)
    D = BASE / ("before" if root == "/tmp/before" else "now") / f"c{k:02d}"
    shutil.rmtree(D, ignore_errors=True)
    D.mkdir(parents=True)
    setup(D)
    before = {p.relative_to(D): p.read_bytes() for p in D.rglob("*") if p.is_file() and "out" not in p.parts[len(D.parts):len(D.parts)+1]}
    script = "driver/compare_sweeps.py" if args and args[0] == "COMPARE" else "driver/sweep.py"
    args = args[1:] if script.endswith("compare_sweeps.py") else args
    p = subprocess.run([PY, f"{root}/{script}", *args], cwd=D, capture_output=True, text=True, env=ENV, timeout=600)
    err = p.stderr.strip().splitlines()
    lost = []
    for q in D.rglob("notes.txt"):
        pass
    notes = [q for q in ["out/neutral__vim0.2/notes.txt", "out/neutral__vim0.2.partial/notes.txt"]]
    return p.returncode, err, p.stdout, D


if __name__ == "__main__":
    only = [int(x) for x in sys.argv[1:]]
    res = []
    for k, (cls, short, args, setup) in enumerate(CASES):
        if only and k not in only:
            continue
        r = {}
        for root in ("/tmp/before", "/work/main"):
            rc, err, out, D = run_case(root, k, cls, short, args, setup)
            r[root] = (rc, err, out, D)
        res.append((k, cls, short, args, r))
        for junk in ("/tmp/before/t.csv", "/tmp/before/t.lock", "/tmp/before/nodir"):
            shutil.rmtree(junk, ignore_errors=True) if junk.endswith("nodir") else Path(junk).unlink(missing_ok=True)
        for root in r:
            rc, err, out, D = r[root]
            print(f"--- {k} {short} [{root}] rc={rc}")
            print("\n".join(err[-4:]))
            print("stdout:", out.strip()[-300:])
            print("files:", sorted(str(p.relative_to(D)) for p in D.rglob("*"))[:12])
        sys.stdout.flush()
    json.dump([(k, cls, short, args, {root: (v[0], v[1], v[2]) for root, v in r.items()}) for k, cls, short, args, r in res],
              open("/tmp/errs/results.json", "w"), ensure_ascii=False, indent=1)
