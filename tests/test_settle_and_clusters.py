"""The stop rule ("nothing changes any more") and cluster counting on hand-built contact lists."""

import numpy as np
import pytest

from lammps_plugin.runner import _settled

from lammps_plugin.postprocess import clusters


def test_settled_needs_a_full_quiet_window():
    quiet = [(t * 1e-4, 18, 1.0 + 1e-5 * np.sin(t)) for t in range(30)]
    assert _settled(quiet, 2e-3)
    assert not _settled(quiet[:15], 2e-3)           # window not yet covered
    broke = quiet[:-3] + [(q[0], 17, q[2]) for q in quiet[-3:]]
    assert not _settled(broke, 2e-3)                # a contact changed
    hot = [(t, n, ke * (1 + 0.01 * (i % 2))) for i, (t, n, ke) in enumerate(quiet)]
    assert not _settled(hot, 2e-3)                  # kinetic energy still changing
    # at rest: relative noise on ~1e-34 J is no change (floor = 1e-9 of the first energy)
    rest = [(0.0, 75, 1e-12)] + [(t * 1e-4, 75, 1e-34 * (1 + (t % 3))) for t in range(1, 30)]
    assert _settled(rest, 2e-3)


def test_cluster_counts_on_hand_built_graphs():
    chain = np.array([[k, k + 1] for k in range(1, 10)])          # 1-2-...-10
    assert clusters.n_clusters(chain, 10)[0] == 1
    two = np.array([[1, 2], [2, 3], [4, 5]])
    assert clusters.n_clusters(two, 6)[0] == 3                   # {1,2,3}, {4,5}, {6}
    assert clusters.n_clusters(np.zeros((0, 2), int), 5)[0] == 5


def test_bonds_are_pairs_carrying_force():
    cols = ["c_pairs[1]", "c_pairs[2]", "c_pforce[1]", "c_pforce[2]", "c_pforce[3]", "c_pforce[4]", "c_pforce[5]"]
    rows = np.array([[1, 2, 2.06e-5, 1e-9, 0, 0, 0],       # compressed contact
                     [2, 3, 2.0601e-5, -4e-7, 0, 0, 0],    # tensile contact beyond zero overlap
                     [3, 4, 2.07e-5, 0, 0, 0, 0]])         # neighbours, not touching
    np.testing.assert_array_equal(clusters.bonds(cols, rows), [[1, 2], [2, 3]])


def test_fragmentation_ratio_limits():
    assert clusters.fragmentation_ratio(1, 50) == 0.0
    assert clusters.fragmentation_ratio(50, 50) == 1.0
    with pytest.raises(ValueError, match="n_agg"):
        clusters.fragmentation_ratio(51, 50)


@pytest.mark.parametrize("contact", ["marshall", "lammps"])
@pytest.mark.parametrize("frac, bonded", [(0.9, True), (1.1, False)])
def test_bond_rule_matches_lammps_at_the_pull_off_distance(tmp_path, frac, bonded, contact):
    """Three spheres in LAMMPS (Table I, the deck's contact model): 1-2 touched and then pulled
    to a surface separation of `frac` times the model's pull-off distance (Marshall: delta_C;
    LAMMPS's jkr: delta_C/9^(1/3)); 3 far away.  Read back from the per-contact dump, the bond
    rule gives 2 clusters just inside the pull-off distance (the contact survives) and 3 just
    outside; geometry alone (d > 2 r_pc) would say 3 in both cases."""
    from lammps_plugin import new_lammps
    from lammps_plugin.jkr import LAMMPS_RELEASE_FRACTION, effective_modulus, jkr_scales
    from lammps_plugin.runner import INPUTS_DIR

    L = new_lammps()
    if contact == "marshall":
        from lammps_plugin import contact_plugin

        contact_plugin.load(L)
    try:
        for cmd in [f"variable inputs index {INPUTS_DIR}", f"variable contact index {contact}",
                    f"include {INPUTS_DIR}/table1.lmp",
                    "units si", "atom_style sphere", "boundary m m m",
                    "region box block -1e-4 1e-4 -1e-4 1e-4 -1e-4 1e-4 units box", "create_box 1 box",
                    "create_atoms 1 single -10.29e-6 0 0 units box", "create_atoms 1 single 10.29e-6 0 0 units box",
                    "create_atoms 1 single 0 6e-5 0 units box",
                    "set group all diameter ${dpc} density ${rho_lmp}", f"include {INPUTS_DIR}/contact_model.lmp",
                    "fix nve all nve/sphere", "timestep ${dtC}", "run 0"]:       # overlap 20 nm: in contact
            L.command(cmd)
        rpc = float(L.extract_variable("rpc"))
        E, nu, gamma = (float(L.extract_variable(k)) for k in ("E", "nu", "gamma"))
        fraction = 1.0 if contact == "marshall" else LAMMPS_RELEASE_FRACTION
        pull_off = fraction * jkr_scales(rpc / 2, effective_modulus(E, nu), gamma)[2]
        sep = frac * pull_off
        for cmd in [f"set atom 1 x {-(rpc + sep / 2)}", f"set atom 2 x {rpc + sep / 2}",
                    "velocity all set 0 0 0 units box",
                    "compute pairs all property/local patom1 patom2",
                    "compute pforce all pair/local dist force p4 p8 p9",
                    f"dump c all local 1 {tmp_path}/contacts.dump c_pairs[1] c_pairs[2] c_pforce[1] c_pforce[2] "
                    "c_pforce[3] c_pforce[4] c_pforce[5]", "dump_modify c format float %.10g", "run 0"]:
            L.command(cmd)
    finally:
        L.close()
    (step, cols, rows), = list(clusters.read_local_dump(tmp_path / "contacts.dump"))
    if bonded:   # listed, at the separation we set, carrying the tensile JKR force
        assert rows[0, 2] - 2 * rpc == pytest.approx(sep, rel=1e-3) and rows[0, 3] < 0
    else:        # beyond the pair cutoff LAMMPS lists the pair no more, or with zero force
        assert len(rows) == 0 or np.all(rows[:, 3:] == 0)
    assert clusters.n_clusters(clusters.bonds(cols, rows), 3)[0] == (2 if bonded else 3)
