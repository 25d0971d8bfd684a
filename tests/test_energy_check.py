"""With damping, adhesion and friction off, a charged impact conserves KE + elastic + electrostatic energy.

Stated bound: |E(t) - E(0)| <= 1e-4 of the initial kinetic energy over a window that contains
the wall impact (measured 8e-6 for kappa_p = 1 over 20 us; forces held for 40 steps and velocity
Verlet are the only sources of drift)."""


import energy_check  # noqa: E402


def test_conservative_charged_impact_conserves_energy():
    drift, rows = energy_check.check(kappa_p=1.0, tmax=2e-5)
    assert any(r[3] > 1e-14 for r in rows[len(rows) // 3:])   # elastic energy during the impact is in the sum
    assert drift <= 1e-4
