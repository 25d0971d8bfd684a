"""Many-sphere checks: Newton's third law, angular momentum, far-field paths, warm start, GMRES failure."""

import numpy as np
import pytest

from lammps_plugin.bem import BEMConvergenceWarning, Solver, solve
from lammps_plugin.bem.testing import random_agglomerate

RP = 10e-6
Q0 = 5e-6 * 4 * np.pi * RP ** 2


@pytest.fixture(scope="module")
def agglomerate50():
    c = random_agglomerate(50, RP, 0.06, seed=1)
    rng = np.random.default_rng(0)
    q = rng.choice([-1.0, 1.0], 50) * rng.exponential(1.0, 50) * Q0
    S = Solver([RP] * 50, q, 10.0)
    r = S.solve(c)
    return c, q, S, r


def test_newton_third_law_50(agglomerate50):
    c, q, S, r = agglomerate50
    Fmax = np.linalg.norm(r.forces, axis=1).max()
    # requirement 1e-4; measured 1.9e-5 (force-quadrature aliasing, ~(a/D)^(L+2))
    assert np.linalg.norm(r.forces.sum(axis=0)) <= 1e-4 * Fmax
    # total torque about the origin vanishes too (internal forces)
    Ttot = r.torques.sum(axis=0) + np.cross(c, r.forces).sum(axis=0)
    assert np.linalg.norm(Ttot) <= 1e-4 * Fmax * RP * 10
    assert np.abs(r.net_charge - q).max() <= 1e-12 * np.abs(q).max()
    assert r.residual <= 1e-4


def test_warm_start_reduces_iterations(agglomerate50):
    c, q, S, r = agglomerate50
    rng = np.random.default_rng(5)
    r2 = S.solve(c + 0.002 * RP * rng.standard_normal(c.shape))   # one DEM-like step
    assert r2.iterations < r.iterations, (r.iterations, r2.iterations)
    cold = Solver([RP] * 50, q, 10.0).solve(c + 0.002 * RP * rng.standard_normal(c.shape))
    assert r2.iterations < cold.iterations


@pytest.fixture(scope="module")
def five_spheres():
    c = random_agglomerate(5, RP, 0.06, seed=3)
    q = np.array([1, -2, 3, 0.5, -1.0]) * Q0
    return c, q, solve(c, [RP] * 5, q, 10.0), solve(c, [RP] * 5, q, 10.0, n_patches=1568, tol=1e-9)


def test_default_resolution_is_within_its_error_budget(five_spheres):
    """Five touching spheres (gap 0.06 r_p): 392 nodes, tol 1e-4 against the converged
    solution (1568 nodes, tol 1e-9; the exact reference gives 1.04e-3 / 2.9e-5 here, measured
    once: 155 s, too slow for the suite): forces within 2e-3 of max|F|, U_inter within 1e-4."""
    c, q, r, fine = five_spheres
    Fm = np.linalg.norm(fine.forces, axis=1).max()
    assert np.abs(r.forces - fine.forces).max() <= 2e-3 * Fm
    assert abs(r.interaction_energy - fine.interaction_energy) <= 1e-4 * abs(fine.interaction_energy)


def test_gmres_failure_is_loud():
    c = np.array([[0, 0, 0], [2.06 * RP, 0, 0]])
    q = np.array([1.0, 10.0]) * Q0
    with pytest.warns(BEMConvergenceWarning, match="residual"):
        solve(c, [RP, RP], q, 1000.0, tol=1e-12, maxiter=2)
    with pytest.raises(RuntimeError, match="residual"):
        solve(c, [RP, RP], q, 1000.0, tol=1e-12, maxiter=2, on_fail="raise")


@pytest.mark.parametrize("restart", [3, 60])
def test_gmres_weights_rebuild_the_solution_from_the_vectors_it_multiplied(restart):
    """gmres(weights=True): x = sum_k w_k v_k over the vectors handed to matvec, the residuals
    of a restart (weight 0) included -- what lets the solve take a correction's field from its
    matvecs' fields (solver._inexact_krylov) -- to round-off, with and without restarts."""
    from lammps_plugin.bem.gmres import gmres

    rng = np.random.default_rng(3)
    n = 40
    A = np.eye(n) + 0.3 * rng.standard_normal((n, n)) / np.sqrt(n)
    b = rng.standard_normal(n)
    seen = []

    def matvec(v):
        seen.append(v.copy())
        return A @ v

    x, it, res, w = gmres(matvec, b, tol=1e-10, restart=restart, weights=True)
    assert res <= 1e-10 and len(w) == len(seen) >= it
    np.testing.assert_allclose(np.array(seen).T @ w, x, rtol=0, atol=1e-12 * np.abs(x).max())
    assert np.linalg.norm(A @ x - b) <= 1e-9 * np.linalg.norm(b)
    with pytest.raises(ValueError, match="x0"):
        gmres(matvec, b, x0=np.zeros(n), weights=True)


def test_kept_matvec_fields_give_the_correction_the_evaluation_gives(agglomerate50, monkeypatch):
    """A warm solve that takes the correction's field from its matvecs' fields (the default)
    and one that evaluates it (KEEP_FIELDS = 0) end within the tolerance of each other: the
    same iterations, forces to 1e-4 of the largest (the GMRES tolerance's own scale)."""
    from lammps_plugin.bem import solver as solver_module

    c, q, _, _ = agglomerate50
    rng = np.random.default_rng(5)
    moved = c + 1e-4 * RP * rng.standard_normal(c.shape)    # 2 GMRES iterations, both kept
    out, calls = {}, {}
    keep_default = solver_module.KEEP_FIELDS
    evaluate = solver_module.Solver._local

    def counted(self, *args, **kw):
        calls[keep] += 1
        return evaluate(self, *args, **kw)

    monkeypatch.setattr(solver_module.Solver, "_local", counted)
    for keep in (keep_default, 0):
        monkeypatch.setattr(solver_module, "KEEP_FIELDS", keep)
        calls[keep] = 0
        S = Solver([RP] * 50, q, 10.0)
        S.solve(c)
        calls[keep] = 0
        out[keep] = S.solve(moved)
    a, b = out[keep_default], out[0]
    assert a.iterations == b.iterations >= 1
    assert calls[keep_default] == calls[0] - 1      # the correction's evaluation was left out
    Fm = np.abs(b.forces).max()
    assert np.abs(a.forces - b.forces).max() <= 1e-4 * Fm


def test_per_particle_kappa_and_radii():
    c = np.array([[0, 0, 0], [2.2 * RP, 0, 0], [0, 2.5 * RP, 0]])
    q = np.array([1.0, -2.0, 0.0]) * Q0
    r = solve(c, [RP, 1.1 * RP, 0.8 * RP], q, [4.0, 10.0, 100.0])
    assert np.isfinite(r.forces).all()
    np.testing.assert_allclose(r.net_charge, q, atol=1e-12 * Q0)
    # a neutral polarisable sphere is attracted towards the charges
    assert r.forces[2, 1] < 0
