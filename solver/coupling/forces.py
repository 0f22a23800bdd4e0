"""Fluid forces on a sphere in the volume-averaged liquid (docs/model.md §4), per particle.

Scalar-in, scalar-out numba functions (inlined into the callers' particle loops) and one
kernel over particle arrays. Symbols: liquid fraction Φ at the particle centre, diameter d
(m), liquid density ρf (kg/m³) and dynamic viscosity μ (Pa s), slip velocity
u_r = u_f − v (m/s), liquid vorticity ω_f = ∇×u_f (1/s), particle spin ω (1/s).

- Drag (Gidaspow): F = V_p β/(1 − Φ) u_r, with β from Ergun for Φ < 0.8,
  β = 150 (1−Φ)² μ/(Φ d²) + 1.75 (1−Φ) ρf |u_r|/d, and from Wen–Yu above,
  β = 0.75 C_D Φ(1−Φ) ρf |u_r| Φ^−2.65 / d, C_D = 24/Re (1 + 0.15 Re^0.687) for Re < 1000,
  else 0.44, Re = Φ ρf |u_r| d/μ. For Φ → 1 this is the single sphere's standard drag.
- Shear (Saffman) lift: 1.615 d² √(μ ρf/|ω_f|) (u_r × ω_f).
- Rotation (Magnus) lift: (π/8) d³ ρf (Ω × u_r), Ω = ½ω_f − ω.
- Torque: −π μ d³ (ω − ½ω_f) (Stokes' rotational drag 8πμa³ on the relative spin).
- Added mass: C_A ρf V_p (Du_f/Dt − dv/dt), treated implicitly: the particle's effective
  mass is m + C_A ρf V_p, and C_A ρf V_p Du_f/Dt is the explicit part.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Liquid fraction below which Gidaspow's drag switches from Wen–Yu to Ergun.
ERGUN_BELOW = 0.8
#: Added-mass coefficient of a sphere.
ADDED_MASS = 0.5


@njit(cache=True, inline="always")
def drag_coefficient(re: float) -> float:
    """Schiller–Naumann C_D of a sphere at particle Reynolds number ``re`` (> 0)."""
    if re >= 1000.0:
        return 0.44
    return 24.0 / re * (1.0 + 0.15 * re**0.687)


@njit(cache=True, inline="always")
def gidaspow_beta(liquid_fraction: float, d: float, rho_f: float, mu: float,
                  slip: float) -> float:
    """Interphase momentum coefficient β (kg/(m³ s)) of Gidaspow's drag.

    ``slip`` = |u_r| (m/s). Continuous in ``slip``; it jumps at Φ = 0.8 as the published
    law does.
    """
    c = 1.0 - liquid_fraction
    if liquid_fraction < ERGUN_BELOW:
        return 150.0 * c * c * mu / (liquid_fraction * d * d) + 1.75 * c * rho_f * slip / d
    re = liquid_fraction * rho_f * slip * d / mu
    if re <= 0.0:
        # |u_r| -> 0: C_D |u_r| -> 24 μ / (Φ ρf d), the Stokes limit
        return 18.0 * c * mu * liquid_fraction**-2.65 / (d * d)
    return (0.75 * drag_coefficient(re) * liquid_fraction * c * rho_f * slip
            * liquid_fraction**-2.65 / d)


@njit(cache=True, inline="always")
def drag_factor(liquid_fraction: float, d: float, rho_f: float, mu: float,
                slip: float) -> float:
    """V_p β / (1 − Φ) (kg/s): the drag force is this times u_r.

    At Φ = 1 the limit of β/(1 − Φ) is taken (a single sphere in unbounded liquid).
    """
    vp = math.pi / 6.0 * d**3
    if liquid_fraction >= ERGUN_BELOW:
        # β / (1 - Φ) of Wen–Yu has no 1/(1 - Φ) singularity: divide it out analytically
        re = liquid_fraction * rho_f * slip * d / mu
        if re <= 0.0:
            return vp * 18.0 * mu * liquid_fraction**-2.65 / (d * d)
        return (vp * 0.75 * drag_coefficient(re) * liquid_fraction * rho_f * slip
                * liquid_fraction**-2.65 / d)
    return vp * gidaspow_beta(liquid_fraction, d, rho_f, mu, slip) / (1.0 - liquid_fraction)


@njit(cache=True)
def fluid_forces(slip: np.ndarray, vorticity: np.ndarray, spin: np.ndarray,
                 liquid_fraction: np.ndarray, diameter: np.ndarray, rho_f: float, mu: float,
                 force: np.ndarray, torque: np.ndarray, drag: bool = True,
                 saffman: bool = True, magnus: bool = True, viscous_torque: bool = True
                 ) -> None:
    """Drag, Saffman and Magnus lift and the viscous torque on every particle.

    Parameters
    ----------
    slip, vorticity, spin : (n, 3) u_r (m/s), ω_f (1/s), ω (1/s) at the particle centres.
    liquid_fraction, diameter : (n,) Φ and d (m).
    rho_f, mu : liquid density (kg/m³) and dynamic viscosity (Pa s).
    force, torque : (n, 3) out, N and N m.
    drag, saffman, magnus, viscous_torque : which terms are on.
    """
    for i in range(slip.shape[0]):
        d = diameter[i]
        ux, uy, uz = slip[i, 0], slip[i, 1], slip[i, 2]
        wx, wy, wz = vorticity[i, 0], vorticity[i, 1], vorticity[i, 2]
        fx, fy, fz = 0.0, 0.0, 0.0
        if drag:
            s = math.sqrt(ux * ux + uy * uy + uz * uz)
            k = drag_factor(liquid_fraction[i], d, rho_f, mu, s)
            fx, fy, fz = k * ux, k * uy, k * uz
        wabs = math.sqrt(wx * wx + wy * wy + wz * wz)
        if saffman and wabs > 0.0:     # 1.615 d² √(μ ρf / |ω_f|) u_r × ω_f
            c = 1.615 * d * d * math.sqrt(mu * rho_f / wabs)
            fx += c * (uy * wz - uz * wy)
            fy += c * (uz * wx - ux * wz)
            fz += c * (ux * wy - uy * wx)
        # Magnus: (π/8) d³ ρf Ω × u_r, Ω = ω_f / 2 - ω
        ox, oy, oz = 0.5 * wx - spin[i, 0], 0.5 * wy - spin[i, 1], 0.5 * wz - spin[i, 2]
        if magnus:
            c = math.pi / 8.0 * d**3 * rho_f
            fx += c * (oy * uz - oz * uy)
            fy += c * (oz * ux - ox * uz)
            fz += c * (ox * uy - oy * ux)
        force[i, 0], force[i, 1], force[i, 2] = fx, fy, fz
        c = math.pi * mu * d**3 if viscous_torque else 0.0   # -π μ d³ (ω - ω_f/2) = π μ d³ Ω
        torque[i, 0], torque[i, 1], torque[i, 2] = c * ox, c * oy, c * oz


@njit(cache=True)
def drag_coefficients(slip: np.ndarray, liquid_fraction: np.ndarray, diameter: np.ndarray,
                      rho_f: float, mu: float, out: np.ndarray) -> None:
    """Every particle's drag coefficient c = |F_drag| / |u_r| (kg/s), ``out`` (n,): the
    :func:`drag_factor` of its slip ``slip`` (n, 3) m/s, Φ and d (n,) as
    :func:`fluid_forces` takes them."""
    for i in range(slip.shape[0]):
        s = math.sqrt(slip[i, 0] ** 2 + slip[i, 1] ** 2 + slip[i, 2] ** 2)
        out[i] = drag_factor(liquid_fraction[i], diameter[i], rho_f, mu, s)


@njit(cache=True)
def fluctuation_damping_rate(liquid_fraction: np.ndarray, speed: np.ndarray, d: float,
                             rho_f: float, mu: float, out: np.ndarray) -> None:
    """The rate D = 2 β / (ρf Φ) (1/s) at which grains at rest drain the liquid's turbulent
    fluctuations, per node (flat arrays of one shape; ``speed`` |u| m/s as the slip).

    The drag per unit liquid mass on a fluctuation u' is β u' / (ρf Φ); its work on the
    fluctuations is −2 k β / (ρf Φ) when the grains do not follow them (the standard
    two-fluid drag term of the k equation for heavy grains), and ε is drained at the same
    rate. β is Gidaspow's at the node's Φ, zero in clear liquid (Φ = 1).
    """
    phi = liquid_fraction.reshape(liquid_fraction.size)
    u = speed.reshape(speed.size)
    o = out.reshape(out.size)
    for n in range(phi.size):
        if phi[n] >= 1.0:
            o[n] = 0.0
        else:
            o[n] = 2.0 * gidaspow_beta(phi[n], d, rho_f, mu, u[n]) / (rho_f * phi[n])


#: The pore's hydraulic diameter d_h = PORE_HYDRAULIC Φ/(1 − Φ) d (Kozeny's, 4 × the pore
#: volume over the grains' surface: 4 Φ / (6 (1 − Φ) / d)).
PORE_HYDRAULIC = 2.0 / 3.0


@njit(cache=True)
def pore_length_scale(liquid_fraction: np.ndarray, d: float, kappa: float, out: np.ndarray
                      ) -> None:
    """The largest turbulence length scale (m) the pores between grains of diameter ``d``
    (m) admit, per node of ``liquid_fraction`` (flat arrays of one shape): κ d_h / 2 with
    d_h = (2/3) d Φ/(1 − Φ) the pores' hydraulic diameter, as a wall-bounded flow's
    length scale is κ times the distance to the wall and no point of a pore lies farther
    than about d_h / 2 from a grain. inf in clear liquid (Φ = 1). For 3 mm grains it is
    0.27 mm in a random packing (Φ ≈ 0.4), 0.96 mm at Φ = 0.7 and 3.7 mm at Φ = 0.9, while
    a log layer's κ z is 1.2 mm one grain diameter above the bed: it acts inside the bed.
    """
    phi = liquid_fraction.reshape(liquid_fraction.size)
    o = out.reshape(out.size)
    for n in range(phi.size):
        if phi[n] >= 1.0:
            o[n] = np.inf
        else:
            o[n] = 0.5 * kappa * PORE_HYDRAULIC * d * phi[n] / (1.0 - phi[n])
