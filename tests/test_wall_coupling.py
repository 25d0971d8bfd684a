"""The electrostatic wall in a LAMMPS run (inputs/impact.lmp -var wall_kappa / efield, issue 23):
a charged sphere falls into its image as energy conservation says, the forces LAMMPS applies
are the solver's, and what cannot work is refused with one line."""
import math
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from lammps_plugin.constants import EPS0
from lammps_plugin.runner import INPUTS_DIR, DeckError, run_deck

RPC = 10.3e-6          # collision radius r_p + dbl [m]


def one_sphere(tmp_path):
    f = tmp_path / "one.data"
    f.write_text("one sphere\n\n1 atoms\n1 atom types\n\n-1e-4 1e-4 xlo xhi\n-1e-4 1e-4 ylo yhi\n"
                 f"-1e-4 1e-4 zlo zhi\n\nAtoms # sphere\n\n1 1 {2 * RPC!r} 2287.8541483829 0 0 0 0 0 0\n")
    return str(f)


def state(lmp):
    n = lmp.extract_global("nlocal")
    x = np.array(lmp.numpy.extract_atom("x")[:n])
    v = np.array(lmp.numpy.extract_atom("v")[:n])
    q = np.array(lmp.numpy.extract_atom("q")[:n])
    m = np.array(lmp.numpy.extract_atom("rmass")[:n])
    return x, v, q, m


def test_charge_falls_into_its_image_with_energy_conserved(tmp_path):
    """kappa_p = kappa_0 (Coulomb mode) over a grounded plane, released ~at rest 5 um above it:
    1/2 m v^2 = q^2/(16 pi eps0) (1/h - 1/h0), h the centre height (the point image at -h); the
    callback every step (velocity Verlet's own error, ~1e-4 as for two charges)."""
    gap0 = 5e-6
    res = run_deck(INPUTS_DIR / "impact.lmp", {"data": one_sphere(tmp_path), "charged": 1, "kappa_p": 1.0,
                                               "wall_kappa": "inf", "vim": 1e-9, "gap0": gap0, "tmax": 1e-4,
                                               "bem_every": 1, "sigma0": 2e-5, "settle_window": 0},
                   tmp_path / "run", progress=False, keep_open=True)
    try:
        assert res.summary["bem_mode"] == "coulomb" and res.summary["bem_settings"]["wall_kappa"] == math.inf
        x, v, q, m = state(res.lmp)
    finally:
        res.lmp.close()
    h0, h = gap0 + RPC, x[0, 2]
    assert h < h0 - 1e-8 and v[0, 2] < 0                                     # pulled down
    ke = 0.5 * m[0] * v[0, 2] ** 2
    assert ke == pytest.approx(q[0] ** 2 / (16 * math.pi * EPS0) * (1 / h - 1 / h0), rel=3e-4)
    assert abs(v[0, 0]) + abs(v[0, 1]) == 0.0
    # the wall is pulled up by the charge's image force (thermo v_bem_fwall, summary)
    Fw = q[0] ** 2 / (16 * math.pi * EPS0 * h * h)
    assert res.summary["wall_force_last_N"] == pytest.approx(Fw, rel=1e-4)
    from lammps_plugin.postprocess.impact_stats import thermo
    assert thermo(tmp_path / "run")["v_bem_fwall"][-1] == pytest.approx(Fw, rel=1e-4)


def test_injected_forces_are_the_solvers_with_a_dielectric_wall(tmp_path):
    """kappa_p = 10 over a glass-like wall (kappa_w = 5) with an applied field: the force LAMMPS
    holds in fix external is lammps_plugin.bem.solve's at the same position (GMRES tolerance)."""
    from lammps_plugin import bem

    res = run_deck(INPUTS_DIR / "impact.lmp", {"data": one_sphere(tmp_path), "charged": 1, "kappa_p": 10.0,
                                               "wall_kappa": 5, "efield": -3e5, "gap0": 1e-6, "tmax": 1e-6,
                                               "settle_window": 0}, tmp_path / "run", progress=False, keep_open=True)
    L = res.lmp
    try:
        assert res.summary["bem_mode"] == "bem" and res.summary["n_bem_updates"] >= 400 // 40
        x, _, q, _ = state(L)
        injected = np.array(L.numpy.fix_external_get_force("bem")[:1])
    finally:
        L.close()
    r = bem.solve(x, [RPC - 0.3e-6], q, 10.0, wall_kappa=5.0, external_field=[0, 0, -3e5])
    free = bem.solve(x, [RPC - 0.3e-6], q, 10.0, external_field=[0, 0, -3e5])
    assert injected[0] == pytest.approx(r.forces[0], rel=1e-4, abs=1e-4 * abs(r.forces[0, 2]))
    assert abs(r.forces[0, 2] - free.forces[0, 2]) > 0.05 * abs(r.forces[0, 2])   # the wall matters here


def test_patch_shell_reaching_the_wall_stops_with_the_atom_named(tmp_path):
    """A 1 nm buffer: the wall contact's overlap passes dbl, the patch shell reaches the plane."""
    from lammps_plugin.coupling import PatchIntersectionError

    with pytest.raises(PatchIntersectionError, match=r"step \d+: the patch shell of atom 1 reaches the wall "
                                                      r"plane z = 0 m"):
        run_deck(INPUTS_DIR / "impact.lmp", {"data": one_sphere(tmp_path), "charged": 1, "kappa_p": 1.0,
                                             "wall_kappa": "inf", "vim": 0.25, "gap0": 1e-8, "tmax": 2e-6,
                                             "dbl": 1e-9, "radii": "data", "settle_window": 0},
                 tmp_path / "run", progress=False)


@pytest.mark.parametrize("over, msg", [
    ({"charged": 1, "wall_kappa": "glass"}, r"wall_kappa: value 'glass' is not allowed; allowed: none \(an inert "
                                            r"wall\), inf \(a grounded conductor\) or a number > 0"),
    ({"charged": 1, "wall_kappa": "-3"}, r"wall_kappa: value '-3' is not allowed"),
    ({"charged": 0, "wall_kappa": "inf"}, r"wall_kappa: inf needs the electrostatics \(-var charged 1\)"),
    ({"charged": 0, "efield": "1e5"}, r"efield: 1e5 V/m needs the electrostatics"),
    ({"charged": 1, "efield": "strong"}, r"efield: value 'strong' is out of range; allowed: a finite number"),
])
def test_bad_wall_settings_are_refused(tmp_path, over, msg):
    with pytest.raises(DeckError, match=msg):
        run_deck(INPUTS_DIR / "impact.lmp", over, tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


def test_wall_refusal_is_one_line_from_the_command_line(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "driver" / "run.py"), "--out", str(tmp_path / "r"),
                          "-var", "wall_kappa", "metal", "-var", "charged", "1"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        "error: wall_kappa: value 'metal' is not allowed; allowed: none (an inert wall), inf (a grounded "
        "conductor) or a number > 0 (a dielectric)"]
