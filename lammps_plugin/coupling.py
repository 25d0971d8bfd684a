"""The only code that touches both LAMMPS and the BEM: a ``fix external`` callback.

A deck declares ``fix bem all external pf/callback N 1`` (N = ``bem_every``, the
paper's dt_E/dt_C = 40) and ``fix_modify bem energy yes``; :func:`attach` (called by
the driver, or by a user's own script: ``lammps_plugin.coupling.attach(lmp)``)
reads the BEM settings from the deck's variables, assigns the charges (Eq. 23,
stored in the per-atom ``q`` so that dumps carry them) and registers the callback.
Every N steps the callback solves the electrostatics on the current positions;
LAMMPS adds the returned forces on every step until the next update (Napply = 1),
as the paper holds them for dt_E.  The interaction energy U_inter (Eq. D3) goes to
LAMMPS's global energy (thermo ``f_bem`` and ``pe``); if the deck declares the internal
variables ``bem_iter``, ``bem_res``, ``bem_sec`` they receive the last BEM solve's GMRES
iterations, residual and wall time (thermo ``v_bem_iter`` ...; they stay 0 in Coulomb mode).
With ``bem_adapt`` = EPS > 0 a callback re-solves only once the particles have moved
relative to each other by EPS (:mod:`.update_rule`, rigid rotation of each fragment
removed) and otherwise re-applies the last forces, rotated with their fragments:
nothing is solved in free flight, in a resting agglomerate, while fragments spin, or
while they drift apart slowly; a re-solve starts GMRES from the last solution turned
with each fragment (:meth:`lammps_plugin.bem.Solver.rotate_warm_start`).

Torques are not injected: the free charge of every particle is uniform and the
particles are isotropic spheres, so the electrostatic free energy is invariant
under a rotation of any particle about its centre and the exact torque (Eq. 11b)
vanishes. (This wheel has no ``fix addtorque/atom`` either.)

Two modes, chosen from what the scene needs:

* ``coulomb`` -- every ``kappa_p == kappa_0`` and no external field: sigma_b = 0 and
  the field outside a uniformly charged sphere is that of a point charge (shell
  theorem), so the forces are exact pairwise Coulomb forces, no patches, no GMRES;
* ``bem`` -- the BEM solver of :mod:`lammps_plugin.bem` (warm-started, mesh,
  buffers and compiled kernels built once).

Patches live on r_p, contacts on r_pc = r_p + dbl (double-shell model, Sec. II D.3).
If two patch shells intersect (centre distance < 2 r_p, i.e. overlap > 2 dbl) the
callback records a :class:`PatchIntersectionError` naming the step and the atom ids;
a ``fix halt`` on the internal variable ``bem_error`` stops LAMMPS at that step and
the driver raises the error -- never NaN forces.
"""
from __future__ import annotations

import ctypes
import math
import time
from functools import cached_property
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange

from . import update_rule
from .update_rule import closest_pair
from .charges import exponential_surface_charges, net_charges

from .constants import EPS0  # noqa: E402  vacuum permittivity [F/m]


class PatchIntersectionError(RuntimeError):
    """Two particles' patch shells intersect: the double-shell model is violated."""


#: spheres from which the Coulomb-mode forces are summed row by row, in SIMD lanes and threads
#: (:func:`coulomb_rows`); below it the serial pair loop (a thread launch costs more than 50
#: spheres' pairs)
COULOMB_ROWS_MIN = 256

#: ``bem_local 1``: a local re-solve of at most this share of the spheres; more, and the callback
#: solves them all (a local one then costs as much or more: its pairs among S go pair by pair)
LOCAL_MAX_SHARE = 0.5
#: ... and it re-solves every sphere whose held motion would reach bem_adapt within this many more
#: steps like its last one, a_i + (1 + LOCAL_AHEAD) m_i >= bem_adapt, so that the next callbacks
#: hold again (500 primaries, first 40 us, side by side: BEM 66 s with 2, 103 s with 5 -- half
#: the re-solves then exceed LOCAL_MAX_SHARE --, 120 s global; docs/performance.md)
LOCAL_AHEAD = 2.0


def coulomb_pairs(x, q, kappa_0, radii):
    """Exact forces [N], interaction energy [J] of uniformly charged spheres with kappa_p = kappa_0,
    and the pair with the smallest gap between its patch shells (radii [m]): (i, j, centre
    distance [m], surface gap [m]); from ``COULOMB_ROWS_MIN`` spheres on that pair only when two
    shells intersect (gap < 0), else (-1, -1, inf, inf).

    F_i = sum_j q_i q_j (x_i - x_j) / (4 pi eps0 kappa_0 |x_i - x_j|^3);
    U_inter = sum_{i<j} q_i q_j / (4 pi eps0 kappa_0 |x_i - x_j|)  (Eq. D3 for point charges).
    Below ``COULOMB_ROWS_MIN`` spheres :func:`coulomb_pair_loop`, from it on :func:`coulomb_rows`
    (called from Python: a cached compiled function that calls a parallel one crashes when
    numba loads it from its cache)."""
    if x.shape[0] >= COULOMB_ROWS_MIN:
        return coulomb_rows(x, q, kappa_0, radii)
    return coulomb_pair_loop(x, q, kappa_0, radii)


@njit(cache=True)
def coulomb_pair_loop(x, q, kappa_0, radii):
    """:func:`coulomb_pairs` with each pair visited once, serially."""
    n = x.shape[0]
    frc = np.zeros((n, 3))
    c = 1.0 / (4.0 * math.pi * EPS0 * kappa_0)
    energy = 0.0
    best = gap = np.inf
    bi = bj = -1
    for i in range(n):
        for j in range(i + 1, n):
            dx = x[i, 0] - x[j, 0]
            dy = x[i, 1] - x[j, 1]
            dz = x[i, 2] - x[j, 2]
            r2 = dx * dx + dy * dy + dz * dz
            r = math.sqrt(r2)
            g = r - radii[i] - radii[j]
            if g < gap:
                best, gap, bi, bj = r, g, i, j
            qq = c * q[i] * q[j]
            s = qq / (r2 * r)
            frc[i, 0] += s * dx
            frc[i, 1] += s * dy
            frc[i, 2] += s * dz
            frc[j, 0] -= s * dx
            frc[j, 1] -= s * dy
            frc[j, 2] -= s * dz
            energy += qq / r
    return frc, energy, bi, bj, best, gap


@njit(fastmath={"reassoc", "contract", "nsz"}, error_model="numpy", cache=True)
def _coulomb_row(xi, yi, zi, ri, j0, j1, X, Y, Z, q, radii):
    """Sums over j in [j0, j1) of q_j (x_i - x_j)/|x_i - x_j|^3 and q_j/|x_i - x_j|, and the
    number of patch shells (``radii`` [m]) that intersect sphere i's (radius ``ri``): (fx, fy,
    fz, energy, intersecting).  One SIMD loop (a count vectorizes, a running minimum does not;
    numba's error_model "numpy": no ZeroDivisionError branch per pair)."""
    fx = fy = fz = e = cross = 0.0
    for j in range(j0, j1):
        dx = xi - X[j]
        dy = yi - Y[j]
        dz = zi - Z[j]
        r = math.sqrt(dx * dx + dy * dy + dz * dz)
        u = 1.0 / r                       # one division and one square root a pair
        qu = q[j] * u
        s = qu * u * u
        fx += s * dx
        fy += s * dy
        fz += s * dz
        e += qu
        cross += 1.0 if r < ri + radii[j] else 0.0
    return fx, fy, fz, e, cross


@njit(parallel=True, cache=True)
def coulomb_rows(x, q, kappa_0, radii):
    """:func:`coulomb_pairs` for many spheres: each sphere's row summed over all others (every
    pair twice, no scatter), the rows across numba's threads and each row in SIMD lanes
    (reassociated: it differs from :func:`coulomb_pair_loop` by round-off, ~1e-15 of the
    largest force, and not with the number of threads).  U_inter is half the rows' sum, summed
    in row order.  The closest pair is looked for only when two patch shells intersect (a
    serial pass); otherwise (i, j, d, gap) = (-1, -1, inf, inf)."""
    n = x.shape[0]
    c = 1.0 / (4.0 * math.pi * EPS0 * kappa_0)
    X = np.ascontiguousarray(x[:, 0])
    Y = np.ascontiguousarray(x[:, 1])
    Z = np.ascontiguousarray(x[:, 2])
    frc = np.empty((n, 3))
    e_row = np.empty(n)
    crossing = np.empty(n)
    for i in prange(n):
        xi, yi, zi, ri = X[i], Y[i], Z[i], radii[i]
        ax, ay, az, ae, ac = _coulomb_row(xi, yi, zi, ri, 0, i, X, Y, Z, q, radii)
        bx, by, bz, be, bc = _coulomb_row(xi, yi, zi, ri, i + 1, n, X, Y, Z, q, radii)
        s = c * q[i]
        frc[i, 0] = s * (ax + bx)
        frc[i, 1] = s * (ay + by)
        frc[i, 2] = s * (az + bz)
        e_row[i] = 0.5 * s * (ae + be)
        crossing[i] = ac + bc
    energy = 0.0
    for i in range(n):
        energy += e_row[i]
    if crossing.max() == 0.0:
        return frc, energy, -1, -1, np.inf, np.inf
    _, _, bi, bj, best, gap = coulomb_pair_loop(x, np.zeros(n), kappa_0, radii)
    return frc, energy, bi, bj, best, gap


@njit(cache=True)
def coulomb_images(x, q, kappa_0, wall_z, beta, frc):
    """Add to ``frc`` the forces [N] of every sphere's image charge -beta q_j at (x_j, y_j,
    2 z_w - z_j) (its own included) and return their energy (1/2) sum_i q_i phi_img(x_i) [J]
    (a plane wall z = ``wall_z`` [m], beta = (kappa_w - kappa_0)/(kappa_w + kappa_0), 1 for a
    grounded conductor; :mod:`lammps_plugin.bem.wall`):

        F_i = sum_j -beta q_i q_j (x_i - x_j') / (4 pi eps0 kappa_0 |x_i - x_j'|^3)."""
    n = x.shape[0]
    c = -beta / (4.0 * math.pi * EPS0 * kappa_0)
    energy = 0.0
    for i in range(n):
        for j in range(n):
            dx = x[i, 0] - x[j, 0]
            dy = x[i, 1] - x[j, 1]
            dz = x[i, 2] + x[j, 2] - 2.0 * wall_z
            r2 = dx * dx + dy * dy + dz * dz
            r = math.sqrt(r2)
            qq = c * q[i] * q[j]
            s = qq / (r2 * r)
            frc[i, 0] += s * dx
            frc[i, 1] += s * dy
            frc[i, 2] += s * dz
            energy += 0.5 * qq / r
    return energy


@njit(fastmath={"reassoc", "contract", "nsz"}, error_model="numpy", cache=True)
def _image_row(xi, yi, zi, twice_zw, X, Y, Z, q):
    """Sums over all j of q_j (x_i - x_j')/|x_i - x_j'|^3 and q_j/|x_i - x_j'|, x_j' = (x_j, y_j,
    2 z_w - z_j) sphere j's mirror point (``twice_zw`` = 2 z_w [m]): (fx, fy, fz, e), one SIMD loop."""
    fx = fy = fz = e = 0.0
    for j in range(X.shape[0]):
        dx = xi - X[j]
        dy = yi - Y[j]
        dz = zi + Z[j] - twice_zw
        u = 1.0 / math.sqrt(dx * dx + dy * dy + dz * dz)
        qu = q[j] * u
        s = qu * u * u
        fx += s * dx
        fy += s * dy
        fz += s * dz
        e += qu
    return fx, fy, fz, e


@njit(parallel=True, cache=True)
def coulomb_image_rows(x, q, kappa_0, wall_z, beta, frc):
    """:func:`coulomb_images` for many spheres: each sphere's row over all images in SIMD lanes,
    the rows across numba's threads (reassociated: round-off ~1e-15 of the largest force from
    the serial loop, the same bits on any number of threads).  Adds to ``frc`` [N], returns the
    images' energy [J]."""
    n = x.shape[0]
    c = -beta / (4.0 * math.pi * EPS0 * kappa_0)
    X = np.ascontiguousarray(x[:, 0])
    Y = np.ascontiguousarray(x[:, 1])
    Z = np.ascontiguousarray(x[:, 2])
    e_row = np.empty(n)
    for i in prange(n):
        fx, fy, fz, e = _image_row(X[i], Y[i], Z[i], 2.0 * wall_z, X, Y, Z, q)
        s = c * q[i]
        frc[i, 0] += s * fx
        frc[i, 1] += s * fy
        frc[i, 2] += s * fz
        e_row[i] = 0.5 * s * e
    energy = 0.0
    for i in range(n):
        energy += e_row[i]
    return energy


def images(x, q, kappa_0, wall_z, beta, frc):
    """:func:`coulomb_images` below ``COULOMB_ROWS_MIN`` spheres, :func:`coulomb_image_rows` from
    it on (called from Python, as :func:`coulomb_pairs`)."""
    if x.shape[0] >= COULOMB_ROWS_MIN:
        return coulomb_image_rows(x, q, kappa_0, wall_z, beta, frc)
    return coulomb_images(x, q, kappa_0, wall_z, beta, frc)


@njit(cache=True)
def lowest_over_wall(x, radii, wall_z):
    """(i, gap [m]) of the sphere (``radii`` [m]) closest to the plane z = ``wall_z``."""
    bi = -1
    gap = np.inf
    for i in range(x.shape[0]):
        g = x[i, 2] - radii[i] - wall_z
        if g < gap:
            bi, gap = i, g
    return bi, gap


def coulomb_forces(x, q, kappa_0, wall_z, beta):
    """(forces [N], U_inter [J]) of :func:`coulomb_pairs` and, for beta != 0, the wall's images
    (:func:`images`)."""
    frc, energy, _, _, _, _ = coulomb_pairs(x, q, kappa_0, np.zeros(x.shape[0]))
    if beta != 0.0:
        energy += images(x, q, kappa_0, wall_z, beta, frc)
    return frc, energy


@njit(cache=True)
def gather(x, tag, order, ids, pos):
    """pos[k] = x[order[k]] (positions by atom id); False if tag[order[k]] != ids[k] for some k
    (LAMMPS reordered its atoms: the caller rebuilds ``order``)."""
    for k in range(ids.shape[0]):
        o = update_rule._u(order[k])
        if tag[o] != ids[k]:
            return False
        pos[k, 0] = x[o, 0]
        pos[k, 1] = x[o, 1]
        pos[k, 2] = x[o, 2]
    return True


@njit(cache=True)
def coulomb_update(x, tag, order, ids, q, kappa_0, radii, pos, f, wall_z, beta):
    """The whole Coulomb-mode callback in one call: :func:`gather`, :func:`coulomb_pair_loop`
    and :func:`coulomb_finish`.

    Returns (status, i, j, d, U_inter): status 0 = done; -2 = LAMMPS reordered its atoms (the
    caller rebuilds ``order``); -3 = the patch shells (``radii`` [m]) of the pair (i, j) at
    centre distance d [m] intersect; -4 = a non-finite force (nothing written); -5 = the patch
    shell of sphere i reaches the wall plane (d: its centre height above it [m])."""
    if not gather(x, tag, order, ids, pos):
        return -2, -1, -1, 0.0, 0.0
    frc, energy, bi, bj, best, gap = coulomb_pair_loop(pos, q, kappa_0, radii)
    return coulomb_finish(pos, q, kappa_0, radii, f, order, wall_z, beta, frc, energy, bi, bj, best, gap)


def coulomb_update_rows(x, tag, order, ids, q, kappa_0, radii, pos, f, wall_z, beta):
    """:func:`coulomb_update` with :func:`coulomb_rows` and :func:`coulomb_image_rows` (from
    ``COULOMB_ROWS_MIN`` spheres on)."""
    if not gather(x, tag, order, ids, pos):
        return -2, -1, -1, 0.0, 0.0
    frc, energy, bi, bj, best, gap = coulomb_rows(pos, q, kappa_0, radii)
    if beta != 0.0 and gap >= 0.0:
        k, wgap = lowest_over_wall(pos, radii, wall_z)
        if wgap <= 0.0:
            return -5, k, -1, pos[k, 2] - wall_z, 0.0
        energy += coulomb_image_rows(pos, q, kappa_0, wall_z, beta, frc)
    return coulomb_finish(pos, q, kappa_0, radii, f, order, wall_z, 0.0, frc, energy, bi, bj, best, gap)


@njit(cache=True)
def coulomb_finish(pos, q, kappa_0, radii, f, order, wall_z, beta, frc, energy, bi, bj, best, gap):
    """The rest of a Coulomb-mode callback after the pair sum (:func:`coulomb_pairs`' results):
    the shell-intersection test, the wall's images (beta != 0: :func:`coulomb_images`), the
    finite-force test and the forces written into LAMMPS's array ``f`` (:func:`scatter_rows`);
    returns :func:`coulomb_update`'s tuple."""
    if gap < 0.0:
        return -3, bi, bj, best, 0.0
    if beta != 0.0:
        k, wgap = lowest_over_wall(pos, radii, wall_z)
        if wgap <= 0.0:
            return -5, k, -1, pos[k, 2] - wall_z, 0.0
        energy += coulomb_images(pos, q, kappa_0, wall_z, beta, frc)
    if not math.isfinite(energy) or not np.all(np.isfinite(frc)):
        return -4, -1, -1, best, energy
    scatter_rows(frc, order, f)
    return 0, bi, bj, best, energy


@njit(cache=True)
def sorted_positions(x, tag, order, ids, pos, radii):
    """:func:`gather`, then the pair of smallest patch-shell gap (i, j, centre distance, gap) [m];
    i = -2 if LAMMPS reordered its atoms (the caller rebuilds ``order``)."""
    if not gather(x, tag, order, ids, pos):
        return -2, -2, 0.0, 0.0
    if ids.shape[0] < 2:
        return -1, -1, np.inf, np.inf
    return closest_pair(pos, radii)


@njit(cache=True)
def gather_and_hold(x, tag, order, ids, pos, pos_last, forces_last, pi, pj, inv_d2, gfar, labels, members,
                    first, R, params, radii, f, debt):
    """A held-forces callback in one call: :func:`gather`, then :func:`update_rule.hold_near`
    (the near pairs exactly, the far ones bounded and measured only where the bound reaches the
    threshold; with spheres held through motion ``debt`` (local re-solves) each pair against its
    own threshold).  Forces are written into ``f`` when held (m < eps, no patch shells
    intersecting).  Returns (i, j, d, gap, m, far): i = -2 if LAMMPS reordered its atoms;
    (i, j) the closest pair found, centre distance d and surface gap [m] (gap < 0: patch
    shells intersect); far = 1 if far pairs were measured one by one."""
    if not gather(x, tag, order, ids, pos):
        return -2, -2, 0.0, 0.0, np.inf, 0
    status, m, i, j, gap = update_rule.hold_near(pos, pos_last, forces_last, pi, pj, inv_d2, gfar, labels,
                                                 members, first, R, params, radii, debt, order, f)
    d = gap + radii[i] + radii[j] if i >= 0 else np.inf
    if gap < 0.0:
        m = np.inf
    return i, j, d, gap, m, status


@njit(cache=True)
def scatter_rows(src, order, dst):
    """dst[order[k]] = src[k] (forces by id back into LAMMPS's local order)."""
    for k in range(src.shape[0]):
        o = order[k]
        for a in range(3):
            dst[o, a] = src[k, a]


@dataclass
class BEMSettings:
    """BEM settings, each a deck variable (``-var`` overridable)."""

    kappa_p: float = 10.0        # particle dielectric constant
    kappa_0: float = 1.0         # medium dielectric constant
    n_patches: int = 392         # patches (quadrature nodes) per particle
    tol: float = 1e-4            # GMRES relative residual
    every: int = 40              # update interval [DEM steps]
    sigma0: float = 5e-6         # characteristic charge density [C/m^2]
    charge_seed: int = 1         # realization of Eq. 23
    rp: float = 10e-6            # patch-shell radius [m] (every particle's unless the data file's radii differ)
    dbl: float = 0.3e-6          # buffer-shell thickness [m]: patch radius = LAMMPS radius - dbl
    adapt: float = 0.0           # adaptive rule (update_rule.py): re-solve only when the pair
                                 # motion measure reaches this; 0 = at every callback
    wall_kappa: float | None = None  # the wall's dielectric constant (inf: grounded metal); None:
                                     # electrostatically inert (the paper's wall)
    wall_z: float = 0.0          # the wall plane z [m] (the decks' wall is z = 0)
    efield: float = 0.0          # applied field E_z in the medium, normal to the wall [V/m]
    local: int = 0               # 1: local re-solves (only the spheres that moved, with their
                                 # neighbours; :meth:`Coupling._local_update`); needs adapt > 0

    #: attribute -> deck variable
    DECK_NAMES = {"kappa_p": "kappa_p", "kappa_0": "kappa_0", "n_patches": "npatch", "tol": "gmres_tol",
                  "every": "bem_every", "sigma0": "sigma0", "charge_seed": "charge_seed", "rp": "rp",
                  "adapt": "bem_adapt", "dbl": "dbl", "wall_kappa": "wall_kappa", "wall_z": "wall_z",
                  "efield": "efield", "local": "bem_local"}

    @classmethod
    def from_lammps(cls, lmp):
        def var(name, default):
            if not lmp.has_id("variable", name):
                return default
            v = lmp.extract_variable(name)
            return default if v is None else v

        s = cls()
        for attr, name in cls.DECK_NAMES.items():
            val = var(name, getattr(s, attr))
            if attr == "wall_kappa":
                from .deck_ranges import check, wall_kappa_value
                check(name, val)
                setattr(s, attr, wall_kappa_value(val))
                continue
            val = float(val)
            setattr(s, attr, int(round(val)) if attr in ("n_patches", "every", "charge_seed", "local") else val)
        s.validate()
        return s

    def validate(self):
        """The deck's ranges (:mod:`lammps_plugin.deck_ranges`), the one table the runner and the
        sweeps use too."""
        from .deck_ranges import DeckError, check

        for attr, name in self.DECK_NAMES.items():
            v = getattr(self, attr)
            check(name, "none" if attr == "wall_kappa" and v is None else v)
        if not math.isfinite(self.wall_z):      # (no shipped deck sets it: the decks' wall is z = 0)
            raise DeckError(f"wall_z: value {self.wall_z!r} is out of range; allowed: a finite number [m]")
        if self.local and (self.adapt <= 0.0 or self.wall_kappa is not None or self.efield != 0.0):
            raise DeckError("bem_local: 1 needs the adaptive rule (bem_adapt > 0), wall_kappa none and "
                            "efield 0; allowed here: 0")

    @property
    def beta(self) -> float:
        """The wall's image factor (:func:`lammps_plugin.bem.wall.image_factor`); 0 without a wall."""
        if self.wall_kappa is None:
            return 0.0
        from .bem.wall import image_factor
        return image_factor(self.wall_kappa, self.kappa_0)

    @property
    def external_field(self):
        """The applied field (3,) [V/m], or None."""
        return None if self.efield == 0.0 else np.array([0.0, 0.0, self.efield])


@dataclass
class Coupling:
    """State of one attached callback (see module docstring)."""

    lmp: object
    fix_id: str
    settings: BEMSettings
    ids: np.ndarray        # atom ids, sorted
    charges: np.ndarray    # net free charges q [C] in the order of ``ids``
    mode: str
    patch_radii: np.ndarray | None = None   # patch-shell radius r_p,i of each particle [m], id order
    solver: object = None
    error: Exception | None = None
    n_updates: int = 0
    bem_time_s: float = 0.0
    iterations: list = field(default_factory=list)
    residuals: list = field(default_factory=list)
    last_energy: float = 0.0
    _hold: object = None       # update_rule.HoldState of the last solve (bem_adapt > 0)
    n_skipped: int = 0
    n_held_far: int = 0        # held callbacks that measured far pairs one by one (update_rule.hold_near)
    held_time_s: float = 0.0   # time in held callbacks [s] (compiled: its time-stamp ticks), in bem_time_s too
    n_local: int = 0           # local re-solves (bem_local 1), counted in n_updates too
    report_stats: bool = False
    report_wall: bool = False   # the deck declares ``bem_fwall`` and there is a wall
    last_wall_force: float = 0.0   # z force of the particles' charges on the wall [N], last update
    _view_key: tuple = ()
    _views: tuple = ()
    _fallback_address: int = 0                 # the ctypes thunk of raw_callback (held_callback)
    #: hold forces in the compiled callback (held_callback.py); False: every callback in Python
    compiled_hold = True
    #: the MPI world on P > 1 ranks (every callback through Python, the ranks solve together), else None
    ranks = None

    def _intersection(self, ntimestep, i, j, d):
        a = self.patch_radii
        raise PatchIntersectionError(
            f"step {ntimestep}: patch shells of atoms {self.ids[i]} and {self.ids[j]} intersect "
            f"(centre distance {d:.6g} m < r_p,i + r_p,j = {a[i] + a[j]:.6g} m; contact overlap exceeds "
            f"2 dbl: the double-shell model needs a thicker buffer or a smaller impact velocity)")

    def _wall_crossing(self, ntimestep, i, h):
        raise PatchIntersectionError(
            f"step {ntimestep}: the patch shell of atom {self.ids[i]} reaches the wall plane z = "
            f"{self.settings.wall_z:.6g} m (centre height {h:.6g} m <= r_p = {self.patch_radii[i]:.6g} m; "
            f"the wall contact's overlap exceeds dbl: the double-shell model at an electrostatic wall "
            f"needs a thicker buffer or a smaller impact velocity)")

    def _fail(self, exc, f):
        # ctypes would swallow the exception: record it, halt LAMMPS, re-raise later
        self.error = exc
        f[:] = 0.0
        try:
            self.lmp.set_internal_variable("bem_error", 1.0)
        except Exception:
            pass

    def request_halt(self):
        """Ask LAMMPS to stop at the next update (the deck's ``fix bemhalt`` on ``bem_error``),
        without an error: the driver's answer to Ctrl-C (runner.StopRequest), which may arrive
        while LAMMPS is inside this callback."""
        try:
            self.lmp.set_internal_variable("bem_error", 1.0)
        except Exception:
            pass

    def _coulomb_call(self, ntimestep, nlocal, tag, x, f):
        """Coulomb mode without the adaptive rule: one numba call does the whole update."""
        t0 = time.perf_counter()
        try:
            if nlocal != len(self.ids):
                raise RuntimeError(f"step {ntimestep}: {nlocal} local atoms, {len(self.ids)} attached "
                                   "(atoms lost, or LAMMPS on several ranks)")
            st = self.settings
            args = (self.charges, st.kappa_0, self.patch_radii, self._pos, f, st.wall_z, self._beta)
            update = coulomb_update if len(self.ids) < COULOMB_ROWS_MIN else coulomb_update_rows
            status, i, j, d, energy = update(x, tag, self._order, self.ids, *args)
            if status == -2:                               # LAMMPS reordered its atoms
                self._order = np.ascontiguousarray(np.argsort(np.asarray(tag[:nlocal])), dtype=np.int64)
                status, i, j, d, energy = update(x, tag, self._order, self.ids, *args)
                if status == -2:
                    raise RuntimeError(f"step {ntimestep}: the local atoms are not the attached ones "
                                       "(the BEM coupling needs every atom on one rank)")
            if status == -3:
                self._intersection(ntimestep, i, j, d)
            if status == -4:
                raise FloatingPointError(f"step {ntimestep}: non-finite electrostatic forces")
            if status == -5:
                self._wall_crossing(ntimestep, i, d)
            self.last_energy = energy
            self._set_energy(self.lmp.lmp, self._fix_id_c, energy)
            self.n_updates += 1
            if self.report_wall:            # the images' reaction: minus the particles' total force
                self.last_wall_force = -float(np.sum(f[:nlocal, 2]))
                self.lmp.set_internal_variable("bem_fwall", self.last_wall_force)
        except Exception as exc:
            self._fail(exc, f)
        finally:
            self.bem_time_s += time.perf_counter() - t0

    def _gather(self, ntimestep, nlocal, tag, x, f, holding):
        """Positions by id into ``self._pos``, the closest pair, and with ``holding`` the
        adaptive rule's measure m (forces written into ``f`` if held): one numba call.
        Returns (i, j, d, gap, m, far: 1 if far pairs were measured one by one); rebuilds the id
        order once if LAMMPS reordered its atoms."""
        for attempt in range(2):
            if holding:
                h = self._hold
                i, j, d, gap, m, far = gather_and_hold(x, tag, self._order, self.ids, self._pos, h.pos_last,
                                                       h.forces_last, h.pi, h.pj, h.inv_d2, h.gfar, h.labels,
                                                       h.members, h.first, h.R, h.params, self.patch_radii, f,
                                                       h.debt)
            else:
                i, j, d, gap = sorted_positions(x, tag, self._order, self.ids, self._pos, self.patch_radii)
                m, far = np.inf, 0
            if i != -2:
                return i, j, d, gap, m, far
            self._order = np.ascontiguousarray(np.argsort(np.asarray(tag[:nlocal])), dtype=np.int64)
        raise RuntimeError(f"step {ntimestep}: the local atoms are not the attached ones "
                           "(the BEM coupling needs every atom on one rank)")

    def raw_callback(self, caller, ntimestep, nlocal, tag_p, x_p, f_p):
        """What LAMMPS calls (through ctypes, with raw pointers): numpy views of ``tag``, ``x``
        and the fix's force array are cached and rebuilt only when LAMMPS reallocates them
        (the lammps module's own wrapper builds three new views on every call: ~25 us)."""
        xa = ctypes.c_void_p.from_address(x_p).value
        fa = ctypes.c_void_p.from_address(f_p).value
        key = (nlocal, tag_p, xa, fa)
        if key != self._view_key:
            tagtype = self.lmp.c_tagint
            self._views = (np.ctypeslib.as_array((tagtype * nlocal).from_address(tag_p)),
                           np.ctypeslib.as_array((ctypes.c_double * (3 * nlocal)).from_address(xa)).reshape(nlocal, 3),
                           np.ctypeslib.as_array((ctypes.c_double * (3 * nlocal)).from_address(fa)).reshape(nlocal, 3))
            self._view_key = key
        tag, x, f = self._views
        if self.ranks is not None:
            self._mpi_call(caller, ntimestep, nlocal, tag, x, f)
        elif self.error is not None:
            f[:] = 0.0
        elif self.mode == "coulomb" and self.settings.adapt == 0.0:
            self._coulomb_call(ntimestep, nlocal, tag, x, f)
        else:
            self(caller, ntimestep, nlocal, tag, x, f)

    def _mpi_call(self, caller, ntimestep, nlocal, tag, x, f):
        """P > 1 ranks: gather every atom's id and position (rank order), run the serial
        callback on all of them on every rank (rank 0's hold-or-solve decision broadcast in
        :meth:`__call__`, the solve collective: each rank evaluates its rows), broadcast rank
        0's forces, energy and error, and add each rank's own rows.  Every rank sets the
        energy and, on an error, ``bem_error`` (so that fix halt stops all of them at this step)."""
        comm = self.ranks.comm
        counts = np.empty(self.ranks.size, np.int64)
        comm.Allgather(np.array([nlocal], np.int64), counts)
        n = int(counts.sum())
        tag_all = np.empty(n, np.int64)
        x_all = np.empty((n, 3))
        comm.Allgatherv(np.ascontiguousarray(tag[:nlocal], dtype=np.int64), [tag_all, counts])
        comm.Allgatherv(np.ascontiguousarray(x[:nlocal], dtype=float), [x_all, 3 * counts])
        f_all = np.zeros((n, 3))
        meta = np.zeros(3)                      # energy [J], error flag, solves so far
        if self.error is None:
            self(caller, ntimestep, n, tag_all, x_all, f_all)
        if self.ranks.root:
            meta[:] = self.last_energy, float(self.error is not None), self.n_updates
        comm.Bcast(f_all, root=0)
        comm.Bcast(meta, root=0)
        off = int(counts[:self.ranks.rank].sum())
        f[:nlocal] = f_all[off:off + nlocal]
        self.last_energy, self.n_updates = float(meta[0]), int(meta[2])
        if meta[1]:
            self.error = comm.bcast(self.error, root=0)
            try:
                self.lmp.set_internal_variable("bem_error", 1.0)
            except Exception:
                pass
        elif not self.ranks.root:
            self._set_energy(self.lmp.lmp, self._fix_id_c, self.last_energy)

    def __call__(self, caller, ntimestep, nlocal, tag, x, f):
        # Runs every bem_every steps (1.7 M times in a full impact): one numba call gathers
        # the positions by id, finds the closest pair and, with the adaptive rule, holds the
        # forces (the common case); otherwise the BEM solves and the forces are written.
        if self.error is not None:
            f[:] = 0.0
            return
        t0 = time.perf_counter()
        try:
            if nlocal != len(self.ids):
                raise RuntimeError(f"step {ntimestep}: {nlocal} local atoms, {len(self.ids)} attached "
                                   "(atoms lost, or LAMMPS on several ranks)")
            pos = self._pos
            adapt = self.settings.adapt
            holding = adapt > 0.0 and self._hold is not None and nlocal > 1
            i, j, d, gap, m, far = self._gather(ntimestep, nlocal, tag, x, f, holding)
            if self.ranks is not None:                     # rank 0 decides for all
                gap, m = self.ranks.bcast((gap, m))
            if gap < 0.0:
                self._intersection(ntimestep, i, j, d)
            if self._beta != 0.0:
                k, wgap = lowest_over_wall(pos, self.patch_radii, self.settings.wall_z)
                if wgap <= 0.0:
                    self._wall_crossing(ntimestep, k, pos[k, 2] - self.settings.wall_z)
            if holding:
                if m < adapt:                              # nothing deformed enough: forces held
                    self.n_skipped += 1
                    self.n_held_far += far
                    self.held_time_s += time.perf_counter() - t0
                    return
                if self.solver is not None:               # start GMRES from the turned solution
                    self.solver.rotate_warm_start(self._hold.R[self._hold.labels])
                if self.settings.local and self.solver is not None and self._local_update(pos, ntimestep, f):
                    return
            order = self._order
            forces, energy = self.compute(pos, ntimestep)
            if not math.isfinite(energy) or not np.all(np.isfinite(forces)):
                raise FloatingPointError(f"step {ntimestep}: non-finite electrostatic forces")
            scatter_rows(forces, order, f)
            self.last_energy = energy
            # the C library call (the fix id was checked at attach): the Python wrapper's
            # argument checks cost more than the Coulomb forces themselves
            self._set_energy(self.lmp.lmp, self._fix_id_c, energy)
            self.n_updates += 1
            if adapt > 0.0:
                st = self.settings
                self._hold = update_rule.HoldState(pos, forces, self.patch_radii, st.rp, adapt,
                                                   st.wall_z if self._beta != 0.0 else None, st.efield != 0.0)
            # per-update stats for thermo, as internal variables the deck declares (BEM solves
            # only: a Coulomb update has no GMRES and takes microseconds)
            if self.report_wall:
                self.lmp.set_internal_variable("bem_fwall", self.last_wall_force)
            if self.report_stats and self.mode == "bem":
                self.lmp.set_internal_variable("bem_iter", float(self.iterations[-1]))
                self.lmp.set_internal_variable("bem_res", float(self.residuals[-1]))
                self.lmp.set_internal_variable("bem_sec", time.perf_counter() - t0)
        except Exception as exc:
            self._fail(exc, f)
        finally:
            self.bem_time_s += time.perf_counter() - t0

    def _local_update(self, pos, ntimestep, f) -> bool:
        """``bem_local 1``: re-solve only the spheres that moved, with their neighbours; False
        when that is more than LOCAL_MAX_SHARE of them (the caller solves globally).

        Each sphere carries a_i, the motion its forces were already held through: the sum of
        its m_i (the largest m_ij over its pairs, :func:`update_rule.sphere_motion`) since its
        own last re-solve, a bound of its m since then (triangle inequality).  Sphere i is
        re-solved when a_i + m_i (1 + LOCAL_AHEAD) >= bem_adapt (it would reach bem_adapt within
        LOCAL_AHEAD more steps like this one), and so are the spheres within LINK_GAP r_p of it
        (the near pairs of the last solve); the others keep their densities and their last
        forces turned with their fragments (the hold), and a_i += m_i < bem_adapt.  The next
        callbacks hold while every pair's m_ij < bem_adapt - max(a_i, a_j)
        (:class:`update_rule.HoldState`), so every sphere's forces stay within the rule's
        bound, m < bem_adapt since its own last re-solve.  U_inter takes the others'
        potentials of their own last solve.  Costs what S touches (Solver.solve_local)."""
        h = self._hold
        st = self.settings
        n = len(pos)
        m = np.empty(n)
        update_rule.sphere_motion(pos, h.pos_last, self.patch_radii, st.rp, h.labels, h.R, m)
        total = m + h.debt
        moved = total + LOCAL_AHEAD * m >= st.adapt
        S = moved.copy()
        S[h.pi[moved[h.pj]]] = True
        S[h.pj[moved[h.pi]]] = True
        S = np.flatnonzero(S)
        if S.size > LOCAL_MAX_SHARE * n:
            return False
        forces = np.empty((n, 3))
        update_rule.write_held_grouped(h.forces_last, h.members, h.first, h.R, np.arange(n), forces)
        energy = self.last_energy
        if S.size:
            FS, energy, it, res = self.solver.solve_local(pos, S, t=ntimestep)
            forces[S] = FS
            self.iterations.append(it)
            self.residuals.append(res)
            self.n_updates += 1
            self.n_local += 1
        if not math.isfinite(energy) or not np.all(np.isfinite(forces)):
            raise FloatingPointError(f"step {ntimestep}: non-finite electrostatic forces")
        scatter_rows(forces, self._order, f)
        self.last_energy = energy
        self._set_energy(self.lmp.lmp, self._fix_id_c, energy)
        total[S] = 0.0
        self._hold = update_rule.HoldState(pos, forces, self.patch_radii, st.rp, st.adapt, debt=total)
        if self.report_stats and S.size:
            self.lmp.set_internal_variable("bem_iter", float(it))
            self.lmp.set_internal_variable("bem_res", float(res))
        return True

    @cached_property
    def _beta(self) -> float:
        """The wall's image factor, 0 without a wall (settings are fixed once attached)."""
        return self.settings.beta

    @cached_property
    def _clock(self):
        from .held_callback import TickClock
        return TickClock()

    @cached_property
    def _slots(self) -> np.ndarray:
        """The compiled callback's address table (:mod:`.held_callback`)."""
        from .held_callback import NSLOTS
        return np.zeros(NSLOTS, np.int64)

    def publish(self) -> None:
        """Refresh the compiled callback's table after Python ran (a solve replaces the arrays,
        a reorder the id order); collect the callbacks it held meanwhile."""
        from . import held_callback

        k, k_far, sec = held_callback.take_held(self._slots, self._clock)
        self.n_skipped += k
        self.n_held_far += k_far
        self.bem_time_s += sec
        self.held_time_s += sec
        hold = None
        if (self.compiled_hold and self.ranks is None and self.error is None
                and self.settings.adapt > 0.0 and self._hold is not None and len(self.ids) > 1):
            hold = self._hold
        held_callback.publish(self._slots, ids=self.ids, order=self._order, pos=self._pos,
                              radii=self.patch_radii, fallback_address=self._fallback_address, hold=hold)

    @cached_property
    def _pos(self) -> np.ndarray:
        """Positions by id order [m], refilled in place by every callback."""
        return np.empty((len(self.ids), 3))

    @cached_property
    def _order(self) -> np.ndarray:
        """Local index of each atom in id order (LAMMPS keeps it: decks switch sorting off)."""
        return np.arange(len(self.ids), dtype=np.int64)

    @cached_property
    def _fix_id_c(self) -> bytes:
        return self.fix_id.encode()

    @cached_property
    def _set_energy(self):
        """lammps_fix_external_set_energy_global of the C library (the fix id was checked at
        attach): the Python wrapper's argument checks cost more than the Coulomb forces."""
        return self.lmp.lib.lammps_fix_external_set_energy_global

    def compute(self, pos: np.ndarray, step=None):
        """Forces (N, 3) [N] and U_inter [J] at sorted-by-id positions ``pos`` [m] (``step``: the
        timestep, the BEM predictor's clock)."""
        q = self.charges
        if self.mode == "coulomb":
            F, U = coulomb_forces(pos, q, self.settings.kappa_0, self.settings.wall_z, self._beta)
            self.last_wall_force = -float(F[:, 2].sum()) if self._beta != 0.0 else 0.0
            return F, U
        res = self.solver.solve(pos, external_field=self.settings.external_field, t=step)
        self.last_wall_force = float(res.wall_force[2])
        self.iterations.append(int(res.iterations))
        self.residuals.append(float(res.residual))
        return np.asarray(res.forces, dtype=float), float(res.interaction_energy)

    def stats(self) -> dict:
        if self._fallback_address:
            self.publish()                  # collects the callbacks held in compiled code
        it = np.array(self.iterations) if self.iterations else np.zeros(0)
        return {
            "bem_mode": self.mode,
            "bem_time_s": self.bem_time_s,
            "n_bem_updates": self.n_updates,
            "n_bem_skipped": self.n_skipped,
            "n_bem_held_far": self.n_held_far,
            "bem_held_time_s": self.held_time_s,
            "n_bem_local": self.n_local,
            "gmres_iterations_mean": float(it.mean()) if it.size else 0.0,
            "gmres_iterations_max": int(it.max()) if it.size else 0,
            "gmres_residual_max": float(np.max(self.residuals)) if self.residuals else 0.0,
            "bem_settings": self.settings.__dict__,
            "u_inter_last_J": self.last_energy,
            "wall_force_last_N": self.last_wall_force,
        }

    def save_state(self, path):
        """Charges by id and the last BEM solution (the warm start), for restarts."""
        if self._fallback_address:
            self.publish()
        warm = self.solver.warm_state() if self.solver is not None else {"x": np.zeros(0)}
        np.savez(path, ids=self.ids, q=self.charges, n_updates=self.n_updates, n_skipped=self.n_skipped,
                 n_local=self.n_local, n_held_far=self.n_held_far, held_time_s=self.held_time_s,
                 bem_time_s=self.bem_time_s, iterations=np.asarray(self.iterations, dtype=np.int64),
                 residuals=np.asarray(self.residuals, dtype=float),
                 warm=warm["x"], warm_dx=warm.get("dx", np.zeros(0)), warm_t=warm.get("t", np.zeros(0)),
                 warm_ok=warm.get("ok", np.zeros(0)))

    def load_state(self, path):
        d = np.load(path)
        self.ids, self.charges = np.array(d["ids"]), np.array(d["q"], dtype=float)
        self.n_updates = int(d["n_updates"])
        if "n_skipped" in d:        # the counts of the session(s) before the checkpoint
            self.n_skipped, self.bem_time_s = int(d["n_skipped"]), float(d["bem_time_s"])
            self.iterations, self.residuals = list(d["iterations"]), list(d["residuals"])
        if "n_local" in d:
            self.n_local = int(d["n_local"])
        if "held_time_s" in d:
            self.n_held_far, self.held_time_s = int(d["n_held_far"]), float(d["held_time_s"])
        if self.solver is not None and d["warm"].size:   # (a state saved before the predictor: none)
            self.solver.set_warm_state(*(d[k] if k in d else None for k in ("warm", "warm_dx", "warm_t", "warm_ok")))
        if self._fallback_address:
            self.publish()

    def raise_if_failed(self):
        if self.error is not None:
            raise self.error


def choose_mode(kappa_p: float, kappa_0: float, external_field=None) -> str:
    """``coulomb`` when sigma_b vanishes identically (kappa_p = kappa_0, no field), else ``bem``."""
    if kappa_p == kappa_0 and (external_field is None or not np.any(external_field)):
        return "coulomb"
    return "bem"


def patch_shell_radii(radius: np.ndarray, settings: BEMSettings, ids: np.ndarray) -> np.ndarray:
    """Patch-shell radius r_p,i = r_pc,i - dbl of each particle [m] from LAMMPS's (collision)
    radius (double-shell model, Sec. II D 3).  Particles of the deck's own size (r_pc = rp + dbl
    to 1e-9) get exactly ``rp``; a polydisperse data file keeps its radii.  Raises ValueError
    naming the atom if a radius leaves no patch shell."""
    a = radius - settings.dbl
    same = np.abs(radius - (settings.rp + settings.dbl)) <= 1e-9 * (settings.rp + settings.dbl)
    a[same] = settings.rp
    bad = np.flatnonzero(~(a > 0) | ~np.isfinite(a))
    if bad.size:
        k = int(bad[0])
        raise ValueError(f"radius of atom {ids[k]}: {radius[k]:.6g} m leaves no patch shell (buffer dbl = "
                         f"{settings.dbl:.6g} m); allowed: radius > dbl")
    return np.ascontiguousarray(a)


def _share_cores(comm) -> None:
    """numba threads per rank = this node's cores / this node's ranks (P ranks each with a
    thread per core would run P^2 threads on P cores)."""
    import numba
    from mpi4py import MPI

    local = comm.Split_type(MPI.COMM_TYPE_SHARED)
    numba.set_num_threads(max(1, numba.config.NUMBA_NUM_THREADS // local.Get_size()))
    local.Free()


def _gathered(ranks, a):
    """Every rank's rows of ``a`` (1-D or (n, 3)), in rank order, on every rank."""
    if ranks is None or ranks.size == 1:
        return np.ascontiguousarray(a)
    parts = ranks.comm.allgather(np.ascontiguousarray(a))
    return np.ascontiguousarray(np.concatenate(parts))


def attach(lmp, fix_id: str = "bem", settings: BEMSettings | None = None, ranks=None) -> Coupling:
    """Assign charges (Eq. 23) and register the BEM callback on ``fix external`` ``fix_id``.

    On P > 1 MPI ranks (``ranks``: a :class:`lammps_plugin.parallel.World`, default the
    process's) every callback gathers the positions of all atoms; all ranks take rank 0's
    decision (hold or solve) and solve together (each its share of every far-field
    evaluation, :class:`lammps_plugin.bem.partition.RowPartition`); rank 0's forces are
    broadcast and each rank adds those of its own atoms (:meth:`Coupling.raw_callback`)."""
    settings = settings or BEMSettings.from_lammps(lmp)
    nranks = lmp.extract_setting("world_size")
    if nranks > 1 and ranks is None:
        from .parallel import world
        ranks = world()
    if nranks > 1 and (ranks is None or ranks.size != nranks):
        raise ValueError(f"the BEM coupling needs the communicator LAMMPS runs on ({nranks} ranks)")
    nlocal = lmp.extract_global("nlocal")
    local_ids = np.array(lmp.numpy.extract_atom("id")[:nlocal], dtype=np.int64)
    ids = _gathered(ranks, local_ids)
    order = np.argsort(ids)
    radius = _gathered(ranks, np.array(lmp.numpy.extract_atom("radius")[:nlocal], dtype=float))
    patch_radii = patch_shell_radii(radius[order], settings, ids[order])
    qarr = lmp.numpy.extract_atom("q")
    if qarr is None:
        raise ValueError("the deck must define per-atom charges: `fix qprop all property/atom q ghost yes`")
    source = lmp.extract_variable("charges") if lmp.has_id("variable", "charges") else None
    if source == "deck":  # keep the charges the deck set (`set atom ... charge`)
        q_sorted = _gathered(ranks, np.array(qarr[:nlocal], dtype=float))[order]
    else:  # the exponential distribution of Eq. 23, one realization per charge_seed
        sigma_f = exponential_surface_charges(len(ids), settings.sigma0, settings.charge_seed)
        q_sorted = net_charges(sigma_f, patch_radii)   # Eq. 23 is a density on each particle's own surface
        qarr[:nlocal] = q_sorted[np.searchsorted(ids[order], local_ids)]
    mode = choose_mode(settings.kappa_p, settings.kappa_0, settings.external_field)
    coupling = Coupling(lmp=lmp, fix_id=fix_id, settings=settings, ids=ids[order],
                        charges=np.ascontiguousarray(q_sorted, dtype=float), mode=mode, patch_radii=patch_radii)
    coupling.ranks = ranks if ranks is not None and ranks.size > 1 else None
    if coupling.ranks is not None:
        _share_cores(coupling.ranks.comm)
    if mode == "bem":
        from . import bem  # imported only when a scene needs it

        coupling.solver = bem.Solver(patch_radii, q_sorted, settings.kappa_p, settings.kappa_0,
                                     n_patches=settings.n_patches, tol=settings.tol,
                                     wall_z=settings.wall_z, wall_kappa=settings.wall_kappa,
                                     comm=coupling.ranks.comm if coupling.ranks is not None else None)
    coupling.report_stats = all(lmp.has_id("variable", v) for v in ("bem_iter", "bem_res", "bem_sec"))
    coupling.report_wall = settings.wall_kappa is not None and lmp.has_id("variable", "bem_fwall")
    register_raw_callback(lmp, fix_id, coupling)
    return coupling


#: fix external's callback, with raw pointers (converted to Python ints by ctypes, cheaply)
RAW_CALLBACK = ctypes.CFUNCTYPE(None, ctypes.py_object, ctypes.c_int64, ctypes.c_int, ctypes.c_void_p,
                                ctypes.c_void_p, ctypes.c_void_p)


def register_raw_callback(lmp, fix_id: str, coupling: Coupling) -> None:
    """``lammps_set_fix_external_callback`` with the compiled callback of :mod:`.held_callback`
    (held forces without Python), which calls :meth:`Coupling.raw_callback` for everything
    else (the same C signature as the lammps module's wrapper, pointers passed as integers)."""
    from . import held_callback

    if lmp.c_bigint is not ctypes.c_int64:
        raise RuntimeError("this LAMMPS library does not use 64-bit bigint; cannot register the callback")
    setter = lmp.lib["lammps_set_fix_external_callback"]   # a fresh function object: own argtypes
    setter.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_void_p, ctypes.c_void_p]
    setter.restype = None
    compiled = held_callback.compiled_callback(lmp.c_tagint)

    def fallback(caller, ntimestep, nlocal, tag_p, x_p, f_p):
        coupling.raw_callback(lmp, ntimestep, nlocal, tag_p, x_p, f_p)
        coupling.publish()

    thunk = held_callback.FALLBACK_TYPE(fallback)
    coupling._fallback_address = ctypes.cast(thunk, ctypes.c_void_p).value
    coupling.publish()
    # keep the thunk, the compiled function and the address table alive with the instance
    lmp.callback[fix_id] = {"function": thunk, "compiled": compiled, "slots": coupling._slots, "caller": lmp}
    setter(lmp.lmp, fix_id.encode(), compiled.address, coupling._slots.ctypes.data)
    if lmp.has_exceptions and lmp.lib.lammps_has_error(lmp.lmp):
        buf = ctypes.create_string_buffer(1000)
        lmp.lib.lammps_get_last_error_message(lmp.lmp, buf, 1000)
        raise RuntimeError(buf.value.decode())
