"""Spectral sphere grid: exact quadrature, orthonormal basis, n_patches validation."""
import numpy as np
import pytest

from lammps_plugin.bem.mesh import degree_from_n_patches, sphere_grid


@pytest.mark.parametrize("L", [3, 13, 27])
def test_grid_weights_and_orthonormality(L):
    g = sphere_grid(L)
    assert g.n == 2 * (L + 1) ** 2
    assert abs(g.weights.sum() - 4 * np.pi) < 1e-13
    np.testing.assert_allclose(np.linalg.norm(g.nodes, axis=1), 1.0, atol=1e-15)
    G = g.proj @ g.Y            # Gram matrix in the quadrature inner product
    assert np.abs(G - np.eye(g.ncoef)).max() < 1e-12


def test_default_is_392_patches_degree_13():
    assert degree_from_n_patches(392) == 13
    assert degree_from_n_patches(1568) == 27


@pytest.mark.parametrize("bad", [391, 390, 6, 2, 0, -392, 392.0, "392", True])
def test_bad_n_patches(bad):
    with pytest.raises(ValueError, match="n_patches"):
        degree_from_n_patches(bad)


def test_filter_is_projection():
    g = sphere_grid(9)
    rng = np.random.default_rng(0)
    f = rng.standard_normal(g.n)
    pf = g.filter(f)
    np.testing.assert_allclose(g.filter(pf), pf, atol=1e-12)
