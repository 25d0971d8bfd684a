"""The adaptive BEM update rule (lammps_plugin/update_rule.py): re-solve only after relative motion."""
import math

import numpy as np
import pytest

from lammps_plugin.coupling import EPS0
from lammps_plugin.runner import INPUTS_DIR, run_deck
from lammps_plugin.update_rule import needs_update, relative_motion

RP = 10e-6


def _cluster(seed=0, n=12):
    rng = np.random.default_rng(seed)
    return rng.uniform(-4 * RP, 4 * RP, (n, 3)) * 3


def test_rigid_translation_is_no_motion():
    x = _cluster()
    r = np.full(len(x), RP)
    assert relative_motion(x + np.array([3e-6, -1e-5, 2e-4]), x, r, RP) <= 1e-9
    assert not needs_update(x + 1e-3, x, r, RP, 1e-3)


def test_rigid_rotation_is_motion():
    """A rotation of the whole set turns the forces with it: the lab-frame forces are stale."""
    x = _cluster()
    c, s = math.cos(0.01), math.sin(0.01)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    m = relative_motion(x @ R.T, x, np.full(len(x), RP), RP)
    # |dr_ij| = 2 sin(th/2) |r_ij,perp| <= th |r_ij|; the measure divides by |r_ij| - rp < |r_ij|
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)[np.triu_indices(len(x), 1)]
    assert 0.5 * 0.01 < m <= 0.01 * (d / (d - RP)).max()


def test_touching_pair_measures_displacement_in_rp():
    x0 = np.array([[0.0, 0, 0], [2.06 * RP, 0, 0]])
    x1 = x0.copy()
    x1[1, 1] += 0.002 * RP
    m = relative_motion(x1, x0, np.full(2, RP), RP)
    assert m == pytest.approx(0.002 / 1.06, rel=1e-9)
    assert needs_update(x1, x0, np.full(2, RP), RP, 1e-3) and not needs_update(x1, x0, np.full(2, RP), RP, 3e-3)
    assert needs_update(x0, x0, np.full(2, RP), RP, 0.0)       # eps = 0: every callback
    assert needs_update(x0, None, np.full(2, RP), RP, 1e-2)    # no previous solve


def test_adaptive_rule_keeps_coulomb_energy_balance_with_few_solves(tmp_path):
    """Like charges released at rest, callback every step, re-solve once the pair moved by
    1e-3 of (d - rp): the held force is at most ~2e-3 too large, so v stays within 1e-3 of
    the energy balance 1/2 mu v^2 = q^2/(4 pi eps0) (1/d0 - 1/d) -- with < 10 % of the solves."""
    d0, steps = 21e-6, 16000
    res = run_deck(INPUTS_DIR / "two_spheres.lmp", {"kappa_p": 1.0, "sigma1": 5e-5, "sigma2": 5e-5, "d0": d0,
                                                    "tmax": steps * 2.5e-9, "bem_every": 1, "bem_adapt": 1e-3},
                   tmp_path, progress=False)
    log = (tmp_path / "log.lammps").read_text().splitlines()
    rows = [[float(p) for p in ln.split()] for ln in log if len(ln.split()) == 7 and ln.split()[0].isdigit()]
    d, v = rows[-1][3], rows[-1][4]
    q = 4 * math.pi * RP**2 * 5e-5
    m = 4 / 3 * math.pi * RP**3 * 2500
    exact = math.sqrt(2 * q * q / (4 * math.pi * EPS0) * (1 / d0 - 1 / d) / (m / 2))
    s = res.summary
    assert s["n_bem_updates"] + s["n_bem_skipped"] == steps + 1
    assert s["n_bem_updates"] < steps / 10
    assert v == pytest.approx(exact, rel=1e-3)
    assert v > exact          # held forces are those of a smaller separation: too large


def test_bem_adapt_range_is_checked(tmp_path):
    from lammps_plugin.runner import DeckError

    with pytest.raises(DeckError, match=r"bem_adapt: value .* allowed: in \[0, 0.1\]"):
        run_deck(INPUTS_DIR / "impact.lmp", {"charged": 1, "bem_adapt": 0.5}, tmp_path, progress=False)
