"""A charged agglomerate at rest (inputs/restructure.lmp): the contact forces it settles to (Fig. 9, Eq. 28)."""

import numpy as np
import pytest

from conftest import INPUTS
from lammps_plugin.bem import BEMResolutionWarning
from lammps_plugin.runner import run_deck

from lammps_plugin.postprocess import contact_force_pdf


@pytest.fixture(scope="module")
def pooled(tmp_path_factory):
    base = tmp_path_factory.mktemp("rest")
    common = {"tmax": 2e-5, "dump_every": 8000, "thermo_every": 8000, "bem_every": 20, "bem_adapt": 3e-3}
    cases = {"neutral": {"charged": 0}, "k1": {"charged": 1, "kappa_p": 1},
             "k10": {"charged": 1, "kappa_p": 10, "npatch": 200}}
    runs = []
    for name, extra in cases.items():
        if name == "k10":    # 200 nodes (fast) do not resolve the packing's closest gap: warned
            with pytest.warns(BEMResolutionWarning, match=r"0\.0599 radii apart.*n_patches = 200"):
                run_deck(INPUTS / "restructure.lmp", {**common, **extra}, base / name, progress=False)
        else:
            run_deck(INPUTS / "restructure.lmp", {**common, **extra}, base / name, progress=False)
        runs.append(base / name)
    return contact_force_pdf.collect(runs), base


def test_neutral_forces_are_tiny_and_charged_ones_small(pooled):
    """Neutral: the packing's residual forces, |F_n|/F_C << 0.01 (paper: < 0.01).  Charged: much
    wider, yet |F_n|/F_C stays O(1e-2), far from the -1 needed to break a contact (Eq. 28)."""
    p, _ = pooled
    assert np.percentile(np.abs(p["neutral"]), 95) < 1e-3
    for case in ("kappa_p = 1", "kappa_p = 10"):
        assert p[case].std() > 10 * p["neutral"].std()
        assert np.abs(p[case]).max() < 0.2


def test_polarization_shifts_the_forces_to_compression(pooled):
    """kappa_p = 1 (pairwise Coulomb): roughly symmetric about zero; kappa_p = 10: polarization
    strengthens attraction and weakens repulsion, so most contacts are compressed (Fig. 8d/9)."""
    p, _ = pooled
    k1, k10 = p["kappa_p = 1"], p["kappa_p = 10"]
    assert abs(k1.mean()) < 0.25 * k1.std()
    assert k10.mean() > k1.mean() + 0.25 * k1.std()
    assert (k10 > 0).mean() > 0.6


def test_resting_agglomerate_needs_few_solves(pooled):
    """The adaptive rule: at rest almost nothing moves, so few of the 400 callbacks re-solve."""
    import json

    _, base = pooled
    s = json.loads((base / "k10" / "summary.json").read_text())
    assert s["n_bem_updates"] + s["n_bem_skipped"] == 8000 // 20 + 1
    assert s["n_bem_updates"] <= 20
