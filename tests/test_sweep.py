"""Sweeps: expansion of the grid, resume after a kill, and the Dask path (LocalCluster)."""
import json
import shutil

import numpy as np
import pytest

from lammps_plugin import sweep, sweep_folders
from lammps_plugin.results_table import read_table

TINY = {"tmax": 2e-6, "gap0": 1e-6, "dump_every": 400}


def spec(tmp_path, vims=(0.1, 0.2)):
    return {"deck": "inputs/impact.lmp", "out": str(tmp_path / "sw"), "fixed": TINY,
            "cases": {"neutral": {"charged": 0}, "kp1": {"charged": 1, "kappa_p": 1}},
            "grid": {"vim": list(vims), "charge_seed": [1, 2]}, "uncharged_axes": ["charge_seed"]}


def test_expand_drops_charge_axis_for_neutral_runs(tmp_path):
    full = json.loads((sweep.ROOT / "inputs" / "sweeps" / "paper_full.json").read_text())
    jobs = sweep.expand(full)
    assert len(jobs) == 8 * 3 + 3 * 8 * 3 * 3     # neutral: impact points only
    assert len({j["name"] for j in jobs}) == len(jobs)
    with pytest.raises(ValueError, match="missing key 'grid'"):
        sweep.expand({"deck": "x", "out": "y", "cases": {}})


def test_resume_redoes_only_missing_or_half_written_runs(tmp_path):
    s = spec(tmp_path)
    rows1, agg1 = sweep.run_sweep(s, workers=1, progress=False)
    out = tmp_path / "sw"
    # simulate a kill: one run half written (partial folder, no summary), one run lost
    victim = sorted(p for p in out.iterdir() if p.is_dir())[0]
    shutil.move(victim, victim.with_name(victim.name + ".partial"))
    (victim.with_name(victim.name + ".partial") / "summary.json").unlink()
    # what the killed sweep left beside it: its claim on the .partial folder (written before the run)
    victim.with_name(victim.name + ".partial.claim").write_text('{"made_by": "lammps_plugin.sweep"}')
    lost = sorted(p for p in out.iterdir() if p.is_dir() and not p.name.endswith(".partial"))[-1]
    shutil.rmtree(lost)
    untouched = [p for p in out.iterdir() if p.is_dir() and p.suffix != ".partial"]
    mtimes = {p: (p / "summary.json").stat().st_mtime for p in untouched}
    rows2, agg2 = sweep.run_sweep(s, workers=1, progress=False)
    assert not any(p.name.endswith((".partial", ".claim")) for p in out.iterdir())
    assert all((p / "summary.json").stat().st_mtime == t for p, t in mtimes.items())   # not rerun
    key = lambda r: r["name"]  # noqa: E731
    # the redone runs reproduce every result bit for bit; only their wall time differs
    strip = lambda rows: [{k: v for k, v in r.items() if k not in ("run", "wall_time_s")}  # noqa: E731
                          for r in sorted(rows, key=key)]
    assert json.dumps(strip(rows1), sort_keys=True) == json.dumps(strip(rows2), sort_keys=True)  # NaN-safe
    assert json.dumps(agg1, sort_keys=True) == json.dumps(agg2, sort_keys=True)
    assert {(a["vim"], a["case"]) for a in agg2} == {(0.1, "neutral"), (0.2, "neutral"), (0.1, "kp1"), (0.2, "kp1")}


def _last_frame(folder):
    """Positions (by atom id) of the last frame of a run's atoms.dump."""
    text = (folder / "atoms.dump").read_text().split("ITEM: ATOMS")[-1].strip().splitlines()
    cols = text[0].split()
    a = np.array([[float(v) for v in ln.split()] for ln in text[1:]])
    a = a[np.argsort(a[:, cols.index("id")])]
    return a[:, [cols.index(c) for c in ("x", "y", "z")]]


def test_a_run_cut_short_continues_from_its_checkpoint(tmp_path, monkeypatch):
    """A sweep killed mid-run leaves the run's .partial folder with its last checkpoint (a sweep's
    runs write one every tenth); the next sweep continues that run from it instead of redoing it,
    and ends where an uninterrupted sweep does.  Free flight of the 50-primary agglomerate with its
    resting contacts (gap0 1 mm, 2 ms: smooth, not chaotic), so the two agree to round-off."""
    import subprocess
    import sys

    from conftest import ROOT, kill_after_checkpoint

    monkeypatch.chdir(ROOT)    # a data file named relative to the working directory, as a study's are
    fixed = {"tmax": 2e-3, "gap0": 1e-3, "settle_window": 0, "dump_every": 80000,
             "data": "inputs/agglomerates/agglomerate_seed1.data"}
    s = {"deck": "inputs/impact.lmp", "out": str(tmp_path / "ref"), "fixed": fixed, "cases": {"a": {"charged": 0}},
         "grid": {"vim": [0.25]}}
    sweep.run_sweep(s, workers=1, progress=False)
    out = tmp_path / "cut"
    out.mkdir()
    part = out / "a__vim0.25.partial"
    (out / "a__vim0.25.partial.claim").write_text('{"made_by": "lammps_plugin.sweep"}')   # the killed sweep's
    args = [a for k, v in {**fixed, "charged": 0, "vim": 0.25}.items() for a in ("-var", k, str(v))]
    proc = subprocess.Popen([sys.executable, str(ROOT / "driver" / "run.py"), "inputs/impact.lmp", *args,
                             "--out", str(part), "--checkpoint-every", str(sweep_folders.CHECKPOINT_EVERY),
                             "--no-progress"], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    kill_after_checkpoint(proc, part, 200_000)
    assert not (part / "summary.json").exists()                       # really cut short
    step = json.loads((part / "checkpoint.json").read_text())["step"]
    rows, _ = sweep.run_sweep({**s, "out": str(out)}, workers=1, progress=False)
    assert not any(p.name.endswith((".partial", ".claim")) for p in out.iterdir())
    done = json.loads((out / "a__vim0.25" / "summary.json").read_text())
    ref = json.loads((tmp_path / "ref" / "a__vim0.25" / "summary.json").read_text())
    assert done["resumed_from_step"] == step and 0 < step < ref["steps"]
    assert done["steps"] == ref["steps"] and rows[0]["status"] == "ok"
    a, b = _last_frame(tmp_path / "ref" / "a__vim0.25"), _last_frame(out / "a__vim0.25")
    assert np.abs(a - b).max() <= 1e-11 * np.abs(a).max()       # the dump's last digit (1e-15 m here)


def test_two_run_sweep_on_a_dask_local_cluster(tmp_path):
    s = spec(tmp_path, vims=(0.15,))
    s["cases"] = {"neutral": {"charged": 0}}
    s["grid"] = {"vim": [0.15], "rot": [0, 1]}
    del s["uncharged_axes"]                  # no charge_seed axis any more (naming one is refused)
    rows, agg = sweep.run_sweep(s, workers=2, scheduler="local", progress=False)
    assert sorted(r["rot"] for r in rows) == ["0", "1"]
    assert agg[0]["n_runs"] == 2
    assert agg[0]["theta_fr_mean"] == pytest.approx(np.mean([float(r["theta_fr"]) for r in rows]), rel=1e-12)
    assert (tmp_path / "sw" / "theta_fr.csv").exists()


def test_aggregate_means_stds_and_delta_theta():
    """Mean and (population) std over parallel runs per (v_im, case), NaN-aware; Eq. 26."""
    nan = float("nan")
    rows = [dict(vim="0.2", case="neutral", theta_fr=0.5, f_C_id=nan, f_C_op=nan, dU_over_U0=0.0, df_largest=nan,
                 n_agg_max=30),
            dict(vim="0.2", case="neutral", theta_fr=0.7, f_C_id=nan, f_C_op=nan, dU_over_U0=0.0, df_largest=2.5,
                 n_agg_max=34),
            dict(vim="0.2", case="kp10", theta_fr=0.2, f_C_id=-0.5, f_C_op=0.1, dU_over_U0=-3.0, df_largest=2.6,
                 n_agg_max=20),
            dict(vim="0.2", case="kp10", theta_fr=0.4, f_C_id=-0.3, f_C_op=0.3, dU_over_U0=-5.0, df_largest=2.8,
                 n_agg_max=22)]
    agg = {a["case"]: a for a in sweep.aggregate(rows)}
    assert agg["neutral"]["theta_fr_mean"] == pytest.approx(0.6) and agg["neutral"]["theta_fr_std"] == pytest.approx(0.1)
    assert agg["neutral"]["df_largest_mean"] == 2.5 and agg["neutral"]["f_C_id_mean"] != agg["neutral"]["f_C_id_mean"]
    assert agg["kp10"]["delta_theta_fr"] == pytest.approx(0.6 - 0.3)
    assert agg["kp10"]["dU_over_U0_mean"] == pytest.approx(-4.0) and agg["kp10"]["dU_over_U0_std"] == pytest.approx(1.0)
    assert agg["kp10"]["f_C_op_mean"] == pytest.approx(0.2)


@pytest.mark.parametrize("text, message", [
    ('{"deck": "inputs/impact.lmp", "out": "x", "cases": {"n": {"charged": 0}}, "grid": {"vim": [0.1], "rott": [0]}}',
     "error: sweep file s.json: grid.rott: not a variable of deck impact.lmp (did you mean 'rot'?); allowed: E, "),
    ('{"deck": "inputs/impact.lmp", "out": "x", "cases": {"n": {"charged": 0}}, "grid": {"vim": []}}',
     "error: sweep file s.json: grid.vim: no values; allowed: a list of at least one value"),
    ('{"deck": "inputs/nope.lmp", "out": "x", "cases": {"n": {}}, "grid": {"vim": [0.1]}}',
     "error: sweep file s.json: deck: inputs/nope.lmp does not exist ("),
    ('{"deck": "inputs/impact.lmp", "out": "x" "cases"', "not valid JSON: Expecting ',' delimiter at line 1"),
    ('{"deck": "inputs/impact.lmp", "out": "x", "cases": {"n": {"contact": "hertz"}}, "grid": {"vim": [0.1]}}',
     "error: sweep file s.json: cases.n.contact: value 'hertz' is not allowed; allowed: marshall, lammps"),
    ('{"deck": "inputs/impact.lmp", "out": "x", "cases": {"n": {}}, "grid": {"vim": [-1]}}',
     "error: sweep file s.json: grid.vim: value '-1' is out of range; allowed: > 0 m/s"),
])
def test_bad_sweep_files_give_one_error_line(tmp_path, text, message):
    import subprocess
    import sys

    from conftest import ROOT

    f = tmp_path / "s.json"
    f.write_text(text)
    out = subprocess.run([sys.executable, str(ROOT / "driver" / "sweep.py"), "s.json", "--dry-run"],
                         capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and message in out.stderr


def test_a_failed_run_is_reported_and_not_counted(tmp_path):
    """One run of the sweep breaks the double-shell model (huge charges): the sweep goes on, its
    row says failed with the reason and where its folder is (kept as <name>.failed), the
    aggregate counts only the good runs, the CLI exits 1."""
    import subprocess
    import sys

    from conftest import ROOT

    spec = {"deck": "inputs/impact.lmp", "out": str(tmp_path / "sw"), "fixed": dict(TINY),
            "cases": {"neutral": {"charged": 0}, "kp1": {"charged": 1, "kappa_p": 1, "sigma0": 1e-2}},
            "grid": {"vim": [0.2]}}
    f = tmp_path / "s.json"
    f.write_text(json.dumps(spec))
    out = subprocess.run([sys.executable, str(ROOT / "driver" / "sweep.py"), str(f), "--workers", "1"],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert "error: run kp1__vim0.2 failed, not counted: PatchIntersectionError" in out.stderr
    rows = sweep.failed_runs(tmp_path / "sw")
    assert [r["name"] for r in rows] == ["kp1__vim0.2"]
    assert rows[0]["run"] == str(tmp_path / "sw" / "kp1__vim0.2.failed") and f"(its folder: {rows[0]['run']})" in out.stderr
    assert json.loads((tmp_path / "sw" / "kp1__vim0.2.failed" / "summary.json").read_text())["status"] == "failed"
    assert sorted(p.name for p in (tmp_path / "sw").iterdir()) == ["kp1__vim0.2.failed", "neutral__vim0.2", "results.csv",
                                                                   "theta_fr.csv"]
    agg = (tmp_path / "sw" / "theta_fr.csv").read_text().splitlines()
    assert len(agg) == 2 and ",neutral," in agg[1]


def test_a_study_resumes_from_its_committed_table(tmp_path):
    """With a results table the sweep writes each run's row and exact N_agg(t) series as it
    finishes and, next session, skips every run the table holds even though the run folders
    are gone; a table written with other variables is refused, not silently mixed."""
    s = spec(tmp_path)
    s["cases"] = {"neutral": {"charged": 0}}
    (tmp_path / "study").mkdir()             # a table's folder must exist (a mistyped one is refused)
    s.update(table=str(tmp_path / "study" / "runs.csv"), series=str(tmp_path / "study" / "nagg"),
             forces=str(tmp_path / "study" / "fn"), order=["vim"])
    s["grid"] = {"vim": [0.2, 0.1]}          # the order key runs them as listed: 0.2 first
    del s["uncharged_axes"]
    sweep.run_sweep(s, workers=1, progress=False, limit=1)
    first = (tmp_path / "study" / "runs.csv").read_text()
    assert [r["name"] for r in read_table(tmp_path / "study" / "runs.csv").values()] == ["neutral__vim0.2"]
    shutil.rmtree(tmp_path / "sw")           # the run folders do not survive the session
    rows, agg = sweep.run_sweep(s, workers=1, progress=False)
    assert sorted(p.name for p in (tmp_path / "sw").iterdir() if p.is_dir()) == ["neutral__vim0.1"]
    table = read_table(tmp_path / "study" / "runs.csv")
    assert list(table) == ["neutral__vim0.2", "neutral__vim0.1"]
    assert first.splitlines()[1] in (tmp_path / "study" / "runs.csv").read_text().splitlines()
    assert [a["vim"] for a in agg] == [0.1, 0.2] and all(a["n_runs"] == 1 for a in agg)
    for name, row in table.items():          # the series ends where the row's final state is
        ser = np.loadtxt(tmp_path / "study" / "nagg" / f"{name}.csv", delimiter=",", skiprows=1, ndmin=2)
        assert ser[-1, 1] == float(row["n_agg"]) and ser[0, 0] == 0.0
        assert ser[-1, 0] == pytest.approx(float(row["t_end_s"]), abs=float(TINY["dump_every"]) * 2.5e-9)
        fn = np.loadtxt(tmp_path / "study" / "fn" / f"{name}.csv", skiprows=1, ndmin=1)
        assert fn.size and np.median(fn) == pytest.approx(float(row["fn_over_fc_median"]), rel=1e-5)
    s["fixed"] = {**TINY, "gap0": 2e-6}
    with pytest.raises(ValueError, match="run neutral__vim0.2 was run with gap0 = 1e-06"):
        sweep.run_sweep(s, workers=1, progress=False)
    # the study report reads only the committed table and series
    import subprocess
    import sys

    from conftest import ROOT

    out = subprocess.run([sys.executable, str(ROOT / "driver" / "study_report.py"), "--out", str(tmp_path / "study")],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    text = (tmp_path / "study" / "tables.md").read_text()
    assert "## The study at the paper's settings (2 runs)" in text
    theta = {name: float(r["theta_fr"]) for name, r in table.items()}
    assert f"| 0.2 | {theta['neutral__vim0.2']:.2f} (1) |" in text and (tmp_path / "study" / "fig7a_theta_fr.png").exists()


def test_only_selects_a_part_of_a_study_and_refuses_typos():
    """``--only``: the paper study's κp = 1/10 runs of realizations 2–3 at v_im >= 0.15 m/s are
    2 cases x 2 seeds x 4 velocities x 3 impact points; neutral runs (no charge_seed axis) are
    not selected by a charge_seed filter; an unknown axis or value is one error."""
    full = json.loads((sweep.ROOT / "inputs" / "sweeps" / "paper_study.json").read_text())
    jobs = sweep.expand(full)
    part = sweep.select(jobs, full, {"case": ["kp1", "kp10"], "charge_seed": ["2", "3"],
                                     "vim": ["0.15", "0.2", "0.3", "0.5"]})
    assert len(part) == 2 * 2 * 4 * 3
    assert {j["case"] for j in part} == {"kp1", "kp10"} and {j["variables"]["charge_seed"] for j in part} == {2, 3}
    assert [j["name"] for j in part] == [j["name"] for j in jobs if j in part]   # the study's order kept
    assert sweep.select(jobs, full, {"charge_seed": ["1"], "case": ["neutral"]}) == []
    assert sweep.select(jobs, full, {}) == jobs
    with pytest.raises(ValueError, match="--only: vim = 0.25 is not in the sweep; allowed: 0.08, 0.1"):
        sweep.select(jobs, full, {"vim": ["0.25"]})
    with pytest.raises(ValueError, match="--only: 'rott' is not an axis of the sweep; allowed: case, charge_seed"):
        sweep.select(jobs, full, {"rott": ["1"]})


def test_wall_table_pairs_runs_by_charges_and_impact_point(monkeypatch):
    """driver/study_report.py's wall table: differences to the inert wall are taken between runs
    of the same charge realization and impact point (paired), unpaired runs are left out."""
    import importlib.util

    from conftest import ROOT

    monkeypatch.syspath_prepend(str(ROOT / "driver"))       # its _bootstrap (a no-op in the venv)
    spec_ = importlib.util.spec_from_file_location("study_report", ROOT / "driver" / "study_report.py")
    sr = importlib.util.module_from_spec(spec_)
    spec_.loader.exec_module(sr)

    def row(case, seed, rot, theta, wall):
        return {"case": case, "vim": "0.2", "charge_seed": str(seed), "rot": str(rot), "theta_fr": str(theta),
                "n_on_wall": str(wall), "f_C_id": "-0.5", "f_C_op": "-0.2", "largest_fragment": "30",
                "v_rebound_largest": "1e-4", "n_bem_updates": "7000", "wall_time_s": "800"}

    rows = [row("inert", 1, 0, 0.30, 10), row("inert", 1, 1, 0.40, 12), row("inert", 2, 0, 0.20, 9),
            row("metal", 1, 0, 0.25, 15), row("metal", 1, 1, 0.31, 16), row("metal", 3, 2, 0.9, 40)]
    metal = [r for r in rows if r["case"] == "metal"]
    inert = [r for r in rows if r["case"] == "inert"]
    # pairs (1, 0) and (1, 1): -0.05 and -0.09 -> -0.07 +- 0.02; (3, 2) has no inert partner
    assert sr.paired_diff(metal, inert, "theta_fr") == "-0.07 ± 0.02 (2)"
    assert sr.paired_diff(metal, inert, "n_on_wall") == "+4.50 ± 0.50 (2)"
    text = "\n".join(sr.wall_tables(rows, []))
    assert "(6 runs of 54)" in text and "| 0.2 | grounded metal | 3 |" in text


def test_big_early_table_takes_theta_at_2_ms_and_pairs_by_impact_point(monkeypatch):
    """driver/study_report.py's 2 ms table of the big agglomerates: Θ_fr(2 ms) = (N_agg(2 ms) − 1)
    /(N_p − 1) with N_p from the run's data file (1,000 primaries), differences taken between
    runs of the same impact point; nothing without a κ_p = 10 run."""
    import importlib.util

    from conftest import ROOT

    monkeypatch.syspath_prepend(str(ROOT / "driver"))
    spec_ = importlib.util.spec_from_file_location("study_report", ROOT / "driver" / "study_report.py")
    sr = importlib.util.module_from_spec(spec_)
    spec_.loader.exec_module(sr)

    def row(case, rot, n2):
        return {"case": case, "vim": "0.2", "charge_seed": "1", "rot": str(rot), "n_agg_t500us": "80",
                "n_agg_t1000us": "60", "n_agg_t2000us": str(n2), "wall_time_s": "900",
                "data": "inputs/agglomerates/agglomerate_np1000_seed1.data"}

    rows = [row("neutral", 0, 51), row("neutral", 1, 41), row("kp1", 0, 61), row("kp1", 1, 41),
            row("kp10_l5", 0, 21), row("kp10_l5", 1, 31), row("kp10_l5", 2, 99)]
    assert sr.big_early_tables([r for r in rows if r["case"] != "kp10_l5"]) == []
    text = "\n".join(sr.big_early_tables(rows))
    # kp10 against neutral, pairs (rot 0, 1): -30/999 and -10/999 -> -0.020 +- 0.010; rot 2 unpaired
    assert "| 0.2 | κ_p = 10, L = 5 (`npatch 72`) | 3 | 80.0 / 60.0 / 50.3 | 0.049 ± 0.025 | -0.020 ± 0.010 (2) | " \
           "-0.025 ± 0.015 (2) |" in text
    assert "| 0.2 | neutral | 2 | 80.0 / 60.0 / 46.0 | 0.045 ± 0.005 | – | – |" in text
    assert all("theta_fr_2ms" not in r for r in rows)   # the caller's rows are left as given


def _numba_threads():
    import numba
    return numba.get_num_threads()


def test_pool_workers_share_the_cores():
    """A sweep's spawned workers run numba on cores / workers threads (2 workers each with all
    cores' threads would run 4 threads on 2 cores; a parallel region waits for its slowest)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from lammps_plugin.sweep import _worker_init

    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                             initializer=_worker_init, initargs=(1,)) as ex:
        assert ex.submit(_numba_threads).result(timeout=120) == 1
