"""Runs of ``inputs/collision.lmp``: one binary or wall collision through LAMMPS, measured.

Kept apart from :mod:`lammps_plugin.calibration` (pure numerics, no LAMMPS), which the deck
runner uses: this module uses the runner, so neither imports the other in a cycle.
"""
from __future__ import annotations

import numpy as np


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
