"""Bad input raises ValueError naming the argument."""
import numpy as np
import pytest

from lammps_plugin.bem import Solver, solve

RP = 10e-6
C2 = np.array([[0.0, 0, 0], [2.5 * RP, 0, 0]])
Q2 = np.array([1e-15, -1e-15])


@pytest.mark.parametrize("kwargs, name", [
    (dict(centers=np.array([[0.0, 0, 0], [1.9 * RP, 0, 0]])), "centers"),     # overlap
    (dict(centers=np.array([[0.0, 0, 0], [2.0 * RP, 0, 0]])), "centers"),     # touching
    (dict(centers=np.zeros((3, 3))), "centers"),                              # shape
    (dict(centers=np.array([[0.0, 0, 0], [np.nan, 0, 0]])), "centers"),
    (dict(radii=[RP, -RP]), "radii"),
    (dict(radii=[RP, 0.0]), "radii"),
    (dict(radii=[RP, np.inf]), "radii"),
    (dict(radii=[RP]), "charges"),                                             # shape mismatch
    (dict(charges=[1e-15]), "charges"),
    (dict(charges=[1e-15, np.nan]), "charges"),
    (dict(kappa_p=0.0), "kappa_p"),
    (dict(kappa_p=[4.0, -1.0]), "kappa_p"),
    (dict(kappa_p=[4.0, 4.0, 4.0]), "kappa_p"),
    (dict(kappa_p=np.nan), "kappa_p"),
    (dict(kappa_0=0.0), "kappa_0"),
    (dict(kappa_0=np.inf), "kappa_0"),
    (dict(n_patches=391), "n_patches"),
    (dict(n_patches=2), "n_patches"),
    (dict(n_patches=6), "n_patches"),
    (dict(n_patches=390), "n_patches"),
    (dict(tol=0.0), "tol"),
    (dict(external_field=[1.0, 2.0]), "external_field"),
    (dict(external_field=[np.nan, 0, 0]), "external_field"),
])
def test_bad_input(kwargs, name):
    args = dict(centers=C2, radii=[RP, RP], charges=Q2, kappa_p=4.0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        solve(**args)


def test_solver_bad_centers_shape():
    S = Solver([RP, RP], Q2, 4.0)
    with pytest.raises(ValueError, match="centers"):
        S.solve(np.zeros((2, 2)))
