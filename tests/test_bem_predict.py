"""The solver's predictor (Solver(predict=True)): a warm solve starts GMRES from the last solution
plus its last change.  It must keep the solver's contract (every solve's true residual <= tol,
forces at the tolerance level of a tightly converged solve) and cut the iterations of a smooth
motion; its state survives a save/restore to the bit."""
import numpy as np
import pytest

from lammps_plugin.bem import Solver

RP = 10e-6


def cluster():
    """12 spheres on a loose random cluster (gaps 0.15-1 r_p), random charges ~ 5 uC/m^2."""
    rng = np.random.default_rng(4)
    x = [np.zeros(3)]
    while len(x) < 12:
        d = rng.normal(size=3)
        p = x[rng.integers(len(x))] + (2.0 + rng.uniform(0.15, 1.0)) * RP * d / np.linalg.norm(d)
        if min(np.linalg.norm(p - y) for y in x) > 2.15 * RP:
            x.append(p)
    q = rng.exponential(5e-6, 12) * rng.choice([-1, 1], 12) * 4 * np.pi * RP ** 2
    return np.array(x), q


def path(x, k):
    """A smooth deformation: every sphere drifts on its own straight line, with a common
    acceleration (0.05 % r_p per step), as between the solves of an adaptive update rule."""
    v = 5e-4 * RP * np.random.default_rng(7).standard_normal(x.shape)
    return x + k * v + 0.5 * 2e-5 * RP * k ** 2


def run(predict, steps=10, **kw):
    x, q = cluster()
    S = Solver(np.full(len(q), RP), q, 10.0, n_patches=200, predict=predict, **kw)
    return [S.solve(path(x, k), t=k * 3.0) for k in range(steps)]


def test_prediction_keeps_the_contract_and_cuts_the_iterations():
    x, q = cluster()
    T = Solver(np.full(len(q), RP), q, 10.0, n_patches=200, tol=1e-10)
    plain, pred = run(False), run(True)
    its_plain = sum(r.iterations for r in plain[1:])
    its_pred = sum(r.iterations for r in pred[1:])
    # measured: 18 -> 10 warm iterations (2 per solve; with the step 0, then 2 after a solve
    # that took its start: nothing measured to extrapolate)
    assert its_pred <= 0.7 * its_plain, (its_plain, its_pred)
    for k, r in enumerate(pred):
        assert r.residual <= 1e-4
        ref = T.solve(path(x, k)).forces
        err = np.abs(r.forces - ref).max() / np.abs(ref).max()
        # a relative residual 1e-4 bounds the force error to a few tol (the operator is
        # well conditioned: kappa_p 10); measured <= 2.9e-5 with and 2.7e-5 without the predictor
        assert err <= 5e-4, (k, err)


def test_without_times_the_step_is_one_and_predict_false_is_the_plain_warm_start():
    x, q = cluster()
    a = Solver(np.full(len(q), RP), q, 10.0, n_patches=200)
    b = Solver(np.full(len(q), RP), q, 10.0, n_patches=200)
    for k in range(4):                 # equally spaced times give alpha = 1, as no times do
        ra, rb = a.solve(path(x, k), t=2.0 * k), b.solve(path(x, k))
    assert np.array_equal(ra.forces, rb.forces)
    c = Solver(np.full(len(q), RP), q, 10.0, n_patches=200, predict=False)
    assert np.all(c._alphas(5.0) == 0.0) and np.all(a._alphas(8.0) == 1.0) and np.all(a._alphas(100.0) == 2.0)


def test_only_a_measured_change_is_extrapolated():
    """A solve that takes its (predicted) start as it is, with 0 iterations, measured no change:
    the next one starts plain.  Extrapolating its own step instead fed the step back from solve
    to solve (growing with alpha up to 2 as the holds lengthen), and the forces wandered within
    the tolerance: in the paper scene's 0.085 s impact 3x the solves of the plain warm start."""
    x, q = cluster()
    S = Solver(np.full(len(q), RP), q, 10.0, n_patches=200)
    seen = 0
    for k in range(10):
        r = S.solve(path(x, k), t=k)
        if k >= 2 and r.iterations == 0:
            seen += 1
            assert S.warm_state()["dx"].size == 0
            assert np.all(S._alphas(k + 1.0) == 0.0)
    assert seen >= 3                                   # measured: 4 of the 8


def test_the_warm_state_round_trips_to_the_bit():
    x, q = cluster()
    a = Solver(np.full(len(q), RP), q, 10.0, n_patches=200)
    for k in range(3):
        a.solve(path(x, k), t=k)
    st = {k: v.copy() for k, v in a.warm_state().items()}
    b = Solver(np.full(len(q), RP), q, 10.0, n_patches=200)
    b.set_warm_state(st["x"], st["dx"], st["t"], st["ok"])
    assert np.array_equal(a.solve(path(x, 3), t=3).forces, b.solve(path(x, 3), t=3).forces)
    with pytest.raises(ValueError, match="warm state: 7 coefficients"):
        b.set_warm_state(np.zeros(7))
    for bad in (float("nan"), "soon", [1.0, 2.0]):
        with pytest.raises(ValueError, match="t must be a finite number"):
            b.solve(path(x, 4), t=bad)


def test_a_spun_cluster_predicts_in_its_own_frame():
    """A rigid cluster turning at a steady rate: the coupling turns the warm start (and the
    predictor's step) with it; the solves still meet the residual and need no more iterations."""
    x, q = cluster()
    x = x - x.mean(axis=0)

    def Rz(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    w = 0.01                                            # rad per solve
    out = {}
    for predict in (False, True):
        S = Solver(np.full(len(q), RP), q, 10.0, n_patches=200, predict=predict)
        its = []
        for k in range(6):
            if k:
                S.rotate_warm_start(np.repeat(Rz(w)[None], len(q), axis=0))
            r = S.solve(x @ Rz(w * k).T, t=k)
            assert r.residual <= 1e-4
            its.append(r.iterations)
        out[predict] = sum(its[1:])
    assert out[True] <= out[False], out


def test_a_random_walk_keeps_the_plain_warm_start():
    """Moves that no step predicts (independent random displacements): the predictor's check
    switches its step off, so it costs no more iterations than the plain warm start."""
    x, q = cluster()
    rng = np.random.default_rng(5)
    walk = [x]
    for _ in range(12):
        walk.append(walk[-1] + 5e-4 * RP * rng.standard_normal(x.shape))
    its = {}
    for predict in (False, True):
        S = Solver(np.full(len(q), RP), q, 10.0, n_patches=200, predict=predict)
        its[predict] = sum(S.solve(y).iterations for y in walk[1:])
        if predict:
            assert not S.warm_state()["ok"][0]
    assert its[True] <= its[False] + 2, its           # measured: equal (22 and 22)


def test_local_re_solves_predict_their_spheres():
    """Local re-solves (Solver.solve_local, the coupling's ``bem_local``) along the smooth path:
    each sphere keeps its own last two solve times and step, so a local re-solve of half the
    cluster starts from its spheres' predicted densities and leaves the other half's steps for
    their own next solve.  Fewer iterations than without the predictor, every residual <= tol,
    and the forces on S within the held-force level of a tight global solve (as
    tests/test_local_resolve.py asks of a local solve).  Measured: 11 -> 7 iterations over the
    six re-solves."""
    x, q = cluster()
    halves = (np.arange(6), np.arange(6, 12))
    T = Solver(np.full(len(q), RP), q, 10.0, n_patches=200, tol=1e-10)
    its = {}
    for predict in (False, True):
        S = Solver(np.full(len(q), RP), q, 10.0, n_patches=200, predict=predict)
        for k in range(3):
            S.solve(path(x, k), t=3.0 * k)
        its[predict] = 0
        for k in range(3, 9):
            part = halves[k % 2]
            F, _, it, res = S.solve_local(path(x, k), part, t=3.0 * k)
            assert res <= S.tol
            its[predict] += it
            ref = T.solve(path(x, k)).forces
            assert np.abs(F - ref[part]).max() <= 2e-3 * np.abs(ref).max()
            if predict:
                assert np.all(S._ts[part, 1] == 3.0 * k) and np.all(S._ts[halves[(k + 1) % 2], 1] < 3.0 * k)
    assert its[True] <= 0.8 * its[False], its
