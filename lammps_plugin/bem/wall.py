"""A plane wall z = z_w below the spheres: the method of images (issue 23).

The medium (kappa_0) fills z > z_w, the wall (kappa_w) z < z_w.  For any charge density
rho in the medium -- here every sphere's *total* (vacuum-kernel) surface density sigma_i,
free and bound together -- the potential in the medium is that of rho plus its mirror
image carrying -beta rho (Jackson, Sec. 4.4; Landau & Lifshitz ECM Sec. 7),

    beta = (kappa_w - kappa_0) / (kappa_w + kappa_0),        beta = 1 for a grounded conductor
                                                             (kappa_w = inf), 0 for no wall.

Mirroring sphere i across the plane puts its image at c_i' = (x_i, y_i, 2 z_w - z_i) with the
density sigma_i'(u) = -beta sigma_i(M u), M = diag(1, 1, -1); for real orthonormal Y_lm,
Y_lm(M u) = (-1)^(l+|m|) Y_lm(u) (theta -> pi - theta), so the image's coefficients are

    c'_lm = -beta (-1)^(l+|m|) c_lm.

The solver (:class:`.solver.Solver`) adds the N images to the sources of every far-field
evaluation and keeps the N real spheres as the only targets: the images are a linear
function of the unknowns, so the mirror sits inside the operator and every multiple
reflection (sphere -> wall -> sphere -> ...) is in the self-consistent solution.  Forces,
torques and the energy (1/2 sum q_i phi_i, Eq. D1, which counts the image energy once) then
include the wall.  Since the wall is homogeneous in x and y, the particles' total force from
the images is normal to it; its reaction is the force on the wall.

A uniform applied field normal to the wall needs no image: it already meets the interface
conditions (D_z continuous, E_x = E_y = 0).  ``E_ext`` is the field in the medium.
"""
from __future__ import annotations

import math

import numpy as np


def image_factor(kappa_w: float, kappa_0: float) -> float:
    """beta = (kappa_w - kappa_0) / (kappa_w + kappa_0); 1 for ``kappa_w = inf`` (a grounded
    conductor)."""
    if math.isinf(kappa_w):
        return 1.0
    return (kappa_w - kappa_0) / (kappa_w + kappa_0)


def validate_wall(wall_z, wall_kappa):
    """(z_w [m], kappa_w) checked: wall_kappa None (no wall), > 0 or math.inf; wall_z finite."""
    if wall_kappa is None:
        return 0.0, None
    if isinstance(wall_kappa, bool):
        raise ValueError(f"wall_kappa must be None, a number > 0 or math.inf, got {wall_kappa!r}")
    try:
        k = float(wall_kappa)
    except (TypeError, ValueError):
        raise ValueError(f"wall_kappa must be None, a number > 0 or math.inf, got {wall_kappa!r}") from None
    if math.isnan(k) or k <= 0 or k == -math.inf:
        raise ValueError(f"wall_kappa must be None, a number > 0 or math.inf, got {wall_kappa!r}")
    return finite_number("wall_z", wall_z, " [m]"), k


def finite_number(name, v, unit=""):
    """float(v), or one ValueError naming ``name`` if v is not a finite number."""
    try:
        x = float(v)
    except (TypeError, ValueError):
        x = math.nan
    if not math.isfinite(x):
        raise ValueError(f"{name} must be a finite number{unit}, got {v!r}")
    return x


def parity(L: int) -> np.ndarray:
    """(-1)^(l+|m|) for the ((L+1)^2,) real Y_lm coefficients (index l^2 + l + m)."""
    out = np.empty((L + 1) ** 2)
    for l in range(L + 1):
        m = np.arange(-l, l + 1)
        out[l * l:(l + 1) ** 2] = (-1.0) ** (l + np.abs(m))
    return out


def mirror(centers: np.ndarray, wall_z: float) -> np.ndarray:
    """Image centres (x, y, 2 z_w - z) [m]."""
    out = np.array(centers, float)
    out[:, 2] = 2.0 * wall_z - out[:, 2]
    return out


def with_images(centers, radii, C, wall_z, beta):
    """Centres, radii and density coefficients of the spheres followed by their images
    (2N rows; C (N, (L+1)^2) [C/m^2], the images' -beta (-1)^(l+|m|) C)."""
    L = int(round(math.sqrt(C.shape[1]))) - 1
    c2 = np.concatenate((centers, mirror(centers, wall_z)))
    r2 = np.concatenate((radii, radii))
    C2 = np.concatenate((C, (-beta) * C * parity(L)[None, :]))
    return np.ascontiguousarray(c2), np.ascontiguousarray(r2), np.ascontiguousarray(C2)


def wall_gaps(centers, radii, wall_z) -> np.ndarray:
    """Surface gap of each sphere to the wall plane, z_i - a_i - z_w [m]."""
    return np.asarray(centers, float)[:, 2] - np.asarray(radii, float) - wall_z


def check_above(centers, radii, wall_z) -> None:
    """ValueError naming the first sphere that touches or crosses the wall plane."""
    g = wall_gaps(centers, radii, wall_z)
    bad = np.flatnonzero(~(g > 0))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"centers: sphere {i} touches or crosses the wall plane z = {wall_z:.6g} m "
                         f"(its centre height {centers[i, 2] - wall_z:.6g} m <= radius {radii[i]:.6g} m)")
