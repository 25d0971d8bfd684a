"""The driver runs decks end to end; its dumps read back with MDAnalysis; bad input is refused."""
import json
import subprocess
import sys

import numpy as np
import pytest

from lammps_plugin.runner import INPUTS_DIR, DeckError, run_deck
from conftest import ROOT


@pytest.fixture(scope="module")
def short_impact(tmp_path_factory):
    # a relative --out, as users type it (the runner changes directory into the run folder)
    base = tmp_path_factory.mktemp("impact")
    out = base / "run"
    cmd = [sys.executable, str(ROOT / "driver" / "run.py"), "-var", "tmax", "3e-4", "-var", "vim", "0.25",
           "-var", "gap0", "1e-6", "-var", "dump_every", "10000", "--out", "run", "--no-progress"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=base)
    assert proc.returncode == 0, proc.stderr
    assert f"results in {out}" in proc.stdout
    return out


def test_impact_summary(short_impact):
    s = json.loads((short_impact / "summary.json").read_text())
    assert s["natoms"] == 50
    assert s["steps"] == 120000
    assert s["physical_time_s"] == pytest.approx(3e-4)
    assert s["wall_time_s"] > 0 and s["lammps_version"] >= 20250722
    assert s["variables"]["vim"] == "0.25"


def test_dumps_read_by_mdanalysis(short_impact):
    import MDAnalysis as mda

    # a dump has no masses: MDAnalysis says it guesses them (expected; masses are never used);
    # the frame interval is given (10,000 steps of 2.5 ns = 25 us = 2.5e7 ps), so it guesses no dt
    with pytest.warns(UserWarning, match="Guessed all Masses to 1.0"):
        u = mda.Universe(str(short_impact / "atoms.dump"), format="LAMMPSDUMP", dt=2.5e7,
                         additional_columns=["radius"], lammps_coordinate_convention="unscaled")
    assert u.atoms.n_atoms == 50
    assert len(u.trajectory) == 120000 // 10000 + 1
    ts = u.trajectory[0]
    np.testing.assert_allclose(ts.data["radius"], 10.3e-6, rtol=1e-6)
    np.testing.assert_allclose(ts.velocities[:, 2], -0.25, rtol=1e-6)
    # after 0.3 ms the agglomerate has hit the wall (1 um gap at 0.25 m/s = 4 us) and the wall
    # has taken its momentum: the mean vertical velocity is within 10 % of v_im of zero (measured
    # -0.046 v_im; no wall would leave -v_im, an elastic one +v_im e) ...
    last = u.trajectory[-1]
    assert abs(last.velocities[:, 2].mean()) < 0.1 * 0.25
    # ... and the particles resting on it sit at the JKR zero-load overlap of a wall contact,
    # delta_0 = 6^(1/3) (2 - 4/3) delta_C = 1.211 delta_C = 0.989 nm (Table I, R = r_pc; Coulomb
    # loads of ~1e-2 F_C shift it by ~1 %).  Positions from the dump (x - origin, float32 in
    # MDAnalysis), so the gap is read from the text dump itself.
    rows = (short_impact / "atoms.dump").read_text().split("ITEM: ATOMS")[-1].strip().splitlines()
    cols = rows[0].split()
    a = np.array([[float(x) for x in r.split()] for r in rows[1:]])
    gap = a[:, cols.index("z")] - a[:, cols.index("radius")]
    assert -gap.min() == pytest.approx(1.2114 * 8.168e-10, rel=0.05)


def test_contact_dump_has_lammps_contacts(short_impact):
    text = (short_impact / "contacts.dump").read_text().split("ITEM: TIMESTEP")[1]
    lines = text.split("ITEM: ENTRIES")[1].strip().splitlines()[1:]
    rows = np.array([[float(v) for v in l.split()] for l in lines])
    ids = rows[:, :2].astype(int)
    assert ids.min() >= 1 and ids.max() <= 50
    in_contact = rows[:, 3] != 0.0
    # the shipped agglomerate of seed 1 is one connected cluster (every primary bonded)
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    c = ids[in_contact] - 1
    g = coo_matrix((np.ones(len(c)), (c[:, 0], c[:, 1])), shape=(50, 50))
    assert connected_components(g, directed=False)[0] == 1


def test_unknown_variable_is_refused(tmp_path):
    with pytest.raises(DeckError, match=r"unknown variable.*'vimm'.*accepts:.*vim"):
        run_deck(INPUTS_DIR / "impact.lmp", {"vimm": 1}, tmp_path, progress=False)


def test_missing_data_file_is_refused(tmp_path):
    with pytest.raises(DeckError, match=r"data: data file .*nope.data does not exist"):
        run_deck(INPUTS_DIR / "impact.lmp", {"data": str(tmp_path / "nope.data")}, tmp_path, progress=False)


def test_large_time_step_is_refused(tmp_path):
    # tau_C(0.25 m/s) = 1.65e-7 s; 2 % of it is 3.3e-9 s
    with pytest.raises(DeckError, match=r"dtC: time step 5e-09 s is .* of the collision time"):
        run_deck(INPUTS_DIR / "impact.lmp", {"dtC": 5e-9, "tmax": 1e-8}, tmp_path, progress=False)
    run_deck(INPUTS_DIR / "impact.lmp", {"dtC": 3e-9, "tmax": 3e-8}, tmp_path / "ok", progress=False)


def test_overlapping_structure_is_refused(tmp_path):
    data = (INPUTS_DIR / "agglomerates" / "agglomerate_seed1.data").read_text().splitlines()
    i = next(k for k, l in enumerate(data) if l.startswith("Atoms")) + 2
    a, b = data[i].split(), data[i + 1].split()
    b[4:7] = [f"{float(a[4 + k]) + (1e-6 if k == 0 else 0.0):.12g}" for k in range(3)]
    data[i + 1] = " ".join(b)
    bad = tmp_path / "bad.data"
    bad.write_text("\n".join(data) + "\n")
    with pytest.raises(DeckError, match=r"initial structure: atoms \d+ and \d+ overlap by .* allowed overlap"):
        run_deck(INPUTS_DIR / "impact.lmp", {"data": str(bad), "tmax": 1e-8}, tmp_path / "run", progress=False)


@pytest.mark.parametrize("name,value,allowed", [("rot", 3, "0, 1 or 2"), ("vim", -0.1, "> 0 m/s"),
                                                ("nu", 0.7, r"in \(-1, 0.5\)"), ("tmax", "nan", "> 0 s")])
def test_out_of_range_values_are_refused(tmp_path, name, value, allowed):
    with pytest.raises(DeckError, match=rf"{name}: value .* out of range; allowed: {allowed}"):
        run_deck(INPUTS_DIR / "impact.lmp", {name: value, "tmax": 1e-8} if name != "tmax" else {name: value},
                 tmp_path, progress=False)


def test_deck_itself_rejects_bad_orientation(tmp_path):
    """Run outside the driver's range check (plain LAMMPS users): the deck stops with a named error."""
    from lammps_plugin import contact_plugin, new_lammps

    L = new_lammps()
    try:
        contact_plugin.load(L)      # (alone in its worker the styles are not loaded yet)
        L.command(f"variable inputs index {INPUTS_DIR}")
        L.command("variable rot index 3")
        with pytest.raises(Exception, match="rot_must_be_0_1_or_2"):
            L.file(str(INPUTS_DIR / "impact.lmp"))
    finally:
        L.close()


def test_a_failed_run_says_so(tmp_path):
    """A run that breaks the double-shell model (huge charges: patch shells intersect) ends in one
    error line (exit 1); its folder keeps its name and says why (summary.json, FAILED), and the
    analysis refuses it.  A bad npatch is refused before anything runs (exit 2)."""
    from lammps_plugin.postprocess import impact_stats

    run = [sys.executable, str(ROOT / "driver" / "run.py"), "-var", "charged", "1", "--no-progress"]
    out = subprocess.run(run + ["-var", "sigma0", "1e-2", "-var", "tmax", "1e-5", "--out", str(tmp_path / "big")],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert out.stderr.strip().startswith("error: the run failed: step") and "patch shells of atoms" in out.stderr
    failed = tmp_path / "big"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big"]          # nothing renamed, nothing beside it
    s = json.loads((failed / "summary.json").read_text())
    assert s["status"] == "failed" and "PatchIntersectionError" in s["error"]
    assert "patch shells of atoms" in (failed / "FAILED").read_text()
    with pytest.raises(ValueError, match="holds a failed run"):
        impact_stats.ImpactStats.from_run(failed).run()
    out = subprocess.run(run + ["-var", "kappa_p", "4", "-var", "npatch", "100", "--out", str(tmp_path / "np")],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip() == ("error: npatch: value '100' is out of range; allowed: 2 (L+1)^2 with L >= 1 "
                                  "(the spectral grid): 8, 18, 32, 50, 72, 98, ..., 392, ...")


FREE_FORM = {"data", "out", "resume"}     # file names (a data file must exist: checked)
BAD_VALUE = {"E": 0, "bem_adapt": 0.5, "bem_every": 2.5, "charge_seed": -1, "charged": 2, "dbl": -1e-7, "dtC": 0,
             "e_rest": 1.5, "eta_pp": -1, "eta_pw": -1, "gamma": -0.01, "gmres_tol": 1, "kappa_0": 0, "kappa_p": -2,
             "muF": -0.1, "np": 0, "npatch": 100, "nu": 0.5, "rho": 0, "rot": 3, "rp": 0, "seed": 0, "sigma0": -1e-6,
             "theta_crit": -1, "tmax": 0, "vim": 0, "vrel": -1, "dump_every": 0, "thermo_every": 1.5, "gap0": -1e-6,
             "settle_window": -2, "d0": 0, "v0": -1, "sigma1": "nan", "sigma2": "inf", "ncoll": 0, "phi0": 0.7,
             "gload": -1, "tpack": -1, "trelax": 0, "kestop": 0, "efield": "inf", "bem_local": 2,
             "target": "floor", "charges": "random", "radii": "big", "contact": "hertz", "wall_kappa": "metal"}


def test_every_deck_variable_is_checked():
    """Each variable of each shipped deck has a range, a list of words, or is a file name."""
    from lammps_plugin.deck_ranges import SPECIAL
    from lammps_plugin.runner import CHOICES, RANGES, deck_variables

    for deck in sorted(INPUTS_DIR.glob("*.lmp")):
        unchecked = set(deck_variables(deck)) - set(RANGES) - set(CHOICES) - set(SPECIAL) - FREE_FORM
        assert not unchecked, (deck.name, unchecked)
    assert set(BAD_VALUE) == set(RANGES) | set(CHOICES) | set(SPECIAL)


@pytest.mark.parametrize("name", sorted(BAD_VALUE))
def test_every_out_of_range_value_is_one_clear_error(tmp_path, name):
    from lammps_plugin.runner import deck_variables

    deck = next(d for d in sorted(INPUTS_DIR.glob("*.lmp")) if name in deck_variables(d))
    with pytest.raises(DeckError, match=rf"^{name}: value '{BAD_VALUE[name]}' is (out of range|not allowed); allowed: "):
        run_deck(deck, {name: BAD_VALUE[name]}, tmp_path, progress=False)


@pytest.mark.parametrize("args, msg", [
    (["inputs/impact.lmp", "-var", "kappa_p", "4"], "kappa_p: 4 acts only on a charged run and this one is neutral "
                                                     "(charged 0, the deck's default); add -var charged 1"),
    (["-var", "charged", "0", "-var", "bem_adapt", "3e-3"], "bem_adapt: 3e-3 acts only on a charged run and this one "
                                                            "is neutral (-var charged 0)")])
def test_an_electrostatics_variable_of_a_neutral_run_is_refused(tmp_path, args, msg):
    """Typed on the command line, it would be ignored by a neutral run: one line, nothing written."""
    args = [str(ROOT / a) if a.endswith(".lmp") else a for a in args]
    proc = subprocess.run([sys.executable, str(ROOT / "driver" / "run.py"), *args, "--out", str(tmp_path / "r")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [f"error: {msg}" + proc.stderr.split(msg, 1)[1].strip()]
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("what", ["run", "sweep"])
def test_a_reader_that_goes_away_ends_a_listing_quietly(tmp_path, what):
    """`... | head -1`: stdout's reader closes before the listing is written; the command ends
    as a Unix tool does (exit 141, nothing on stderr), not with a BrokenPipeError traceback."""
    if what == "run":
        args = ["driver/run.py", "--list-vars"]
    else:                                   # a sweep of its own (a shipped one's folder may be in use)
        sweep = tmp_path / "s.json"
        sweep.write_text(json.dumps({"deck": "inputs/impact.lmp", "out": str(tmp_path / "out"),
                                     "fixed": {"tmax": 1e-5}, "cases": {"neutral": {"charged": 0}},
                                     "grid": {"rot": [0, 1, 2], "vim": [0.1, 0.2, 0.3]}}))
        args = ["driver/sweep.py", str(sweep), "--dry-run"]
    proc = subprocess.Popen([sys.executable, *args], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()                                  # before the interpreter has even started
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 141, err.decode()
    assert b"Traceback" not in err and err.strip() == b""
