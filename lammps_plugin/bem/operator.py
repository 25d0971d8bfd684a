"""Sphere-sphere interaction field and the preconditioned BEM operator (Eqs. 7-10, 14, 21).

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
* Other spheres, default path (``Solver(far_field='multipole')``): rotation-based
  exact M2L per pair, see :mod:`.translate`, far spheres grouped into octree cells
  from 200 spheres on (:mod:`.spheretree`; this module's InteractionField is then
  unused).  The previous default, kept as ``far_field='sampled'``, is the
  ``method='multipole'`` path below.
* Other spheres (``InteractionField(method='multipole')``): sphere j's density of degree L
  is exactly an exterior multipole series about c_j (exact for any target outside
  S_j, however small the gap -- no near-singular quadrature).  For the matvec the
  potential of that series (truncated at degree p_ij) is sampled on a product
  grid of degree q_ij on S_i and projected ("discrete M2L"); since psi_j is
  harmonic in ball i, Pi_lm[eps0 E_j . n] = -(l / a_i) Pi_lm[eps0 psi_j] exactly
  per degree (see :func:`.kernels.local_normal_field_coeffs_v2`).  p_ij, q_ij are
  chosen from the worst-case multipole/local convergence ratios a_j/(D-a_i),
  a_i/(D-a_j) and the field tolerance (0.1 tol); for contacts both equal L.
  The ``'direct'``/``'tree'`` paths instead sample eps0 E_others . n at the nodes
  (nodal quadrature = Eq. 18 with quadrature weights as patch areas for spheres
  farther than rnear a_j, exact multipole series for nearer ones; far sum by
  direct summation or by the treecode of :mod:`.treecode`, i.e. the FMM-
  accelerated Eq. 21 of the paper).

Forces and torques (Eq. 11, :mod:`.forces`) use the full field E_others + E_ext
at the nodes (exact multipole series, degree adapted to distance with tolerance
min(0.01 tol, 1e-7)); the sphere's own field exerts no net force or torque.

The linear system solved by GMRES is Eq. (10) left-preconditioned by D^-1:

    x + D^-1 dk Pi_{l>=1}[ e_others(x) . n ] = -D^-1 dk Pi_{l>=1}[ (e_others(c00) + e_ext) . n ]

with Pi the (exact) spherical-harmonic projection and e = eps0 E.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from . import kernels
from .mesh import SphereGrid, sphere_grid



def rnear_factor(L: int, tol: float) -> float:
    """Centre distance (in units of a_j) below which sphere j is evaluated exactly.

    The product grid integrates degree <= 2L+1 exactly; against a degree-L density
    the first aliased term of the kernel's Legendre series is degree L+2, whose
    size relative to the monopole is (a/R)^(L+2).  We require that to be < tol/10
    and never use the plain quadrature closer than R = 1.5 a.
    """
    return max(1.5, (0.1 * tol) ** (-1.0 / (L + 2)))


@lru_cache(maxsize=8)
def _packed_grids(L):
    """Product grids of degree 1..L packed for numba (nodes, offsets, projections, offsets)."""
    grids = [sphere_grid(q) for q in range(1, L + 1)]
    node_off = np.zeros(L + 2, np.int64)
    proj_off = np.zeros(L + 2, np.int64)
    for q, gq in enumerate(grids, start=1):
        node_off[q + 1] = node_off[q] + gq.n
        proj_off[q + 1] = proj_off[q] + gq.proj.size
    node_off[0] = node_off[1]   # q = 0 unused
    nodes_all = np.ascontiguousarray(np.concatenate([gq.nodes for gq in grids]))
    proj_all = np.ascontiguousarray(np.concatenate([gq.proj.ravel() for gq in grids]))
    return nodes_all, node_off, proj_all, proj_off


class InteractionField:
    """Field of all *other* spheres at arbitrary targets tagged with their own sphere.

    Built for one geometry (centres); ``evaluate`` is linear in the coefficients.

    method
      'multipole' (default): every other sphere j contributes its exterior
          multipole series (exact for a degree-L density) truncated at the
          smallest degree p with (a_j/R)^(p+1) <= tol_f -- no quadrature at all.
      'direct':  plain nodal quadrature (Eq. 18 with quadrature weights) for
          spheres farther than rnear*a_j, exact degree-L multipole series for nearer ones;
          O(M N n) -- the verification path.
      'tree':    as 'direct' but the nodal far field by the treecode (with
          per-target exclusion of the own and the near spheres).
    """

    def __init__(self, grid: SphereGrid, centers, radii, targets, target_group, rnear,
                 method="multipole", tree=None):
        self.grid = grid
        self.method = method
        self.centers = np.ascontiguousarray(centers, float)
        self.radii = np.ascontiguousarray(radii, float)
        self.targets = np.ascontiguousarray(targets, float)
        self.group = np.ascontiguousarray(target_group, np.int64)
        self.tree = tree
        if method == "multipole":
            self._nodes_all, self._node_off, self._proj_all, self._proj_off = _packed_grids(grid.L)
            return
        M = self.targets.shape[0]
        ptr = np.zeros(M + 1, np.int64)
        dummy = np.zeros(1, np.int64)
        kernels.near_lists(self.targets, self.group, self.centers, self.radii, rnear,
                           True, ptr, dummy)
        np.cumsum(ptr, out=ptr)
        ids = np.empty(ptr[-1], np.int64)
        kernels.near_lists(self.targets, self.group, self.centers, self.radii, rnear,
                           False, ptr, ids)
        self.ex_ptr = ptr
        self.ex_ids = ids

    def normal_field_coeffs(self, C, tol_f=1e-5):
        """Pi_lm[eps0 E_others . n] on every sphere (N, (L+1)^2) [C/m^2] -- the matvec core.

        'multipole': discrete M2L (:func:`.kernels.local_normal_field_coeffs`);
        otherwise: evaluate the field at all nodes and project.
        """
        g = self.grid
        C = np.ascontiguousarray(C, float)
        if self.method == "multipole":
            W = kernels.multipole_weights(C, self.radii, g.L)
            out = np.empty((self.radii.size, g.ncoef))
            kernels.local_normal_field_coeffs_v2(
                self.centers, self.radii, np.ascontiguousarray(W.real),
                np.ascontiguousarray(W.imag), g.L, float(np.log(tol_f)), self._nodes_all,
                self._node_off, self._proj_all, self._proj_off, out)
            return out
        e, _ = self.evaluate(C, tol_f=tol_f)
        N = self.radii.size
        en = np.einsum("ikd,kd->ik", e.reshape(N, g.n, 3), g.nodes)
        return en @ g.proj.T

    def node_field(self, C, tol_f=1e-7):
        """e = eps0 E_others [C/m^2] at all nodes (N*n, 3) (targets must be the nodes)."""
        g = self.grid
        C = np.ascontiguousarray(C, float)
        if self.method != "multipole":
            return self.evaluate(C, tol_f=tol_f)[0]
        W = kernels.multipole_weights(C, self.radii, g.L)
        G = kernels.gradient_weights(W, g.L)
        E = np.empty((self.radii.size, g.n, 3))
        kernels.node_field(self.centers, self.radii, np.ascontiguousarray(G.real),
                           np.ascontiguousarray(G.imag), g.L, float(np.log(tol_f)),
                           np.ascontiguousarray(g.nodes), E)
        return E.reshape(-1, 3)

    def evaluate(self, C, want_pot=False, tol_f=1e-5):
        """e = eps0 E [C/m^2] (M,3) and p = eps0 psi [C/m] (M,) of densities C (N,(L+1)^2).

        C are the real-Y_lm coefficients of the total density sigma [C/m^2].
        """
        M = self.targets.shape[0]
        E = np.zeros((M, 3))
        P = np.zeros(M)
        g = self.grid
        L = g.L
        W = kernels.multipole_weights(np.ascontiguousarray(C, float), self.radii, L)
        if self.method == "multipole":
            kernels.multipole_field(self.targets, self.group, self.centers, self.radii, W, L,
                                    float(np.log(tol_f)), True, E, P)
            return E, P
        qw = np.ascontiguousarray((C @ g.Y.T) * self.radii[:, None] ** 2 * g.weights[None, :])
        if self.method == "tree" and not want_pot:
            self.tree.far_field(qw, self.targets, self.ex_ptr, self.ex_ids, E, tol=tol_f)
        else:
            kernels.far_direct_field(self.targets, self.ex_ptr, self.ex_ids, self.centers,
                                     self.radii, g.nodes, qw, want_pot, E, P)
        kernels.near_multipole_field(self.targets, self.ex_ptr, self.ex_ids, self.centers,
                                     self.radii, W, L, E, P)
        return E, P
