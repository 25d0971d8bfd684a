"""Solve the polarisation problem of N charged dielectric spheres (Eqs. 3, 7-13, 11, D1).

Unknown: the *total* surface charge density sigma = sigma_f + sigma_b (vacuum-kernel
charge, C/m^2) on every sphere, as spherical-harmonic coefficients c_{i,lm}
(see :mod:`.mesh`).  The interface condition, Eq. (3) with E the principal-value
(mean of inside/outside) field,

    kbar_i sigma + eps0 dk_i (E_self + E_others + E_ext) . n = sigma_f          (3)

is split into the sphere's own field and the field of all other spheres:

* Own sphere, analytic: a degree-l density c Y_lm on a sphere of radius a has
  potential a c Y_lm (r/a)^l / (eps0 (2l+1)) inside and a c Y_lm (a/r)^(l+1) /
  (eps0 (2l+1)) outside, so its principal-value normal field is
  eps0 E_self.n = + c Y_lm / (2 (2l+1)).  (The paper's Eq. 14 with I_ii = 0 and
  centroid collocation is a low-order approximation of this operator.)  Eq. (3) for degree l
  therefore reads  D_il c_lm + dk_i [eps0 (E_others + E_ext).n]_lm = sigma_f delta_l0,
  with D_il = kbar_i + dk_i / (2 (2l+1)); D_i0 = kappa_0.
* Degree 0: the flux of E_others + E_ext through S_i vanishes (Gauss), so
  c_i00 = sqrt(4 pi) q_i / (4 pi a_i^2 kappa_0) *exactly*; it is fixed, not solved
  for -- Eq. (12) (net charge q_i / kappa_0, i.e. q_i for kappa_0 = 1) holds to
  round-off for any kappa_p.
* Other spheres: sphere j's density of degree L is exactly an exterior multipole series
  about c_j (exact for any target outside S_j, however small the gap -- no near-singular
  quadrature), translated to a local series about c_i by rotation-based exact M2L per pair
  (:mod:`.translate`); far spheres grouped into octree cells from 200 spheres on
  (:mod:`.spheretree`).  Since psi_j is harmonic in ball i,
  Pi_lm[eps0 E_j . n] = -(l / a_i) Pi_lm[eps0 psi_j] exactly per degree.

The linear system solved by GMRES is Eq. (10) left-preconditioned by D^-1:

    x + D^-1 dk Pi_{l>=1}[ e_others(x) . n ] = -D^-1 dk Pi_{l>=1}[ (e_others(c00) + e_ext) . n ]

with Pi the (exact) spherical-harmonic projection and e = eps0 E.  Forces and torques
(Eq. 11) and the energy (Eq. D1/D3) come from the same local expansions (degree L+1), in
coefficient space (exact); an external field's contribution by nodal quadrature
(:mod:`.forces`).  Earlier far-field paths (a sampled discrete M2L, nodal direct and
treecode sums) were retired; their measured accuracy and cost are in
docs/accuracy_report.md ("Retired far-field paths").
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from . import fmm, lanes, spheretree, translate, wall
from .partition import RowPartition
from .gmres import gmres
from .mesh import degree_from_n_patches, sphere_grid
from ..constants import EPS0

__all__ = ["solve", "Solver", "BEMResult", "BEMConvergenceWarning", "EPS0"]

try:  # small BLAS calls between numba parallel regions: threaded BLAS only oversubscribes
    from threadpoolctl import ThreadpoolController
    _POOLS = ThreadpoolController()

    def _blas_serial():
        return _POOLS.limit(limits=1, user_api="blas")
except Exception:  # pragma: no cover - threadpoolctl is optional
    from contextlib import nullcontext as _blas_serial


class BEMConvergenceWarning(RuntimeWarning):
    """GMRES stopped before reaching the requested relative residual."""


class BEMResolutionWarning(RuntimeWarning):
    """Two polarizable spheres are closer than the surface resolution can follow."""


#: near-contact error model, fitted to the exact reference (two spheres, kappa_p 10-100):
#: force error ~ A exp(-RESOLUTION_B L sqrt(gap/r)), A <= 2; warn where it may exceed 1 %
RESOLUTION_B = 1.9
RESOLUTION_LIMIT = 2.79  # L sqrt(gap/r) below which the estimate exceeds 1e-2

#: the predictor extrapolates a solve's change only if |x - x_start| > PREDICT_MIN tol |x|: a
#: smaller one is the solve's own error (Solver, ``predict``)
PREDICT_MIN = 2.0

#: smallest N whose pair kernels run on numba's threads (``parallel=None``): a warm 50-sphere solve
#: 32 -> 19 ms on 2 idle cores, 30 spheres 17 -> 10 ms, no gain below ~16 (on busy cores a parallel
#: region waits for its slowest thread: a sweep gives each worker cores / workers threads)
PARALLEL_MIN_N = 24

#: smallest N for which the far field goes through the octree of spheretree.py
TREE_MIN_N = 200
#: smallest N for which far_field="auto" takes the FMM (bem/fmm.py) instead of the treecode:
#: warm updates of packed balls (benchmarks/bench_bem_scale.py, 2 cores), FMM/treecode 1.09 (1,000),
#: 0.96 (4,000), 0.90 (10,000); side by side in one process 0.94 (300), 1.16 (1,000), 1.15 (2,000)
FMM_MIN_N = 4000


@lru_cache(maxsize=8)
def _force_operators(L):
    """CSR copies of the gradient G (3, (L+1)^2, (L+2)^2) and angular Lam (3, (L+1)^2, (L+1)^2)
    matrices of :mod:`.translate`: ~1 % of their entries are non-zero (degree n couples to n - 1
    and n only), so the forces cost O(N L^2) instead of O(N L^4)."""
    from scipy.sparse import csr_matrix
    G = translate.tables(L)[3]
    Lam = translate.angular_matrices(L)
    return tuple(csr_matrix(g) for g in G), tuple(csr_matrix(m) for m in Lam)


def resolution_gap(L: int) -> float:
    """Smallest relative surface gap d/r resolved to ~1 % force error at degree L."""
    return (RESOLUTION_LIMIT / L) ** 2


def min_relative_gap(centers, radii):
    """Smallest surface gap over the smaller radius, min_ij (|x_i - x_j| - r_i - r_j)/min(r_i, r_j)."""
    from scipy.spatial import cKDTree

    if len(radii) < 2:
        return np.inf, -1, -1
    tree = cKDTree(centers)
    d, j = tree.query(centers, k=2)
    gaps = (d[:, 1] - radii - radii[j[:, 1]]) / np.minimum(radii, radii[j[:, 1]])
    i = int(np.argmin(gaps))
    return float(gaps[i]), i, int(j[i, 1])


@dataclass
class BEMResult:
    """Output of :func:`solve` / :meth:`Solver.solve` (SI units).

    forces (N,3) [N]; torques (N,3) [N m] about each centre; energy [J] (Eq. D1);
    interaction_energy [J] (Eq. D3; with a wall it includes the image energy, counted once); sigma_b (N,n) [C/m^2] = sigma - sigma_f at the
    nodes; sigma (N,n) total (vacuum-kernel) density; patch_centers (N,n,3) [m];
    patch_areas (N,n) [m^2] (quadrature weights, sum 4 pi a^2); normals (n,3);
    coefficients (N,(L+1)^2) of sigma in real orthonormal Y_lm [C/m^2];
    iterations; residual (relative, preconditioned); L (degree); wall_force (3,) [N]: the
    force of the spheres' charges on the wall (the reaction of their image forces; zero
    without a wall; an applied field's own force on the wall's charges is not included).
    """

    forces: np.ndarray
    energy: float
    interaction_energy: float
    patch_areas: np.ndarray
    normals: np.ndarray
    coefficients: np.ndarray
    iterations: int
    residual: float
    L: int
    wall_force: np.ndarray = None
    #: torques, sigma, sigma_b, patch_centers: computed when first read (a coupled run reads
    #: only the forces and the energy; these cost ~5 % of a warm 50-sphere solve)
    _lazy: dict = field(default_factory=dict, repr=False)

    def __getattr__(self, name):
        lazy = self.__dict__.get("_lazy", {})
        if name in lazy:
            value = lazy.pop(name)()
            setattr(self, name, value)
            return value
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @property
    def net_charge(self) -> np.ndarray:
        """Integral of the total density over each sphere [C] (Eq. 12: q_i / kappa_0)."""
        return np.sum(self.sigma * self.patch_areas, axis=1)


# ----------------------------------------------------------------------------- validation
def _finite(name, a):
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")


def _per_particle(name, v, N, positive=True):
    a = np.asarray(v, float)
    if a.ndim == 0:
        a = np.full(N, float(a))
    if a.shape != (N,):
        raise ValueError(f"{name} must be a scalar or have shape ({N},), got {a.shape}")
    _finite(name, a)
    if positive and np.any(a <= 0):
        raise ValueError(f"{name} must be > 0")
    return a


def _validate_static(radii, charges, kappa_p, kappa_0, tol):
    r = np.asarray(radii, float)
    if r.ndim != 1 or r.size == 0:
        raise ValueError(f"radii must be a non-empty 1-D array, got shape {r.shape}")
    N = r.size
    _finite("radii", r)
    if np.any(r <= 0):
        raise ValueError("radii must be > 0")
    q = np.asarray(charges, float)
    if q.shape != (N,):
        raise ValueError(f"charges must have shape ({N},), got {q.shape}")
    _finite("charges", q)
    kp = _per_particle("kappa_p", kappa_p, N)
    k0 = np.asarray(kappa_0, float)
    if k0.ndim != 0 or not np.isfinite(k0) or k0 <= 0:
        raise ValueError(f"kappa_0 must be a finite scalar > 0, got {kappa_0!r}")
    t = float(tol)
    if not np.isfinite(t) or not (0 < t < 1):
        raise ValueError(f"tol must be in (0, 1), got {tol!r}")
    return r, q, kp, float(k0), t


def _validate_centers(centers, radii):
    c = np.asarray(centers, float)
    N = radii.size
    if c.shape != (N, 3):
        raise ValueError(f"centers must have shape ({N}, 3), got {c.shape}")
    _finite("centers", c)
    if N > 1:
        from scipy.spatial import cKDTree
        tree = cKDTree(c)
        pairs = tree.query_pairs(2.0 * radii.max(), output_type="ndarray")
        if len(pairs):
            i, j = pairs[:, 0], pairs[:, 1]
            d = np.linalg.norm(c[i] - c[j], axis=1)
            bad = d <= radii[i] + radii[j]
            if np.any(bad):
                k = np.flatnonzero(bad)[0]
                raise ValueError(
                    f"centers: spheres {i[k]} and {j[k]} overlap or touch "
                    f"(distance {d[k]:.6g} m <= r_i + r_j = {radii[i[k]] + radii[j[k]]:.6g} m)")
    return np.ascontiguousarray(c)


def _external_field(external_field, points):
    """E_ext [V/m] at points (M,3): None, a uniform (3,) vector or a callable."""
    if external_field is None:
        return None
    if callable(external_field):
        E = np.asarray(external_field(points), float)
        if E.shape != points.shape:
            raise ValueError(f"external_field(points) must return shape {points.shape}, got {E.shape}")
    else:
        E0 = np.asarray(external_field, float)
        if E0.shape != (3,):
            raise ValueError(f"external_field must be None, a callable or shape (3,), got {E0.shape}")
        E = np.broadcast_to(E0, points.shape)
    _finite("external_field", E)
    return E


# ----------------------------------------------------------------------------- solver
def _coefficient_forces(G, Bf, C, a, k0):
    """Eq. 11 in coefficient space: the forces (k, 3) [N] on k spheres of radii ``a`` [m] with
    density coefficients ``C`` (k, ncoef), from the local coefficients ``Bf`` (k, (L+2)^2) of
    the others' potential on them (G: the gradient operators of :func:`_force_operators`;
    ``k0`` the medium's kappa at each)."""
    BT = np.ascontiguousarray(Bf.T)
    F = np.empty((len(C), 3))
    for c in range(3):
        F[:, c] = -k0 * a / EPS0 * np.einsum("ki,ik->i", G[c] @ BT, C)
    return F


KEEP_FIELDS = 4             # the matvecs' fields kept for the correction (see _inexact_krylov):
KEEP_FIELDS_BYTES = 256e6   # at most this many and this much memory
BNORM_TOL = 1e-3            # accuracy of the monopoles' field for |b| alone (the stopping test's scale)


def _inexact_krylov(x, Bf, residual, field, apply, L, bnorm, tol, maxiter, field_tol):
    """The solve's iteration (global and local): ``Bf`` the field of ``x`` (degree L + 1, to
    ``field_tol``), ``residual(x, Bf)`` = b - A x; while |b - A x| > tol |b| (``bnorm``), GMRES
    for the correction y (A y = r), then x += y and Bf += the field of y.  ``field(v, Q, t)``:
    the field (local coefficients to degree Q) of unknowns v to relative accuracy t;
    ``apply(v, B)`` = A v from v's field B.  Inexact Krylov: with |r| = res |b| the operator
    needs relative accuracy only ~ 0.1 tol / res (0.05 and a 3e-3 cap for margin); GMRES aims
    at 0.7 tol (margin for the inexact matvec: the true residual decides).  The matvecs'
    fields are taken to degree L + 1 and kept (the first KEEP_FIELDS, within KEEP_FIELDS_BYTES;
    none at a cold start, x = 0, where the sum would not be accurate enough): y = sum_k w_k v_k
    over the vectors GMRES multiplied, so y's field is sum_k w_k B_k, without evaluating it
    again, when that sum's error bound sum_k |w_k| t_k (t_k: the accuracy v_k's fields had) is
    within what the evaluation of y would be allowed, t_y |y| (t_y = field_tol |x| / |y|
    capped at 3e-3), or within half the allowance of x's own field, field_tol |x| / 2 (so
    Bf's error stays <= 1.5 field_tol |x|); else y's field is evaluated at t_y.  Returns (x, Bf,
    GMRES iterations, the true relative residual)."""
    it = 0
    keep = min(KEEP_FIELDS, int(KEEP_FIELDS_BYTES // (8 * Bf.shape[0] * (L + 2) ** 2))) if np.any(x) else 0
    while True:
        r = residual(x, Bf)
        rn = np.linalg.norm(r)
        res = rn / bnorm if bnorm > 0 else 0.0
        if res <= tol or it >= maxiter:
            return x, Bf, it, res
        tol_mv = min(3e-3, max(field_tol, 0.05 * tol / res))
        kept = []

        def matvec(v):
            full = len(kept) < keep
            B = field(v, L + 1 if full else L, tol_mv)
            if full:
                kept.append(B)
            return apply(v, B)

        y, k, _, w = gmres(matvec, r.ravel(), tol=0.7 * tol * bnorm / rn, maxiter=maxiter - it,
                           final_residual=False, weights=True)
        it += k
        y = y.reshape(x.shape)
        x = x + y
        yn = np.linalg.norm(y)
        xn = np.linalg.norm(x)
        tol_y = min(3e-3, max(field_tol, field_tol * xn / yn)) if yn > 0 else field_tol
        if len(w) <= len(kept) and tol_mv * np.abs(w).sum() <= max(tol_y * yn, 0.5 * field_tol * xn):
            for wk, B in zip(w, kept):
                if wk != 0.0:
                    Bf = Bf + wk * B
        else:
            Bf = Bf + field(y, L + 1, tol_y)


class Solver:
    """Reusable solver for fixed radii, charges and dielectric constants.

    ``Solver(radii, charges, kappa_p, kappa_0=1.0, *, n_patches=392, tol=1e-4)``;
    ``.solve(centers, external_field=None)`` returns a :class:`BEMResult`.  Successive
    calls warm-start GMRES from the previous solution (coefficients are in the
    lab frame, so they stay valid as spheres move and rotate).

    ``parallel``: numba-parallel pair kernels (default: from ``PARALLEL_MIN_N`` spheres on, when
    numba has more than one thread).  From ``tree_min`` (= ``TREE_MIN_N``,
    200) spheres on, far spheres enter through the cell multipoles of an octree
    (:mod:`.spheretree`, same truncation tolerance), by the fast multipole method of
    :mod:`.fmm` (``far_field="fmm"``) or as a treecode (``"tree"``); ``"auto"`` (default):
    the treecode below ``FMM_MIN_N`` spheres, the FMM from there on.  :meth:`rotate_warm_start` turns the
    stored solution with the spheres (the coupling does it for fragments that spun).

    ``predict`` (default True): a warm solve starts GMRES from the previous solution plus
    its last change, x_k + alpha (x_k - x_k^0) (x_k^0: the start solve k was given, i.e.
    x_{k-1} turned with the spheres), alpha = (t - t_k) / (t_k - t_{k-1}) (at most 2) when
    :meth:`solve` is given the configuration's time ``t``, else 1 (an adaptive update rule
    re-solves after about the same motion each time): a linear predictor in time, as
    polarizable force fields in MD use.  Sphere by sphere: each keeps the times of its own last
    two solves and its change between them, so that :meth:`solve_local` (which re-solves some
    spheres) predicts its spheres and leaves the others' steps for a later solve (in the
    500-primary window's replay, ``benchmarks/bench_solve_replay.py --scene np500``, GMRES
    iterations 1.94 -> 1.56 per global solve, 3.01 -> 1.73 per local re-solve).  Only a change
    that GMRES measured is extrapolated: not
    after a solve that took its start as it was (0 iterations), nor a change below
    ``PREDICT_MIN`` tol |x| (the solve's own error, which would otherwise be fed back from
    solve to solve and make the forces drift within the tolerance).  After each solve it checks
    itself: the next solve takes the step only if this solution lies closer to the predicted
    start than to the plain one (a random walk, which no step predicts, keeps the plain warm
    start).  The stopping test is the same true residual, so only the number of GMRES iterations
    changes (docs/performance.md).

    ``wall_kappa``: a plane wall z = ``wall_z`` [m] below the spheres with this dielectric
    constant (``math.inf``: a grounded conductor; ``None``, the default: no wall), by the
    images of every sphere's whole density inside the operator (:mod:`.wall`);
    ``wall_kappa = kappa_0`` has no image and gives the free-space solution.
    """

    def __init__(self, radii, charges, kappa_p, kappa_0=1.0, *, n_patches=392, tol=1e-4,
                 maxiter=600, on_fail="warn", parallel=None, far_field="auto", comm=None,
                 wall_z=0.0, wall_kappa=None, predict=True):
        self.radii, self.charges, self.kappa_p, self.kappa_0, self.tol = _validate_static(
            radii, charges, kappa_p, kappa_0, tol)
        self.wall_z, self.wall_kappa = wall.validate_wall(wall_z, wall_kappa)
        #: image factor beta = (kappa_w - kappa_0)/(kappa_w + kappa_0) (0: no wall, no images)
        self.beta = 0.0 if self.wall_kappa is None else wall.image_factor(self.wall_kappa, self.kappa_0)
        self.L = degree_from_n_patches(n_patches)
        self.grid = sphere_grid(self.L)
        if on_fail not in ("warn", "raise"):
            raise ValueError(f"on_fail must be 'warn' or 'raise', got {on_fail!r}")
        self.maxiter = int(maxiter)
        self.on_fail = on_fail
        N = self.radii.size
        k0 = self.kappa_0
        self.kbar = 0.5 * (self.kappa_p + k0)
        self.dk = k0 - self.kappa_p
        deg = self.grid.degree
        # D_il = kbar_i + dk_i / (2 (2l + 1)); l = 0 gives kappa_0
        self.D = self.kbar[:, None] + self.dk[:, None] / (2.0 * (2.0 * deg[None, :] + 1.0))
        self.sigma0 = self.charges / (4.0 * np.pi * self.radii ** 2 * k0)   # total uniform part
        self.c00 = self.sigma0 * np.sqrt(4.0 * np.pi)
        self.wphys = self.radii[:, None] ** 2 * self.grid.weights[None, :]  # (N, n) m^2
        self._x = None  # warm start (N, ncoef-1)
        self.predict = bool(predict)
        self._dx = None  # the last solve's change from the start it was given (N, ncoef-1)
        self._ts = np.full((N, 2), np.nan)  # per sphere: times of its last two solves (NaN: not given)
        self._predict_ok = True  # the last solve's check: would its step have helped?
        self._warned_resolution = False
        self.N = N
        # numba-parallel pair kernels when this process has threads (numba's: the machine's cores;
        # a sweep's worker gets cores / workers) and the work per call dwarfs the parallel start-up
        if parallel is None:
            import numba
            parallel = numba.get_num_threads() > 1 and N >= PARALLEL_MIN_N
        self._parallel = bool(parallel)
        # far spheres through cell multipoles (spheretree.py) from this many spheres on:
        # at N = 1000 that is 1.4x faster per evaluation, at N = 50 there is nothing to group
        self.tree_min = TREE_MIN_N
        if far_field not in ("auto", "fmm", "tree"):
            raise ValueError(f"far_field must be 'auto', 'fmm' or 'tree', got {far_field!r}")
        #: the evaluations' rows split over the ranks of ``comm`` (mpi4py), allgathered
        self.part = RowPartition(comm)
        #: far field from tree_min on: "fmm" (cell-to-cell, :mod:`.fmm`), "tree" (cell-to-sphere)
        #: or "auto" (the treecode below FMM_MIN_N spheres, the FMM from there on)
        self.far_field = far_field

    def rotate_warm_start(self, rotations) -> None:
        """Turn the stored solution (the next solve's initial guess) with the spheres:
        sphere i's density becomes sigma_i(R_i^T u) (rotations (N, 3, 3), proper).  A
        fragment that spun since the last solve then starts GMRES from its own turned
        solution instead of the lab-frame one, which is off by ~ l * angle per degree l."""
        if self._x is None:
            return
        R = np.ascontiguousarray(rotations, float)
        if R.shape != (self.N, 3, 3):
            raise ValueError(f"rotations must have shape ({self.N}, 3, 3), got {R.shape}")
        C = np.zeros((self.N, self.grid.ncoef))
        C[:, 1:] = np.asarray(self._x, float).reshape(self.N, -1)
        out = np.empty_like(C)
        Jp, Jc, Jv, Tp, Tc, Tv, _ = translate.sparse_tables(self.L)
        translate.rotate_coefficients(C, R, self.L, Jp, Jc, Jv, Tp, Tc, Tv, out)
        self._x = out[:, 1:].copy()
        if self._dx is not None:              # the predictor's step turns with its spheres
            C[:, 1:] = np.asarray(self._dx, float).reshape(self.N, -1)
            translate.rotate_coefficients(C, R, self.L, Jp, Jc, Jv, Tp, Tc, Tv, out)
            self._dx = out[:, 1:].copy()

    def warm_state(self) -> dict:
        """The warm start of the next solve (arrays; empty before the first solve): the last
        solution ``x``, its change ``dx`` for the predictor, the last two solve times ``t``
        (NaN: not given).  :meth:`set_warm_state` restores it (restarts resume to the bit)."""
        def arr(a):                          # copies: the step is updated in place by later solves
            return np.zeros(0) if a is None else np.array(a, float)
        return {"x": arr(self._x), "dx": arr(self._dx),
                "t": self._ts.ravel().copy(),
                "ok": np.array([self._predict_ok])}

    def set_warm_state(self, x, dx=None, t=None, ok=None) -> None:
        """Restore :meth:`warm_state`'s arrays (``dx``, ``t``, ``ok`` may be missing)."""
        shape = (self.N, self.grid.ncoef - 1)

        def arr(a):
            if a is None or np.size(a) == 0:
                return None
            a = np.array(a, float)
            if a.size != shape[0] * shape[1]:
                raise ValueError(f"warm state: {a.size} coefficients, this solver has {shape[0] * shape[1]}")
            return a.reshape(shape)
        self._x, self._dx = arr(x), arr(dx)
        if self._x is None:
            self._dx = None
        self._ts = np.full((self.N, 2), np.nan)   # t: (N, 2) per sphere, or (2,) for all (older states)
        if t is not None and np.size(t) in (2, 2 * self.N):
            self._ts[:] = np.asarray(t, float).reshape(-1, 2)
        self._predict_ok = True if ok is None or np.size(ok) == 0 else bool(np.asarray(ok).ravel()[0])

    def _alphas(self, t):
        """The predictor's factors (N,): (t - t_k)/(t_k - t_{k-1}) capped at 2 with sphere i's
        own last two solve times; 1 where they (or t) are not known; 0 without a step."""
        if not self.predict or self._dx is None:
            return np.zeros(self.N)
        t0, t1 = self._ts[:, 0], self._ts[:, 1]
        if t is None:
            return np.ones(self.N)
        with np.errstate(invalid="ignore", divide="ignore"):
            ok = (t1 > t0) & (t >= t1)                 # False where NaN
            return np.where(ok, np.minimum(2.0, (t - t1) / np.where(ok, t1 - t0, 1.0)), 1.0)

    def _solved(self, S, t):
        """Spheres S (indices or a slice) were solved at time t (None: not given)."""
        self._ts[S, 0] = self._ts[S, 1]
        self._ts[S, 1] = np.nan if t is None else t

    def _new_step(self, S, dx, x, alpha, dx_prev):
        """After a solve of spheres S that moved their densities by dx from the (unpredicted)
        start to x (dx None: nothing measured, it took its start or started cold): dx becomes
        their next step where it is above the solve's own error, PREDICT_MIN tol |x| (a change at
        the tolerance's level, extrapolated, would be fed back from solve to solve), else they
        have none; and the check of whether the step taken (alpha dx_prev) helped."""
        big = False
        if dx is not None:
            if dx_prev is not None and np.any(alpha[:, None] * dx_prev):
                self._predict_ok = bool(np.linalg.norm(dx - alpha[:, None] * dx_prev) < np.linalg.norm(dx))
            big = np.linalg.norm(dx) > PREDICT_MIN * self.tol * np.linalg.norm(x)
        if self._dx is None:
            if not big:
                return
            self._dx = np.zeros_like(self._x)
        self._dx[S] = dx if big else 0.0
        if not np.any(self._dx):
            self._dx = None

    # -- helpers --------------------------------------------------------------
    def _en(self, e):
        """Normal component at the nodes: (N*n,3) -> (N,n)."""
        n = self.grid.n
        return np.einsum("ikd,kd->ik", e.reshape(self.N, n, 3), self.grid.nodes)

    # -- main -------------------------------------------------------------------
    def solve(self, centers, external_field=None, t=None) -> "BEMResult":
        """Solve at ``centers`` (N, 3) [m]; ``t``: the configuration's time (any unit; only
        the predictor's step uses it, optional)."""
        centers = _validate_centers(centers, self.radii)
        if t is not None:
            t = wall.finite_number("t", t)
        if self.wall_kappa is not None:
            wall.check_above(centers, self.radii, self.wall_z)
        if not self._warned_resolution and np.any(self.dk != 0.0):
            gap, i, j = min_relative_gap(centers, self.radii)
            what = f"spheres {i} and {j} are"
            if self.beta != 0.0:            # a sphere and its own image: twice its wall gap
                gw = 2.0 * wall.wall_gaps(centers, self.radii, self.wall_z) / self.radii
                if gw.min() < gap:
                    gap, i = float(gw.min()), int(np.argmin(gw))
                    what = f"sphere {i} and its wall image are"
            if gap < resolution_gap(self.L):
                L_need = int(np.ceil(RESOLUTION_LIMIT / np.sqrt(max(gap, 1e-12))))
                warnings.warn(
                    f"{what} {gap:.3g} radii apart, below the ~1 % force-accuracy limit "
                    f"{resolution_gap(self.L):.3g} of n_patches = {2 * (self.L + 1) ** 2} (degree {self.L}); "
                    f"n_patches >= {2 * (L_need + 1) ** 2} resolves this gap (warned once per Solver)",
                    BEMResolutionWarning, stacklevel=2)
                self._warned_resolution = True
        with _blas_serial():
            res = self._solve_m2l(centers, external_field, self._alphas(t), self._predict_ok)
        self._solved(slice(None), t)
        return res

    def _check_converged(self, res, it, what=""):
        if not (res <= self.tol):
            msg = (f"BEM GMRES{what} did not converge: relative residual {res:.3e} > tol "
                   f"{self.tol:.1e} after {it} iterations")
            if self.on_fail == "raise":
                raise RuntimeError(msg)
            warnings.warn(msg, BEMConvergenceWarning, stacklevel=3)

    def solve_local(self, centers, spheres, t=None):
        """Re-solve the spheres ``spheres`` (indices) only, the others' densities kept as the
        last solve left them (or as :meth:`rotate_warm_start` turned them): rows S of A x = b,
        A_SS x_S = b_S - A_SF x_F, by the same steps as :meth:`solve` (the full-accuracy
        field of every sphere on S at the warm start, relaxed Krylov corrections among S, the
        true residual of rows S against |b_S| at ``tol``).  Costs what S touches: its rows of
        one far-field evaluation and the pairs among S (the coupling's local re-solves,
        ``bem_local``; docs/performance.md).  Returns (forces on S (k, 3) [N], U_inter [J]
        with the other spheres' potentials of their last solve, GMRES iterations, residual).
        Not with a wall (images) or an applied field; needs a previous solve."""
        centers = _validate_centers(centers, self.radii)
        S = np.unique(np.asarray(spheres, dtype=np.int64))
        if self._x is None or self.beta != 0.0 or not np.any(self.dk != 0.0):
            raise ValueError("solve_local needs a previous solve, no wall and kappa_p != kappa_0")
        if S.size == 0 or S[0] < 0 or S[-1] >= self.N:
            raise ValueError(f"solve_local: spheres must be indices in [0, {self.N}), at least one")
        g = self.grid
        N, nc, L = self.N, g.ncoef, self.L
        lfac = (g.degree / 1.0)[None, :] / self.radii[S][:, None]
        scale = (self.dk[S][:, None] / self.D[S])[:, 1:]
        field_tol = 0.1 * self.tol
        x = np.array(self._x, float).reshape(N, nc - 1)
        if t is not None:
            t = wall.finite_number("t", t)
        x_start = x[S].copy()                    # the predictor's next step is xS - x_start
        alpha = self._alphas(t)[S]
        dx_prev = self._dx[S] if np.any(alpha) else None
        if dx_prev is not None and self._predict_ok:
            x[S] += alpha[:, None] * dx_prev
        with _blas_serial():
            tree = spheretree.build_tree(centers, self.radii) if N >= self.tree_min else None
            C = np.zeros((N, nc))
            C[:, 0] = self.c00
            C[:, 1:] = x
            # every rank computes the rows S itself, by the treecode (whose targets are the
            # spheres; the FMM's are cells too)
            Bf = self._local(centers, C, L + 1, field_tol, tree, rows=S)[S]
            Bmono = self._local_monopoles(centers, L, BNORM_TOL, tree, rows=S)[S]     # for |b_S| only
            cS, rS = np.ascontiguousarray(centers[S]), np.ascontiguousarray(self.radii[S])
            rows = np.arange(S.size, dtype=np.int64)

            def en_coeffs(B):
                return -(lfac * B[:, :nc])[:, 1:]

            def among(v, Q, tol_f):              # rows S, sources S (no monopoles)
                CS = np.zeros((S.size, nc))
                CS[:, 1:] = v.reshape(S.size, nc - 1)
                B = np.empty((S.size, (Q + 1) ** 2))
                self._direct(cS, rS, CS, Q, tol_f, B, rows)
                return B

            bnorm = np.linalg.norm(-scale * en_coeffs(Bmono))
            xS, Bf, it, res = _inexact_krylov(
                x[S].copy(), Bf, lambda xS, Bf: -xS - scale * en_coeffs(Bf),
                among, lambda v, B: v + (scale * en_coeffs(B)).ravel(), L, bnorm, self.tol, self.maxiter,
                field_tol)
        self._check_converged(res, it, f" (local re-solve of {S.size} spheres)")
        x[S] = xS
        self._x = x
        self._new_step(S, xS - x_start if it > 0 else None, xS, alpha, dx_prev)
        self._solved(S, t)
        CS = np.zeros((S.size, nc))
        CS[:, 0] = self.c00[S]
        CS[:, 1:] = xS
        F = _coefficient_forces(_force_operators(L)[0], Bf, CS, rS, np.broadcast_to(self.kappa_0, (N,))[S])
        self._pc[S] = Bf[:, 0] / np.sqrt(4.0 * np.pi)
        Uint = float(0.5 * np.sum(self.charges * self._pc) / EPS0)
        return F, Uint, int(it), float(res)

    # -- the solve: rotation-based M2L (translate.py) ---------------------------
    def _sources(self, centers, C):
        """The sources of a far-field evaluation: the spheres, then (with a wall) their images
        (:func:`.wall.with_images`); the targets are always the first N."""
        C = np.ascontiguousarray(C, float)
        if self.beta == 0.0:
            return centers, self.radii, C
        return wall.with_images(centers, self.radii, C, self.wall_z, self.beta)

    def _local(self, centers, C, Q, tol_f, tree=None, rows=None):
        """Local coefficients (N, (Q+1)^2) of the potential of the other spheres (and of every
        sphere's wall image) on each S_i (far spheres through the cells of ``tree``, a
        :class:`.spheretree.SphereTree` over the sources of :meth:`_sources`: by the FMM of
        :mod:`.fmm`, or by the treecode when ``far_field == "tree"``); under MPI each rank
        computes its rows (:class:`.partition.RowPartition`) and every rank gets all of them.
        ``rows``: only these targets, on every rank alike, by the treecode (a local re-solve;
        the other rows of the result are undefined)."""
        N = self.N
        sc, sr, C = self._sources(centers, C)
        B = np.empty((len(sc), (Q + 1) ** 2))
        mine = self.part.mine(N) if rows is None else rows
        gather = self.part.gather if rows is None else (lambda out: out)
        if tree is not None and (self._far() == "tree" or rows is not None):
            spheretree.local_expansions(sc, sr, C, self.L, Q, tol_f, tree, B, mine)
            return gather(B[:N])
        if tree is not None:
            return fmm.m2l_local_fmm(sc, sr, C, self.L, Q, tol_f, tree,
                                     self._fmm_lists(tree, tol_f), B, part=self.part, n_targets=N)
        self._direct(sc, sr, C, Q, tol_f, B, mine)
        return gather(B[:N])

    def _direct(self, sc, sr, C, Q, tol_f, B, targets):
        """B[targets] = the local coefficients (degree Q) on each target of every other source's
        series C, pair by pair (:mod:`.lanes`, four pairs at a time, where its written-out
        rotations reach Q; else :func:`.translate.m2l_local`)."""
        log_tol = float(np.log(tol_f))
        tables = translate.sparse_tables(self.L)
        if lanes.usable(Q):
            kern = lanes.m2l_local_lanes if self._parallel else lanes.m2l_local_lanes_serial
            kern(sc, sr, C, self.L, Q, log_tol, tables[-1], B, targets)
        else:
            kern = translate.m2l_local if self._parallel else translate.m2l_local_serial
            kern(sc, sr, C, self.L, Q, self.L, log_tol, *tables, B, targets)

    def _far(self):
        """The far-field path this solver takes from tree_min on: "fmm" or "tree"."""
        if self.far_field == "auto":
            return "fmm" if self.N >= FMM_MIN_N else "tree"
        return self.far_field

    def _fmm_lists(self, tree, tol_f):
        """The FMM's interaction lists for this geometry, one per quarter decade of tolerance."""
        key = fmm.list_tolerance(tol_f)
        if key not in self._lists:
            self._lists[key] = fmm.interaction_lists(tree, fmm.list_acceptance(self.L, key))
        return self._lists[key]

    def _local_monopoles(self, centers, Q, tol_f, tree=None, rows=None):
        """The fixed monopoles' local coefficients on each sphere (``rows``: as in :meth:`_local`)."""
        N = self.N
        C = np.zeros((N, self.grid.ncoef))
        C[:, 0] = self.c00
        sc, sr, C = self._sources(centers, C)
        B = np.empty((len(sc), (Q + 1) ** 2))
        if tree is not None and self._far() == "fmm" and rows is None:
            return fmm.m2l_local_fmm(sc, sr, C, self.L, Q, tol_f, tree,
                                     self._fmm_lists(tree, tol_f), B, pcap=0, part=self.part, n_targets=N)
        kern = translate.monopole_local if self._parallel else translate.monopole_local_serial
        kern(sc, sr, sr * C[:, 0], Q, float(np.log(tol_f)),
             translate.legendre_norms(Q), B, self.part.mine(N) if rows is None else rows)
        return self.part.gather(B[:N]) if rows is None else B[:N]

    def _solve_m2l(self, centers, external_field, alpha, use_step=False):
        g = self.grid
        N, nc, L = self.N, g.ncoef, self.L
        dx_prev = self._dx                   # the predictor's step (alpha = 0: none)
        X = (centers[:, None, :] + self.radii[:, None, None] * g.nodes[None, :, :]).reshape(-1, 3)
        eext = _external_field(external_field, X)
        en_ext = 0.0
        if eext is not None:
            eext = EPS0 * eext
            en_ext = (self._en(eext) @ g.proj.T)[:, 1:]
        lfac = (g.degree / 1.0)[None, :] / self.radii[:, None]          # l / a_i
        scale = (self.dk[:, None] / self.D)[:, 1:]
        # One truncation tolerance for the residual, the forces and the energy: on the 50-
        # and 1000-sphere agglomerates (kappa_p = 10, tol 1e-4) it changes the forces by
        # 1.9e-7 / 1.3e-6 of max |F| against a 1e-9 evaluation (1e-3 is the discretisation
        # error at 392 patches) and U by < 1e-8.
        field_tol = 0.1 * self.tol

        def en_coeffs(B):                    # Pi_lm[eps0 E_others . n], l >= 1
            return -(lfac * B[:, :nc])[:, 1:]

        def coeffs(v, monopoles):            # all coefficients from the l >= 1 unknowns
            C = np.zeros((N, nc))
            if monopoles:
                C[:, 0] = self.c00
            C[:, 1:] = v.reshape(N, nc - 1)
            return C

        coupled = np.any(self.dk != 0.0)
        if N >= self.tree_min:               # over the sources: the spheres and their images
            imaged = self.beta != 0.0
            tree = spheretree.build_tree(
                np.concatenate((centers, wall.mirror(centers, self.wall_z))) if imaged else centers,
                np.concatenate((self.radii, self.radii)) if imaged else self.radii)
        else:
            tree = None
        self._lists = {}                     # the FMM's interaction lists of this geometry

        def local(C, Q, tol_f):
            return self._local(centers, C, Q, tol_f, tree)

        if coupled:
            # Bf: local coefficients (degree L + 1) of the potential of the other spheres'
            # current densities -- the residual, the forces and the energy.  At a cold start
            # those of the fixed monopoles; then updated by superposition with each GMRES
            # correction y, evaluated to the accuracy its size needs (|y| << |x| when warm).
            # ||b||, b = -D^-1 dk Pi[(e(monopoles) + e_ext) . n]: a scale only (of the stopping
            # test), from the monopoles' field to degree L at BNORM_TOL when warm; at a cold start
            # that field is the first Bf (degree L + 1, field_tol)
            cold = self._x is None
            Bmono = self._local_monopoles(centers, L + 1 if cold else L, field_tol if cold else BNORM_TOL, tree)
            bnorm = np.linalg.norm(-scale * (en_coeffs(Bmono) + en_ext))
            if cold:
                x = np.zeros((N, nc - 1))
                x_start = None
                Bf = Bmono
            else:
                x = np.array(self._x, float).reshape(N, nc - 1)
                x_start = x.copy()               # the predictor's next step is x - x_start
                if use_step and np.any(alpha):
                    x = x + alpha[:, None] * dx_prev
                Bf = local(coeffs(x, True), L + 1, field_tol)

            x, Bf, it, res = _inexact_krylov(
                x, Bf, lambda x, Bf: -x - scale * (en_coeffs(Bf) + en_ext),             # b - A x
                lambda v, Q, t: local(coeffs(v, False), Q, t),
                lambda v, B: v + (scale * en_coeffs(B)).ravel(), L, bnorm, self.tol, self.maxiter, field_tol)
            self._check_converged(res, it)
        else:
            x, it, res = np.zeros((N, nc - 1)), 0, 0.0
            x_start = None
            Bf = self._local_monopoles(centers, L + 1, field_tol, tree)  # sigma_b = 0: monopoles only
        measured = x_start is not None and it > 0      # a change GMRES measured (none when it took the start)
        self._new_step(slice(None), x - x_start if measured else None, x, alpha, dx_prev)
        self._x = x.copy()
        C = coeffs(x, True)
        return self._postprocess_m2l(centers, X, C, Bf, eext, it, res)

    def _postprocess_m2l(self, centers, X, C, Bf, eext, it, res):
        from .forces import forces_and_torques
        g = self.grid
        N, n = self.N, g.n
        G, Lam = _force_operators(self.L)
        nc = g.ncoef
        a = self.radii
        k0 = self.kappa_0
        # Eq. 11 in coefficient space (orthonormal Y_lm, exact): eps0 E_others = -grad p,
        # p = sum B_nm (r/a)^n Y_nm, grad of degree n -> degree n - 1 (G); torque from
        # (u x grad) p, degree-preserving (Lam).  Only degrees <= L of E meet sigma.
        F = _coefficient_forces(G, Bf, C, a, k0)

        def sigma():
            return C @ g.Y.T

        def torques():
            T = np.empty((N, 3))
            BTn = np.ascontiguousarray(Bf[:, :nc].T)
            for c in range(3):
                T[:, c] = -k0 * a ** 2 / EPS0 * np.einsum("ki,ik->i", Lam[c] @ BTn, C)
            return T

        # the wall's reaction: minus the spheres' forces other than the applied field's (their
        # mutual forces sum to zero to the field tolerance, so this is the images' part)
        wall_force = -F.sum(axis=0) if self.beta != 0.0 else np.zeros(3)
        lazy = {"sigma": sigma, "torques": torques}
        if eext is not None:
            S = sigma()
            Fx, Tx = forces_and_torques(S * self.wphys, eext.reshape(N, n, 3), g.nodes, a, k0)
            F = F + Fx
            T = torques() + Tx
            lazy = {"sigma": lambda: S, "torques": lambda: T}
        U_self = self.charges ** 2 / (8.0 * np.pi * EPS0 * k0 * self.radii)
        pc = Bf[:, 0] / np.sqrt(4.0 * np.pi)            # eps0 psi_others (and images) at the centres
        self._pc = pc.copy()                             # (what a local re-solve keeps of the others)
        Uint = float(0.5 * np.sum(self.charges * pc) / EPS0) if (N > 1 or self.beta != 0.0) else 0.0
        U = float(np.sum(U_self) + Uint)
        sigma_f = self.charges / (4.0 * np.pi * self.radii ** 2)
        result = BEMResult(
            forces=F, energy=U, interaction_energy=Uint, patch_areas=self.wphys.copy(),
            normals=np.asarray(g.nodes), coefficients=C, iterations=int(it),
            residual=float(res), L=self.L, wall_force=wall_force)
        lazy["sigma_b"] = lambda: result.sigma - sigma_f[:, None]
        lazy["patch_centers"] = lambda: X.reshape(N, n, 3)
        result._lazy = lazy
        return result


def solve(centers, radii, charges, kappa_p, kappa_0=1.0, *, n_patches=392, tol=1e-4,
          external_field=None, **kwargs) -> BEMResult:
    """One-shot solve; see :class:`Solver` (kwargs: maxiter, on_fail, parallel, far_field,
    wall_z, wall_kappa, predict)."""
    return Solver(radii, charges, kappa_p, kappa_0, n_patches=n_patches, tol=tol,
                  **kwargs).solve(centers, external_field=external_field)
