"""The formulas of the physics, each written once (docs/physics.md): constants, Λ and Fr,
grain and pair masses, the stiffness factor, and the linear spring–dashpot's ζ, t_c, e_n.
Every Python module takes them from here; the engine's own copies are in C++
(``yade-ext/include/drumdem/ContactLaw.h``), and the slip cap's helpers are bound from there
(``_drumdem.capped_gamma_t``, ``viscous_slip_factor``, ``SLIP_MOBILITY``).

The floating-point expressions are the ones the run config has always used (their order
fixes the automatic dt and the derived record bit for bit): change none of them lightly.
"""
from __future__ import annotations

import math

__all__ = ["G", "D", "SMALL_RATIO", "lambda_number", "froude", "sphere_mass", "density_of",
           "pair_masses", "scale_kn", "scale_gamma_n", "scale_kt", "damping_ratio", "contact_time",
           "restitution", "contact_time_restitution"]

G = 9.81            # gravity [m/s²], along −y (docs/physics.md, frame)
D = 0.008           # the paper's (large) grain diameter d [m] (docs/physics.md, grains)
SMALL_RATIO = 0.8   # small/large diameter ratio of the paper's bidisperse grains


# -- dimensionless groups -------------------------------------------------------------------
def lambda_number(d, omega, g, R, L):
    """Λ = (d Ω²/g)^(1/4) · R/L (paper Eq. 7), dimensionless.

    d: grain diameter [m]; omega: drum rotation rate Ω [rad/s]; g: gravity [m/s²];
    R: drum radius [m]; L: drum length, end plate to end plate [m].
    """
    return (d * omega**2 / g) ** 0.25 * R / L


def froude(R, omega, g):
    """Froude number Fr = R Ω²/g (dimensionless); R [m], omega [rad/s], g [m/s²].

    With Λ from :func:`lambda_number`: Λ⁴ = Fr · (d/R) · (R/L)⁴.
    """
    return R * omega**2 / g


# -- grains and pairs -----------------------------------------------------------------------
def sphere_mass(density, diameter):
    """Mass of a sphere [kg]: ρ π/6 D³."""
    return density * math.pi / 6 * diameter**3


def density_of(mass, diameter):
    """Solid density [kg/m³] of a sphere of that mass and diameter: m / (π/6 D³)."""
    return mass / (math.pi / 6 * diameter**3)


def pair_masses(m_large, m_small):
    """Effective mass m_eff = m_i m_j/(m_i + m_j) per pair kind (dd, ds, ss) and m_i per
    grain–wall kind (dwall, swall: a wall has infinite mass) [kg]."""
    mL, mS = m_large, m_small
    return {"dd": mL / 2, "ds": mL * mS / (mL + mS), "ss": mS / 2,
            "dwall": mL, "swall": mS}


# -- the stiffness factor (docs/physics.md): k_n → s k_n, γ_n → √s γ_n, k_t with k_n --------
def scale_kn(s, kn):
    """A stiffness (k_n, or a k_t given in N/m) at stiffness factor s: s k."""
    return s * kn


def scale_gamma_n(s, gamma_n):
    """The normal dashpot at stiffness factor s: √s γ_n (e_n unchanged)."""
    return math.sqrt(s) * gamma_n


def scale_kt(s, kt_ratio, kn):
    """The tangential spring k_t = kt_ratio · s k_n at stiffness factor s."""
    return kt_ratio * s * kn


# -- the linear spring–dashpot (docs/physics.md, contact law) -------------------------------
def damping_ratio(kn, gamma_n, m_eff):
    """ζ = γ_n / (2 sqrt(k_n m_eff))."""
    return gamma_n / (2 * math.sqrt(kn * m_eff))


def contact_time(kn, m_eff, zeta):
    """t_c = π / sqrt(k_n/m_eff (1 − ζ²)) [s] (ζ < 1)."""
    return math.pi / math.sqrt(kn / m_eff * (1 - zeta**2))


def restitution(zeta):
    """e_n = exp(−π ζ / sqrt(1 − ζ²)) of the unclipped law (ζ < 1)."""
    return math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))


def contact_time_restitution(kn, gamma_n, m_eff) -> dict:
    """{m_eff, zeta, t_c, e_n} of a pair; overdamped (ζ ≥ 1): t_c = inf, e_n = 0."""
    zeta = damping_ratio(kn, gamma_n, m_eff)
    if zeta >= 1:
        return {"m_eff": m_eff, "zeta": zeta, "t_c": math.inf, "e_n": 0.0}
    return {"m_eff": m_eff, "zeta": zeta, "t_c": contact_time(kn, m_eff, zeta), "e_n": restitution(zeta)}
