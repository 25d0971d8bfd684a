"""Local re-solves (``bem_local 1``): only the spheres that moved are re-solved
(lammps_plugin.bem.solver.Solver.solve_local, lammps_plugin.coupling.Coupling._local_update),
the others held through a bounded motion (update_rule.HoldState's per-sphere a_i)."""
import subprocess
import sys

import numpy as np
import pytest

from lammps_plugin.bem.solver import Solver
from lammps_plugin.bem.testing import packed_ball
from conftest import ROOT
from lammps_plugin.runner import INPUTS_DIR, run_deck
from lammps_plugin.update_rule import (HoldState, held_motion, hold_near, near_pairs, relative_motion,
                                       sphere_motion)

RP = 1e-5


def _ball(n, seed=1):
    c = packed_ball(n, radius=RP, seed=seed)
    rng = np.random.default_rng(seed)
    r = np.full(n, RP)
    q = rng.choice([-1.0, 1.0], n) * 4 * np.pi * r ** 2 * 5e-6
    return c, r, q, rng


@pytest.mark.parametrize("n", [50, 300])       # pair by pair; the octree's rows (N >= 200)
def test_all_spheres_local_is_the_global_solve(n):
    """S = every sphere: the same equations, the same steps -- the global solve's forces and
    U_inter (to the treecode's row path: 1e-5 of its field tolerance at N = 300)."""
    c, r, q, rng = _ball(n)
    a, b = Solver(r, q, 10.0, predict=False), Solver(r, q, 10.0, predict=False)
    a.solve(c)
    b.solve(c)
    c2 = c + rng.normal(scale=3.5e-8, size=c.shape)
    ref = a.solve(c2)
    F, U, it, res = b.solve_local(c2, np.arange(n))
    fmax = np.abs(ref.forces).max()
    assert np.abs(F - ref.forces).max() <= 1e-5 * fmax
    assert abs(U - ref.interaction_energy) <= 1e-6 * abs(ref.interaction_energy)
    assert it == ref.iterations and res <= b.tol


def test_a_local_solve_satisfies_its_rows_and_keeps_the_others():
    """Five spheres moved 0.3 % r_p (the rule's eps), S = them and their neighbours: the others'
    densities are untouched, rows S of A x = b hold at tol (checked against a fresh global
    evaluation of the residual: the global solve started from the local solution takes 0
    iterations on rows S), and the forces on S are the global solve's to the held-force level
    (a few 1e-4 of the largest: the others' densities would have changed by ~eps)."""
    c, r, q, rng = _ball(50)
    loc, glob = Solver(r, q, 10.0, predict=False), Solver(r, q, 10.0, predict=False)
    loc.solve(c)
    glob.solve(c)
    x_old = loc._x.copy()
    c2 = c.copy()
    c2[:5] += rng.normal(scale=3e-3 * RP / np.sqrt(3), size=(5, 3))
    pairs, _ = near_pairs(c, r, 0.5 * RP)
    S = {0, 1, 2, 3, 4} | {int(j) for i, j in pairs if i < 5} | {int(i) for i, j in pairs if j < 5}
    S = np.array(sorted(S))
    F, U, it, res = loc.solve_local(c2, S)
    assert it >= 1 and res <= loc.tol
    keep = np.setdiff1d(np.arange(50), S)
    np.testing.assert_array_equal(loc._x[keep], x_old[keep])
    ref = glob.solve(c2)
    assert np.abs(F - ref.forces[S]).max() <= 2e-3 * np.abs(ref.forces).max()
    assert abs(U - ref.interaction_energy) <= 2e-3 * abs(ref.interaction_energy)


def test_solve_local_refuses_what_it_cannot_do():
    c, r, q, _ = _ball(20)
    s = Solver(r, q, 10.0)
    with pytest.raises(ValueError, match="previous solve"):
        s.solve_local(c, [0])
    s.solve(c)
    for bad in ([], [20], [-1]):
        with pytest.raises(ValueError, match="indices"):
            s.solve_local(c, bad)


def test_sphere_motion_is_the_pairs_measure_per_sphere():
    """max_i sphere_motion = relative_motion over all pairs, and each m_i the largest over the
    pairs with i (checked by brute force)."""
    c, r, _, rng = _ball(30)
    x = c + rng.normal(scale=1e-3 * RP, size=c.shape)
    labels = np.zeros(30, np.int64)
    labels[15:] = 1
    R = np.stack([np.eye(3)] * 2)
    m = np.empty(30)
    sphere_motion(x, c, r, RP, labels, R, m)
    assert m.max() == pytest.approx(relative_motion(x, c, r, RP, labels, R), rel=1e-14)
    for i in (0, 17):
        best = 0.0
        for j in range(30):
            if j != i:
                mm = relative_motion(x[[i, j]], c[[i, j]], r[[i, j]], RP, labels[[i, j]], R)
                best = max(best, mm)
        assert m[i] == pytest.approx(best, rel=1e-14)


def test_held_motion_measures_each_pair_against_its_own_threshold():
    """held_motion (the all-pairs definition of the rule with held motions): without held
    motion relative_motion itself; with a_i it is max_ij m_ij eps / (eps - max(a_i, a_j))."""
    c, r, _, rng = _ball(20)
    x = c + rng.normal(scale=1e-3 * RP, size=c.shape)
    labels = np.zeros(20, np.int64)
    R = np.eye(3)[None].copy()
    eps = 3e-3
    assert held_motion(x, c, r, RP, labels, R, np.zeros(20), eps) == relative_motion(x, c, r, RP, labels, R)
    debt = rng.uniform(0, 0.9 * eps, 20)
    want = max(relative_motion(x[[i, j]], c[[i, j]], r[[i, j]], RP, labels[[i, j]], R) * eps
               / (eps - max(debt[i], debt[j])) for i in range(20) for j in range(i + 1, 20))
    assert held_motion(x, c, r, RP, labels, R, debt, eps) == pytest.approx(want, rel=1e-14)


def test_hold_with_held_motions_decides_as_every_pair_against_its_own_threshold():
    """hold_near with spheres held through motion a_i (up to 0.9 eps), on the 50-sphere
    agglomerate cut into three fragments that drift and deform: it holds exactly when
    held_motion (every pair against eps - max(a_i, a_j)) is below eps, also where the far pairs
    had to be measured one by one (status 1), and its m never exceeds held_motion's."""
    from lammps_plugin.agglomerate import read_data

    x0 = read_data(INPUTS_DIR / "agglomerates" / "agglomerate_seed1.data").positions.copy()
    x0[x0[:, 0] > 1.5 * RP] += [6 * RP, 0, 0]
    x0[x0[:, 0] < -2.0 * RP] += [-5 * RP, 2 * RP, 0]
    r = np.full(len(x0), RP)
    rng = np.random.default_rng(11)
    eps = 3e-3
    seen = {(status, held): 0 for status in (0, 1) for held in (False, True)}
    for trial in range(200):
        debt = rng.uniform(0, 0.9 * eps, len(x0)) * (rng.uniform(size=len(x0)) < 0.3)
        st = HoldState(x0, rng.standard_normal(x0.shape), r, RP, eps, debt=debt)
        x = x0.copy()
        for c in range(st.labels.max() + 1):
            x[st.labels == c] += rng.standard_normal(3) * RP * 10 ** rng.uniform(-5, -2.3)
        x += rng.standard_normal(x.shape) * RP * 10 ** rng.uniform(-8, -3)
        out = np.zeros_like(x)
        status, m, *_ = hold_near(x, st.pos_last, st.forces_last, st.pi, st.pj, st.inv_d2, st.gfar, st.labels,
                                  st.members, st.first, st.R, st.params, r, st.debt, np.arange(len(x)), out)
        want = held_motion(x, x0, r, RP, st.labels, st.R, st.debt, eps)
        assert (m < eps) == (want < eps) and m <= want * (1 + 1e-9), (m, want)   # (two roundings of 1 / denom)
        seen[status, bool(m < eps)] += 1
    assert min(seen.values()) >= 10, seen


def test_big_fragment_hold_decides_as_every_pair():
    """The 500-primary agglomerate, one fragment (more than update_rule.PRUNE_MIN spheres: its
    far pairs measured only within their reach at the last solve): strained, jittered, five
    spheres kicked, held motions random or 0.9 eps on all but the kicked spheres and their
    neighbours (so that far pairs decide). hold_near holds exactly when held_motion over every
    pair is below eps, and its m never exceeds it (1e-8: the cancellation in x - R x_last at
    motions ~1e-13 m); both outcomes occur where far pairs were measured. With the reach cut to
    0.3 of itself a far pair over its threshold is missed (checked by hand)."""
    from lammps_plugin.agglomerate import read_data
    from lammps_plugin.update_rule import PRUNE_MIN

    x0 = read_data(INPUTS_DIR / "agglomerates" / "agglomerate_np500_seed1.data").positions.copy()
    r = np.full(len(x0), RP)
    rng = np.random.default_rng(3)
    eps = 3e-3
    base = HoldState(x0, np.zeros_like(x0), r, RP, eps)
    assert np.diff(base.first).max() > PRUNE_MIN
    seen = {(status, held): 0 for status in (0, 1) for held in (False, True)}
    for trial in range(120):
        kick = rng.choice(len(x0), 5, replace=False)
        if trial % 2:
            debt = rng.uniform(0, 0.9 * eps, len(x0)) * (rng.uniform(size=len(x0)) < 0.3)
        else:
            debt = np.full(len(x0), 0.9 * eps)
            fresh = np.isin(base.pi, kick) | np.isin(base.pj, kick)
            debt[kick] = 0.0
            debt[base.pi[fresh]] = debt[base.pj[fresh]] = 0.0
        st = HoldState(x0, rng.standard_normal(x0.shape), r, RP, eps, debt=debt)
        A = rng.standard_normal((3, 3))
        S = (A + A.T) / 2 * 10 ** rng.uniform(-6, -3.5)
        x = x0 + (x0 - x0.mean(0)) @ S.T + rng.standard_normal(x0.shape) * RP * 10 ** rng.uniform(-8, -5)
        x[kick] += rng.standard_normal((5, 3)) * RP * 10 ** rng.uniform(-4, -2.7)
        out = np.zeros_like(x)
        status, m, *_ = hold_near(x, st.pos_last, st.forces_last, st.pi, st.pj, st.inv_d2, st.gfar, st.labels,
                                  st.members, st.first, st.R, st.params, r, st.debt, np.arange(len(x)), out)
        want = held_motion(x, x0, r, RP, st.labels, st.R, st.debt, eps)
        assert (m < eps) == (want < eps) and m <= want * (1 + 1e-8), (m, want)
        seen[status, bool(m < eps)] += 1
    assert seen[1, False] >= 10 and seen[1, True] >= 10, seen


def test_held_motion_lowers_the_pairs_threshold():
    """A near pair whose sphere was held through a = 0.6 eps holds only while its own m stays
    below eps - a = 0.4 eps: moved to 0.3 eps it holds, to 0.5 eps not; a >= eps is refused;
    without debts the rule is as before (params[5] = 0)."""
    eps = 3e-3
    x0 = np.array([[0.0, 0.0, 0.0], [2.05 * RP, 0.0, 0.0]])
    r = np.full(2, RP)
    out = np.zeros((2, 3))
    denom = 0.05 * RP + RP
    for a, frac, held in ((0.0, 0.9, True), (0.6 * eps, 0.3, True), (0.6 * eps, 0.5, False)):
        st = HoldState(x0, np.ones((2, 3)), r, RP, eps, debt=[a, 0.0])
        assert st.params[5] == a
        x = x0.copy()
        x[1, 0] += frac * eps * denom
        status, m, *_ = hold_near(x, st.pos_last, st.forces_last, st.pi, st.pj, st.inv_d2, st.gfar,
                                  st.labels, st.members, st.first, st.R, st.params, r, st.debt, np.arange(2), out)
        assert status == 0 and (m < eps) == held, (a, frac, m)
    with pytest.raises(ValueError, match="re-solved first"):
        HoldState(x0, np.ones((2, 3)), r, RP, eps, debt=[eps, 0.0])


IMPACT = {"data": str(INPUTS_DIR / "agglomerates" / "agglomerate_np500_seed1.data"), "charged": 1,
          "kappa_p": 10, "bem_every": 20, "bem_adapt": 3e-3, "vim": 0.2, "gap0": 1e-7, "tmax": 2.5e-6,
          "dump_every": 1000, "settle_window": 0}


def test_a_local_impact_follows_the_global_one(tmp_path, monkeypatch):
    """The 500-primary agglomerate's first 1,000 steps against the wall (kappa_p = 10, the
    adaptive rule) with local re-solves and with global ones: local re-solves are made, and
    positions agree to 1e-12 m (1e-7 r_p; measured 1.8e-13, the dump's 10 digits) and
    velocities to 2e-6 m/s (1e-5 of v_im; measured 3.2e-7): the held forces' error, ~1e-3 of
    the electrostatic forces, over 2.5 us.  A wrong local solve (a row of the operator, a sign)
    moves them by orders of magnitude more.  The compiled callback (which holds, and hands
    every decision its bound cannot make to Python) and the Python one give the same run to the
    bit: the same re-solves, the same end state."""
    from lammps_plugin import coupling
    from test_restart import final_frame

    g = run_deck(INPUTS_DIR / "impact.lmp", IMPACT, tmp_path / "global", progress=False)
    loc = run_deck(INPUTS_DIR / "impact.lmp", dict(IMPACT, bem_local=1), tmp_path / "local", progress=False)
    assert g.summary["n_bem_local"] == 0 and loc.summary["n_bem_local"] >= 1
    assert loc.summary["gmres_residual_max"] <= 1e-4
    _, a, _ = final_frame(tmp_path / "global")
    _, b, _ = final_frame(tmp_path / "local")
    monkeypatch.setattr(coupling.Coupling, "compiled_hold", False)
    py = run_deck(INPUTS_DIR / "impact.lmp", dict(IMPACT, bem_local=1), tmp_path / "python", progress=False)
    for key in ("n_bem_updates", "n_bem_local", "n_bem_skipped"):
        assert py.summary[key] == loc.summary[key], key
    np.testing.assert_array_equal(final_frame(tmp_path / "python")[1], b)
    assert np.abs(a[:, 2:5] - b[:, 2:5]).max() <= 1e-12           # x, y, z [m]
    assert np.abs(a[:, 5:8] - b[:, 5:8]).max() <= 2e-6            # vx, vy, vz [m/s]


@pytest.mark.parametrize("over, text", [
    ({"bem_local": 2}, "bem_local: value '2' is out of range; allowed: 0 or 1"),
    ({"bem_local": 1, "bem_adapt": 0}, "bem_local: 1 needs the adaptive rule (bem_adapt > 0)"),
    ({"bem_local": 1, "bem_adapt": 3e-3, "wall_kappa": 5}, "bem_local: 1 needs the adaptive rule"),
    ({"bem_local": 1, "bem_adapt": 3e-3, "kappa_p": 1}, "bem_local: 1 re-solves the BEM's surface charges, and "
                                                        "with kappa_p = kappa_0 (1) there are none"),
])
def test_bad_bem_local_is_one_line(tmp_path, over, text):
    args = [sys.executable, str(ROOT / "driver" / "run.py"), "inputs/impact.lmp", "-var", "charged", "1",
            "-var", "tmax", "1e-7", "--out", str(tmp_path / "run")]
    for k, v in over.items():
        args += ["-var", k, str(v)]
    p = subprocess.run(args, capture_output=True, text=True, cwd=ROOT, timeout=600)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2 and len(lines) == 1 and text in lines[0], p.stderr
