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


def lammps_collision(v: float, target: str, out_dir, **variables):
    """Run ``inputs/collision.lmp`` once; return ``(e, separated)`` from the final state.

    ``e`` = outgoing / incoming normal speed; ``separated`` = the surfaces ended farther
    apart than 2 delta_C (the contact broke).  ``variables`` are extra deck overrides.
    """
    from .jkr import effective_modulus, jkr_scales
    from .runner import INPUTS_DIR, run_deck

    res = run_deck(INPUTS_DIR / "collision.lmp", {"vrel": v, "target": target, **variables}, out_dir,
                   progress=False, keep_open=True, allow_large_dt=True)
    L = res.lmp
    try:
        n = L.extract_global("nlocal")
        o = np.argsort(np.array(L.numpy.extract_atom("id")[:n]))
        vel = np.array(L.numpy.extract_atom("v")[:n])[o]
        x = np.array(L.numpy.extract_atom("x")[:n])[o]
        r = np.array(L.numpy.extract_atom("radius")[:n])[o]
        E, nu, gamma = (float(L.extract_variable(k)) for k in ("E", "nu", "gamma"))
    finally:
        L.close()
    d_C = jkr_scales(r[0] / (2 if target == "pair" else 1), effective_modulus(E, nu), gamma)[2] if gamma else 0.0
    if target == "pair":
        return (vel[1, 0] - vel[0, 0]) / v, np.linalg.norm(x[1] - x[0]) - 2 * r[0] > 2 * d_C
    return vel[0, 2] / v, x[0, 2] - r[0] > 2 * d_C
