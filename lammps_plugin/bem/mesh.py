"""Surface discretisation of a sphere: spectral quadrature grid + real spherical harmonics.

The paper (Sec. II D 1) tiles each sphere with ``N_pat = 392`` flat triangles and
uses piecewise-constant charge with centroid collocation (Eqs. 13-17).  That
scheme does not converge near contact (see the package docstring).  Here each
sphere instead carries a *spectral* representation: the total surface charge
density is a spherical-harmonic expansion of degree ``L``

    sigma_i(r_i + a_i u) = sum_{l<=L, m} c_{i,lm} Y_lm(u),

sampled on a Gauss-Legendre (in cos theta) x trapezoidal (in phi) product grid
of ``n_theta = L+1`` by ``n_phi = 2L+2`` nodes, i.e.

    n_patches = 2 (L+1)^2          (392 -> L = 13, 1568 -> L = 27).

The grid integrates every spherical harmonic of degree <= 2L+1 exactly, so the
projection ``c = Y^T W f`` of a degree-L function is exact and the quadrature
weights ("patch areas") sum to 4 pi a^2 exactly (no rescaling is needed).

Units: the unit-sphere quantities here are dimensionless; multiply the nodes
by ``a`` [m] and the weights by ``a**2`` [m^2] for a physical sphere.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.special import sph_harm_y

__all__ = ["SphereGrid", "sphere_grid", "degree_from_n_patches", "valid_n_patches"]


def valid_n_patches(n_max: int = 5000) -> list[int]:
    """The admissible values of ``n_patches`` (``2 (L+1)^2``, L >= 1) up to ``n_max``."""
    return [2 * (L + 1) ** 2 for L in range(1, 200) if 2 * (L + 1) ** 2 <= n_max]


def degree_from_n_patches(n_patches) -> int:
    """Map ``n_patches = 2 (L+1)^2`` to the spherical-harmonic degree ``L``.

    Raises ValueError (naming ``n_patches``) for non-integers, odd values, values
    below 8 (L = 1) or values not of the form ``2 (L+1)^2``.  Degrees below ~5 are
    truncated-polarization models, not converged solutions: L = 1 keeps each sphere's
    charge and its induced dipole only (the self-consistent point-dipole model), L = 2
    adds quadrupoles; their errors against the exact solution are in docs/accuracy_report.md.
    """
    if isinstance(n_patches, bool) or not isinstance(n_patches, (int, np.integer)):
        raise ValueError(f"n_patches must be an integer, got {n_patches!r}")
    n = int(n_patches)
    if n % 2:
        raise ValueError(f"n_patches must be even, got {n}")
    if n < 8:
        raise ValueError(f"n_patches must be >= 8 (degree L = 1), got {n}")
    k = int(round(np.sqrt(n / 2)))
    if 2 * k * k != n:
        lo = 2 * int(np.floor(np.sqrt(n / 2))) ** 2
        hi = 2 * int(np.ceil(np.sqrt(n / 2))) ** 2
        raise ValueError(
            f"n_patches must be of the form 2*(L+1)**2 (spectral product grid), got {n}; "
            f"nearest valid values are {lo} and {hi}")
    return k - 1


@dataclass(frozen=True)
class SphereGrid:
    """Quadrature grid and real orthonormal spherical-harmonic basis on the unit sphere.

    Attributes
    ----------
    L : int                spherical-harmonic degree
    nodes : (n, 3)         unit vectors (= outward normals)
    weights : (n,)         quadrature weights, sum = 4 pi  [sr]
    Y : (n, (L+1)^2)       real orthonormal Y_lm at the nodes (column index l*l + l + m)
    degree : ((L+1)^2,)    degree l of each column
    proj : ((L+1)^2, n)    analysis matrix ``Y^T diag(weights)`` (nodal values -> c_lm)
    """

    L: int
    nodes: np.ndarray
    weights: np.ndarray
    Y: np.ndarray
    degree: np.ndarray
    proj: np.ndarray

    @property
    def n(self) -> int:
        return self.nodes.shape[0]

    @property
    def ncoef(self) -> int:
        return (self.L + 1) ** 2

    def filter(self, f: np.ndarray) -> np.ndarray:
        """Project nodal values (..., n) onto degree <= L and resample at the nodes."""
        return (f @ self.proj.T) @ self.Y.T


def real_sph_harm(L: int, theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Real orthonormal spherical harmonics up to degree L at polar angle theta, azimuth phi."""
    theta = np.asarray(theta, float)
    phi = np.asarray(phi, float)
    out = np.empty(theta.shape + ((L + 1) ** 2,))
    for l in range(L + 1):
        for m in range(0, l + 1):
            y = sph_harm_y(l, m, theta, phi)
            if m == 0:
                out[..., l * l + l] = y.real
            else:
                s = np.sqrt(2.0) * (-1.0) ** m
                out[..., l * l + l + m] = s * y.real
                out[..., l * l + l - m] = s * y.imag
    return out


@lru_cache(maxsize=16)
def sphere_grid(L: int) -> SphereGrid:
    """Gauss-Legendre x trapezoid product grid exact for degree <= 2L+1 (cached per L)."""
    if L < 1:
        raise ValueError(f"degree L must be >= 1, got {L}")
    x, wx = np.polynomial.legendre.leggauss(L + 1)
    nphi = 2 * L + 2
    phi = (np.arange(nphi) + 0.5) * (2.0 * np.pi / nphi)
    theta = np.arccos(x)
    TH, PH = np.meshgrid(theta, phi, indexing="ij")
    W = np.outer(wx, np.full(nphi, 2.0 * np.pi / nphi))
    st = np.sin(TH)
    nodes = np.stack([st * np.cos(PH), st * np.sin(PH), np.cos(TH)], axis=-1).reshape(-1, 3)
    weights = W.reshape(-1)
    Y = real_sph_harm(L, TH.reshape(-1), PH.reshape(-1))
    degree = np.concatenate([np.full(2 * l + 1, l) for l in range(L + 1)])
    proj = (Y * weights[:, None]).T.copy()
    for a in (nodes, weights, Y, degree, proj):
        a.setflags(write=False)
    return SphereGrid(L=L, nodes=nodes, weights=weights, Y=Y, degree=degree, proj=proj)
