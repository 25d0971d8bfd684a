"""Per-run impact statistics: contact-sign counting (Eq. 32) and a real run read from its dumps."""

import numpy as np
import pytest

from conftest import INPUTS

from lammps_plugin.postprocess import clusters, impact_stats

COLS = ["c_pairs[1]", "c_pairs[2]", "c_pforce[1]", "c_pforce[2]", "c_pforce[3]", "c_pforce[4]", "c_pforce[5]"]


def frame(pairs):
    return np.array([[i, j, 2.06e-5, 1e-9 if on else 0.0, 0, 0, 0] for i, j, on in pairs], dtype=float)


def count(charges, ids, pairs):
    """(N_id, N_op, N_agg) of one hand-built contacts.dump frame, as ImpactStats counts a frame."""
    b = clusters.bond_indices(COLS, frame(pairs), np.asarray(ids))
    return (*impact_stats.sign_counts(charges, b), clusters.components(b, len(ids))[0])


@pytest.mark.parametrize("ids", [[1, 2, 3, 4], [101, 102, 103, 104], [3, 7, 40, 41]])
def test_same_and_opposite_sign_contacts_and_f_C(ids):
    """Four atoms with charges +1, +2, -1, -3 (by id order), whatever their ids."""
    q = np.array([1.0, 2.0, -1.0, -3.0])
    a, b, c, d = ids
    first = count(q, ids, [(a, b, 1), (b, c, 1), (c, d, 1), (a, d, 0)])   # id: a-b, c-d; op: b-c
    last = count(q, ids, [(a, b, 0), (b, c, 1), (c, d, 0), (a, d, 1)])    # op: b-c, a-d
    assert first == (2, 1, 1) and last == (0, 2, 2)
    assert impact_stats.contact_change(last[0], first[0]) == -1.0
    assert impact_stats.contact_change(last[1], first[1]) == 1.0
    assert np.isnan(impact_stats.contact_change(3, 0))                    # N_0 = 0: undefined
    with pytest.raises(ValueError, match="names atom 99"):                # an atom the dumps lack
        count(q, ids, [(a, 99, 1)])


def test_adhesion_force_of_equal_and_unequal_pairs():
    """F_C = 3 pi gamma R, R = r_i r_j/(r_i + r_j): r_pc/2 for equal particles."""
    r = np.array([10.3e-6])
    assert impact_stats.adhesion_force(0.01, r, r)[0] == pytest.approx(3 * np.pi * 0.01 * 10.3e-6 / 2, rel=1e-14)
    assert impact_stats.adhesion_force(0.01, r, 3 * r)[0] == pytest.approx(3 * np.pi * 0.01 * 0.75 * 10.3e-6,
                                                                          rel=1e-14)


@pytest.mark.filterwarnings("error::UserWarning")   # no library warning reaches the user
def test_stats_of_a_real_charged_run(tmp_path):
    """Two real runs of seed 1 (kappa_p = 1), 20 us each: launched 10 um above the wall it is still
    one agglomerate at the end, with seed 1's own R_g and D_f (docs/agglomerates.md: 3.584, 2.86);
    launched 1 um above it hits the wall at 4 us and breaks up, and Theta_fr is Eq. 25 of the
    fragments counted from the contact dump."""
    from lammps_plugin.runner import run_deck

    base = {"charged": 1, "kappa_p": 1, "tmax": 2e-5, "dump_every": 2000}
    run_deck(INPUTS / "impact.lmp", {**base, "gap0": 1e-5}, tmp_path / "whole", progress=False)
    s = impact_stats.ImpactStats.from_run(tmp_path / "whole")
    r = s.run().row()
    n_agg = s.results.n_agg
    assert list(n_agg) == [1] * len(n_agg) and r["theta_fr"] == 0.0 and r["largest_fragment"] == 50
    assert r["rg_largest_over_rpc"] == pytest.approx(3.584, abs=0.005)
    assert r["df_largest"] == pytest.approx(2.86, abs=0.02)
    # the agglomerate of seed 1 has 71 contacts, 25 positive and 25 negative particles
    assert s.results.n_id[0] + s.results.n_op[0] == 71 and (s.charges > 0).sum() == 25
    assert (s.results.n_id0, s.results.n_op0) == (s.results.n_id[0], s.results.n_op[0])
    # free flight restructures it only slightly: U_inter moves by a few per cent of U0
    assert abs(r["dU_over_U0"]) < 0.2
    # in flight towards the wall at v_im = 0.25 m/s: nothing on the wall, no rebound
    assert r["n_on_wall"] == 0
    assert r["v_largest_z"] == pytest.approx(-0.25, rel=1e-3) and r["v_rebound_largest"] == pytest.approx(-0.25, rel=1e-3)

    run_deck(INPUTS / "impact.lmp", {**base, "gap0": 1e-6}, tmp_path / "hit", progress=False)
    s = impact_stats.ImpactStats.from_run(tmp_path / "hit")
    r = s.run().row()
    n_agg = s.results.n_agg
    assert n_agg[0] == 1 and r["n_agg"] == n_agg[-1] > 5 and r["n_agg_max"] == max(n_agg)
    assert r["theta_fr"] == pytest.approx((r["n_agg"] - 1) / 49, rel=1e-12)
    assert r["largest_fragment"] < 50
    assert 0 < r["n_on_wall"] < 50 and r["v_rebound_largest"] > -0.25        # it reached the wall and stopped
