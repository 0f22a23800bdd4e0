"""Published sediment-transport laws, the expected values of the bed-physics checks (issue 21).

Pure functions of the flow and the grains (SI units), each named after its source, with
the coefficients as published. They give what the literature expects of the reference case
(docs/bed-quantities.md): the wave friction factor and the peak bed shear stress of the
oscillating flow, the threshold of motion, the bedload flux as a function of the Shields
number, and the Sleath criterion for plug flow. The model's own bed quantities are measured
by :mod:`solver.diagnostics.bed`.

Sources (in the order of the functions):

- Swart, D.H. (1974). Offshore sediment transport and equilibrium beach profiles. Delft
  Hydraulics Laboratory, Publication 131 (a report, not a journal paper): the explicit
  wave friction factor f_w = exp(5.213 (k_s/A)^0.194 − 5.977), f_w = 0.3 for A/k_s ≤ 1.57.
- Jonsson, I.G. (1966). Wave boundary layers and friction factors. Proceedings of the
  10th International Conference on Coastal Engineering, Tokyo, ASCE, 127–148: the
  implicit law 1/(4√f_w) + log10(1/(4√f_w)) = −0.08 + log10(A/k_s), with the same cap.
- Nielsen, P. (1992). Coastal Bottom Boundary Layers and Sediment Transport. World
  Scientific, Advanced Series on Ocean Engineering 4: f_w = exp(5.5 (A/k_s)^−0.2 − 6.3),
  fitted to rough-bed measurements (his recommended k_s of a flat bed: 2.5 d); and the
  grain-roughness Shields number θ_2.5 (f_w at k_s = 2.5 d) above about 1 of sheet flow,
  where the ripples are washed out and the bed's top moves as a layer
  (:func:`sheet_flow_velocity`).
- Soulsby, R.L. (1997). Dynamics of Marine Sands. Thomas Telford, eq. 62a: f_w = 1.39
  (A/z0)^−0.52 with z0 = k_s/30, a fit to the same body of data.
- Soulsby, R.L. & Whitehouse, R.J.S. (1997). Threshold of sediment motion in coastal
  environments. Proceedings of Pacific Coasts and Ports '97, Christchurch, vol. 1,
  149–154 (also Soulsby 1997, Dynamics of Marine Sands, Thomas Telford, eq. 77):
  θ_c = 0.30/(1 + 1.2 D*) + 0.055 (1 − exp(−0.020 D*)), D* = d ((s − 1) g/ν²)^(1/3).
- Meyer-Peter, E. & Müller, R. (1948). Formulas for bed-load transport. Proceedings of
  the 2nd Meeting of the IAHR, Stockholm, 39–64: q* = 8 (θ − 0.047)^1.5.
- Wong, M. & Parker, G. (2006). Reanalysis and correction of bed-load relation of
  Meyer-Peter and Müller using their own database. Journal of Hydraulic Engineering
  132(11), 1159–1168: q* = 3.97 (θ − 0.0495)^1.5.
- Sleath, J.F.A. (1999). Conditions for plug formation in oscillatory flow. Continental
  Shelf Research 19(13), 1643–1664: S = ρf U0 ω/((ρs − ρf) g) has a lower bound for plug
  formation, quoted as about 0.3 (see :func:`sleath_plug_threshold` for what was and was
  not checked).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import brentq

#: A/k_s at and below which both friction laws are capped at f_w = 0.3 (Swart 1974;
#: Jonsson's implicit law itself gives 0.300 there, so the cap joins it continuously).
FRICTION_CAP_BELOW = 1.57
#: The cap.
FRICTION_CAP = 0.3

#: Soulsby–Whitehouse (1997) coefficients: θ_c = A/(1 + B D*) + C (1 − exp(−E D*)).
SOULSBY_WHITEHOUSE = (0.30, 1.2, 0.055, 0.020)
#: Meyer-Peter & Müller (1948): q* = 8 (θ − 0.047)^1.5.
MEYER_PETER_MULLER = (8.0, 0.047, 1.5)
#: Wong & Parker (2006), their corrected MPM relation: q* = 3.97 (θ − 0.0495)^1.5.
WONG_PARKER = (3.97, 0.0495, 1.5)

#: The critical Sleath number for plug formation as usually quoted from Sleath (1999).
SLEATH_PLUG = 0.3
#: Nielsen's (1992) grain-roughness Shields number θ_2.5 above which the bed is in sheet
#: flow (ripples washed out); the reference case's drive amplitude is set by it.
NIELSEN_SHEET_FLOW = 1.0


# ----------------------------------------------------------------- oscillatory flow
def orbital_amplitude(u0: ArrayLike, period: float) -> np.ndarray:
    """Excursion amplitude A = U0 T / (2π) (m) of a flow U0 sin(2πt/T).

    Parameters
    ----------
    u0 : m/s
        Velocity amplitude.
    period : float, s
        T.

    Returns
    -------
    float64 array of ``u0``'s shape, m
    """
    return np.asarray(u0, dtype=np.float64) * period / (2.0 * math.pi)


def swart_friction_factor(amplitude: ArrayLike, roughness: ArrayLike) -> np.ndarray:
    """Wave friction factor of a rough bed after Swart (1974).

    f_w = exp(5.213 (k_s/A)^0.194 − 5.977) for A/k_s > 1.57, f_w = 0.3 at and below: the
    explicit fit to Jonsson's (1966) implicit law (:func:`jonsson_friction_factor`).

    Parameters
    ----------
    amplitude : m
        Orbital excursion amplitude A (:func:`orbital_amplitude`).
    roughness : m
        Nikuradse roughness k_s (≈ 2.5 d for a flat bed of grains of diameter d).

    Returns
    -------
    float64 array of the broadcast shape, dimensionless
    """
    r = np.asarray(amplitude, dtype=np.float64) / np.asarray(roughness, dtype=np.float64)
    fw = np.exp(5.213 * r**-0.194 - 5.977)
    return np.where(r > FRICTION_CAP_BELOW, fw, FRICTION_CAP)


def nielsen_friction_factor(amplitude: ArrayLike, roughness: ArrayLike) -> np.ndarray:
    """Wave friction factor of a rough bed after Nielsen (1992).

    f_w = exp(5.5 (A/k_s)^−0.2 − 6.3), capped at 0.3 (the cap of Swart and Jonsson; the
    law itself reaches 0.3 at A/k_s = 1.46).

    Parameters
    ----------
    amplitude : m
        Orbital excursion amplitude A.
    roughness : m
        Nikuradse roughness k_s.

    Returns
    -------
    float64 array of the broadcast shape, dimensionless
    """
    r = np.asarray(amplitude, dtype=np.float64) / np.asarray(roughness, dtype=np.float64)
    return np.minimum(np.exp(5.5 * r**-0.2 - 6.3), FRICTION_CAP)


def nielsen_grain_shields(u0: ArrayLike, period: float, diameter: float, s: float,
                          g: float) -> np.ndarray:
    """Nielsen's (1992) grain-roughness Shields number θ_2.5 of an oscillating flow.

    θ_2.5 = ½ f_2.5 U0² / ((s − 1) g d) with f_2.5 Nielsen's friction factor at
    k_s = 2.5 d (:func:`nielsen_friction_factor`) and A = U0 T/(2π).

    Parameters
    ----------
    u0 : m/s
        Velocity amplitude.
    period : float, s
    diameter : float, m
    s : float
        Specific gravity ρs/ρf.
    g : float, m/s²

    Returns
    -------
    float64 array of ``u0``'s shape, dimensionless
    """
    u0 = np.asarray(u0, dtype=np.float64)
    f = nielsen_friction_factor(orbital_amplitude(u0, period), 2.5 * diameter)
    return 0.5 * f * u0**2 / ((s - 1.0) * g * diameter)


def sheet_flow_velocity(period: float, diameter: float, s: float, g: float,
                        theta: float = NIELSEN_SHEET_FLOW) -> float:
    """The velocity amplitude U0 (m/s) at which :func:`nielsen_grain_shields` reaches
    ``theta`` (by default Nielsen's sheet-flow onset, θ_2.5 = 1) for grains of ``diameter``
    (m); θ_2.5 rises monotonically with U0, so the root is unique."""
    return float(brentq(
        lambda u: float(nielsen_grain_shields(u, period, diameter, s, g)) - theta,
        1e-4, 100.0, xtol=1e-10))


def soulsby_friction_factor(amplitude: ArrayLike, roughness: ArrayLike) -> np.ndarray:
    """Wave friction factor of a rough bed after Soulsby (1997, eq. 62a).

    f_w = 1.39 (A/z0)^−0.52, z0 = k_s/30 the bed's roughness length, capped at 0.3 like
    the others (reached at A/k_s = 0.64: never in a case here).

    Parameters
    ----------
    amplitude : m
        Orbital excursion amplitude A.
    roughness : m
        Nikuradse roughness k_s.

    Returns
    -------
    float64 array of the broadcast shape, dimensionless
    """
    r = np.asarray(amplitude, dtype=np.float64) / np.asarray(roughness, dtype=np.float64)
    return np.minimum(1.39 * (30.0 * r) ** -0.52, FRICTION_CAP)


def _jonsson_one(r: float) -> float:
    if r <= FRICTION_CAP_BELOW:
        return FRICTION_CAP
    rhs = -0.08 + math.log10(r)
    # y + log10 y is increasing in y > 0; y = 1/(4 √f_w)
    y = brentq(lambda y: y + math.log10(y) - rhs, 1e-3, rhs + 10.0, xtol=1e-15, rtol=1e-15)
    return 1.0 / (16.0 * y * y)


def jonsson_friction_factor(amplitude: ArrayLike, roughness: ArrayLike) -> np.ndarray:
    """Wave friction factor of a rough turbulent bed after Jonsson (1966), solved exactly.

    1/(4√f_w) + log10(1/(4√f_w)) = −0.08 + log10(A/k_s), solved for f_w by bracketing
    (Brent's method, to round-off); f_w = 0.3 for A/k_s ≤ 1.57 (where the law gives 0.300).

    Parameters
    ----------
    amplitude : m
        Orbital excursion amplitude A.
    roughness : m
        Nikuradse roughness k_s.

    Returns
    -------
    float64 array of the broadcast shape, dimensionless
    """
    r = np.asarray(amplitude, dtype=np.float64) / np.asarray(roughness, dtype=np.float64)
    return np.vectorize(_jonsson_one, otypes=[np.float64])(r)


def wave_shear_stress(u0: ArrayLike, friction_factor: ArrayLike, rho_f: float) -> np.ndarray:
    """Peak bed shear stress of an oscillatory flow, τ = ½ ρf f_w U0² (Pa).

    Parameters
    ----------
    u0 : m/s
        Velocity amplitude.
    friction_factor : dimensionless
        f_w (:func:`swart_friction_factor`, :func:`jonsson_friction_factor`).
    rho_f : float, kg/m³

    Returns
    -------
    float64 array of the broadcast shape, Pa
    """
    return (0.5 * rho_f * np.asarray(friction_factor, dtype=np.float64)
            * np.asarray(u0, dtype=np.float64) ** 2)


# --------------------------------------------------------------------- threshold
def dimensionless_grain_size(diameter: ArrayLike, s: float, nu: float,
                             g: float) -> np.ndarray:
    """D* = d ((s − 1) g / ν²)^(1/3).

    Parameters
    ----------
    diameter : m
    s : float
        Specific gravity ρs / ρf.
    nu : float, m²/s
        Kinematic viscosity of the liquid.
    g : float, m/s²

    Returns
    -------
    float64 array of ``diameter``'s shape, dimensionless
    """
    return np.asarray(diameter, dtype=np.float64) * ((s - 1.0) * g / nu**2) ** (1.0 / 3.0)


def soulsby_whitehouse_critical_shields(d_star: ArrayLike) -> np.ndarray:
    """Critical Shields number after Soulsby & Whitehouse (1997).

    θ_c = 0.30/(1 + 1.2 D*) + 0.055 (1 − exp(−0.020 D*)).

    Parameters
    ----------
    d_star : dimensionless
        D* (:func:`dimensionless_grain_size`).

    Returns
    -------
    float64 array of ``d_star``'s shape, dimensionless
    """
    a, b, c, e = SOULSBY_WHITEHOUSE
    ds = np.asarray(d_star, dtype=np.float64)
    return a / (1.0 + b * ds) + c * (1.0 - np.exp(-e * ds))


# ---------------------------------------------------------------------- transport
def _excess_power(theta: ArrayLike, coeffs: tuple[float, float, float]) -> np.ndarray:
    k, theta_c, p = coeffs
    excess = np.maximum(np.asarray(theta, dtype=np.float64) - theta_c, 0.0)
    return k * excess**p


def meyer_peter_muller_flux(theta: ArrayLike) -> np.ndarray:
    """Dimensionless bedload flux after Meyer-Peter & Müller (1948): q* = 8 (θ − 0.047)^1.5.

    Zero at and below θ = 0.047. q* = q / √((s − 1) g d³) (docs/bed-quantities.md).

    Parameters
    ----------
    theta : dimensionless
        Shields number.

    Returns
    -------
    float64 array of ``theta``'s shape, dimensionless
    """
    return _excess_power(theta, MEYER_PETER_MULLER)


def wong_parker_flux(theta: ArrayLike) -> np.ndarray:
    """Dimensionless bedload flux after Wong & Parker (2006): q* = 3.97 (θ − 0.0495)^1.5.

    Their refit of Meyer-Peter & Müller's own plane-bed data, dropping MPM's form-drag
    correction; at a given θ it gives about half MPM's flux.
    Zero at and below θ = 0.0495.

    Parameters
    ----------
    theta : dimensionless
        Shields number.

    Returns
    -------
    float64 array of ``theta``'s shape, dimensionless
    """
    return _excess_power(theta, WONG_PARKER)


# ------------------------------------------------------------------------ plug flow
def sleath_plug_threshold(porosity: float, friction_angle: float) -> float:
    """Sleath number at which a bed can fail as a block: S_c = (1 − n) tan φ.

    A layer of bed of porosity n and internal friction angle φ is pushed along by the
    oscillating pressure gradient with ρf U0 ω per unit volume and held by friction on its
    base, (1 − n)(ρs − ρf) g tan φ per unit volume; it can slide once the first exceeds the
    second, S = ρf U0 ω/((ρs − ρf) g) ≥ (1 − n) tan φ. This is the rigid-block balance of
    Madsen's (1974) "momentary bed failure" and gives the order of the lower bound that
    Sleath (1999, Continental Shelf Research 19) derives for plug formation: 0.30 for
    n = 0.4 and tan φ = 0.5 (φ = 26.6°), 0.37 at φ = 32°, against the ≈ 0.3
    (:data:`SLEATH_PLUG`) usually quoted from Sleath. Checked against his abstract (the
    parameter, the existence of the bound, and that above it compaction decides, plugs
    forming in his acrylic beds for W0/(ω δs) below about 0.12); his expression for the
    bound itself was not available here, so this estimate is ours.

    Parameters
    ----------
    porosity : float
        n, 0 ≤ n < 1.
    friction_angle : float, rad
        φ.

    Returns
    -------
    float, dimensionless
    """
    if not 0.0 <= porosity < 1.0:
        raise ValueError(f"porosity must lie in [0, 1), got {porosity}")
    return (1.0 - porosity) * math.tan(friction_angle)


def plug_flow_possible(sleath: ArrayLike, threshold: float = SLEATH_PLUG) -> np.ndarray:
    """Sleath's necessary condition for plug formation: S above the lower bound.

    Above it, whether plugs form depends on the bed's compaction (Sleath 1999); below it
    they do not.

    Parameters
    ----------
    sleath : dimensionless
        S (:func:`solver.diagnostics.bed.sleath_number`).
    threshold : float
        The bound, :data:`SLEATH_PLUG` or :func:`sleath_plug_threshold`.

    Returns
    -------
    bool array of ``sleath``'s shape
    """
    return np.asarray(sleath, dtype=np.float64) >= threshold
