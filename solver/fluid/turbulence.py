"""Standard k-epsilon model (Launder & Spalding 1974): constants, production, sources.

    Dk/Dt = (1/Phi) div(Phi (nu + nu_t/sigma_k) grad k) + P_k - eps
    Deps/Dt = (1/Phi) div(Phi (nu + nu_t/sigma_e) grad eps) + (eps/k)(C1 P_k - C2 eps)
    nu_t = C_mu k^2 / eps,   P_k = nu_t 2 S_ij S_ij.

Transport (semi-Lagrangian with the bound-preserving cubic, explicit diffusion) is done by
the solver; this module owns the point-wise parts. Sources are integrated with the sinks
linearized implicitly (Patankar), so k and eps stay positive for any time step:

    k^{n+1} = (k* + dt P_k) / (1 + dt (eps^n / k^n + D)),
    eps^{n+1} = (eps* + dt C1 P_k eps^n / k^n) / (1 + dt (C2 eps^n / k^n + D)),

D the grains' drag on the fluctuations where the coupling supplies it (zero otherwise).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True)
class KEpsilonConstants:
    """Model constants (standard values, docs/model.md §2) and floors."""

    c_mu: float = 0.09
    c1: float = 1.44
    c2: float = 1.92
    sigma_k: float = 1.0
    sigma_e: float = 1.3
    kappa: float = 0.41
    e_wall: float = 9.8
    k_min: float = 1e-12
    eps_min: float = 1e-14
    nut_max_ratio: float = 1e5


@njit(cache=True)
def strain_rate_sq(du: np.ndarray, xi_x: np.ndarray, i0: int, i1: int, out: np.ndarray) -> None:
    """2 S_ij S_ij [1/s^2] at nodes of rows i0..i1-1 from ``du[a, n]`` = du_a/dxi^n."""
    _, _, _, nj, nk = du.shape
    g = np.empty((3, 3))
    for i in range(i0, i1):
        for j in range(nj):
            for k in range(nk):
                for a in range(3):
                    for b in range(3):
                        s = 0.0
                        for n in range(3):
                            s += du[a, n, i, j, k] * xi_x[n, b, i, j, k]
                        g[a, b] = s
                tot = 0.0
                for a in range(3):
                    for b in range(3):
                        sab = g[a, b] + g[b, a]
                        tot += 0.5 * sab * sab
                out[i, j, k] = tot


@njit(cache=True)
def eddy_viscosity(k: np.ndarray, eps: np.ndarray, c_mu: float, nut_cap: float,
                   out: np.ndarray) -> None:
    """nu_t = C_mu k^2 / eps [m^2/s], capped at ``nut_cap``."""
    kf = k.reshape(k.size)
    ef = eps.reshape(eps.size)
    of = out.reshape(out.size)
    for n in range(kf.size):
        v = c_mu * kf[n] * kf[n] / ef[n]
        of[n] = min(v, nut_cap)


@njit(cache=True)
def source_update(k: np.ndarray, eps: np.ndarray, k_old: np.ndarray, eps_old: np.ndarray,
                  prod: np.ndarray, dt: float, c1: float, c2: float, k_min: float,
                  eps_min: float) -> None:
    """Implicit-sink source step in place on ``k``, ``eps`` (all arrays same shape)."""
    kf = k.reshape(k.size)
    ef = eps.reshape(eps.size)
    ko = k_old.reshape(k_old.size)
    eo = eps_old.reshape(eps_old.size)
    pf = prod.reshape(prod.size)
    for n in range(kf.size):
        rate = eo[n] / ko[n]
        kn = (kf[n] + dt * pf[n]) / (1.0 + dt * rate)
        en = (ef[n] + dt * c1 * pf[n] * rate) / (1.0 + dt * c2 * rate)
        kf[n] = max(kn, k_min)
        ef[n] = max(en, eps_min)


@njit(cache=True)
def limit_length_scale(k: np.ndarray, eps: np.ndarray, max_length: np.ndarray, c_mu: float
                       ) -> None:
    """Raise ``eps`` in place so that the turbulence length scale C_μ^¾ k^{3/2} / ε
    nowhere exceeds ``max_length`` (m; all arrays of one shape, inf: no limit): the eddies
    of a node cannot be larger than the space it leaves them (the pores of a bed). The
    wall function sets ε from the wall distance in the same way."""
    kf = k.reshape(k.size)
    ef = eps.reshape(eps.size)
    lf = max_length.reshape(max_length.size)
    c = c_mu**0.75
    for n in range(kf.size):
        if lf[n] < np.inf:
            ef[n] = max(ef[n], c * kf[n] ** 1.5 / lf[n])


@njit(cache=True)
def source_update_damped(k: np.ndarray, eps: np.ndarray, k_old: np.ndarray,
                         eps_old: np.ndarray, prod: np.ndarray, dt: float, c1: float,
                         c2: float, k_min: float, eps_min: float,
                         damping: np.ndarray) -> None:
    """:func:`source_update` with a further sink rate D (1/s) of both, ``damping``: the
    grains' drag on the fluctuations; k and ε lose D k and D ε per unit time. A kernel of
    its own so that the undamped step keeps its exact arithmetic (``dt c2 rate`` rounds
    otherwise than ``dt (c2 rate + 0)``)."""
    kf = k.reshape(k.size)
    ef = eps.reshape(eps.size)
    ko = k_old.reshape(k_old.size)
    eo = eps_old.reshape(eps_old.size)
    pf = prod.reshape(prod.size)
    df = damping.reshape(damping.size)
    for n in range(kf.size):
        rate = eo[n] / ko[n]
        kn = (kf[n] + dt * pf[n]) / (1.0 + dt * (rate + df[n]))
        en = (ef[n] + dt * c1 * pf[n] * rate) / (1.0 + dt * (c2 * rate + df[n]))
        kf[n] = max(kn, k_min)
        ef[n] = max(en, eps_min)
