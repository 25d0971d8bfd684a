"""Per-run impact statistics: contact-sign counting (Eq. 32) and a real run read from its dumps."""

import numpy as np
import pytest

from conftest import INPUTS

from lammps_plugin.postprocess import impact_stats

COLS = ["c_pairs[1]", "c_pairs[2]", "c_pforce[1]", "c_pforce[2]", "c_pforce[3]", "c_pforce[4]", "c_pforce[5]"]


def frame(pairs):
    return np.array([[i, j, 2.06e-5, 1e-9 if on else 0.0, 0, 0, 0] for i, j, on in pairs], dtype=float)


def test_same_and_opposite_sign_contacts_and_f_C():
    s = impact_stats.ImpactStats.__new__(impact_stats.ImpactStats)
    s.n = 4
    s.charges = np.array([1.0, 2.0, -1.0, -3.0])
    s.steps, s.n_agg, s.n_id, s.n_op = [], [], [], []
    s.count(0, COLS, frame([(1, 2, 1), (2, 3, 1), (3, 4, 1), (1, 4, 0)]))   # id: 1-2, 3-4; op: 2-3
    s.count(1, COLS, frame([(1, 2, 0), (2, 3, 1), (3, 4, 0), (1, 4, 1)]))   # op: 2-3, 1-4
    assert (s.n_id, s.n_op, s.n_agg) == ([2, 0], [1, 2], [1, 2])
    f_id = (s.n_id[-1] - s.n_id[0]) / s.n_id[0]
    f_op = (s.n_op[-1] - s.n_op[0]) / s.n_op[0]
    assert (f_id, f_op) == (-1.0, 1.0)


@pytest.mark.filterwarnings("error::UserWarning")   # no library warning reaches the user
def test_stats_of_a_real_charged_run(tmp_path):
    """Two real runs of seed 1 (kappa_p = 1), 20 us each: launched 10 um above the wall it is still
    one agglomerate at the end, with seed 1's own R_g and D_f (docs/agglomerates.md: 3.584, 2.86);
    launched 1 um above it hits the wall at 4 us and breaks up, and Theta_fr is Eq. 25 of the
    fragments counted from the contact dump."""
    from lammps_plugin.runner import run_deck

    base = {"charged": 1, "kappa_p": 1, "tmax": 2e-5, "dump_every": 2000}
    run_deck(INPUTS / "impact.lmp", {**base, "gap0": 1e-5}, tmp_path / "whole", progress=False)
    s = impact_stats.ImpactStats(tmp_path / "whole")
    r = s.run().results
    assert s.n_agg == [1] * len(s.n_agg) and r["theta_fr"] == 0.0 and r["largest_fragment"] == 50
    assert r["rg_largest_over_rpc"] == pytest.approx(3.584, abs=0.005)
    assert r["df_largest"] == pytest.approx(2.86, abs=0.02)
    # the agglomerate of seed 1 has 71 contacts, 25 positive and 25 negative particles
    assert s.n_id[0] + s.n_op[0] == 71 and (s.charges > 0).sum() == 25
    # free flight restructures it only slightly: U_inter moves by a few per cent of U0
    assert abs(r["dU_over_U0"]) < 0.2

    run_deck(INPUTS / "impact.lmp", {**base, "gap0": 1e-6}, tmp_path / "hit", progress=False)
    s = impact_stats.ImpactStats(tmp_path / "hit")
    r = s.run().results
    assert s.n_agg[0] == 1 and r["n_agg"] == s.n_agg[-1] > 5 and r["n_agg_max"] == max(s.n_agg)
    assert r["theta_fr"] == pytest.approx((r["n_agg"] - 1) / 49, rel=1e-12)
    assert r["largest_fragment"] < 50
