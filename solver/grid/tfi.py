"""Transfinite interpolation (TFI) and one-dimensional point distributions.

TFI builds the algebraic starting grid of the elliptic solve from the boundary of a
block. Blending functions are the (possibly stretched) normalised arc-length parameters
``s`` in [0, 1] of each lattice direction, so the interior lines inherit the boundary
clustering.

Arrays: a 2D section is ``(nj, nk, 3)``, a 3D block ``(ni, nj, nk, 3)``; coordinates in m.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq


def uniform(n: int) -> np.ndarray:
    """``n`` uniformly spaced parameters on [0, 1], shape (n,)."""
    return np.linspace(0.0, 1.0, n)


def tanh_two_sided(n: int, beta: float) -> np.ndarray:
    """Parameters on [0, 1] clustered symmetrically toward both ends.

    s_j = ½ [1 + tanh(β (2j/(n-1) − 1)) / tanh β]; β → 0 gives uniform spacing.

    Parameters
    ----------
    n : number of points (>= 2).
    beta : stretching strength (dimensionless, >= 0).

    Returns
    -------
    s : (n,) float64, s[0] = 0, s[-1] = 1, symmetric about ½.
    """
    t = np.linspace(-1.0, 1.0, n)
    if beta < 1e-8:
        return 0.5 * (t + 1.0)
    s = 0.5 * (1.0 + np.tanh(beta * t) / np.tanh(beta))
    s[0], s[-1] = 0.0, 1.0
    return s


def tanh_one_sided(n: int, beta: float) -> np.ndarray:
    """Parameters on [0, 1] clustered toward s = 0 only (flip with ``1 - s[::-1]``).

    s_j = 1 + tanh(β (j/(n-1) − 1)) / tanh β; β → 0 gives uniform spacing.
    """
    t = np.linspace(0.0, 1.0, n)
    if beta < 1e-8:
        return t
    s = 1.0 + np.tanh(beta * (t - 1.0)) / np.tanh(beta)
    s[0], s[-1] = 0.0, 1.0
    return s


def beta_for_first_cell(n: int, first: float) -> float:
    """Stretching β of :func:`tanh_two_sided` whose first interval is ``first`` (fraction).

    Parameters
    ----------
    n : number of points.
    first : wanted first interval as a fraction of the whole [0, 1]; must not exceed the
        uniform interval 1/(n-1) (clustering only).
    """
    uniform_first = 1.0 / (n - 1)
    if first >= uniform_first * (1.0 - 1e-12):
        return 0.0
    return brentq(lambda b: tanh_two_sided(n, b)[1] - first, 1e-8, 20.0, xtol=1e-14)


def tfi_2d(edges: dict[str, np.ndarray], s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Two-dimensional TFI of a section from its four boundary curves.

    Parameters
    ----------
    edges : ``{"j0": (nk,3), "j1": (nk,3), "k0": (nj,3), "k1": (nj,3)}`` — the curves at
        j = 0, j = nj−1 (functions of k) and k = 0, k = nk−1 (functions of j); corners must
        agree.
    s : (nj,) blending parameter along j, t : (nk,) along k, both from 0 to 1.

    Returns
    -------
    x : (nj, nk, 3) float64; equals the edges on the boundary.
    """
    j0, j1, k0, k1 = edges["j0"], edges["j1"], edges["k0"], edges["k1"]
    S = s[:, None, None]
    T = t[None, :, None]
    x = ((1 - S) * j0[None, :, :] + S * j1[None, :, :]
         + (1 - T) * k0[:, None, :] + T * k1[:, None, :]
         - (1 - S) * (1 - T) * j0[0] - (1 - S) * T * j0[-1]
         - S * (1 - T) * j1[0] - S * T * j1[-1])
    return np.ascontiguousarray(x)


def tfi_3d(x: np.ndarray, s: np.ndarray, t: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Three-dimensional TFI (Boolean sum of three 1D projectors) from six boundary faces.

    Parameters
    ----------
    x : (ni, nj, nk, 3); only the six boundary faces are read.
    s, t, u : blending parameters along i, j, k, each from 0 to 1.

    Returns
    -------
    (ni, nj, nk, 3) float64 equal to ``x`` on the faces; exact for trilinear maps.
    """
    S = s[:, None, None, None]
    T = t[None, :, None, None]
    U = u[None, None, :, None]
    ws = (1 - S, S)
    wt = (1 - T, T)
    wu = (1 - U, U)
    ends = (0, -1)
    p1 = sum(ws[a] * x[ends[a]][None, :, :, :] for a in range(2))
    p2 = sum(wt[b] * x[:, ends[b]][:, None, :, :] for b in range(2))
    p3 = sum(wu[c] * x[:, :, ends[c]][:, :, None, :] for c in range(2))
    p12 = sum(ws[a] * wt[b] * x[ends[a], ends[b]][None, None, :, :]
              for a in range(2) for b in range(2))
    p13 = sum(ws[a] * wu[c] * x[ends[a], :, ends[c]][None, :, None, :]
              for a in range(2) for c in range(2))
    p23 = sum(wt[b] * wu[c] * x[:, ends[b], ends[c]][:, None, None, :]
              for b in range(2) for c in range(2))
    p123 = sum(ws[a] * wt[b] * wu[c] * x[ends[a], ends[b], ends[c]]
               for a in range(2) for b in range(2) for c in range(2))
    out = p1 + p2 + p3 - p12 - p13 - p23 + p123
    return np.ascontiguousarray(out, dtype=np.float64)
