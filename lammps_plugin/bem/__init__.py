"""Boundary-element electrostatics of charged dielectric spheres (Ruan & Li 2022, Sec. II C-D).

Arrays in, arrays out, SI units; knows nothing about LAMMPS.

Public API
----------
solve(centers, radii, charges, kappa_p, kappa_0=1.0, *, n_patches=392, tol=1e-4, external_field=None)
Solver(radii, charges, kappa_p, kappa_0=1.0, *, n_patches=392, tol=1e-4).solve(centers)
treecode_field(sources, charges, targets=None, *, tol=1e-4)
direct_field(sources, charges, targets=None)

Discretisation (differs from the paper, deliberately): each sphere carries a
spectral (spherical-harmonic, degree L) representation of its total surface
charge on a Gauss x trapezoid product grid of n_patches = 2 (L+1)^2 nodes
(392 -> L = 13), an analytic self-operator (diagonal in Y_lm), exact charge
conservation (Eq. 12, the l = 0 coefficient is fixed to q_i/(4 pi a_i^2 kappa_0)),
and exact exterior multipole evaluation between spheres (no near-singular
quadrature).  Eq. (10) is solved by GMRES, left-preconditioned by the self-operator.
Far field: rotation-based O(p^3) multipole-to-local translation per sphere pair
(translate.py; exact Galerkin projection of the truncated series), one numba pair
kernel per operator application (from 200 spheres on, far spheres through octree
cell multipoles, spheretree.py); the same local expansions (degree L+1) give the
true residual, the forces and torques (coefficient space, exact) and the energy;
inexact-Krylov GMRES (matvec truncation relaxed to 0.1 tol / residual of the warm
start).  Earlier comparison paths (sampled discrete M2L, nodal direct / treecode far
sums) are retired; their numbers are in docs/accuracy_report.md.
Modules: mesh (grid, Y_lm), translate (rotation M2L, coefficient rotation), spheretree (cell
multipoles over an octree of spheres), solver (the equations and the API), gmres,
forces (Eq. 11, an external field's part), treecode and kernels (point-charge field sums
for users and verification: Barnes-Hut with Cartesian Taylor multipoles, direct sum),
reference (exact multipole re-expansion solver, independent author), testing (agglomerate
generator).

``n_patches`` must be of the form 2 (L+1)^2 (8, 18, 32, 50, 72, ..., 392, ..., 1568; L = 1 is the
induced-dipole model, L = 2 adds quadrupoles);
"patches" are the quadrature nodes, "patch areas" the quadrature weights
(spherical-quadrature weights, summing to 4 pi r^2 exactly, no rescaling).
``sigma_b`` = sigma - sigma_f, with sigma the total (vacuum-kernel) density; for
kappa_0 != 1 it includes the medium's polarisation charge -(1 - 1/kappa_0) sigma_f.
"""
from .solver import BEMConvergenceWarning, BEMResolutionWarning, BEMResult, EPS0, Solver, solve
from .treecode import direct_field, treecode_field

__all__ = ["solve", "Solver", "BEMResult", "BEMConvergenceWarning", "BEMResolutionWarning", "EPS0",
           "treecode_field", "direct_field"]
