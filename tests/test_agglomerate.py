"""Agglomerates from centripetal packing (Sec. II E): reproducible and with the paper's structure."""
import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from lammps_plugin import agglomerate as A
from lammps_plugin.runner import INPUTS_DIR, run_deck

SHIPPED = sorted((INPUTS_DIR / "agglomerates").glob("agglomerate_seed*.data"))


def test_five_seeds_shipped():
    assert [p.name for p in SHIPPED] == [f"agglomerate_seed{s}.data" for s in range(1, 6)]


def test_fractal_dimension_limits():
    # a straight chain of touching spheres: D_f -> 1
    chain = np.array([[2.0 * k, 0, 0] for k in range(-40, 41)])
    df, _ = A.fractal_dimension(chain, np.full(len(chain), 1.0))
    assert df == pytest.approx(1.0, abs=0.1)
    # a simple-cubic block of touching spheres cut to a ball: D_f -> 3
    g = np.arange(-8, 9) * 2.0
    cube = np.array(np.meshgrid(g, g, g)).reshape(3, -1).T
    ball = cube[np.linalg.norm(cube, axis=1) <= 16.0]
    df, _ = A.fractal_dimension(ball, np.full(len(ball), 1.0))
    assert df == pytest.approx(3.0, abs=0.1)
    assert A.radius_of_gyration(np.array([[1.0, 0, 0], [-1.0, 0, 0]])) == pytest.approx(1.0)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_agglomerate_structure(path):
    d = A.read_data(path)
    s = A.stats(d.positions, d.radii)
    assert s.n == 50
    # paper: R_g/r_pc = 3.64; our five seeds scatter by ~1 %, 5 % catches a wrong packing
    assert s.rg_over_rpc == pytest.approx(3.64, rel=0.05)
    # paper: D_f = 2.82 +- 0.03; seed-to-seed scatter here ~0.05, allow 3 of those
    assert s.fractal_dimension == pytest.approx(2.82, abs=0.15)
    # one agglomerate: the contact graph is connected; coordination of an adhesive packing
    pairs = A.contact_pairs(d.positions, d.radii)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(50, 50))
    assert connected_components(g, directed=False)[0] == 1
    assert 2.0 <= 2 * len(pairs) / 50 <= 4.0
    # overlaps are JKR-sized (nm), far below the buffer layer 0.3 um
    dist = np.linalg.norm(d.positions[pairs[:, 0]] - d.positions[pairs[:, 1]], axis=1)
    assert (2 * d.radii[0] - dist).max() < 1e-8


BIGGER = {500: (7.84, 815), 1000: (9.79, 1676), 5000: (16.61, 8839), 10000: (20.80, 18160)}


@pytest.mark.parametrize("n", sorted(BIGGER))
def test_bigger_packings_are_one_body_as_documented(n):
    """The shipped 500-10,000-primary packings (docs/agglomerates.md's table): one connected body
    of touching primaries (the deck keeps the largest cluster), compact (D_f near 3), JKR-sized
    overlaps, and the R_g and contact count the table states."""
    d = A.read_data(INPUTS_DIR / "agglomerates" / f"agglomerate_np{n}_seed1.data")
    m = len(d.radii)
    pairs = A.contact_pairs(d.positions, d.radii)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    assert connected_components(g, directed=False)[0] == 1
    assert n - 5 <= m <= n                                   # 3 of 5,000 never attached
    rg, contacts = BIGGER[n]
    assert A.radius_of_gyration(d.positions) / d.radii.mean() == pytest.approx(rg, abs=0.005)
    assert len(pairs) == contacts
    assert 2.85 <= A.fractal_dimension(d.positions, d.radii)[0] <= 3.05
    dist = np.linalg.norm(d.positions[pairs[:, 0]] - d.positions[pairs[:, 1]], axis=1)
    assert (2 * d.radii[0] - dist).max() < 1e-8


def test_packing_is_reproducible(tmp_path):
    """Re-running the deck with seed 1 reproduces the shipped file (LAMMPS is deterministic on 1 rank).
    The shipped packings were made with `contact lammps`; they are kept (see docs/agglomerates.md):
    at rest they are equilibria of the plugin's model too (test_contact_marshall)."""
    out = tmp_path / "agg1.data"
    res = run_deck(INPUTS_DIR / "agglomerate.lmp", {"seed": 1, "out": out, "contact": "lammps"}, tmp_path / "run",
                   progress=False)
    assert res.summary["steps"] < 2_000_000  # the relaxation stopped on the kinetic-energy criterion
    new, ref = A.read_data(out), A.read_data(INPUTS_DIR / "agglomerates" / "agglomerate_seed1.data")
    np.testing.assert_allclose(new.positions, ref.positions, rtol=0, atol=1e-15)


def test_packing_with_the_marshall_model_has_the_papers_structure(tmp_path):
    """Seed 1 packed with the plugin (the paper's contact model): one connected agglomerate with
    the paper's R_g/r_pc = 3.64 and D_f = 2.82 within the seed-to-seed scatter (as above)."""
    out = tmp_path / "agg1m.data"
    run_deck(INPUTS_DIR / "agglomerate.lmp", {"seed": 1, "out": out, "contact": "marshall"}, tmp_path / "run",
             progress=False)
    d = A.read_data(out)
    s = A.stats(d.positions, d.radii)
    assert s.rg_over_rpc == pytest.approx(3.64, rel=0.05)
    assert s.fractal_dimension == pytest.approx(2.82, abs=0.15)
    pairs = A.contact_pairs(d.positions, d.radii)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(50, 50))
    assert connected_components(g, directed=False)[0] == 1


def test_loose_primaries_are_deleted(tmp_path):
    """inputs/largest_cluster.lmp (the packing's last step): of a touching pair, a touching
    triple and a lone sphere only the triple stays, renumbered 1..3; with nothing loose the
    atoms and their IDs are untouched."""
    from lammps_plugin import contact_plugin, new_lammps

    def run(spheres):
        L = new_lammps()
        contact_plugin.load(L)
        try:
            L.command(f"variable inputs index {INPUTS_DIR}")
            L.command("variable contact index marshall")
            L.file(str(INPUTS_DIR / "table1.lmp"))
            d = float(L.extract_variable("dpc"))
            L.commands_string("units si\natom_style sphere\nboundary m m m\n"
                              "region box block -1e-3 1e-3 -1e-3 1e-3 -1e-3 1e-3 units box\ncreate_box 1 box")
            for x, y in spheres:
                L.command(f"create_atoms 1 single {x * d:.17g} {y * d:.17g} 0 units box")
            L.commands_string("set group all diameter ${dpc} density ${rho_lmp}\n"
                              f"include {INPUTS_DIR}/contact_model.lmp\n"
                              f"include {INPUTS_DIR}/largest_cluster.lmp")
            n = L.get_natoms()
            tags = np.sort(np.array(L.numpy.extract_atom("id")[:n]))
            x = np.array(L.numpy.extract_atom("x")[:n])[np.argsort(np.array(L.numpy.extract_atom("id")[:n]))]
            return n, tags, x / d
        finally:
            L.close()

    # overlap 1e-4 d: touching; the pair 10 d away, the lone sphere 20 d away
    triple = [(0, 0), (0.9999, 0), (0.9999 * 2, 0)]
    n, tags, x = run([(10, 0), (10.9999, 0), *triple, (0, 20)])
    assert n == 3 and list(tags) == [1, 2, 3]
    np.testing.assert_allclose(x[:, 0], [0, 0.9999, 1.9998], atol=1e-12)
    n, tags, x = run([(0, 20), *triple])  # the lone sphere is atom 1: the triple renumbered 1..3
    assert n == 3 and list(tags) == [1, 2, 3]
    np.testing.assert_allclose(x[:, 0], [0, 0.9999, 1.9998], atol=1e-12)
    n, tags, x = run(triple[::-1])       # nothing loose: IDs and positions kept
    assert n == 3 and list(tags) == [1, 2, 3]
    np.testing.assert_allclose(x[:, 0], [1.9998, 0.9999, 0], atol=1e-12)
