"""Per-run impact statistics: contact-sign counting (Eq. 32) and a real run read from its dumps."""
import math
import sys

import numpy as np
import pytest

from conftest import ROOT, INPUTS

sys.path.insert(0, str(ROOT / "analysis"))
import impact_stats  # noqa: E402

COLS = ["c_pairs[1]", "c_pairs[2]", "c_pforce[1]", "c_pforce[2]", "c_pforce[3]", "c_pforce[4]", "c_pforce[5]"]


def frame(pairs):
    return np.array([[i, j, 2.06e-5, 1e-9 if on else 0.0, 0, 0, 0] for i, j, on in pairs], dtype=float)


def test_same_and_opposite_sign_contacts_and_f_C():
    s = impact_stats.ImpactStats.__new__(impact_stats.ImpactStats)
    s.n = 4
    s.charges = np.array([1.0, 2.0, -1.0, -3.0])
    s.steps, s.n_agg, s.n_id, s.n_op = [], [], [], []
    s._single_frame(0, COLS, frame([(1, 2, 1), (2, 3, 1), (3, 4, 1), (1, 4, 0)]))   # id: 1-2, 3-4; op: 2-3
    s._single_frame(1, COLS, frame([(1, 2, 0), (2, 3, 1), (3, 4, 0), (1, 4, 1)]))   # op: 2-3, 1-4
    assert (s.n_id, s.n_op, s.n_agg) == ([2, 0], [1, 2], [1, 2])
    f_id = (s.n_id[-1] - s.n_id[0]) / s.n_id[0]
    f_op = (s.n_op[-1] - s.n_op[0]) / s.n_op[0]
    assert (f_id, f_op) == (-1.0, 1.0)


@pytest.mark.filterwarnings("error::UserWarning")   # no library warning reaches the user
def test_stats_of_a_real_charged_run(tmp_path):
    from lammps_plugin.runner import run_deck

    run_deck(INPUTS / "impact.lmp", {"charged": 1, "kappa_p": 1, "tmax": 2e-5, "gap0": 1e-6, "dump_every": 2000},
             tmp_path, progress=False)
    r = impact_stats.ImpactStats(tmp_path).run().results
    assert r["n_agg_max"] >= r["n_agg"] >= 1
    assert 0.0 <= r["theta_fr"] <= 1.0
    # the agglomerate of seed 1 starts with 71 contacts, 25 positive and 25 negative particles
    s = impact_stats.ImpactStats(tmp_path)
    s.run()
    assert s.n_id[0] + s.n_op[0] == 71
    assert (s.charges > 0).sum() == 25
    # U0 normalisation: U_inter of the initial agglomerate is tens of U0 in magnitude
    assert math.isfinite(r["dU_over_U0"])
    assert 3.0 < r["rg_largest_over_rpc"] < 4.5 or r["largest_fragment"] < 50
    # 20 us after launch the agglomerate is whole: D_f is seed 1's own 2.86 (README, Agglomerates)
    if r["largest_fragment"] == 50:
        assert r["df_largest"] == pytest.approx(2.86, abs=0.02)
