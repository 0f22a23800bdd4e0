"""Semi-Lagrangian advection in computational space.

For node p the departure point is xi_d = xi_p - d with the displacement d (lattice units)
solving the implicit midpoint rule

    d = dt * U(xi_p - d / 2, t^{n+1/2}),     U^m = (dxi^m/dx_a) u_a,

by fixed-point iteration (second-order trajectory; Staniforth & Cote 1991). U at
t^{n+1/2} is extrapolated, 3/2 U^n - 1/2 U^{n-1}, when the previous field is given, and is
interpolated trilinearly at the midpoint (second order is enough for the trajectory). The
advected value is the local cubic (``interpolation.cubic_at``) of the old field at xi_d.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .interpolation import cubic_field, linear_at


@njit(cache=True)
def contravariant(u: np.ndarray, xi_x: np.ndarray, out: np.ndarray) -> None:
    """U^m = sum_a dxi^m/dx_a u_a [lattice units / s] for all nodes; u, out (3, NI, nj, nk)."""
    _, ni, nj, nk = u.shape
    for m in range(3):
        for i in range(ni):
            for j in range(nj):
                for k in range(nk):
                    out[m, i, j, k] = (xi_x[m, 0, i, j, k] * u[0, i, j, k]
                                       + xi_x[m, 1, i, j, k] * u[1, i, j, k]
                                       + xi_x[m, 2, i, j, k] * u[2, i, j, k])


@njit(cache=True)
def departure_points(uc: np.ndarray, dt: float, i0: int, i1: int, niter: int,
                     pts: np.ndarray) -> float:
    """Departure points of the nodes of axial rows i0..i1-1.

    Parameters
    ----------
    uc : (3, NI, nj, nk) contravariant velocity at t^{n+1/2} [lattice units / s].
    dt : time step [s].
    niter : fixed-point iterations of the midpoint rule (2-3 suffice for CFL <= 2).
    pts : (3, NI, nj, nk) output lattice coordinates (array indices) of xi_d.

    Returns
    -------
    The largest axial displacement |d^0| (lattice units), to check it against the halo.
    """
    _, ni, nj, nk = uc.shape
    dmax = 0.0
    for i in range(i0, i1):
        for j in range(nj):
            for k in range(nk):
                d0 = dt * uc[0, i, j, k]
                d1 = dt * uc[1, i, j, k]
                d2 = dt * uc[2, i, j, k]
                for _ in range(niter):
                    m0 = i - 0.5 * d0
                    m1 = j - 0.5 * d1
                    m2 = k - 0.5 * d2
                    d0 = dt * linear_at(uc[0], m0, m1, m2)
                    d1 = dt * linear_at(uc[1], m0, m1, m2)
                    d2 = dt * linear_at(uc[2], m0, m1, m2)
                pts[0, i, j, k] = i - d0
                pts[1, i, j, k] = j - d1
                pts[2, i, j, k] = k - d2
                dmax = max(dmax, abs(d0))
    return dmax


def advect(field: np.ndarray, pts: np.ndarray, i0: int, i1: int, bounded: bool = False,
           out: np.ndarray | None = None) -> np.ndarray:
    """Semi-Lagrangian update of a scalar (NI, nj, nk) or of m fields (m, NI, nj, nk): a
    vector's components, or scalars advected alike (one point's weights serve them all).

    Rows outside i0..i1-1 of ``out`` are left as they were (halo rows are refilled by the
    caller's halo exchange).
    """
    if out is None:
        out = field.copy()
    if field.ndim == 3:
        cubic_field(field[None], pts, i0, i1, bounded, out[None])
    else:
        cubic_field(field, pts, i0, i1, bounded, out)
    return out
