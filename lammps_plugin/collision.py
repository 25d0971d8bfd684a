"""Head-on collision of two adhesive spheres (or a sphere and a wall): an ODE reference.

Integrates ``M d^2 delta/dt^2 = -F_ne(delta) - eta(a) d delta/dt`` (paper Eq. A1)
with scipy's ``solve_ivp`` and returns the coefficient of restitution
``e = |v_out| / v_in`` (0 when the particles stick).  Used to calibrate
LAMMPS's damping coefficient against Marshall's (2009) model and to check LAMMPS
itself (tests compare LAMMPS runs with this ODE for the same model).

Damping laws ``eta(a)`` [kg/s] (``M`` effective mass [kg], ``a`` contact radius [m]):

* ``"marshall"``: ``eta = alpha * sqrt(M * K_n)``, ``K_n = 4/3 E* a`` (App. A);
* ``"velocity"``: ``eta = c`` (LAMMPS ``damping velocity``);
* ``"mass_velocity"``: ``eta = c M`` (LAMMPS ``damping mass_velocity``);
* ``"viscoelastic"``: ``eta = c M a`` (LAMMPS ``damping viscoelastic``, its default).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.optimize import brentq

from . import jkr

SIX13 = jkr.SIX13
AHAT_MIN = jkr.AHAT_MARSHALL_RELEASE

DAMPING_LAWS = ("marshall", "velocity", "mass_velocity", "viscoelastic")


@dataclass(frozen=True)
class Pair:
    """Effective properties of a binary contact (SI)."""

    R: float  # effective radius [m]
    M: float  # effective mass [kg]
    E_star: float  # effective Young's modulus [Pa]
    gamma: float  # surface energy [J/m^2]; 0 gives Hertz

    @classmethod
    def spheres(cls, r: float, m: float, E: float, nu: float, gamma: float, wall: bool = False):
        """Two equal spheres of radius ``r`` and mass ``m`` (or one sphere and a wall)."""
        E_star = jkr.effective_modulus(E, nu)
        return cls(R=r if wall else r / 2, M=m if wall else m / 2, E_star=E_star, gamma=gamma)


def eta_of_a(law: str, coeff: float, pair: Pair, a: float) -> float:
    """Normal damping coefficient [kg/s] of ``law`` at contact radius ``a`` [m]."""
    if law == "marshall":
        return coeff * math.sqrt(pair.M * 4.0 / 3.0 * pair.E_star * max(a, 0.0))
    if law == "velocity":
        return coeff
    if law == "mass_velocity":
        return coeff * pair.M
    if law == "viscoelastic":
        return coeff * pair.M * max(a, 0.0)
    raise ValueError(f"law must be one of {DAMPING_LAWS}, got {law!r}")


@njit(cache=True)
def _ahat(dhat):
    # stable-branch inverse of delta/delta_C = 6^(1/3) (2 ah^2 - 4/3 ah^0.5), Newton on s = sqrt(ah)
    c = dhat / SIX13
    s_min = AHAT_MIN ** 0.5
    s = max(s_min, (max(c, 0.0) / 2.0 + 1.0) ** 0.25 + 0.5)
    for _ in range(60):
        f = 2.0 * s ** 4 - 4.0 / 3.0 * s - c
        step = f / (8.0 * s ** 3 - 4.0 / 3.0)
        s -= step
        if s < s_min:
            return AHAT_MIN
        if abs(step) < 1e-14 * s:
            break
    return s * s


@njit(cache=True)
def _collide(v_in, R, M, E_star, F_C, a0, d_C, law, coeff, rel_dhat, n_per_tau):
    """Velocity-Verlet integration of the normal collision; returns (v_out, sticks)."""
    hertz = F_C == 0.0
    E_eff = E_star * 4.0 / 3.0
    tau = 2.87 * (M * M / (R * E_eff * E_eff * v_in)) ** 0.2
    dt = tau / n_per_tau
    delta = 0.0
    v = v_in  # d delta / dt, > 0 on approach
    rel = rel_dhat * d_C
    nmax = int(200 * n_per_tau)
    for it in range(nmax):
        if hertz:
            d = max(delta, 0.0)
            a = (R * d) ** 0.5
            F = E_eff * a * d
        else:
            ah = _ahat(max(delta / d_C, -1.0))
            a = ah * a0
            F = F_C * 4.0 * (ah ** 3 - ah ** 1.5)
        if law == 0:
            eta = coeff * (M * E_eff * a) ** 0.5
        elif law == 1:
            eta = coeff
        elif law == 2:
            eta = coeff * M
        else:
            eta = coeff * M * a
        # semi-implicit (symplectic Euler) with implicit damping term
        v = (v - dt * F / M) / (1.0 + dt * eta / M)
        delta += dt * v
        if (hertz and delta < 0.0) or ((not hertz) and delta < rel):
            return -v, False
    return 0.0, True


def restitution(v_in: float, pair: Pair, law: str, coeff: float, release: str = "marshall",
                n_per_tau: int = 4000) -> float:
    """Coefficient of restitution of a head-on collision at approach speed ``v_in`` [m/s].

    ``release``: ``"marshall"`` (contact ends at ``delta_N = -delta_C``) or
    ``"lammps"`` (at ``-9^(-1/3) delta_C``, LAMMPS ``jkr``).  With
    ``pair.gamma == 0`` the force is Hertz's and the contact ends at ``delta = 0``.
    The contact forms at ``delta = 0`` in all cases (as in LAMMPS and Marshall).
    Integrated by symplectic Euler with ``n_per_tau`` steps per Hertz collision
    time (relative error ~1e-4 at the default).  Returns 0.0 if the particles stick.
    """
    if not v_in > 0:
        raise ValueError(f"v_in must be > 0 m/s, got {v_in}")
    if law not in DAMPING_LAWS:
        raise ValueError(f"law must be one of {DAMPING_LAWS}, got {law!r}")
    if release not in ("marshall", "lammps"):
        raise ValueError(f"release must be 'marshall' or 'lammps', got {release!r}")
    if pair.gamma == 0.0:
        F_C = a0 = 0.0
        d_C = 1.0
    else:
        F_C, a0, d_C = jkr.jkr_scales(pair.R, pair.E_star, pair.gamma)
    rel = -1.0 if release == "marshall" else -jkr.LAMMPS_RELEASE_FRACTION
    v_out, sticks = _collide(float(v_in), pair.R, pair.M, pair.E_star, F_C, a0, d_C,
                             DAMPING_LAWS.index(law), float(coeff), rel, n_per_tau)
    return 0.0 if sticks else v_out / v_in


def calibrate(law: str, pair_hertz: Pair, e_target: float, v: float = 1.0) -> float:
    """Damping coefficient of ``law`` giving restitution ``e_target`` at speed ``v``.

    For ``"marshall"`` on a Hertz pair (``gamma = 0``) the result is independent of ``v``:
    that is Marshall's definition of ``alpha_n(e)``.
    """
    if not 0.0 < e_target < 1.0:
        raise ValueError(f"e_target must be in (0, 1), got {e_target}")

    def f(log_c):
        return restitution(v, pair_hertz, law, math.exp(log_c), release="marshall") - e_target

    # bracket in log space
    lo, hi = -40.0, 40.0
    grid = np.linspace(lo, hi, 81)
    vals = [f(g) for g in grid]
    for g0, g1, f0, f1 in zip(grid[:-1], grid[1:], vals[:-1], vals[1:]):
        if f0 > 0 >= f1:
            return math.exp(brentq(f, g0, g1, xtol=1e-10))
    raise RuntimeError(f"could not bracket the damping coefficient of {law} for e={e_target}")


def sticking_velocity(pair: Pair, law: str, coeff: float, release: str = "marshall",
                      v_lo: float = 1e-4, v_hi: float = 1.0) -> float:
    """Critical sticking velocity [m/s]: largest approach speed with ``e = 0`` (bisection)."""
    if restitution(v_hi, pair, law, coeff, release) == 0.0:
        raise RuntimeError(f"sticks even at {v_hi} m/s")
    if restitution(v_lo, pair, law, coeff, release) > 0.0:
        return v_lo
    for _ in range(40):
        mid = math.sqrt(v_lo * v_hi)
        if restitution(mid, pair, law, coeff, release) > 0.0:
            v_hi = mid
        else:
            v_lo = mid
        if v_hi / v_lo < 1.0005:
            break
    return math.sqrt(v_lo * v_hi)


def elastic_sticking_velocity(pair: Pair, release: str = "marshall") -> float:
    """Sticking velocity [m/s] without damping: ``1/2 M v^2 = W_sep`` (JKR estimate)."""
    rel = -1.0 if release == "marshall" else -jkr.LAMMPS_RELEASE_FRACTION
    F_C, _, d_C = jkr.jkr_scales(pair.R, pair.E_star, pair.gamma)
    W = jkr.separation_work(rel) * F_C * d_C
    return math.sqrt(2.0 * W / pair.M)
