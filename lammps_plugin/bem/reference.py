r"""Exact (multipole-series) reference solver for charged dielectric spheres.

This module is an *independent* check of the boundary-element solver: it
solves the electrostatics of ``N`` non-overlapping dielectric spheres that
carry a uniform free surface charge (optionally in a uniform applied field)
by spherical-harmonic multipole re-expansion, as in

* E. Bichoutskaia, A. L. Boatwright, A. Khachatourian, A. J. Stace,
  J. Chem. Phys. 133, 024105 (2010);
* E. B. Lindgren, A. J. Stace, E. Polack, Y. Maday, B. Stamm, E. Besley,
  J. Comput. Phys. 371, 712 (2018).

Physical model (SI units, paper Sec. II C and App. D)
-----------------------------------------------------
Sphere ``i`` has centre :math:`\mathbf c_i` [m], radius :math:`a_i` [m],
dielectric constant :math:`\kappa_{p,i}` inside, the medium has
:math:`\kappa_0`, and the free charge :math:`q_i` [C] is spread uniformly
over the surface, :math:`\sigma_{f,i} = q_i/(4\pi a_i^2)`.  With
:math:`\varepsilon = \varepsilon_0\kappa_0` and local coordinates
:math:`\mathbf r = \mathbf x - \mathbf c_i`, the potential [V] is

.. math::

    \phi_{\rm out}(\mathbf x) = \phi_{\rm ext}(\mathbf x)
        + \sum_j \sum_{lm} A^j_{lm}\, I_l^m(\mathbf x - \mathbf c_j),
    \qquad
    \phi_{\rm in,i}(\mathbf x) = \sum_{lm} B^i_{lm}\, R_l^m(\mathbf r),

with the Racah-normalised solid harmonics
:math:`R_l^m(\mathbf r) = \sqrt{4\pi/(2l+1)}\, r^l Y_l^m(\hat{\mathbf r})`
and :math:`I_l^m(\mathbf r) = \sqrt{4\pi/(2l+1)}\, Y_l^m(\hat{\mathbf r})/r^{l+1}`
(Condon-Shortley phase; :math:`|R_l^m| \le r^l`, :math:`|I_l^m| \le r^{-l-1}`).
Near sphere ``i`` the field of the external source and of all other spheres
is re-expanded as :math:`\sum_{lm} C^i_{lm} R_l^m(\mathbf r)` with the
addition theorem (valid for :math:`|\mathbf r| < |\mathbf d|`)

.. math::

    I_{l'}^{m'}(\mathbf r + \mathbf d) = \sum_{\lambda\mu}
        (-1)^{\lambda+\mu}
        \sqrt{\binom{l'+\lambda-m'+\mu}{\lambda+\mu}
              \binom{l'+\lambda+m'-\mu}{\lambda-\mu}}\,
        R_\lambda^\mu(\mathbf r)\, I_{l'+\lambda}^{m'-\mu}(\mathbf d),
    \qquad \mathbf d = \mathbf c_i - \mathbf c_j .

The interface conditions on :math:`|\mathbf r| = a_i`,

.. math::

    \phi_{\rm out} = \phi_{\rm in},\qquad
    \kappa_0 \partial_n\phi_{\rm out} - \kappa_p \partial_n\phi_{\rm in}
        = -\sigma_f/\varepsilon_0,

decouple degree by degree:

.. math::

    A^i_{00} = \frac{q_i}{4\pi\varepsilon_0\kappa_0},\qquad
    A^i_{lm} = f_l\, a_i^{2l+1} C^i_{lm},\quad
    f_l = \frac{l(\kappa_0-\kappa_p)}{(l+1)\kappa_0 + l\kappa_p}\ (l\ge 1),
    \qquad B^i_{lm} = C^i_{lm} + A^i_{lm} a_i^{-2l-1}.

With :math:`C^i = \sum_{j\ne i} T^{ij} A^j + C^{i,\rm ext}` this is one dense
linear system for the truncated coefficients (degree ``l <= L``), solved with
LAPACK.  Internally lengths are scaled by the mean radius and the unknowns
are :math:`x^i_{lm} = A^i_{lm}/a_i^{l+1}` [V] (the degree-``l`` potential on
the surface), which keeps the system well scaled for any ``L``.

Derived quantities (all exact for the truncated multipole set)
--------------------------------------------------------------
* Total ("charge in vacuum") surface charge density, defined by the jump of
  the normal field, :math:`\sigma = \varepsilon_0(\mathbf E_{\rm out} -
  \mathbf E_{\rm in})\cdot\mathbf n`:

  .. math::  \sigma_i(\hat{\mathbf n}) = \frac{\varepsilon_0}{a_i}
       \sum_{lm} (2l+1)\, x^i_{lm}\, \sqrt{\tfrac{4\pi}{2l+1}} Y_l^m(\hat{\mathbf n})
       \quad [{\rm C/m^2}],

  so that :math:`\oint\sigma_i\,dS = q_i/\kappa_0`.
* Force [N].  The exterior field near sphere ``i`` is "own multipoles" plus
  a regular field; the medium's Maxwell stress integrated around sphere ``i``
  equals the force on the effective charges
  :math:`Q_{lm} = 4\pi\varepsilon A^i_{lm}` in the regular field:

  .. math::  F_\alpha = -4\pi\varepsilon_0\kappa_0 \sum_{lm} (-1)^m
        A^i_{l,-m}\, D^{i,\alpha}_{lm},\qquad
        \partial_\alpha \sum_{lm} C^i_{lm} R_l^m = \sum_{lm} D^{i,\alpha}_{lm} R_l^m ,

  where ``C^i`` is needed to degree ``L+1``.  This is the exact force between
  the truncated multipole sets, so Newton's third law holds to rounding, and
  it equals :math:`\kappa_0\oint \sigma\,\mathbf E_{\rm avg}\,dS` (the BEM
  formula, paper Eq. 11a).
* Energy [J] (paper Eq. D1): :math:`U = \tfrac12\sum_i\oint\sigma_{f,i}\psi\,dS
  = \tfrac12\sum_i q_i\langle\psi\rangle_{S_i}` where only the ``l = 0`` part
  of :math:`\psi` survives the average.  :math:`\psi` is the potential of all
  sphere multipoles (free + bound charges, including their response to the
  external field) **but excluding** :math:`\phi_{\rm ext}` itself.  The
  self part is :math:`U_{{\rm iso},i} = q_i^2/(8\pi\varepsilon_0\kappa_0 a_i)`
  and :math:`U_{\rm inter} = U - \sum_i U_{{\rm iso},i}
  = \tfrac12\sum_i q_i C^{i,\rm spheres}_{00}`.

For two spheres without external field (or with one) the problem is solved in
a frame whose z axis is the line of centres, where the translation conserves
``m`` and the system splits into independent blocks for ``m = 0`` (and
``m = +-1`` if the field has a perpendicular component).  This fast path
allows ``L`` of several hundred (near contact) and doubles as a cross-check
of the general code.

Command line: ``python -m lammps_plugin.bem.reference`` prints
:func:`two_sphere_table` (paper Fig. 2b).
"""
from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import scipy.linalg
from scipy.special import gammaln

__all__ = [
    "EPS0",
    "ReferenceSolution",
    "solve_reference",
    "two_sphere_table",
    "regular_solid_harmonics",
    "irregular_solid_harmonics",
]

from ..constants import EPS0  # noqa: E402  vacuum permittivity [F/m]

#: L schedule used when ``lmax=None`` (general N-sphere solver).
_SCHEDULE_GENERAL = (4, 6, 8, 10, 12, 14, 16, 20, 24, 28, 32, 40, 48, 56, 64, 72, 80)
#: L schedule used when ``lmax=None`` (two-sphere axial fast path).
_SCHEDULE_TWO = (4, 8, 12, 16, 24, 32, 40, 48, 64, 80, 96, 112, 128, 160, 192,
                 224, 256, 320, 384, 448, 512, 640, 768)
#: largest number of complex unknowns the dense general solver will build
#: (``N (L+1)^2``); the matrix alone is 16 bytes * n^2 (~2.3 GB at 12000).
_MAX_UNKNOWNS = 12000


# ----------------------------------------------------------------------------
# solid harmonics
# ----------------------------------------------------------------------------
def _idx(l, m):
    """Flat index of (l, m) in an array ordered l = 0.., m = -l..l."""
    return l * l + l + m


def _lm_arrays(L):
    """Arrays (l, m) for all n = (L+1)^2 flat indices."""
    l = np.repeat(np.arange(L + 1), 2 * np.arange(L + 1) + 1)
    m = np.arange((L + 1) ** 2) - l * l - l
    return l, m


def _fill_negative_m(out, L, mmax):
    # X_l^{-m} = (-1)^m conj(X_l^m) for both regular and irregular harmonics
    for m in range(1, mmax + 1):
        sgn = -1.0 if (m % 2) else 1.0
        for l in range(m, L + 1):
            out[:, _idx(l, -m)] = sgn * np.conj(out[:, _idx(l, m)])


def regular_solid_harmonics(vecs, L, mmax=None):
    r"""Racah-normalised regular solid harmonics
    :math:`R_l^m(\mathbf r)=\sqrt{4\pi/(2l+1)}\,r^lY_l^m` (Condon-Shortley phase).

    ``vecs`` (P,3) -> complex (P, (L+1)^2), column ``l*l+l+m``.  Entries with
    ``|m| > mmax`` are left zero.  Recurrences (stable, no factorials):
    :math:`R_m^m = -\sqrt{(2m-1)/2m}\,(x+iy)R_{m-1}^{m-1}`,
    :math:`R_l^m = [(2l-1)zR_{l-1}^m - \sqrt{(l+m-1)(l-m-1)}\,r^2R_{l-2}^m]/\sqrt{(l+m)(l-m)}`.
    """
    v = np.asarray(vecs, dtype=float).reshape(-1, 3)
    mmax = L if mmax is None else min(int(mmax), L)
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    r2 = x * x + y * y + z * z
    xy = x + 1j * y
    out = np.zeros((v.shape[0], (L + 1) ** 2), dtype=complex)
    diag = np.ones(v.shape[0], dtype=complex)
    for m in range(0, mmax + 1):
        if m > 0:
            diag = -math.sqrt((2 * m - 1) / (2 * m)) * xy * diag
        out[:, _idx(m, m)] = diag
        if m + 1 <= L:
            out[:, _idx(m + 1, m)] = math.sqrt(2 * m + 1) * z * diag
        for l in range(m + 2, L + 1):
            s = math.sqrt((l + m) * (l - m))
            out[:, _idx(l, m)] = ((2 * l - 1) * z * out[:, _idx(l - 1, m)]
                                  - math.sqrt((l + m - 1) * (l - m - 1)) * r2
                                  * out[:, _idx(l - 2, m)]) / s
    _fill_negative_m(out, L, mmax)
    return out


def irregular_solid_harmonics(vecs, L, mmax=None):
    r"""Racah-normalised irregular solid harmonics
    :math:`I_l^m(\mathbf r)=\sqrt{4\pi/(2l+1)}\,Y_l^m/r^{l+1}`.

    ``vecs`` (P,3), nonzero -> complex (P, (L+1)^2).  Recurrences:
    :math:`I_0^0 = 1/r`, :math:`I_m^m = -\sqrt{(2m-1)/2m}\,(x+iy)I_{m-1}^{m-1}/r^2`,
    :math:`I_l^m = [(2l-1)zI_{l-1}^m/\sqrt{(l+m)(l-m)}
    - \sqrt{(l+m-1)(l-m-1)/((l+m)(l-m))}\,I_{l-2}^m]/r^2`.
    """
    v = np.asarray(vecs, dtype=float).reshape(-1, 3)
    mmax = L if mmax is None else min(int(mmax), L)
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    r2 = x * x + y * y + z * z
    inv_r2 = 1.0 / r2
    xy = x + 1j * y
    out = np.zeros((v.shape[0], (L + 1) ** 2), dtype=complex)
    diag = (1.0 / np.sqrt(r2)).astype(complex)
    for m in range(0, mmax + 1):
        if m > 0:
            diag = -math.sqrt((2 * m - 1) / (2 * m)) * xy * inv_r2 * diag
        out[:, _idx(m, m)] = diag
        if m + 1 <= L:
            out[:, _idx(m + 1, m)] = math.sqrt(2 * m + 1) * z * inv_r2 * diag
        for l in range(m + 2, L + 1):
            s = (l + m) * (l - m)
            out[:, _idx(l, m)] = ((2 * l - 1) * z * out[:, _idx(l - 1, m)] / math.sqrt(s)
                                  - math.sqrt((l + m - 1) * (l - m - 1) / s)
                                  * out[:, _idx(l - 2, m)]) * inv_r2
    _fill_negative_m(out, L, mmax)
    return out


def _grad_regular_coeffs(C, L):
    r"""Coefficients of :math:`\partial_{x,y,z}\sum_{lm}C_{lm}R_l^m` in the
    regular basis, degree ``<= L-1`` (returned with length (L+1)^2, zero-padded).

    Uses :math:`\partial_z R_l^m = \sqrt{(l+m)(l-m)}R_{l-1}^m`,
    :math:`(\partial_x+i\partial_y)R_l^m = \sqrt{(l-m)(l-m-1)}R_{l-1}^{m+1}`,
    :math:`(\partial_x-i\partial_y)R_l^m = -\sqrt{(l+m)(l+m-1)}R_{l-1}^{m-1}`.
    ``C`` may have shape (..., (L+1)^2).
    """
    C = np.asarray(C)
    n = (L + 1) ** 2
    Dz = np.zeros(C.shape[:-1] + (n,), dtype=complex)
    Dp = np.zeros_like(Dz)
    Dm = np.zeros_like(Dz)
    if L >= 1:
        l, m = _lm_arrays(L - 1)
        tgt = _idx(l, m)
        Dz[..., tgt] = C[..., _idx(l + 1, m)] * np.sqrt((l + 1 + m) * (l + 1 - m))
        Dp[..., tgt] = C[..., _idx(l + 1, m - 1)] * np.sqrt((l - m + 2) * (l - m + 1))
        Dm[..., tgt] = -C[..., _idx(l + 1, m + 1)] * np.sqrt((l + m + 2) * (l + m + 1))
    Dx = 0.5 * (Dp + Dm)
    Dy = (Dp - Dm) / 2j
    return Dx, Dy, Dz


def _grad_irregular_coeffs(A, L):
    r"""Coefficients of :math:`\partial_{x,y,z}\sum_{lm}A_{lm}I_l^m` in the
    irregular basis, degree ``<= L+1`` (length (L+2)^2).

    Uses :math:`\partial_z I_l^m = -\sqrt{(l+m+1)(l-m+1)}I_{l+1}^m`,
    :math:`(\partial_x+i\partial_y)I_l^m = \sqrt{(l+m+1)(l+m+2)}I_{l+1}^{m+1}`,
    :math:`(\partial_x-i\partial_y)I_l^m = -\sqrt{(l-m+1)(l-m+2)}I_{l+1}^{m-1}`.
    """
    A = np.asarray(A)
    n = (L + 2) ** 2
    l, m = _lm_arrays(L)
    Gz = np.zeros(A.shape[:-1] + (n,), dtype=complex)
    Gp = np.zeros_like(Gz)
    Gm = np.zeros_like(Gz)
    Gz[..., _idx(l + 1, m)] = -A * np.sqrt((l + m + 1) * (l - m + 1))
    Gp[..., _idx(l + 1, m + 1)] = A * np.sqrt((l + m + 1) * (l + m + 2))
    Gm[..., _idx(l + 1, m - 1)] = -A * np.sqrt((l - m + 1) * (l - m + 2))
    return 0.5 * (Gp + Gm), (Gp - Gm) / 2j, Gz


# ----------------------------------------------------------------------------
# translation operators
# ----------------------------------------------------------------------------
def _log_binom(n, k):
    return gammaln(n + 1.0) - gammaln(k + 1.0) - gammaln(n - k + 1.0)


_TRANS_CACHE: dict = {}


def _translation_pattern(Lr, Lc):
    """(W, G, lam_r, l_c) for the irregular->regular addition theorem.

    Row (lambda, mu) <= Lr, column (l', m') <= Lc:  coefficient
    ``W[row, col] * I_{l'+lambda}^{m'-mu}(d)`` with flat index ``G[row, col]``
    into harmonics of degree ``Lr + Lc``.
    """
    key = (Lr, Lc)
    if key not in _TRANS_CACHE:
        lam, mu = _lm_arrays(Lr)
        lc, mc = _lm_arrays(Lc)
        lam2, mu2 = lam[:, None], mu[:, None]
        lc2, mc2 = lc[None, :], mc[None, :]
        G = _idx(lc2 + lam2, mc2 - mu2)
        logk = 0.5 * (_log_binom(lc2 + lam2 - mc2 + mu2, lam2 + mu2)
                      + _log_binom(lc2 + lam2 + mc2 - mu2, lam2 - mu2))
        W = np.where((lam2 + mu2) % 2 == 0, 1.0, -1.0) * np.exp(logk)
        _TRANS_CACHE[key] = (W, G, lam, lc)
    return _TRANS_CACHE[key]


def _z_translation(m, Lr, Lc, d_signed, a_col):
    r"""Block of the addition theorem for a translation along z.

    Returns the matrix ``T[lambda, l']`` (``lambda = |m|..Lr``, ``l' = |m|..Lc``)
    such that ``C_{lambda m} = sum_{l'} T x_{l' m}`` where ``x = A/a_col^{l'+1}``
    and ``d_signed`` is the z component of :math:`\mathbf c_i - \mathbf c_j`
    (:math:`I_n^0(d\hat z) = {\rm sign}(d)^n / |d|^{n+1}`, other orders vanish).
    """
    am = abs(m)
    lam = np.arange(am, Lr + 1)[:, None].astype(float)
    lc = np.arange(am, Lc + 1)[None, :].astype(float)
    dist = abs(d_signed)
    logk = 0.5 * (_log_binom(lc + lam, lam + m) + _log_binom(lc + lam, lam - m))
    logmag = logk + (lc + 1.0) * math.log(a_col) - (lc + lam + 1.0) * math.log(dist)
    sign = (-1.0) ** (lam + m)
    if d_signed < 0:
        sign = sign * (-1.0) ** (lc + lam)
    return sign * np.exp(logmag)


# ----------------------------------------------------------------------------
# result object
# ----------------------------------------------------------------------------
@dataclass
class ReferenceSolution:
    """Result of :func:`solve_reference`.

    Attributes
    ----------
    forces : (N,3) total electrostatic force on each sphere [N].
    energy : U of paper Eq. (D1) [J] (excludes the external potential).
    interaction_energy : U - sum_i U_iso,i [J].
    self_energies : U_iso,i = q_i^2/(8 pi eps0 kappa_0 a_i) [J].
    lmax : truncation degree used.
    converged : whether the L-adaptive loop met ``tol`` (True for fixed lmax).
    history : list of (L, rel. force change, rel. energy change).
    kappa_p : (N,) particle dielectric constants; kappa_0 : medium.
    """

    centers: np.ndarray
    radii: np.ndarray
    charges: np.ndarray
    kappa_p: np.ndarray
    kappa_0: float
    external_field: Optional[np.ndarray]
    lmax: int
    forces: np.ndarray
    energy: float
    interaction_energy: float
    self_energies: np.ndarray
    converged: bool = True
    history: list = field(default_factory=list)
    # internals (frame: p_frame = R @ (p - origin) / a_ref)
    _x: np.ndarray = field(default=None, repr=False)        # (N, (L+1)^2) [V]
    _C: np.ndarray = field(default=None, repr=False)        # (N, (L+1)^2) local coeffs
    _R: np.ndarray = field(default=None, repr=False)
    _origin: np.ndarray = field(default=None, repr=False)
    _a_ref: float = 1.0
    _mmax: int = 0
    _ext_nd: np.ndarray = field(default=None, repr=False)   # E_ext in frame [V/unit]

    # -- helpers -------------------------------------------------------------
    def _to_frame(self, points):
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        return (p - self._origin) @ self._R.T / self._a_ref

    def _centers_nd(self):
        return self._to_frame(self.centers)

    def multipoles(self, i):
        """Multipole coefficients :math:`A^i_{lm}` of sphere ``i`` in the internal
        frame (rotated so that z is the line of centres on the two-sphere path,
        lengths in units of the mean radius): units V * (length unit)^(l+1)."""
        L = self.lmax
        l, _ = _lm_arrays(L)
        a = self.radii[i] / self._a_ref
        return self._x[i] * a ** (l + 1)

    def surface_charge(self, i, points):
        r"""Total surface charge density :math:`\sigma = \sigma_f + \sigma_b`
        [C/m^2] at ``points`` (P,3) [m] on sphere ``i`` (projected radially),

        :math:`\sigma = \varepsilon_0(\mathbf E_{\rm out}-\mathbf E_{\rm in})\cdot\mathbf n
        = (\varepsilon_0/a_i)\sum_{lm}(2l+1)x^i_{lm}R_l^m(\hat{\mathbf n})`.
        """
        i = int(i)
        if not 0 <= i < len(self.radii):
            raise ValueError(f"i: sphere index {i} out of range")
        p = np.asarray(points, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or not np.all(np.isfinite(p)):
            raise ValueError("points: expected finite array of shape (P, 3)")
        rel = (p - self.centers[i]) @ self._R.T
        nrm = np.linalg.norm(rel, axis=1)
        if np.any(nrm == 0):
            raise ValueError("points: a point coincides with the sphere centre")
        n = rel / nrm[:, None]
        L = self.lmax
        l, _ = _lm_arrays(L)
        coef = (2 * l + 1) * self._x[i]
        out = np.empty(len(n))
        for s in _chunks(len(n), (L + 1) ** 2):
            Y = regular_solid_harmonics(n[s], L, self._mmax)
            out[s] = (Y @ coef).real
        return EPS0 / self.radii[i] * out

    def surface_field(self, i, points):
        r"""Fields just outside and just inside sphere ``i`` at ``points``
        (P,3) [m] (projected radially onto the surface), lab frame [V/m].

        :math:`\mathbf E_{\rm out/in} = \mathbf E_{\rm r} + \mathbf E^{\rm self}_{\rm out/in}`,
        where :math:`\mathbf E_{\rm r}` is the field of the external source and
        of the other spheres' multipoles evaluated directly (no re-expansion)
        and the self field is that of :math:`\sum A^i_{lm}I_l^m` outside and of
        its interior continuation :math:`\sum A^i_{lm}a_i^{-2l-1}R_l^m` inside.
        Then :math:`\sigma = \varepsilon_0(\mathbf E_{\rm out}-\mathbf E_{\rm in})\cdot\mathbf n`
        and :math:`\kappa_0\oint\sigma(\mathbf E_{\rm out}+\mathbf E_{\rm in})/2\,dS`
        equals ``forces[i]`` (paper Eq. 11a).
        """
        i = int(i)
        if not 0 <= i < len(self.radii):
            raise ValueError(f"i: sphere index {i} out of range")
        p = np.asarray(points, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or not np.all(np.isfinite(p)):
            raise ValueError("points: expected finite array of shape (P, 3)")
        cen = self._centers_nd()
        a = self.radii / self._a_ref
        L = self.lmax
        l, _ = _lm_arrays(L)
        rel = (p - self.centers[i]) @ self._R.T
        n = rel / np.linalg.norm(rel, axis=1)[:, None]
        r = n * a[i]
        pts = cen[i] + r
        Er = np.tile(self._ext_nd, (len(r), 1)).astype(float)
        mm = min(self._mmax + 1, L + 1)
        for j in range(len(a)):
            if j == i:
                continue
            G = _grad_irregular_coeffs(self._x[j] * a[j] ** (l + 1), L)
            H = irregular_solid_harmonics(pts - cen[j], L + 1, mm)
            for k in range(3):
                Er[:, k] -= (H @ G[k]).real
        A = self._x[i] * a[i] ** (l + 1)
        Go = _grad_irregular_coeffs(A, L)
        Gi = _grad_regular_coeffs(A * a[i] ** (-2.0 * l - 1), L)
        Ho = irregular_solid_harmonics(r, L + 1, mm)
        Hi = regular_solid_harmonics(r, L, self._mmax)
        Eo = Er.copy()
        Ei = Er.copy()
        for k in range(3):
            Eo[:, k] -= (Ho @ Go[k]).real
            Ei[:, k] -= (Hi @ Gi[k]).real
        return Eo @ self._R / self._a_ref, Ei @ self._R / self._a_ref

    def potential(self, points):
        """Potential [V] at ``points`` (P,3) [m] (inside spheres: interior
        expansion; outside: all multipoles + external potential)."""
        return self._evaluate(points, gradient=False)

    def field(self, points):
        """Electric field E = -grad(phi) [V/m] at ``points`` (P,3) [m], in the
        lab frame.  Inside spheres the (truncated) interior expansion is used."""
        E = self._evaluate(points, gradient=True)
        return E @ self._R / self._a_ref

    def _evaluate(self, points, gradient):
        pts = self._to_frame(points)
        cen = self._centers_nd()
        a = self.radii / self._a_ref
        L = self.lmax
        l, _ = _lm_arrays(L)
        P = len(pts)
        out = np.zeros((P, 3)) if gradient else np.zeros(P)
        inside = np.full(P, -1)
        for i in range(len(a)):
            d = np.linalg.norm(pts - cen[i], axis=1)
            inside[d < a[i]] = i
        E = self._ext_nd
        outside = inside < 0
        if gradient:
            out[outside] += E  # E = -grad phi_ext
        else:
            out[outside] += -(pts[outside] @ E)
        for j in range(len(a)):
            A = self._x[j] * a[j] ** (l + 1)
            sel = np.nonzero(outside)[0]
            if gradient:
                G = _grad_irregular_coeffs(A, L)
                for s in _chunks(len(sel), (L + 2) ** 2):
                    H = irregular_solid_harmonics(pts[sel[s]] - cen[j], L + 1, min(self._mmax + 1, L + 1))
                    for k in range(3):
                        out[sel[s], k] -= (H @ G[k]).real
            else:
                for s in _chunks(len(sel), (L + 1) ** 2):
                    H = irregular_solid_harmonics(pts[sel[s]] - cen[j], L, self._mmax)
                    out[sel[s]] += (H @ A).real
        for i in range(len(a)):
            sel = np.nonzero(inside == i)[0]
            if len(sel) == 0:
                continue
            B = self._C[i] + self._x[i] * a[i] ** (l + 1) * a[i] ** (-2.0 * l - 1)
            if not gradient:
                for s in _chunks(len(sel), (L + 1) ** 2):
                    H = regular_solid_harmonics(pts[sel[s]] - cen[i], L, self._mmax)
                    out[sel[s]] += (H @ B).real
            else:
                G = _grad_regular_coeffs(B, L)
                for s in _chunks(len(sel), (L + 1) ** 2):
                    H = regular_solid_harmonics(pts[sel[s]] - cen[i], L, self._mmax)
                    for k in range(3):
                        out[sel[s], k] -= (H @ G[k]).real
        return out


def _chunks(P, width, budget=2_000_000):
    step = max(1, budget // max(1, width))
    return [slice(s, min(P, s + step)) for s in range(0, P, step)]


# ----------------------------------------------------------------------------
# input validation
# ----------------------------------------------------------------------------
def _validate(centers, radii, charges, kappa_p, kappa_0, external_field, lmax, tol):
    c = np.asarray(centers, dtype=float)
    if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] < 1:
        raise ValueError(f"centers: expected shape (N, 3), got {c.shape}")
    N = c.shape[0]
    if not np.all(np.isfinite(c)):
        raise ValueError("centers: non-finite value")

    def per_sphere(val, name):
        v = np.asarray(val, dtype=float)
        if v.ndim == 0:
            v = np.full(N, float(v))
        if v.shape != (N,):
            raise ValueError(f"{name}: expected a scalar or shape ({N},), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{name}: non-finite value")
        return v.copy()

    a = per_sphere(radii, "radii")
    if np.any(a <= 0):
        raise ValueError("radii: must be > 0")
    q = per_sphere(charges, "charges")
    kp = per_sphere(kappa_p, "kappa_p")
    if np.any(kp <= 0):
        raise ValueError("kappa_p: must be > 0")
    k0 = np.asarray(kappa_0, dtype=float)
    if k0.ndim != 0 or not np.isfinite(k0) or k0 <= 0:
        raise ValueError("kappa_0: must be a finite scalar > 0")
    k0 = float(k0)
    if external_field is None:
        E = np.zeros(3)
    else:
        E = np.asarray(external_field, dtype=float)
        if E.shape != (3,):
            raise ValueError(f"external_field: expected shape (3,), got {E.shape}")
        if not np.all(np.isfinite(E)):
            raise ValueError("external_field: non-finite value")
    if lmax is not None:
        if int(lmax) != lmax or int(lmax) < 1:
            raise ValueError("lmax: must be an integer >= 1 or None")
        lmax = int(lmax)
    if not (np.isfinite(tol) and tol > 0):
        raise ValueError("tol: must be finite and > 0")
    for i in range(N):
        d = np.linalg.norm(c[i + 1:] - c[i], axis=1)
        bad = np.nonzero(d <= (a[i + 1:] + a[i]) * (1.0 + 1e-12))[0]
        if len(bad):
            j = i + 1 + bad[0]
            raise ValueError(f"centers/radii: spheres {i} and {j} overlap or touch "
                             f"(distance {d[bad[0]]:.6g} m <= a_i + a_j = {a[i] + a[j]:.6g} m)")
    return c, a, q, kp, k0, E, lmax


# ----------------------------------------------------------------------------
# solvers at fixed L
# ----------------------------------------------------------------------------
def _f_l(L, kp, k0):
    """Reaction factors f_l (l = 0..L), f_0 = 0."""
    l = np.arange(L + 1, dtype=float)
    return l * (k0 - kp) / ((l + 1.0) * k0 + l * kp)


def _ext_local(E_nd, cen_nd, a_nd, Lr):
    """Local coefficients C^{ext}_{lm} (unscaled, degree <= Lr) of
    phi_ext = -E.r (referenced to phi_ext(origin) = 0) about each centre.

    -E.(c + r) = -E.c - E_z R_1^0 + (E_x - iE_y)/sqrt2 R_1^1 - (E_x + iE_y)/sqrt2 R_1^{-1}.
    """
    N = len(cen_nd)
    C = np.zeros((N, (Lr + 1) ** 2), dtype=complex)
    C[:, 0] = -(cen_nd @ E_nd)
    if Lr >= 1:
        Ex, Ey, Ez = E_nd
        s2 = math.sqrt(2.0)
        C[:, _idx(1, 0)] = -Ez
        C[:, _idx(1, 1)] = (Ex - 1j * Ey) / s2
        C[:, _idx(1, -1)] = -(Ex + 1j * Ey) / s2
    return C


def _solve_general(cen, a, src, fl, E_nd, L):
    """Dense solve for all N spheres at degree L.

    Returns x (N, n) [V], the local coefficients from the other spheres
    only, Csph (N, (L+2)^2), and the external-field local coefficients
    Cext (N, (L+2)^2) (both unscaled, degree <= L+1).
    """
    N = len(a)
    n = (L + 1) ** 2
    l, _ = _lm_arrays(L)
    W, G, lam, lc = _translation_pattern(L, L)
    M = np.zeros((N * n, N * n), dtype=complex)
    for i in range(N):
        others = [j for j in range(N) if j != i]
        if not others:
            continue
        H = irregular_solid_harmonics(cen[i] - cen[others], 2 * L)  # (N-1, (2L+1)^2)
        Fi = fl[i][l][:, None]
        rowscale = (a[i] ** lam)[:, None]
        for k, j in enumerate(others):
            T = W * H[k][G] * rowscale * (a[j] ** (lc + 1))[None, :]
            M[i * n:(i + 1) * n, j * n:(j + 1) * n] = -Fi * T
    M[np.diag_indices(N * n)] += 1.0
    Cext = _ext_local(E_nd, cen, a, L + 1)
    rhs = np.zeros((N, n), dtype=complex)
    rhs[:, 0] = src
    for i in range(N):
        rhs[i] += fl[i][l] * Cext[i, :n] * a[i] ** l
    x = scipy.linalg.solve(M, rhs.ravel(), overwrite_a=True, check_finite=False)
    x = x.reshape(N, n)
    # local expansions to degree L+1 for forces/energy
    Wf, Gf, lamf, lcf = _translation_pattern(L + 1, L)
    Csph = np.zeros((N, (L + 2) ** 2), dtype=complex)
    for i in range(N):
        others = [j for j in range(N) if j != i]
        if not others:
            continue
        H = irregular_solid_harmonics(cen[i] - cen[others], 2 * L + 1)
        for k, j in enumerate(others):
            T = Wf * H[k][Gf] * (a[j] ** (lcf + 1))[None, :]
            Csph[i] += T @ x[j]
    return x, Csph, Cext


def _solve_two_axial(a, src, fl, E_nd, d, L):
    """Two spheres, sphere 0 at the origin and sphere 1 at (0, 0, d), in the
    aligned frame.  Blocks m = 0 (and m = +-1 if E has an x/y component)."""
    n = (L + 1) ** 2
    nf = (L + 2) ** 2
    cen = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, d]])
    Cext = _ext_local(E_nd, cen, a, L + 1)
    ms = [0] if (E_nd[0] == 0 and E_nd[1] == 0) else [-1, 0, 1]
    x = np.zeros((2, n), dtype=complex)
    Csph = np.zeros((2, nf), dtype=complex)
    dvec = {(0, 1): -d, (1, 0): d}  # z of c_i - c_j
    for m in ms:
        am = abs(m)
        ls = np.arange(am, L + 1)
        k = len(ls)
        T01 = _z_translation(m, L, L, dvec[(0, 1)], a[1]) * (a[0] ** ls)[:, None]
        T10 = _z_translation(m, L, L, dvec[(1, 0)], a[0]) * (a[1] ** ls)[:, None]
        M = np.eye(2 * k, dtype=complex)
        M[:k, k:] = -fl[0][ls][:, None] * T01
        M[k:, :k] = -fl[1][ls][:, None] * T10
        rhs = np.zeros(2 * k, dtype=complex)
        idx = _idx(ls, m)
        for i in range(2):
            rhs[i * k:(i + 1) * k] = fl[i][ls] * Cext[i, idx] * a[i] ** ls
        if m == 0:
            rhs[0] += src[0]
            rhs[k] += src[1]
        sol = np.linalg.solve(M, rhs)
        x[0, idx] = sol[:k]
        x[1, idx] = sol[k:]
        lsf = np.arange(am, L + 2)
        idxf = _idx(lsf, m)
        Csph[0, idxf] = _z_translation(m, L + 1, L, dvec[(0, 1)], a[1]) @ sol[k:]
        Csph[1, idxf] = _z_translation(m, L + 1, L, dvec[(1, 0)], a[0]) @ sol[:k]
    return x, Csph, Cext, max(abs(mm) for mm in ms)


def _forces_energy(x, Csph, Cext, a, q, k0, L):
    """Forces (frame, N) and interaction energy from the coefficients."""
    l, m = _lm_arrays(L)
    N = len(a)
    Ctot = Csph + Cext
    F = np.zeros((N, 3))
    sgn = np.where(m % 2 == 0, 1.0, -1.0)
    neg = _idx(l, -m)
    for i in range(N):
        A = x[i] * a[i] ** (l + 1)
        D = _grad_regular_coeffs(Ctot[i], L + 1)
        for k in range(3):
            F[i, k] = -4.0 * math.pi * EPS0 * k0 * np.sum(sgn * D[k][:len(l)] * A[neg]).real
    U_inter = 0.5 * float(np.sum(q * Csph[:, 0].real))
    return F, U_inter


def _rotation_to_z(u):
    """Rotation matrix R (rows = new axes) with R @ u = |u| z."""
    ez = u / np.linalg.norm(u)
    t = np.array([1.0, 0.0, 0.0]) if abs(ez[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    ex = t - ez * (t @ ez)
    ex /= np.linalg.norm(ex)
    ey = np.cross(ez, ex)
    return np.vstack([ex, ey, ez])


# ----------------------------------------------------------------------------
# public driver
# ----------------------------------------------------------------------------
def solve_reference(centers, radii, charges, kappa_p, kappa_0=1.0, *,
                    external_field=None, lmax=None, tol=1e-10,
                    lmax_max=None, method="auto"):
    r"""Solve the N-sphere dielectric problem by multipole re-expansion.

    Parameters
    ----------
    centers : (N,3) sphere centres [m].
    radii : (N,) or scalar, radii [m] (> 0).
    charges : (N,) or scalar, net free charge q_i [C], uniform on the surface.
    kappa_p : scalar or (N,), particle dielectric constants (> 0).
    kappa_0 : medium dielectric constant (> 0).
    external_field : optional (3,) uniform applied field in the medium [V/m];
        potential -E.(x - x_ref) with an internal reference point x_ref (only
        shifts ``potential()`` by a constant; forces, energy and sigma do not
        depend on it).  The energy excludes phi_ext (see module docstring).
    lmax : truncation degree L; ``None`` -> adaptive: L is raised along a
        fixed schedule until the relative change of the forces (scale
        max_i |F_i|) and of the interaction energy (scale |U_inter|) between
        successive L is below ``tol``.
    tol : convergence tolerance for the adaptive mode.
    lmax_max : cap of the adaptive schedule (default 768 for the two-sphere
        axial path, 80 otherwise, and never more than ~12000 unknowns).
    method : "auto" (two-sphere axial fast path when N == 2), "general" or
        "axial".

    Returns
    -------
    ReferenceSolution  (forces [N], energy [J], interaction_energy [J],
    lmax, converged, surface_charge(i, points) [C/m^2], potential, field).
    """
    c, a, q, kp, k0, E, lmax = _validate(centers, radii, charges, kappa_p, kappa_0,
                                         external_field, lmax, tol)
    N = len(a)
    if method not in ("auto", "general", "axial"):
        raise ValueError("method: must be 'auto', 'general' or 'axial'")
    axial = (method == "axial") or (method == "auto" and N == 2)
    if axial and N != 2:
        raise ValueError("method: 'axial' requires exactly two spheres")
    a_ref = float(np.mean(a))
    if axial:
        origin = c[0].copy()
        R = _rotation_to_z(c[1] - c[0])
    else:
        origin = c.mean(axis=0)
        R = np.eye(3)
    cen = (c - origin) @ R.T / a_ref
    a_nd = a / a_ref
    E_nd = R @ E * a_ref
    src = q / (4.0 * math.pi * EPS0 * k0 * a)          # x_00 [V]
    U_iso = q ** 2 / (8.0 * math.pi * EPS0 * k0 * a)

    def run(L):
        fl = [_f_l(L, kp[i], k0) for i in range(N)]
        if axial:
            x, Csph, Cext, mmax = _solve_two_axial(a_nd, src, fl, E_nd, cen[1, 2], L)
        else:
            x, Csph, Cext = _solve_general(cen, a_nd, src, fl, E_nd, L)
            mmax = L
        F, Ui = _forces_energy(x, Csph, Cext, a_nd, q, k0, L)
        return x, Csph, Cext, mmax, F @ R, Ui

    history = []
    converged = True
    if lmax is not None:
        Ls = [lmax]
    else:
        if lmax_max is None:
            lmax_max = 768 if axial else 80
        sched = _SCHEDULE_TWO if axial else _SCHEDULE_GENERAL
        Ls = [L for L in sched if L <= lmax_max]
        if not axial:
            Ls = [L for L in Ls if N * (L + 1) ** 2 <= _MAX_UNKNOWNS] or [Ls[0]]
        if N == 1 and not np.any(E):
            Ls = Ls[:2]
    prev = None
    for L in Ls:
        res = run(L)
        if prev is not None:
            F, Ui = res[4], res[5]
            Fs = np.max(np.linalg.norm(F, axis=1))
            dF = np.max(np.linalg.norm(F - prev[4], axis=1)) / Fs if Fs > 0 else 0.0
            Us = abs(Ui)
            dU = abs(Ui - prev[5]) / Us if Us > 0 else 0.0
            history.append((L, dF, dU))
            prev = res
            if dF < tol and dU < tol:
                break
        else:
            history.append((L, np.nan, np.nan))
            prev = res
    else:
        if lmax is None and len(Ls) > 1:
            converged = False
            warnings.warn(
                f"solve_reference: not converged to tol={tol:g} at L={Ls[-1]} "
                f"(last rel. change: force {history[-1][1]:.3g}, energy {history[-1][2]:.3g}); "
                "spheres too close and/or kappa_p too large for the L cap",
                RuntimeWarning, stacklevel=2)
    x, Csph, Cext, mmax, F, Ui = prev
    L = history[-1][0]
    Lc = (L + 1) ** 2
    return ReferenceSolution(
        centers=c, radii=a, charges=q, kappa_p=kp, kappa_0=k0,
        external_field=None if external_field is None else E,
        lmax=L, forces=F, energy=float(Ui + U_iso.sum()), interaction_energy=Ui,
        self_energies=U_iso, converged=converged, history=history,
        _x=x, _C=(Csph + Cext)[:, :Lc], _R=R, _origin=origin, _a_ref=a_ref,
        _mmax=mmax, _ext_nd=E_nd)


# ----------------------------------------------------------------------------
# Fig. 2b table
# ----------------------------------------------------------------------------
def two_sphere_table(gaps=(0.01, 0.03, 0.06, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0),
                     kappas=(1.0, 4.0, 10.0), sigma0=5e-6, a=10e-6, kappa_0=1.0,
                     tol=1e-8, verbose=True):
    r"""U_inter/U_0 for two equal spheres (radius ``a``) versus gap d/a (paper
    Fig. 2b), with :math:`U_0 = 2\pi a^3\sigma_0^2/\varepsilon_0`, for like
    (sigma0, sigma0) and opposite (sigma0, -sigma0) free charge densities.

    Returns ``{(kappa_p, sign): [U_inter/U_0 for each gap]}`` and, if
    ``verbose``, prints the table (with the L used per entry).
    """
    U0 = 2.0 * math.pi * a ** 3 * sigma0 ** 2 / EPS0
    q = 4.0 * math.pi * a ** 2 * sigma0
    table = {}
    lused = {}
    for kp in kappas:
        for sgn in (+1, -1):
            vals, Ls = [], []
            for g in gaps:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    sol = solve_reference([[0, 0, 0], [0, 0, (2 + g) * a]], a,
                                          [q, sgn * q], kp, kappa_0, tol=tol)
                vals.append(sol.interaction_energy / U0)
                Ls.append(sol.lmax if sol.converged else -sol.lmax)
            table[(kp, sgn)] = vals
            lused[(kp, sgn)] = Ls
    if verbose:
        print("U_inter/U0 (U0 = 2 pi a^3 sigma0^2/eps0), two equal spheres, kappa_0 = %g" % kappa_0)
        print("%-14s" % "d/a" + "".join("%11g" % g for g in gaps))
        for (kp, sgn), vals in table.items():
            lab = "kp=%g %s" % (kp, "like" if sgn > 0 else "opp")
            print("%-14s" % lab + "".join("%11.6f" % v for v in vals))
            print("%-14s" % "   (L)" + "".join("%11d" % L for L in lused[(kp, sgn)]))
    return table


if __name__ == "__main__":  # pragma: no cover
    t0 = time.perf_counter()
    two_sphere_table()
    print("(%.1f s)" % (time.perf_counter() - t0))
