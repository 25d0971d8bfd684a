"""The accuracy report (--quick): its tables hold the committed report's structure, and their
numbers show what the report claims — errors fall with resolution, each measured error is
below its stated tolerance or bound, timings are positive — read back from the written report.

The quick report is built once (1-4 min on 2 busy cores); its rows also come back unformatted
(``tables``) where the report's three-decimal formatting would hide a small positive time.
"""
import math
import re

import numpy as np
import pytest

import accuracy_report  # noqa: E402
import extreme_cases  # noqa: E402
from conftest import ROOT
from lammps_plugin.bem import BEMResolutionWarning

COMMITTED = ROOT / "docs" / "accuracy_report.md"
#: workloads the quick report leaves out (benchmarks/accuracy_report.py, octree_rows: N = 1000)
QUICK_SKIPS = {"Far field of many spheres: octree cells (N ≥ 200)": {"1000-particle agglomerate, κp=10, cold solve"},
               "Local re-solves (`bem_local 1`)": {"500-particle agglomerate, κp=10, 50 spheres moved 3e-3 rp, "
                                                   "the rest 3e-5 rp"}}
DT_C = 2.5e-9    # the decks' collision time step dt_C (inputs/table1.lmp) [s]


def parse(text):
    """{section heading: [(header, rows)]} of a report's markdown tables; cells stripped of
    the bold and ' (default)' marks, which go into a last boolean column 'default'."""
    out, section, table = {}, None, None
    for line in text.splitlines():
        if line.startswith("## "):
            section = line[3:].strip()
            out[section] = []
            table = None
        elif line.startswith("|") and section is not None:
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if table is None:
                table = (cells + ["default"], [])
                out[section].append(table)
            elif not all(set(c) <= set("-:") for c in cells):
                dflt = any("(default)" in c for c in cells)
                cells = [c.replace(" (default)", "").replace("**", "") for c in cells]
                table[1].append(dict(zip(table[0], cells + [dflt])))
        else:
            table = None
    return out


def num(cell):
    return float("nan") if cell in ("–", "-", "") else float(cell)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("acc")
    tables = {}
    # the resolution tables go below the packing's and the pair's resolution limit on purpose
    # (72 and 200 nodes at gaps of 0.06 r_p): the solver warns there, and only there
    with pytest.warns(BEMResolutionWarning) as rec:
        accuracy_report.build(out, quick=True, tables=tables)
    text = (out / "accuracy_report.md").read_text()    # the tests read what a user reads
    warned = [str(w.message) for w in rec if issubclass(w.category, BEMResolutionWarning)]
    return dict(dir=out, text=text, md=parse(text), tables=tables, warned=warned)


def table(report, section, k=0):
    return report["md"][section][k]


def test_warned_where_under_resolved(report):
    warned = {re.search(r"n_patches = (\d+)", m).group(1) for m in report["warned"]}
    assert warned == {"72", "200"}, report["warned"]     # never at the default 392 or above
    assert "nan" not in report["text"].lower()


def test_same_tables_and_rows_as_the_committed_report(report):
    """Same sections in the same order, the same table headers; the quick report's rows are
    a subset of the committed (full) report's rows, with every workload of each table present.
    Labels: the non-numeric columns of a row."""
    quick, full = report["md"], parse(COMMITTED.read_text())
    assert list(quick) == list(full)
    label_cols = ("workload", "knob", "value", "method", "rule", "patches", "case", "κp")
    for section in full:
        assert [h for h, _ in quick[section]] == [h for h, _ in full[section]], section
        for (h, q_rows), (_, f_rows) in zip(quick[section], full[section]):
            key = [c for c in h if c in label_cols]

            def labels(rows):
                return [tuple(r[c] for c in key) for r in rows]

            if section == "Stiff and extreme cases":    # the quick run skips the slowest cases
                assert set(labels(q_rows)) <= set(labels(f_rows)), section
                continue
            if section.startswith("Retired"):            # recorded once, static text
                assert q_rows == f_rows
                continue
            assert q_rows and set(labels(q_rows)) <= set(labels(f_rows)), (section, labels(q_rows))
            if "workload" in h:
                skipped = QUICK_SKIPS.get(section, set())
                assert {r["workload"] for r in q_rows} == {r["workload"] for r in f_rows} - skipped, section


def test_every_quick_row_is_present(report):
    """The quick settings of benchmarks/accuracy_report.py, row by row."""
    md = report["md"]
    res = table(report, "Resolution (patches per particle)")[1]
    assert [int(r["value"]) for r in res] == [72, 200, 392, 800] * 2
    tol = table(report, "GMRES tolerance")[1]
    assert [float(r["value"]) for r in tol] == [1e-2, 1e-4, 1e-6]
    agg = table(report, "50-particle agglomerate: resolution, warm vs cold start")[1]
    assert [r["value"] for r in agg] == ["200", "392", "cold", "warm"]
    meth = table(report, "The method itself")[1]
    assert len(meth) == 2 * 4 + 1      # per pair: paper 392, project, reference at 2 tolerances
    tree = table(report, "Treecode knobs (verification path)")[1]
    assert [r["value"] for r in tree] == ["-", "1.00e-02", "1.00e-04"]
    octree = table(report, "Far field of many spheres: octree cells (N ≥ 200)")[1]
    assert [r["value"] for r in octree] == ["pair by pair", "treecode", "FMM"]
    local = table(report, "Local re-solves (`bem_local 1`)")[1]
    assert [r["value"].split(" (")[0] for r in local] == ["hold", "global warm solve", "local re-solve"]
    wall = table(report, "Electrostatic wall (images)")[1]
    assert [r["value"] for r in wall] == ["200", "392", "800"] * 3 + ["392", "none", "glass, κ_w = 5",
                                                                      "metal (grounded)"]
    imp = table(report, "50-particle impact: patches per particle (error on the dynamics)")[1]
    assert [r["patches"] for r in imp] == ["72", "392"]
    rules = table(report, "BEM update interval and the adaptive rule (error on the dynamics)")[1]
    assert [r["rule"] for r in rules] == ["every 1", "every 10", "every 40", "adapt 0.003"]
    energy = table(report, "Energy conservation (damping, adhesion, friction off)")[1]
    assert [float(r["κp"]) for r in energy] == [1.0]
    assert len(md["Stiff and extreme cases"][0][1]) >= 10


def test_resolution_converges_spectrally(report):
    """Two spheres at gap 0.06 r_p (kappa_p = 10) against the exact solution: force and energy
    errors fall by >= 3x per refinement (measured 7-21x: spectral convergence), and the default
    392 nodes are within 1 % in force (the solver's stated accuracy above its gap limit 0.046)."""
    rows = table(report, "Resolution (patches per particle)")[1]
    for wl in {r["workload"] for r in rows}:
        sel = [r for r in rows if r["workload"] == wl]
        n = [int(r["value"]) for r in sel]
        assert n == sorted(n)
        for col in ("max force error", "U_inter error"):
            e = [num(r[col]) for r in sel]
            assert all(b < a / 3 for a, b in zip(e, e[1:])), (wl, col, e)
        dflt = next(r for r in sel if r["default"])
        assert int(dflt["value"]) == 392 and num(dflt["max force error"]) < 1e-2
        it = [int(r["GMRES it."]) for r in sel]
        assert all(b >= a for a, b in zip(it, it[1:]))               # finer mesh: no fewer iterations


def test_tolerance_below_the_default_changes_nothing(report):
    """GMRES tolerance: tighter means no fewer iterations; from the default 1e-4 down the force
    error is the discretization's alone: the resolution table's 392-node error of the same pair
    (solved at 1e-8) to within 5 % (the printed 3 digits)."""
    rows = table(report, "GMRES tolerance")[1]
    tols = [float(r["value"]) for r in rows]
    assert tols == sorted(tols, reverse=True)
    it = [int(r["GMRES it."]) for r in rows]
    assert all(b >= a for a, b in zip(it, it[1:]))
    res = table(report, "Resolution (patches per particle)")[1]
    e392 = num(next(r for r in res if "(1σ0, 3σ0)" in r["workload"] and r["value"] == "392")["max force error"])
    for r in rows:
        if float(r["value"]) <= 1e-4:
            assert num(r["max force error"]) == pytest.approx(e392, rel=0.05)
        assert num(r["max force error"]) >= 0.95 * e392              # never better than the mesh allows


def test_agglomerate_resolution_and_warm_start(report):
    """50 spheres against 800 nodes: the error falls from 200 to 392 nodes, RMS <= max, the
    default within 1 % (its closest gap 0.06 r_p > 0.046); a warm start (particles moved by
    0.5 % r_p) needs fewer GMRES iterations than a cold one."""
    rows = table(report, "50-particle agglomerate: resolution, warm vs cold start")[1]
    res = [r for r in rows if r["knob"] == "n_patches"]
    e = [num(r["max force error"]) for r in res]
    assert e[1] < e[0] / 3 and e[1] < 1e-2
    assert all(num(r["RMS force error"]) <= num(r["max force error"]) for r in res)
    start = {r["value"]: int(r["GMRES it."]) for r in rows if r["knob"] == "start"}
    assert start["warm"] < start["cold"]


def test_methods_meet_their_claims(report):
    """The project's default beats the paper's discretization at the same 392 patches by >= 10x
    in force (measured 60-360x); the exact reference used as a solver at tolerance t is within t
    of the converged reference."""
    rows = table(report, "The method itself")[1]
    for wl in {r["workload"] for r in rows if r["workload"].startswith("2 spheres")}:
        sel = {r["method"]: r for r in rows if r["workload"] == wl}
        paper = num(sel["paper (flat, I_ii = 0), 392 patches"]["max force error"])
        project = num(sel["project (spectral), 392 nodes"]["max force error"])
        assert project < paper / 10, (wl, project, paper)
        for m, r in sel.items():
            if m.startswith("exact reference, tol "):
                t = float(m.rsplit(" ", 1)[1])
                assert num(r["max force error"]) < t and num(r["U_inter error"]) < t, (wl, m)


def test_treecode_and_octree_within_their_tolerances(report):
    """Treecode field error below each row's tolerance (direct sum: 0); octree cells (treecode
    and FMM) within the pair translations' tolerance 1e-4 of the pair-by-pair solve, same GMRES
    iterations."""
    tree = table(report, "Treecode knobs (verification path)")[1]
    assert num(tree[0]["max field error"]) == 0.0
    for r in tree[1:]:
        assert 0.0 < num(r["max field error"]) < float(r["value"]), r
        assert int(r["p"]) >= 1 and 0.0 < num(r["θ"]) < 1.0
    octree = table(report, "Far field of many spheres: octree cells (N ≥ 200)")[1]
    pair, *cells = octree
    assert num(pair["max force error"]) == 0.0
    for c in cells:
        assert num(c["max force error"]) < 1e-4 and num(c["U_inter error"]) < 1e-4
        assert c["GMRES it."] == pair["GMRES it."]


def test_dynamics_errors_order_as_claimed(report):
    """Impact at 72 vs 392 nodes against 800: the position error falls with resolution, RMS <=
    max; BEM update interval: every step is the reference (0), the error grows with the
    interval, updates = steps / interval + 1 over the 1 us window (400 steps of dt_C), and the
    adaptive rule (callback every 20 steps) solves at most as often as every 20 steps would."""
    steps = round(1e-6 / DT_C)
    wall = table(report, "Electrostatic wall (images)")[1]
    assert [r["value"] for r in wall] == ["200", "392", "800"] * 3 + ["392", "none", "glass, κ_w = 5",
                                                                      "metal (grounded)"]
    imp = table(report, "50-particle impact: patches per particle (error on the dynamics)")[1]
    dx = [num(r["max Δx / r_p"]) for r in imp]
    assert dx[1] < dx[0] / 3
    assert all(num(r["RMS Δx / r_p"]) <= num(r["max Δx / r_p"]) for r in imp)
    assert {int(r["updates"]) for r in imp} == {steps // 40 + 1}
    rules = {r["rule"]: r for r in table(report, "BEM update interval and the adaptive rule (error on the dynamics)")[1]}
    assert num(rules["every 1"]["max Δx / r_p"]) == 0.0
    fixed = [num(rules[f"every {k}"]["max Δx / r_p"]) for k in (1, 10, 40)]
    assert fixed == sorted(fixed) and fixed[1] > 0
    for k in (1, 10, 40):
        assert int(rules[f"every {k}"]["updates"]) == steps // k + 1
    assert 1 <= int(rules["adapt 0.003"]["updates"]) <= steps // 20 + 1
    assert num(rules["adapt 0.003"]["max Δx / r_p"]) < 1e-4


def test_energy_and_extreme_cases_checked(report):
    for r in table(report, "Energy conservation (damping, adhesion, friction off)")[1]:
        assert 0.0 <= num(r["max ΔE / KE0"]) <= num(r["bound"]) and r["met"] == "yes"
    ext = table(report, "Stiff and extreme cases")[1]
    assert ext and all(r["checked"] == "yes" for r in ext), [r["case"] for r in ext if r["checked"] != "yes"]


def test_timings_positive_and_finite(report):
    """Every measured time of every table (unformatted: the report prints 3 decimals)."""
    n = 0
    for name, rows in report["tables"].items():
        for r in rows:
            for key in ("time_s", "wall_s", "bem_s"):
                if key in r:
                    assert math.isfinite(r[key]) and r[key] > 0.0, (name, key, r)
                    n += 1
    assert n >= 25
    # and as printed: finite, non-negative
    for section, tabs in report["md"].items():
        for h, rows in tabs:
            for c in h:
                if c.startswith(("time [s]", "wall [s]", "wall s per", "BEM s per")):
                    assert all(math.isfinite(num(r[c])) and num(r[c]) >= 0 for r in rows), (section, c)


def _series_colours(path, n_expected):
    """The PNG's pixel size equals figsize x dpi (5 x 3.8 in at 150 dpi), it is not blank, and
    exactly the first n_expected colours of matplotlib's cycle are drawn (one per workload)."""
    import matplotlib
    import matplotlib.image as mpimg
    from matplotlib.colors import to_rgb

    img = mpimg.imread(path)
    assert img.shape[:2] == (round(3.8 * 150), 5 * 150)
    assert img[..., :3].std() > 0.05
    cycle = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    present = []
    for c in cycle[:n_expected + 2]:
        close = np.all(np.abs(img[..., :3] - np.array(to_rgb(c))) < 0.02, axis=-1)
        present.append(int(close.sum()) >= 20)     # a marker of ms 4 at 150 dpi is ~60 px
    return present


def test_pareto_plots_draw_one_series_per_workload(report):
    """pareto_resolution.png: the 2 two-sphere workloads and the agglomerate (n_patches rows);
    pareto_method.png: the same 3 workloads of the method table."""
    t = report["tables"]
    for png, rows, knob in (("pareto_resolution.png", t["resolution"] + t["agglomerate"], "n_patches"),
                            ("pareto_method.png", t["method"], "method")):
        n = len({r["workload"] for r in rows if r["knob"] == knob})
        assert n == 3
        assert _series_colours(report["dir"] / png, n) == [True] * n + [False, False], png


def test_extreme_cases_name_their_limits():
    rows = extreme_cases.bem_cases(quick=True)
    assert all(r["ok"] for r in rows), rows
    assert any("overlap" in r["outcome"] for r in rows)
    assert any("kappa_p must be > 0" in r["outcome"] for r in rows)


def test_wall_converges_to_the_mirror_system(report):
    """A sphere over a grounded plane against the exact mirror pair: spectral convergence at
    wall gap 0.03 r_p (>= 5x per refinement: it is a pair 0.06 r_p apart; measured 7-21x), the
    default 392 nodes within 2e-3 there; far gaps at round-off; the cluster within the
    reference's own convergence (1e-7 in L, measured 9.4e-6); the images cost a finite factor."""
    rows = table(report, "Electrostatic wall (images)")[1]
    near = [r for r in rows if "gap 0.03 rp" in r["workload"]]
    e = [num(r["max force error"]) for r in near]
    assert all(b < a / 5 for a, b in zip(e, e[1:])), e
    assert num(next(r for r in near if r["default"])["max force error"]) < 2e-3
    for r in (r for r in rows if r["workload"].startswith("1 sphere")):
        if "gap 2 rp" in r["workload"] or ("gap 0.5 rp" in r["workload"] and r["value"] != "200"):
            assert num(r["max force error"]) < 1e-9, r
    cluster = next(r for r in rows if r["workload"].startswith("3 spheres"))
    assert num(cluster["max force error"]) < 3e-5 and num(cluster["U_inter error"]) < 1e-6
    cost = {r["value"]: num(r["time [s]"]) for r in rows if r["knob"] == "wall"}
    assert all(t > 0 for t in cost.values())


def test_a_local_re_solve_fixes_what_moved(report):
    """A tenth of a 200-sphere agglomerate moved by the adaptive rule's bound (3e-3 r_p), the
    rest by 3e-5 r_p: re-solving only the moved spheres and their neighbours (Solver.solve_local)
    takes the force error to at most a quarter of holding every force (measured 1/11: what is
    left is the held spheres' own small motion and the boundary of the re-solved set), and
    never below the global warm solve's."""
    rows = {r["value"].split(" (")[0]: r for r in table(report, "Local re-solves (`bem_local 1`)")[1]}
    hold, glob, loc = (num(rows[k]["max force error"]) for k in ("hold", "global warm solve", "local re-solve"))
    assert glob <= loc <= 0.25 * hold, (hold, glob, loc)
    assert num(rows["local re-solve"]["GMRES it."]) >= 1 and hold > 1e-3
