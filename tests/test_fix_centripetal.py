"""fix centripetal (the packing load of Sec. II E) against LAMMPS's own addforce and Newton.

References nobody here wrote: `fix addforce` with the atom-style variables inputs/agglomerate.lmp
used before (same forces to the last bit), the uniformly accelerated motion r(t) = r0 - a t^2/2
(velocity Verlet integrates a constant force exactly), and momentum: the net force of a
symmetric pair is zero.
"""
import numpy as np
import pytest

from lammps_plugin import contact_plugin, new_lammps

A = 98.1  # 10 g [m/s^2]


def marshall_lammps():
    L = new_lammps()
    contact_plugin.load(L)
    return L


def _box(L, n=0, seed=7):
    L.commands_string("""
units si
atom_style sphere
boundary m m m
region box block -1e-4 1e-4 -1e-4 1e-4 -1e-4 1e-4 units box
create_box 1 box
""")
    if n:
        L.command(f"create_atoms 1 random {n} {seed} NULL units box")
        L.command("set group all diameter 1e-6 density 2500")
    L.command("pair_style zero 1e-6")
    L.command("pair_coeff * *")


def _forces(L):
    return np.array(L.numpy.extract_atom("f")[: L.get_natoms()], copy=True)


def test_forces_are_addforce_to_the_last_bit():
    L = marshall_lammps()
    try:
        _box(L, n=300)
        # one atom at the centre: no force there (addforce's +1e-30 gives 0 as well)
        L.command("create_atoms 1 single 0 0 0 units box")
        L.command("set atom 301 diameter 2e-6 density 1000")
        L.command(f"fix pull all centripetal {A} 0 0 0")
        L.command("run 0")
        mine = _forces(L)
        L.command("unfix pull")
        L.commands_string(f"""
variable rr atom sqrt(x*x+y*y+z*z)+1.0e-30
variable fx atom -{A}*mass*x/v_rr
variable fy atom -{A}*mass*y/v_rr
variable fz atom -{A}*mass*z/v_rr
fix pull all addforce v_fx v_fy v_fz
run 0
""")
        ref = _forces(L)
        assert np.array_equal(mine, ref)
        x = np.array(L.numpy.extract_atom("x")[:301])
        m = np.array(L.numpy.extract_atom("rmass")[:301])
        # magnitude m a, direction toward the centre
        assert np.allclose(np.linalg.norm(mine[:300], axis=1), A * m[:300], rtol=1e-14)
        assert np.all(np.einsum("ij,ij->i", mine[:300], x[:300]) < 0)
        assert np.all(mine[300] == 0.0)
    finally:
        L.close()


def test_uniformly_accelerated_fall_and_energy():
    """A sphere released at rest 20 um from an off-origin centre: r(t) = r0 - a t^2/2 to rounding;
    the fix's scalar is m a |r - c| and the total energy ke + that is conserved."""
    L = marshall_lammps()
    try:
        _box(L)
        c = np.array([1e-5, -2e-5, 3e-6])
        d = np.array([2.0, -1.0, 2.0]) / 3.0 * 2e-5  # |d| = 20 um
        L.command(f"create_atoms 1 single {c[0] + d[0]:.17g} {c[1] + d[1]:.17g} {c[2] + d[2]:.17g} units box")
        L.command("set group all diameter 1e-6 density 2500")
        L.command(f"fix pull all centripetal {A} {c[0]:.17g} {c[1]:.17g} {c[2]:.17g}")
        L.command("fix nve all nve/sphere")
        L.command("timestep 1e-5")
        L.command("thermo_style custom step ke f_pull")
        L.command("run 0")
        m = float(L.numpy.extract_atom("rmass")[0])
        e0 = L.get_thermo("ke") + L.get_thermo("f_pull")
        assert L.get_thermo("f_pull") == pytest.approx(m * A * 2e-5, rel=1e-14)
        L.command("run 50")  # t = 0.5 ms: falls 12.3 um of its 20
        t = 50 * 1e-5
        x = np.array(L.numpy.extract_atom("x")[0])
        r = np.linalg.norm(x - c)
        assert r == pytest.approx(2e-5 - 0.5 * A * t * t, rel=1e-12)
        assert np.allclose((x - c) / r, d / 2e-5, atol=1e-12)  # straight toward the centre
        assert L.get_thermo("ke") + L.get_thermo("f_pull") == pytest.approx(e0, rel=1e-12)
    finally:
        L.close()


@pytest.mark.parametrize("cmd, msg", [
    ("fix p all centripetal 98.1 0 0", "expected 'fix ID group centripetal a x0 y0 z0'"),
    ("fix p all centripetal -1 0 0 0", "a = -1 is not allowed; allowed: an acceleration >= 0"),
    ("fix p all centripetal 98.1 0 -1e999 0", "Floating point number -1e999 .* is out of range"),  # LAMMPS's own
    ("fix p all centripetal ten 0 0 0", "Expected floating point parameter instead of 'ten'"),  # LAMMPS's own
])
def test_bad_input_names_the_argument(cmd, msg):
    L = marshall_lammps()
    try:
        _box(L)
        with pytest.raises(Exception, match=msg.replace("(", r"\(").replace(")", r"\)")):
            L.command(cmd)
    finally:
        L.close()
