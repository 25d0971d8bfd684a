"""The one declared table of every deck variable's allowed values (SI units).

Used by the runner (``-var`` overrides), the sweeps (every run of a sweep file, before
anything runs) and :class:`lammps_plugin.coupling.BEMSettings` (the values LAMMPS holds),
so that the three can never disagree.  ``check(name, raw)`` gives the one error line.
"""
from __future__ import annotations

import math


class DeckError(ValueError):
    """Bad input to a deck: the message names the parameter and the allowed range."""


def _npatch_ok(x: float) -> bool:
    return x == int(x) and x >= 8 and 2 * round(math.sqrt(x / 2)) ** 2 == x


def _int(lo: int):
    return lambda x: x >= lo and x == int(x)


#: numeric deck variables: name -> (test on the float value, allowed values in words)
RANGES = {
    "rp": (lambda x: x > 0, "> 0 m"),
    "dbl": (lambda x: x >= 0, ">= 0 m"),
    "rho": (lambda x: x > 0, "> 0 kg/m^3"),
    "E": (lambda x: x > 0, "> 0 Pa"),
    "nu": (lambda x: -1 < x < 0.5, "in (-1, 0.5)"),
    "e_rest": (lambda x: 0 < x <= 1, "in (0, 1] (1 = no normal damping)"),
    "muF": (lambda x: x >= 0, ">= 0"),
    "gamma": (lambda x: x >= 0, ">= 0 J/m^2"),
    "dtC": (lambda x: x > 0, "> 0 s"),
    "theta_crit": (lambda x: x >= 0, ">= 0 rad"),
    "vim": (lambda x: x > 0, "> 0 m/s"),
    "vrel": (lambda x: x > 0, "> 0 m/s"),
    "rot": (lambda x: x in (0, 1, 2), "0, 1 or 2"),
    "charged": (lambda x: x in (0, 1), "0 or 1"),
    "kappa_p": (lambda x: x > 0, "> 0"),
    "kappa_0": (lambda x: x > 0, "> 0"),
    "npatch": (_npatch_ok, "2 (L+1)^2 with L >= 1 (the spectral grid): 8, 18, 32, 50, 72, 98, ..., 392, ..."),
    "gmres_tol": (lambda x: 0 < x < 1, "in (0, 1)"),
    "bem_every": (_int(1), "an integer >= 1"),
    "bem_adapt": (lambda x: 0 <= x <= 0.1, "in [0, 0.1]"),
    "bem_local": (lambda x: x in (0, 1), "0 or 1"),
    "sigma0": (lambda x: x >= 0, ">= 0 C/m^2"),
    "charge_seed": (_int(0), "an integer >= 0"),
    "tmax": (lambda x: x > 0, "> 0 s"),
    "np": (_int(1), "an integer >= 1"),
    "seed": (_int(1), "an integer >= 1"),
    "eta_pp": (lambda x: x >= 0, ">= 0 kg/s"),
    "eta_pw": (lambda x: x >= 0, ">= 0 kg/s"),
    "dump_every": (_int(1), "an integer >= 1 (steps)"),
    "thermo_every": (_int(1), "an integer >= 1 (steps)"),
    "gap0": (lambda x: x >= 0, ">= 0 m"),
    "settle_window": (lambda x: x == -1 or x >= 0, "-1 (auto) or >= 0 s"),
    "d0": (lambda x: x > 0, "> 0 m"),
    "v0": (lambda x: x >= 0, ">= 0 m/s"),
    "sigma1": (lambda x: True, "a finite number [C/m^2]"),
    "sigma2": (lambda x: True, "a finite number [C/m^2]"),
    "ncoll": (lambda x: x > 0, "> 0 collision times"),
    "phi0": (lambda x: 0 < x < 0.64, "in (0, 0.64) (a random packing's solid fraction)"),
    "gload": (lambda x: x >= 0, ">= 0 g"),
    "tpack": (lambda x: x >= 0, ">= 0 s"),
    "trelax": (lambda x: x > 0, "> 0 s"),
    "kestop": (lambda x: x > 0, "> 0 J"),
    "efield": (lambda x: True, "a finite number [V/m] (the applied field normal to the wall)"),
}
#: the wall's dielectric constant: a word or a number (:func:`wall_kappa_value`)
WALL_KAPPA = "none (an inert wall), inf (a grounded conductor) or a number > 0 (a dielectric)"
#: deck variables with their own test (a word or a number): name -> allowed values in words
SPECIAL = {"wall_kappa": WALL_KAPPA}


def wall_kappa_value(raw):
    """``wall_kappa`` as the solver takes it: None ('none'), math.inf ('inf') or a float > 0
    (ValueError otherwise)."""
    if raw is None:
        return None
    word = str(raw).strip().lower()
    if word == "none":
        return None
    if word in ("inf", "infinity"):
        return math.inf
    x = _as_float(raw)
    if isinstance(raw, bool) or x is None or not (x > 0) or math.isnan(x):
        raise ValueError(f"wall_kappa: value {str(raw)!r} is not allowed; allowed: {WALL_KAPPA}")
    return x
#: deck variables that take one of a few words
CHOICES = {"target": ("pair", "wall"), "charges": ("deck", "eq23"), "radii": ("rp", "data", "auto"),
           "contact": ("marshall", "lammps")}


def _as_float(raw):
    try:
        return float(raw)
    except (TypeError, ValueError):
        return None


def problem(name: str, raw) -> str | None:
    """The one-line complaint about ``name = raw`` (``"<name>: value '<raw>' is out of range;
    allowed: ..."``), or None when the value is allowed or ``name`` has no declared range."""
    if name == "wall_kappa":
        try:
            wall_kappa_value(raw)
        except ValueError as e:
            return str(e)
        return None
    if name in RANGES:
        test, allowed = RANGES[name]
        x = _as_float(raw)
        if isinstance(raw, bool) or x is None or not math.isfinite(x) or not test(x):
            return f"{name}: value {str(raw)!r} is out of range; allowed: {allowed}"
    elif name in CHOICES and str(raw) not in CHOICES[name]:
        return f"{name}: value {str(raw)!r} is not allowed; allowed: {', '.join(CHOICES[name])}"
    return None


def check(name: str, raw) -> None:
    """Raise :class:`DeckError` with :func:`problem`'s line if ``name = raw`` is not allowed."""
    msg = problem(name, raw)
    if msg:
        raise DeckError(msg)
