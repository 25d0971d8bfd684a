"""The compiled Marshall-Li plugin (pair_style marshall, fix wall/marshall) against theory.

References nobody here tuned: the JKR curve of App. A (lammps_plugin.jkr), Marshall's normal
damping integrated by the project's ODE (lammps_plugin.collision, its own integrator and
inversion of a(delta)), energy balances, the spring-dashpot-slider limits of Marshall (2009)
evaluated by hand, and Newton's third law.  Every collision is a real LAMMPS run.
"""
import math

import numpy as np
import pytest

from lammps_plugin import calibration, collision, collision_runs, jkr
from lammps_plugin.runner import INPUTS_DIR

DT = 2.5e-9


@pytest.fixture(scope="module")
def pairs(table1):
    (pp, _), (pw, _) = calibration.pairs(table1)
    return {"pair": pp, "wall": pw}


@pytest.fixture(scope="module")
def alpha(table1):
    return calibration.marshall_alpha(table1)


def collide(tmp_path, v, target, **extra):
    return collision_runs.lammps_collision(v, target, tmp_path / f"{target}-{v:.6g}-{sorted(extra.items())}",
                                        contact="marshall", **extra)


def restitution(tmp_path, v, target, **extra):
    e, separated = collide(tmp_path, v, target, **extra)
    return e if separated else 0.0


@pytest.mark.parametrize("target", ["pair", "wall"])
def test_restitution_matches_marshall_ode(tmp_path, pairs, alpha, target):
    """e(v), 0.05-2 m/s: LAMMPS with the plugin equals Marshall's model integrated by the ODE
    (4000 steps per collision time) within 0.005 (the deck's dt = tau_C/56 at 0.5 m/s)."""
    for v in (0.05, 0.1, 0.2, 0.5, 1.0, 2.0):
        extra = {"dtC": 1e-9} if v > 1.0 else {}   # the driver's own 2 % rule at 2 m/s
        e_l = restitution(tmp_path, v, target, **extra)
        e_m = collision.restitution(v, pairs[target], "marshall", alpha, release="marshall")
        assert e_l == pytest.approx(e_m, abs=0.005), (v, e_l, e_m)


def test_sticking_velocity_matches_marshall_ode(tmp_path, pairs, alpha):
    """Critical sticking velocity (bisection on real LAMMPS runs) within 1 % of the ODE's."""
    v_ode = collision.sticking_velocity(pairs["pair"], "marshall", alpha, release="marshall")
    lo, hi = 0.9 * v_ode, 1.1 * v_ode
    assert restitution(tmp_path, lo, "pair") == 0.0 and restitution(tmp_path, hi, "pair") > 0.0
    for _ in range(6):
        mid = math.sqrt(lo * hi)
        if restitution(tmp_path, mid, "pair") > 0.0:
            hi = mid
        else:
            lo = mid
    assert math.sqrt(lo * hi) == pytest.approx(v_ode, rel=0.01)


@pytest.mark.parametrize("target", ["pair", "wall"])
def test_undamped_collision_energy(tmp_path, pairs, target):
    """e_rest = 1 (no damping), mu_F = 0: a Hertz collision (gamma = 0) returns its energy to
    1e-6 of KE0 at dt = dt_C/8 (measured: velocity Verlet's error, 2e-5 at dt_C and 0.1 m/s,
    4e-8 at dt_C/8, i.e. it converges with dt); an adhesive one loses exactly Marshall's
    separation work W = 0.936 F_C delta_C (release at -delta_C), up to the step in which the
    contact forms and breaks: |d(e^2)| <= 4 F_C dt / (M v)."""
    free = {"e_rest": 1.0, "muF": 0.0, "theta_crit": 0.0}
    for v in (0.1, 1.0):
        e_coarse, _ = collide(tmp_path, v, target, gamma=0.0, **free)
        e, separated = collide(tmp_path, v, target, gamma=0.0, dtC=DT / 8, **free)
        assert separated and e**2 == pytest.approx(1.0, abs=1e-6)
        assert abs(e**2 - 1) < abs(e_coarse**2 - 1)
    pair = pairs[target]
    F_C, _, d_C = jkr.jkr_scales(pair.R, pair.E_star, pair.gamma)
    W = jkr.separation_work(-1.0) * F_C * d_C
    for v in (0.05, 0.2):
        e, separated = collide(tmp_path, v, target, **free)
        assert separated
        tol = 4 * F_C * DT / (pair.M * v)
        assert e**2 == pytest.approx(1.0 - W / (0.5 * pair.M * v**2), abs=tol)


# ---------------------------------------------------------------------------------------
# single contacts driven by prescribed velocities (no integrator: the atoms do not move)

def marshall_lammps(variables=(), table1=True):
    """A LAMMPS instance with the plugin loaded and, with ``table1``, the deck variables of
    inputs/table1.lmp (``contact marshall``; ``variables`` = (name, value) overrides)."""
    from lammps_plugin import contact_plugin, new_lammps

    L = new_lammps()
    contact_plugin.load(L)
    if table1:
        L.command(f"variable inputs index {INPUTS_DIR}")
        L.command("variable contact index marshall")
        for k, v in variables:
            L.command(f"variable {k} index {v}")
        L.file(str(INPUTS_DIR / "table1.lmp"))
    return L


def two_spheres(delta, contact_vars=(), wall=False):
    """LAMMPS with two Table I spheres overlapping by ``delta`` along x (or one sphere on the
    wall), no time integration; returns (lmp, r_pc)."""
    L = marshall_lammps(contact_vars)
    rpc = float(L.extract_variable("rpc"))
    L.commands_string("""
units si
atom_style sphere
boundary m m m
region box block -1e-4 1e-4 -1e-4 1e-4 -1e-4 1e-4 units box
create_box 1 box
""")
    if wall:
        L.command(f"create_atoms 1 single 0 0 {rpc - delta:.17g} units box")
    else:
        L.command(f"create_atoms 1 single {-(rpc - delta / 2):.17g} 0 5e-5 units box")
        L.command(f"create_atoms 1 single {rpc - delta / 2:.17g} 0 5e-5 units box")
    L.commands_string("""
set group all diameter ${dpc} density ${rho_lmp}
velocity all set 0 0 0 units box
include ${inputs}/contact_model.lmp
compute pairs all property/local patom1 patom2
compute pforce all pair/local dist force p1 p2 p3 p4 p5 p6 p7 p8 p9
timestep ${dtC}
thermo 0
""")
    if wall:
        L.file(str(INPUTS_DIR / "wall.lmp"))
    return L, rpc


def pair_row(L):
    """[dist, F_n, Ft(3), |Ft|, Fr(3), |Fr|, M_twist] of the only pair (zeros when the pair
    is beyond the cutoff r_i + r_j + delta_C and compute pair/local lists it no more)."""
    from lammps import LMP_STYLE_LOCAL, LMP_TYPE_ARRAY

    L.command("run 0 post no")
    a = np.array(L.numpy.extract_compute("pforce", LMP_STYLE_LOCAL, LMP_TYPE_ARRAY))
    a = a.reshape(-1, 11)
    return a[0] if len(a) else np.zeros(11)


def table1_pair(delta):
    """JKR state of a Table I pair at overlap delta: (R, M, E*, G*, F_C, a0, d_C, a, F_ne)."""
    E, nu, gamma, rp, rpc, rho = 1e10, 0.33, 0.010, 10e-6, 10.3e-6, 2500.0
    R, m = rpc / 2, 4 / 3 * math.pi * rp**3 * rho
    Es, Gs = jkr.effective_modulus(E, nu), jkr.effective_shear_modulus(E, nu)
    F_C, a0, d_C = jkr.jkr_scales(R, Es, gamma)
    ah = jkr.ahat_from_overlap(delta / d_C)
    return dict(R=R, M=m / 2, Es=Es, Gs=Gs, F_C=F_C, a0=a0, d_C=d_C, a=ah * a0, ahat=ah,
                F_ne=F_C * float(jkr.force_from_ahat(ah)))


def test_force_separation_curve_and_release():
    """A pair touched, pressed to 2 delta_C and pulled apart quasi-statically (positions set,
    no damping): the normal force follows F_ne(a(delta)) of App. A on loading and unloading,
    with no force before first touch, tension down to delta = -delta_C and none beyond."""
    ref = table1_pair(0.0)
    d_C = ref["d_C"]
    L, rpc = two_spheres(-0.5 * d_C, [("e_rest", 1.0)])
    try:
        def at(delta):
            L.command(f"set atom 1 x {-(rpc - delta / 2):.17g}")
            L.command(f"set atom 2 x {rpc - delta / 2:.17g}")
            L.command("run 1 post no")   # a step creates/keeps/releases the contact
            return pair_row(L)[1]
        approach = np.array([-0.5, -0.2, 0.05, 0.3, 0.8, 1.4, 2.0])
        unload = np.linspace(2.0, -0.98, 26)
        f_app = [at(x * d_C) for x in approach]
        f_unl = [at(x * d_C) for x in unload]
        f_gone = at(-1.02 * d_C)
        f_back = at(-0.5 * d_C)      # once released, no force until the next geometric touch
    finally:
        L.close()
    for x, f in zip(approach, f_app):
        want = 0.0 if x < 0 else table1_pair(x * d_C)["F_ne"]
        assert f == pytest.approx(want, rel=1e-8, abs=1e-12 * ref["F_C"]), x
    for x, f in zip(unload, f_unl):
        assert f == pytest.approx(table1_pair(x * d_C)["F_ne"], rel=1e-8), x
    assert min(f_unl) == pytest.approx(-ref["F_C"], rel=1e-2)       # the tensile maximum -F_C
    assert f_unl[-1] < -0.3 * ref["F_C"]                            # still in tension at -0.98 d_C
    assert f_gone == 0.0 and f_back == 0.0


def test_sliding_stick_to_slip():
    """A held contact sheared at u: |F_t| = 8 G* a u t (spring, eta = 0) until
    mu_F |F_ne + 2 F_C|, then stays at the limit."""
    delta = 1.0 * table1_pair(0.0)["d_C"]
    ref = table1_pair(delta)
    L, _ = two_spheres(delta, [("e_rest", 1.0)])
    u = 1e-3
    try:
        L.command(f"set atom 2 vy {u}")
        kT = 8 * ref["Gs"] * ref["a"]
        crit = 0.3 * abs(ref["F_ne"] + 2 * ref["F_C"])
        n_slip = crit / (kT * u * DT)
        rows = []
        for n in (int(0.3 * n_slip), int(0.8 * n_slip), int(1.5 * n_slip), int(3 * n_slip)):
            L.command(f"run {n - sum(r[0] for r in rows)} post no")
            rows.append((n, pair_row(L)))
    finally:
        L.close()
    for n, row in rows:
        want = min(kT * u * DT * n, crit)
        assert row[5] == pytest.approx(want, rel=1e-9), (n, n_slip)
        assert row[3] == pytest.approx(row[5], rel=1e-12)     # drags atom 1 along atom 2's +y motion


def test_rolling_stick_to_slip():
    """Pure rolling (omega_1 = -omega_2 normal to n, no sliding): rolling moment
    k_R xi_R with k_R = 4 F_C (a/a0)^(3/2), xi_R = R |omega_1 - omega_2| t, up to
    k_R theta_crit R; no sliding force, no twist."""
    delta = 0.5 * table1_pair(0.0)["d_C"]
    ref = table1_pair(delta)
    L, _ = two_spheres(delta, [("e_rest", 1.0)])
    w = 1e-1
    try:
        L.command(f"set atom 1 omega 0 0 {w}")
        L.command(f"set atom 2 omega 0 0 {-w}")
        kR = 4 * ref["F_C"] * ref["ahat"] ** 1.5
        xi_dot = ref["R"] * 2 * w
        n_slip = 0.01 * ref["R"] / (xi_dot * DT)
        rows = []
        for n in (int(0.5 * n_slip), int(2 * n_slip)):
            L.command(f"run {n - sum(r[0] for r in rows)} post no")
            rows.append((n, pair_row(L)))
    finally:
        L.close()
    for n, row in rows:
        moment = ref["R"] * row[9]                 # |torque| = R |F_r|
        want = kR * min(xi_dot * DT * n, 0.01 * ref["R"])
        assert moment == pytest.approx(want, rel=1e-9), n
        assert row[5] == pytest.approx(0.0, abs=1e-12 * ref["F_C"]) and row[10] == 0.0


def test_twisting_stick_to_slip():
    """Twisting (omega_1 = -omega_2 along n): moment k_Q Omega, k_Q = k_T a^2 / 2,
    until (3 pi a / 16) mu_F |F_ne + 2 F_C|."""
    delta = 2.0 * table1_pair(0.0)["d_C"]
    ref = table1_pair(delta)
    L, _ = two_spheres(delta, [("e_rest", 1.0)])
    w = 10.0
    try:
        L.command(f"set atom 1 omega {w} 0 0")
        L.command(f"set atom 2 omega {-w} 0 0")
        kQ = 0.5 * 8 * ref["Gs"] * ref["a"] * ref["a"] ** 2
        crit = 3 * math.pi * ref["a"] / 16 * 0.3 * abs(ref["F_ne"] + 2 * ref["F_C"])
        n_slip = crit / (kQ * 2 * w * DT)
        rows = []
        for n in (int(0.5 * n_slip), int(2 * n_slip)):
            L.command(f"run {n - sum(r[0] for r in rows)} post no")
            rows.append((n, pair_row(L)))
    finally:
        L.close()
    for n, row in rows:
        assert abs(row[10]) == pytest.approx(min(kQ * 2 * w * DT * n, crit), rel=1e-9), n
        assert row[9] == pytest.approx(0.0, abs=1e-20)


def test_wall_is_the_pair_limit():
    """A sphere on the wall at overlap delta feels the JKR force of R = r_pc (the wall as a
    sphere of infinite radius and mass, the same material), read from fix wall's vector."""
    E, nu, gamma = 1e10, 0.33, 0.010
    F_C, a0, d_C = jkr.jkr_scales(10.3e-6, jkr.effective_modulus(E, nu), gamma)
    for x in (0.5, 2.0):
        L, _ = two_spheres(x * d_C, [("e_rest", 1.0)], wall=True)
        try:
            L.command("run 0 post no")
            fz = L.extract_fix("wall", 0, 1, 1)
        finally:
            L.close()
        want = F_C * float(jkr.force_from_ahat(jkr.ahat_from_overlap(x)))
        assert fz == pytest.approx(want, rel=1e-8)


def test_newton_third_law_and_angular_momentum():
    """In a 50-sphere agglomerate with random velocities and spins, the contact forces sum
    to zero and so do the torques about the origin (contact point at r_i - delta/2)."""
    L = marshall_lammps()
    try:
        L.commands_string(f"""
units si
atom_style sphere
boundary m m m
read_data {INPUTS_DIR}/agglomerates/agglomerate_seed1.data
set group all diameter ${{dpc}} density ${{rho_lmp}}
include ${{inputs}}/contact_model.lmp
velocity all create 1e-3 4 dist gaussian units box
fix nve all nve/sphere
timestep ${{dtC}}
thermo 0
run 200
set group all omega 30 -20 10
run 50
""")
        n = L.extract_global("nlocal")
        x = np.array(L.numpy.extract_atom("x")[:n])
        f = np.array(L.numpy.extract_atom("f")[:n])
        t = np.array(L.numpy.extract_atom("torque")[:n])
    finally:
        L.close()
    scale = np.abs(f).sum()
    assert scale > 0
    assert np.abs(f.sum(axis=0)).max() <= 1e-12 * scale
    ang = np.cross(x, f).sum(axis=0) + t.sum(axis=0)
    assert np.abs(ang).max() <= 1e-12 * (np.abs(np.cross(x, f)).sum() + np.abs(t).sum())


def test_relaxed_agglomerate_stays_at_rest(tmp_path):
    """The shipped agglomerate (relaxed with this model) kept at rest for 25 us: no contact
    forms or breaks and the kinetic energy per particle stays below the relaxation's 1e-19 J."""
    from lammps_plugin.runner import run_deck

    res = run_deck(INPUTS_DIR / "restructure.lmp", {"charged": 0, "tmax": 2.5e-5, "dump_every": 5000,
                                                    "thermo_every": 1000}, tmp_path / "rest", progress=False,
                   keep_open=True)
    L = res.lmp
    try:
        ke = float(L.get_thermo("ke")) + float(L.extract_compute("erot", 0, 0))
        n = L.extract_global("nlocal")
    finally:
        L.close()
    assert ke / n < 1e-19
    from lammps.formats import LogFile

    log = LogFile(str(tmp_path / "rest" / "log.lammps"))
    nc = np.concatenate([np.asarray(run["v_ncontacts"]) for run in log.runs])
    assert len(set(nc.tolist())) == 1


def test_bad_input_names_the_keyword():
    cases = [("pair_coeff * * E 1e10 nu 0.33 gamma 0.01 e 0.7 mu 0.3", "theta_crit is missing"),
             ("pair_coeff * * E 1e10 nu 0.33 gamma 0.01 e 1.5 mu 0.3 theta_crit 0.01", "e = 1.5 must be in (0, 1]"),
             ("pair_coeff * * E 1e10 nu 0.33 gamma 0.01 e 0.7 mu 0.3 theta_crit 0.01 stiff 2", "unknown keyword 'stiff'"),
             ("fix w all wall/marshall zplane 0.0 nu 0.7", "nu = 0.7 must be in (-1, 0.5)"),
             ("fix w all wall/marshall 0.0", "zplane")]
    for cmd, msg in cases:
        L = marshall_lammps(table1=False)
        try:
            L.commands_string("units si\natom_style sphere\nregion b block 0 1 0 1 0 1\ncreate_box 1 b\n"
                              "pair_style marshall")
            with pytest.raises(Exception, match=msg.replace("(", r"\(").replace(")", r"\)")):
                L.command(cmd)
        finally:
            L.close()


@pytest.mark.parametrize("cmd, msg", [("neighbor 1e-10 nsq", "neighbor skin"),          # skin < delta_C
                                      ("set atom 1 diameter 0.0", "atom 1 has radius 0 m")])  # point particle
def test_setup_checks_name_the_problem(cmd, msg):
    L, _ = two_spheres(0.0)
    try:
        L.command(cmd)
        with pytest.raises(Exception, match=msg):
            L.command("run 0")
    finally:
        L.close()


def _local_rows(L):
    """Per-pair rows (id1, id2, dist, F_n, |F_t|, |F_r|, M_twist) of observe.lmp's computes, sorted."""
    from lammps import LMP_STYLE_LOCAL, LMP_TYPE_ARRAY

    ids = np.array(L.numpy.extract_compute("pairs", LMP_STYLE_LOCAL, LMP_TYPE_ARRAY)).reshape(-1, 2)
    val = np.array(L.numpy.extract_compute("pforce", LMP_STYLE_LOCAL, LMP_TYPE_ARRAY)).reshape(-1, 5)
    rows = np.hstack([np.sort(ids, axis=1), val])
    return rows[np.lexsort((rows[:, 1], rows[:, 0]))]


def test_restart_restores_contact_histories(tmp_path):
    """write_restart in the middle of an impact, read back through the deck's resume path in a
    new LAMMPS instance: every pair's normal, sliding, rolling and twisting force (which depend on
    the stored displacements) and the wall's force equal the original ones at that step."""
    from lammps_plugin.runner import run_deck

    base = {"vim": 0.25, "gap0": 1e-7, "tmax": 2e-5, "settle_window": 0, "dump_every": 100000,
            "thermo_every": 100000}
    res = run_deck(INPUTS_DIR / "impact.lmp", base, tmp_path / "a", progress=False, keep_open=True)
    L = res.lmp
    try:
        L.command(f"write_restart {tmp_path / 'mid.restart'}")
        L.command("run 0 post no")
        ref, wall_ref = _local_rows(L), [L.extract_fix("wall", 0, 1, k) for k in (0, 1)]
    finally:
        L.close()
    assert (ref[:, 4] > 0).sum() > 10 and wall_ref[0] > 0      # sliding contacts and wall contacts exist
    res = run_deck(INPUTS_DIR / "impact.lmp", {**base, "resume": tmp_path / "mid.restart"}, tmp_path / "b",
                   progress=False, keep_open=True)
    L = res.lmp
    try:
        assert res.summary["steps"] == 0
        got, wall_got = _local_rows(L), [L.extract_fix("wall", 0, 1, k) for k in (0, 1)]
    finally:
        L.close()
    np.testing.assert_array_equal(got[:, :2], ref[:, :2])
    # the JKR inversion is solved to 1e-12 of sqrt(a/a0) from the last s (marshall_law.h), so a
    # force recomputed from another warm start agrees to ~1e-11 F_C (F_C = 4.854e-7 N)
    np.testing.assert_allclose(got[:, 2:], ref[:, 2:], rtol=1e-12, atol=1e-10 * 4.854e-7)
    assert wall_got == pytest.approx(wall_ref, rel=1e-12)


def test_without_a_compiler_the_default_scene_falls_back(tmp_path):
    """No C++ compiler: the default run says so in one line and uses contact lammps; asking for
    contact marshall explicitly stops with that reason (exit 2, no traceback)."""
    import json
    import os
    import subprocess
    import sys

    from conftest import ROOT

    env = dict(os.environ, CXX=str(tmp_path / "no-such-compiler"))
    run = [sys.executable, str(ROOT / "driver" / "run.py"), "inputs/impact.lmp", "-var", "tmax", "1e-7",
           "--no-progress"]
    out = subprocess.run(run + ["--out", str(tmp_path / "fb")], env=env, cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    lines = [ln for ln in out.stderr.splitlines() if "plugin" in ln]
    assert len(lines) == 1 and "uses contact lammps" in lines[0]
    assert json.loads((tmp_path / "fb" / "summary.json").read_text())["variables"]["contact"] == "lammps"
    out = subprocess.run(run + ["-var", "contact", "marshall", "--out", str(tmp_path / "ex")], env=env, cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip().startswith("error: contact: marshall needs the compiled contact plugin")


def test_histories_follow_their_atoms_through_sorting(tmp_path):
    """LAMMPS's spatial sort every 50 steps (reorders the local atoms, hence the per-atom
    history arrays) changes nothing but the summation order: 20 us into an impact (contacts
    sliding, rolling, on the wall) positions agree to 1e-12 of the agglomerate size and every
    pair force to 1e-6 of F_C (compute pair/local recomputes the force from the current state:
    a 1e-16 m difference of position moves it by k_n 1e-16 m ~ 1.5e-13 N = 3e-7 F_C), where a
    history lost at a reordering would reset its spring (a change of order F_t ~ 1e-8 N)."""
    from lammps_plugin.runner import run_deck

    base = {"vim": 0.25, "gap0": 1e-7, "tmax": 2e-5, "settle_window": 0, "dump_every": 100000,
            "thermo_every": 100000}
    out = {}
    for name, hook in (("plain", None), ("sorted", lambda L: L.command("atom_modify sort 50 0.0"))):
        res = run_deck(INPUTS_DIR / "impact.lmp", base, tmp_path / name, progress=False, keep_open=True,
                       setup_hook=hook)
        L = res.lmp
        try:
            n = L.extract_global("nlocal")
            ids = np.array(L.numpy.extract_atom("id")[:n])
            x = np.array(L.numpy.extract_atom("x")[:n])[np.argsort(ids)]
            out[name] = (x, _local_rows(L), ids)
        finally:
            L.close()
    assert not np.array_equal(out["sorted"][2], np.sort(out["sorted"][2]))   # the sort did reorder
    x0, r0, _ = out["plain"]
    x1, r1, _ = out["sorted"]
    assert np.abs(x1 - x0).max() < 1e-12 * 1e-4
    np.testing.assert_array_equal(r1[:, :2], r0[:, :2])
    assert (r0[:, 4] > 0).sum() > 10
    np.testing.assert_allclose(r1[:, 3:], r0[:, 3:], rtol=0, atol=1e-6 * 4.854e-7)


def test_unknown_contact_model_is_refused(tmp_path):
    from lammps_plugin.runner import DeckError, run_deck

    with pytest.raises(DeckError, match="contact: value 'hertz' is not allowed; allowed: marshall, lammps"):
        run_deck(INPUTS_DIR / "impact.lmp", {"contact": "hertz", "tmax": 1e-7}, tmp_path, progress=False)


@pytest.mark.parametrize("vrand", [0.05, 2.0])
def test_the_simd_batch_is_the_scalar_law(vrand):
    """A step's adhesive contacts are evaluated in SIMD lanes (marshall_lanes.h), a setup's
    (`run 0`) by the scalar law of marshall_law.h.  With positions and velocities held (no
    integrator), a step leaves the forces and torques of its updated histories; `run 0`
    recomputes them from the same positions, velocities and stored histories with the scalar
    law: they agree to round-off (1e-15 of the largest, measured; bound 1e-12).  The bed
    (benchmarks/contact_bed.lmp, 256 spheres on the wall) was first shaken for 400 steps at
    `vrand` per velocity component: contacts in every regime, made and broken at 2 m/s."""
    from lammps_plugin import contact_plugin, new_lammps

    L = new_lammps()
    try:
        for k, v in dict(plugin=contact_plugin.plugin_path(), nx=8, nz=4, vrand=vrand, steps=400,
                         inputs=INPUTS_DIR).items():
            L.command(f"variable {k} index {v}")
        L.file(str(INPUTS_DIR.parent / "benchmarks" / "contact_bed.lmp"))
        L.command("unfix nve")
        L.command("run 1 post no")
        n = L.extract_global("nlocal")
        step = [np.array(L.numpy.extract_atom(q)[:n]) for q in ("f", "torque")]
        L.command("run 0 post no")
        setup = [np.array(L.numpy.extract_atom(q)[:n]) for q in ("f", "torque")]
    finally:
        L.close()
    for a, b in zip(step, setup):
        assert np.abs(a).max() > 0
        assert np.abs(a - b).max() <= 1e-12 * np.abs(a).max()
