"""LAMMPS's contact model against theory: restitution e(v) and sticking velocity.

Collisions run through the real deck ``inputs/collision.lmp`` with ``contact lammps``
(LAMMPS's own jkr + damping velocity, kept for comparison with the plugin; the plugin's
own checks are in test_contact_marshall.py).  References:
* elastic JKR (no damping): energy balance gives ``e = sqrt(1 - (v_s/v)^2)`` with
  ``1/2 M v_s^2 = W_sep`` (``W_sep`` = 0.462 F_C delta_C for LAMMPS's release point);
* damped: the same model integrated by our ODE (:mod:`lammps_plugin.collision`);
* Marshall's model (the paper's), which the calibration approximates.
"""
import math

import pytest

from lammps_plugin import calibration, collision, collision_runs, jkr


def lammps_collision(tmp_path, v, target="pair", **extra):
    """Run one collision; return (e, separated) (see collision_runs.lammps_collision)."""
    return collision_runs.lammps_collision(v, target, tmp_path / f"{target}-{v:.6g}-{len(extra)}",
                                        **{"contact": "lammps", **extra})


def lammps_restitution(tmp_path, v, target="pair", **extra):
    e, separated = lammps_collision(tmp_path, v, target, **extra)
    return e if separated else 0.0


@pytest.fixture(scope="module")
def pairs(table1):
    (pp, _), (pw, _) = calibration.pairs(table1)
    return {"pair": pp, "wall": pw}


@pytest.mark.parametrize("target", ["pair", "wall"])
def test_elastic_jkr_energy_balance(tmp_path, pairs, target):
    """Undamped JKR collisions lose exactly the separation work of LAMMPS's release point."""
    pair = pairs[target]
    v_s = collision.elastic_sticking_velocity(pair, release="lammps")
    F_C = jkr.jkr_scales(pair.R, pair.E_star, pair.gamma)[0]
    dt = 2.5e-9
    for factor in (1.5, 3.0, 10.0):
        v = factor * v_s
        e, separated = lammps_collision(tmp_path, v, target, eta_pp=0.0, eta_pw=0.0)
        assert separated
        # tolerance: the contact forms and breaks at the first step past the threshold, so
        # each event can misplace up to F_C * v * dt of work: |d(e^2)| <= 4 F_C dt / (M v)
        tol = 4 * F_C * dt / (pair.M * v)
        assert e**2 == pytest.approx(1 - factor**-2, abs=tol)
    # just below the estimate the particles stay bound (they oscillate in the JKR well)
    assert not lammps_collision(tmp_path, 0.9 * v_s, target, eta_pp=0.0, eta_pw=0.0)[1]


@pytest.mark.parametrize("target", ["pair", "wall"])
def test_damped_restitution_matches_ode_and_marshall(tmp_path, table1, pairs, target):
    """e(v) of the calibrated LAMMPS model: equals its ODE (to dt error) and Marshall's (to the fit error)."""
    pair = pairs[target]
    eta = 2.1691e-05 if target == "pair" else 3.8023e-05
    alpha = calibration.marshall_alpha(table1)
    for v in (0.05, 0.2, 1.0):
        e_l = lammps_restitution(tmp_path, v, target)
        e_ode = collision.restitution(v, pair, "velocity", eta, release="lammps")
        e_m = collision.restitution(v, pair, "marshall", alpha, release="marshall")
        assert e_l == pytest.approx(e_ode, abs=0.015), (v, e_l, e_ode)   # dt = tau_C/56
        assert e_l == pytest.approx(e_m, abs=0.085), (v, e_l, e_m)       # calibration max |de| = 0.08


def test_deck_damping_is_the_calibrated_value(table1):
    """The numbers in inputs/table1.lmp are what the calibration produces for Table I."""
    eta_pp, eta_pw, alpha = calibration.fit_velocity_damping(table1)
    assert eta_pp == pytest.approx(2.1691e-05, rel=2e-3)
    assert eta_pw == pytest.approx(3.8023e-05, rel=2e-3)
    assert alpha == pytest.approx(0.2523, abs=2e-4)


def test_sticking_velocity_damped(tmp_path, table1, pairs):
    """Critical sticking velocity of the LAMMPS model (bisection on real runs) vs the ODE and Marshall."""
    pair = pairs["pair"]
    v_ode = collision.sticking_velocity(pair, "velocity", 2.1691e-05, release="lammps")
    lo, hi = 0.5 * v_ode, 2.0 * v_ode
    assert lammps_restitution(tmp_path, lo) < 0.02 and lammps_restitution(tmp_path, hi) > 0.1
    for _ in range(7):
        mid = math.sqrt(lo * hi)
        if lammps_restitution(tmp_path, mid) > 0.02:
            hi = mid
        else:
            lo = mid
    v_lmp = math.sqrt(lo * hi)
    assert v_lmp == pytest.approx(v_ode, rel=0.03)
    v_m = collision.sticking_velocity(pair, "marshall", calibration.marshall_alpha(table1))
    assert v_lmp == pytest.approx(v_m, rel=0.10)   # calibration keeps v_stick within 10 % of Marshall's
