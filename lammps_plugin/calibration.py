"""Calibrate LAMMPS's ``damping velocity`` to Marshall's normal damping (paper App. A).

Marshall (2009): ``eta_n = alpha_n sqrt(M K_n)``, ``K_n = 4/3 E* a``, with
``alpha_n`` fixed by requiring restitution ``e`` in a Hertz (non-adhesive)
collision.  LAMMPS's ``jkr`` refuses ``damping tsuji`` (the same law), so we
use ``damping velocity`` (``eta_n = const``) and choose the constant by least
squares on ``e(v)`` over ``V_FIT`` = 0.05..2 m/s, each model with its own
release rule (LAMMPS at ``-0.48 delta_C``, Marshall at ``-delta_C``).  Of the
laws LAMMPS allows with ``jkr`` this one fits best (max |de| 0.08 against
0.12 for ``viscoelastic``; see docs/contact_model.md).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import minimize_scalar

from . import collision

V_FIT = np.geomspace(0.05, 2.0, 12)


def pairs(params: dict[str, float]):
    """(pair, wall) :class:`collision.Pair` objects with and without adhesion."""
    rp, rpc = params["rp"], params["rp"] + params["dbl"]
    m = 4.0 / 3.0 * math.pi * rp**3 * params["rho"]
    out = []
    for wall in (False, True):
        out.append(tuple(collision.Pair.spheres(rpc, m, params["E"], params["nu"], g, wall=wall)
                         for g in (params["gamma"], 0.0)))
    return out


def marshall_alpha(params: dict[str, float]) -> float:
    """``alpha_n(e)`` of Marshall's law (Hertz definition); 0.2523 for e = 0.7."""
    (pp, pp_hertz), _ = pairs(params)
    return collision.calibrate("marshall", pp_hertz, params["e_rest"])


def fit_velocity_damping(params: dict[str, float], v_fit=V_FIT):
    """Return ``(eta_pp, eta_pw, alpha_n)``: LAMMPS ``damping velocity`` coefficients [kg/s]."""
    alpha = marshall_alpha(params)
    etas = []
    for adhesive, _hertz in pairs(params):
        e_ref = np.array([collision.restitution(v, adhesive, "marshall", alpha) for v in v_fit])
        # initial guess: Marshall's eta at the zero-load contact radius
        from .jkr import jkr_scales

        a0 = jkr_scales(adhesive.R, adhesive.E_star, adhesive.gamma)[1]
        eta0 = collision.eta_of_a("marshall", alpha, adhesive, a0)

        def loss(log_c):
            e = np.array([collision.restitution(v, adhesive, "velocity", eta0 * math.exp(log_c), "lammps")
                          for v in v_fit])
            return float(np.sum((e - e_ref) ** 2))

        res = minimize_scalar(loss, bounds=(-3.0, 3.0), method="bounded", options={"xatol": 1e-4})
        etas.append(eta0 * math.exp(res.x))
    return etas[0], etas[1], alpha
