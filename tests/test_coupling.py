"""The fix-external coupling: charged particles in LAMMPS feel the right electrostatic forces."""
import math

import numpy as np
import pytest


from lammps_plugin.coupling import EPS0, PatchIntersectionError
from lammps_plugin.runner import INPUTS_DIR, run_deck

RP = 10e-6


def thermo_rows(log):
    """The run's thermo table (lammps.formats.LogFile through impact_stats.thermo), columns in the
    deck's order: step time ke dist vrel ncontacts f_bem."""
    from lammps_plugin.postprocess.impact_stats import thermo

    cols = thermo(log.parent)
    assert len(cols) == 7, list(cols)
    return np.column_stack(list(cols.values()))


def test_opposite_charges_attract_touch_and_stick(tmp_path):
    res = run_deck(INPUTS_DIR / "two_spheres.lmp", {"kappa_p": 1.0, "sigma1": 5e-5, "sigma2": -5e-5,
                                                    "tmax": 5e-4}, tmp_path, progress=False)
    assert res.summary["bem_mode"] == "coulomb"       # kappa_p = kappa_0: no patches, no GMRES
    assert res.summary["n_bem_updates"] == 200000 // 40 + 1
    rows = thermo_rows(tmp_path / "log.lammps")
    assert rows[-1, 5] == 1                            # one JKR contact at the end
    assert rows[-1, 3] == pytest.approx(2 * 10.3e-6, abs=5e-9)   # at contact distance (nm JKR overlap)
    assert abs(rows[-1, 4]) < 1e-6                     # stuck: no relative motion
    q = 4 * math.pi * RP**2 * 5e-5
    assert rows[-1, 6] == pytest.approx(-q * q / (4 * math.pi * EPS0 * rows[-1, 3]), rel=1e-6)


def test_like_charges_repel_with_coulomb_energy_balance(tmp_path):
    """Released at rest, like charges fly apart; 1/2 mu v^2 = q^2/(4 pi eps0) (1/d0 - 1/d)."""
    d0 = 21e-6
    run_deck(INPUTS_DIR / "two_spheres.lmp", {"kappa_p": 1.0, "sigma1": 5e-5, "sigma2": 5e-5,
                                                    "d0": d0, "tmax": 4e-5, "bem_every": 1}, tmp_path,
                   progress=False)
    rows = thermo_rows(tmp_path / "log.lammps")
    d, v = rows[-1, 3], rows[-1, 4]
    assert d > d0 and v > 0
    q = 4 * math.pi * RP**2 * 5e-5
    m = 4 / 3 * math.pi * RP**3 * 2500
    predicted = math.sqrt(2 * q * q / (4 * math.pi * EPS0) * (1 / d0 - 1 / d) / (m / 2))
    assert v == pytest.approx(predicted, rel=1e-4)      # velocity Verlet, force updated every step


def _held_coulomb_pair(d0, q, mu, every, dt=2.5e-9, t_end=4e-5):
    """Two point charges parting from rest, integrated here by LAMMPS's velocity Verlet with
    the Coulomb force re-evaluated every `every` steps and held in between: (d, v) at t_end."""
    force = lambda d: q * q / (4 * math.pi * EPS0 * d * d)  # noqa: E731
    d, v = d0, 0.0
    held = force(d)
    for k in range(round(t_end / dt)):
        v += 0.5 * dt * held / mu
        d += dt * v
        if (k + 1) % every == 0:
            held = force(d)
        v += 0.5 * dt * held / mu
    return d, v


def test_held_forces_lag_by_half_an_update(tmp_path):
    """Forces held for 40 steps (dt_E = 1e-7 s, the paper's rule) lag the exact ones by ~dt_E/2:
    the repulsion falls as the spheres part, so the held force is the larger one and the pair
    ends farther apart and faster.  LAMMPS + the coupling against an independent integration of
    the same scheme (velocity Verlet, force held for N steps), for N = 1 and 40: the speed-up and
    the extra separation agree to the printed digits (thermo: 7 significant digits)."""
    out = {}
    d0 = 21e-6
    for every in (1, 40):
        run_deck(INPUTS_DIR / "two_spheres.lmp", {"kappa_p": 1.0, "sigma1": 5e-5, "sigma2": 5e-5,
                                                  "d0": d0, "tmax": 4e-5, "bem_every": every},
                 tmp_path / f"e{every}", progress=False)
        out[every] = thermo_rows(tmp_path / f"e{every}" / "log.lammps")[-1, 3:5]
    (d1, v1), (d40, v40) = out[1], out[40]
    q = 4 * math.pi * RP**2 * 5e-5
    mu = 4 / 3 * math.pi * RP**3 * 2500 / 2
    (r1, u1), (r40, u40) = (_held_coulomb_pair(d0, q, mu, n) for n in (1, 40))
    assert v40 - v1 == pytest.approx(u40 - u1, rel=5e-3)
    assert d40 - d1 == pytest.approx(r40 - r1, rel=5e-3)
    assert 0 < d40 - d1 <= 40 * 2.5e-9 * v1


def test_patch_shell_intersection_stops_with_named_atoms(tmp_path):
    with pytest.raises(PatchIntersectionError, match=r"step \d+: patch shells of atoms 1 and 2 intersect"):
        run_deck(INPUTS_DIR / "two_spheres.lmp", {"kappa_p": 1.0, "d0": 20.7e-6, "v0": 60.0, "dtC": 5e-10,
                                                  "tmax": 2e-8, "bem_every": 1}, tmp_path, progress=False)


def test_neutral_scene_never_imports_the_bem(tmp_path):
    import subprocess
    import sys

    code = ("import sys; from lammps_plugin.runner import run_deck, INPUTS_DIR; "
            f"run_deck(INPUTS_DIR / 'impact.lmp', {{'tmax': 1e-6}}, r'{tmp_path}', progress=False); "
            "print('lammps_plugin.bem' in sys.modules, 'lammps_plugin.coupling' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[-2:] == ["False", "False"]


def test_charges_follow_eq23_and_are_in_the_dump(tmp_path):
    from lammps_plugin.charges import exponential_surface_charges

    res = run_deck(INPUTS_DIR / "impact.lmp", {"charged": 1, "kappa_p": 1.0, "tmax": 1e-6, "charge_seed": 7,
                                               "dump_every": 100}, tmp_path, progress=False)
    assert res.summary["bem_mode"] == "coulomb"
    lines = (tmp_path / "atoms.dump").read_text().split("ITEM: ATOMS")[1].strip().splitlines()
    q = np.array([float(l.split()[-1]) for l in lines[1:51]])
    sig = exponential_surface_charges(50, 5e-6, 7)
    np.testing.assert_allclose(q, 4 * math.pi * RP**2 * sig, rtol=1e-9)
    assert (sig > 0).sum() == 25 and (sig < 0).sum() == 25


def test_exponential_distribution_statistics():
    from lammps_plugin.charges import exponential_surface_charges

    s = np.concatenate([exponential_surface_charges(50, 1.0, k) for k in range(400)])
    # |sigma|/sigma0 ~ Exp(0.87): mean 1/0.87 = 1.149, P(|s| > 2) = exp(-1.74) = 0.1755
    assert np.abs(s).mean() == pytest.approx(1 / 0.87, rel=0.02)       # 20,000 samples: SE 0.7 %
    assert (np.abs(s) > 2).mean() == pytest.approx(math.exp(-1.74), abs=0.01)
    np.testing.assert_array_equal(exponential_surface_charges(50, 5e-6, 3), exponential_surface_charges(50, 5e-6, 3))
    with pytest.raises(ValueError, match="sigma0"):
        exponential_surface_charges(50, -1.0, 3)


def test_bad_bem_settings_are_refused(tmp_path):
    from lammps_plugin.runner import DeckError

    with pytest.raises(DeckError, match=r"kappa_p: value .* allowed: > 0"):
        run_deck(INPUTS_DIR / "impact.lmp", {"charged": 1, "kappa_p": -2}, tmp_path, progress=False)
    with pytest.raises(DeckError, match=r"charged: value .* allowed: 0 or 1"):
        run_deck(INPUTS_DIR / "impact.lmp", {"charged": 2}, tmp_path, progress=False)


def test_charged_impact_injects_the_bem_forces(tmp_path):
    """50 particles, kappa_p = 10, 2000 steps through the driver: the forces LAMMPS holds in
    fix external equal lammps_plugin.bem.solve on the same positions (to the GMRES tolerance)."""
    from lammps_plugin import bem

    res = run_deck(INPUTS_DIR / "impact.lmp", {"charged": 1, "kappa_p": 10, "tmax": 5e-6, "gap0": 1e-6,
                                               "dump_every": 1000}, tmp_path, progress=False, keep_open=True)
    L = res.lmp
    try:
        s = res.summary
        assert s["bem_mode"] == "bem" and s["n_bem_updates"] == 2000 // 40 + 1
        assert s["gmres_residual_max"] <= 1e-4 and s["gmres_iterations_max"] >= 1
        n = L.extract_global("nlocal")
        ids = np.array(L.numpy.extract_atom("id")[:n])
        order = np.argsort(ids)
        x = np.array(L.numpy.extract_atom("x")[:n])[order]          # positions at the last update (step 2000)
        q = np.array(L.numpy.extract_atom("q")[:n])[order]
        injected = np.array(L.numpy.fix_external_get_force("bem")[:n])[order]  # what LAMMPS adds each step
    finally:
        L.close()
    ref = bem.solve(x, np.full(50, RP), q, 10.0, n_patches=392, tol=1e-8)
    scale = np.abs(ref.forces).max()
    assert np.abs(injected - ref.forces).max() <= 2e-3 * scale
    assert abs(s["u_inter_last_J"] - ref.interaction_energy) <= 2e-3 * abs(ref.interaction_energy)
