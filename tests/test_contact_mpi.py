"""pair marshall + fix wall/marshall on several MPI ranks: contact histories kept beside the
neighbor list, moved through per-atom partner lists (reverse communication of ghosts with
newton on), carried across ranks and box faces, into restart files and back on another
number of ranks; no cap on contacts per atom.

The scene is benchmarks/contact_bed.lmp: a simple-cubic bed of touching Table I spheres,
lifted off the wall, periodic in x and y, random velocities of 0.5 m/s per component and a
drift of 20 m/s in x, so that in 10 us every atom crosses the box (and every rank boundary)
once.  Atoms are named by their lattice site (create_atoms numbers them by rank).

Tolerance: the chaos floor, measured in each test as the deviation that a 1e-10 m/s change of
the drift (a 1e-15 m displacement after the run) causes on one rank.  Different rank counts
change only the order of the force sums (~1e-16 relative), so they must stay below it; a
history lost or mangled at a migration resets a tangential spring, a change of order of the
contact's own displacement (~1e-9 m here), six orders above the floor.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT

BED = ROOT / "benchmarks" / "contact_bed.lmp"
SCENE = ["-var", "nx", "8", "-var", "nz", "6", "-var", "lift", "5e-5", "-var", "vrand", "0.05"]


def _bin(name):
    return str(Path(sys.executable).parent / name)


@pytest.fixture(scope="module")
def plugin():
    from lammps_plugin.contact_plugin import plugin_path

    return str(plugin_path())


def run_bed(plugin, tmp, name, ranks=1, deck=BED, **var):
    """Run `deck` on `ranks` MPI ranks; the state at its end, rows sorted by lattice site:
    site, x y z [m], v [m/s], omega [rad/s]."""
    out = tmp / name
    args = ["-var", "plugin", plugin, "-var", "write_out", "1", "-var", "restart_out", str(out), *SCENE]
    for k, v in var.items():
        args += ["-var", k, str(v)]
    cmd = [_bin("mpirun"), "-np", str(ranks), _bin("lmp"), "-in", str(deck), "-log", "none", "-screen", "none",
           *args]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    return np.loadtxt(f"{out}.dump", skiprows=9)


def deviation(a, b):
    np.testing.assert_array_equal(a[:, 0], b[:, 0])
    return np.abs(a[:, 1:4] - b[:, 1:4]).max()



def test_ranks_reproduce_one_rank_below_the_chaos_floor(plugin, tmp_path):
    ref = run_bed(plugin, tmp_path, "r1", 1, steps=4000, drift=20)
    floor = deviation(ref, run_bed(plugin, tmp_path, "r1p", 1, steps=4000, drift=20.0000000001))
    assert 1e-16 < floor < 1e-13     # the 1e-15 m perturbation, amplified a little by contacts
    start = run_bed(plugin, tmp_path, "r0", 1, steps=0, drift=20)
    moved = np.abs(ref[:, 1] - start[:, 1])
    assert np.median(moved) > 8 * 20.6e-6    # every atom crossed the box (8 sites) and the ranks
    for ranks, newton in ((2, "on"), (4, "on"), (2, "off")):
        got = run_bed(plugin, tmp_path, f"r{ranks}{newton}", ranks, steps=4000, drift=20, newton=newton)
        assert deviation(ref, got) < 0.5 * floor, (ranks, newton)


RESUME = r"""
# continue benchmarks/contact_bed.lmp from its restart file, on any number of ranks
variable inputs index inputs
plugin load ${plugin}
read_restart ${restart_in}
fix site all property/atom i_site    # its values come back from the restart file
include ${inputs}/table1.lmp
comm_modify vel yes
neighbor 2.0e-6 bin
neigh_modify every 1 delay 0 check yes
include ${inputs}/wall_marshall.lmp
fix nve all nve/sphere
compute pl all pair/local p4 p8
compute pid all property/local patom1 patom2
run ${steps}
write_dump all custom ${restart_out}.dump i_site xu yu zu vx vy vz omegax omegay omegaz modify sort 1 format float %.17g
write_dump all local ${restart_out}.pairs c_pl[1] c_pl[2] c_pid[1] c_pid[2] modify format float %.17g
"""


def contacts(path):
    """{(id_lo, id_hi): (|F_t|, |F_r|) [N]} of a local dump of compute pair/local."""
    rows = np.loadtxt(path, skiprows=9, ndmin=2)
    return {(int(min(a, b)), int(max(a, b))): (ft, fr) for ft, fr, a, b in rows if ft or fr}


def test_restart_on_another_number_of_ranks_keeps_every_history(plugin, tmp_path):
    """write_restart on 2 ranks, read_restart on 1 (and 1 -> 3): every contact's tangential and
    rolling force comes back to 1e-12 (they are the stored springs; a lost history would give
    the dashpot's alone), pair_coeff from the restart file (restartinfo).  Continued for 2000
    steps, the run ends as far from an uninterrupted one as a restart on the same number of
    ranks does: LAMMPS's setup after read_restart evaluates the forces with the full-step
    velocities, the uninterrupted run with the half-step ones, so the damping forces of that
    one step differ (3.7e-14 m after 2000 steps here, measured); the two restarts agree to
    within the chaos floor."""
    deck = tmp_path / "resume.lmp"
    deck.write_text(RESUME)
    ref = run_bed(plugin, tmp_path, "ref", 1, steps=4000, drift=20)
    floor = deviation(ref, run_bed(plugin, tmp_path, "refp", 1, steps=4000, drift=20.0000000001))
    dev = {}
    for first, second in ((1, 1), (2, 1), (1, 3)):
        run_bed(plugin, tmp_path, f"half{first}", first, steps=2000, drift=20)
        before = contacts(tmp_path / f"half{first}.pairs")
        run_bed(plugin, tmp_path, f"back{first}{second}", second, deck=deck, steps=0,
                restart_in=tmp_path / f"half{first}")
        after = contacts(tmp_path / f"back{first}{second}.pairs")
        assert len(before) > 500 and after.keys() == before.keys()
        got = np.array([after[k] for k in before])
        want = np.array([before[k] for k in before])
        assert np.abs(want[:, 0]).max() > 1e-9      # the springs are loaded (F_C = 4.9e-7 N)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
        end = run_bed(plugin, tmp_path, f"cont{first}{second}", second, deck=deck, steps=2000,
                      restart_in=tmp_path / f"half{first}")
        dev[first, second] = deviation(ref, end)
    assert dev[1, 1] < 1e-12
    for k in ((2, 1), (1, 3)):
        assert abs(dev[k] - dev[1, 1]) < floor, (k, dev)


def test_no_cap_on_contacts_per_atom(plugin, tmp_path):
    """A sphere of 10 r_pc with 40 Table I spheres on its surface (overlap 10 nm, not touching
    each other): all 40 contacts are held, more than the 24 per atom of the old layout, and
    survive a re-neighboring at every step (compute pair/local: 40 nonzero normal forces on
    atom 1, from the stored histories)."""
    import lammps

    L = lammps.lammps(cmdargs=["-log", "none", "-screen", "none"])
    try:
        L.command(f"plugin load {plugin}")
        L.commands_string(f"""
units si
atom_style sphere
boundary f f f
variable inputs index {ROOT / 'inputs'}
include ${{inputs}}/table1.lmp
region box block -3e-4 3e-4 -3e-4 3e-4 -3e-4 3e-4 units box
create_box 1 box
""")
        rpc = L.extract_variable("rpc")
        n, big = 40, 10.0
        L.command("create_atoms 1 single 0 0 0 units box")
        for k in range(n):     # a Fibonacci sphere: neighbours ~5 r_pc apart
            z = 1 - 2 * (k + 0.5) / n
            r, phi = (1 - z * z) ** 0.5, 2.399963229728653 * k
            c = (big + 1.0) * rpc - 1e-8
            L.command(f"create_atoms 1 single {c * r * np.cos(phi):.17g} {c * r * np.sin(phi):.17g} "
                      f"{c * z:.17g} units box")
        L.commands_string(f"""
set group all diameter ${{dpc}} density ${{rho_lmp}}
set atom 1 diameter {2 * big * rpc:.17g}
include ${{inputs}}/contact_marshall.lmp
fix nve all nve/sphere
timestep ${{dtC}}
compute pl all pair/local force
compute pid all property/local patom1 patom2
""")
        L.command("run 10")
        L.command("neigh_modify every 1 delay 0 check no")    # a rebuild at every step
        L.command("run 10")
        force = np.array(L.numpy.extract_compute("pl", 2, 1))    # [N] per pair, repulsive > 0
        ids = np.array(L.numpy.extract_compute("pid", 2, 2)).reshape(-1, 2)
        mine = force[(ids[:, 0] == 1) | (ids[:, 1] == 1)]
        assert len(mine) == n and (mine != 0).all()
    finally:
        L.close()


def _thermo(text: str) -> np.ndarray:
    rows = []
    for block in text.split("   Step ")[1:]:
        for line in block.splitlines()[1:]:
            parts = line.split()
            if len(parts) != 4 or not parts[0].isdigit():
                break
            rows.append([float(p) for p in parts])
    return np.array(rows)


def test_hybrid_overlay_and_the_wall_on_two_ranks(plugin):
    """`pair_style hybrid/overlay marshall zero` gives the trajectory of plain `marshall` (pair
    zero adds nothing), on 2 ranks; fix wall/marshall finds the sub-style (force->pair_match)
    and its contact count is the sum over the ranks (the 36 spheres of the bottom layer)."""
    deck = ROOT / "tests" / "hybrid_bed.lmp"
    out = {}
    for h in (0, 1):
        res = subprocess.run([_bin("mpirun"), "-np", "2", _bin("lmp"), "-in", str(deck), "-log", "none", "-var",
                              "plugin", plugin, "-var", "hybrid", str(h)], cwd=ROOT, capture_output=True, text=True,
                             timeout=300)
        assert res.returncode == 0, res.stdout[-1500:]
        out[h] = _thermo(res.stdout)
    assert out[0].shape == (5, 4) and out[0][0, 2] == 36
    np.testing.assert_allclose(out[1], out[0], rtol=1e-12, atol=0)


def test_wall_in_a_periodic_dimension_is_refused(plugin):
    res = subprocess.run([_bin("lmp"), "-in", str(ROOT / "tests" / "hybrid_bed.lmp"), "-log", "none", "-var",
                          "plugin", plugin, "-var", "hybrid", "0", "-var", "boundary_z", "p"], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode != 0
    assert "fix wall/marshall: the box is periodic in z" in res.stdout + res.stderr
