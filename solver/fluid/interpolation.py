"""Local cubic interpolation in computational space (the LCSI of the semi-Lagrangian step).

A field on the unit lattice is interpolated at a point by a tensor product of 1D cubics,
each through the 4 nodes around the point (s, s+1, s+2, s+3 with s = floor(x) - 1). Near
the ends of a direction the 4-node window is shifted inwards (one-sided cubic), so no
ghost values beyond a wall are needed; along the axis the arrays carry halo layers. The
1D weights are the Lagrange basis, so the 1D error is O(h^4) and cubics are reproduced
exactly.

The bound-preserving option (Bermejo & Staniforth 1992, quasi-monotone SL) clips the
cubic value to [min, max] of the 8 nodes of the cell containing the point: no new extrema,
which keeps k and epsilon positive.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def _window(x: float, n: int) -> tuple[int, float]:
    """Start index s of the 4-node window and local coordinate t = x - s."""
    if x < 0.0:
        x = 0.0
    elif x > n - 1.0:
        x = n - 1.0
    s = int(np.floor(x)) - 1
    if s < 0:
        s = 0
    elif s > n - 4:
        s = n - 4
    return s, x - s


@njit(cache=True, inline="always")
def _lagrange4(t: float, w: np.ndarray) -> None:
    """Lagrange weights of nodes 0..3 at coordinate t."""
    w[0] = -(t - 1.0) * (t - 2.0) * (t - 3.0) / 6.0
    w[1] = t * (t - 2.0) * (t - 3.0) / 2.0
    w[2] = -t * (t - 1.0) * (t - 3.0) / 2.0
    w[3] = t * (t - 1.0) * (t - 2.0) / 6.0


@njit(cache=True, inline="always")
def _cell(x: float, n: int) -> int:
    """Lower index of the cell [c, c+1] containing x (clamped)."""
    c = int(np.floor(x))
    if c < 0:
        c = 0
    elif c > n - 2:
        c = n - 2
    return c


@njit(cache=True)
def cubic_at(f: np.ndarray, x0: float, x1: float, x2: float, bounded: bool) -> float:
    """Tensor-product local cubic of ``f`` (n0, n1, n2) at lattice coordinates (x0, x1, x2).

    Coordinates are array indices (floats); points outside are clamped onto the array.
    """
    out = np.empty(1)
    _cubic_into(f[np.newaxis], x0, x1, x2, bounded, np.empty(4), np.empty(4),
                np.empty(4), out)
    return out[0]


@njit(cache=True, inline="always")
def _cubic_into(f, x0, x1, x2, bounded, w0, w1, w2, out):
    """:func:`cubic_at` of each component f[q] (m, n0, n1, n2) into out[q] (m,), with the
    window and the weights (work arrays w0, w1, w2 (4,)) found once for all of them."""
    _, n0, n1, n2 = f.shape
    s0, t0 = _window(x0, n0)
    s1, t1 = _window(x1, n1)
    s2, t2 = _window(x2, n2)
    _lagrange4(t0, w0)
    _lagrange4(t1, w1)
    _lagrange4(t2, w2)
    c0 = _cell(x0, n0)
    c1 = _cell(x1, n1)
    c2 = _cell(x2, n2)
    for q in range(f.shape[0]):
        v = 0.0
        for a in range(4):
            va = 0.0
            for b in range(4):
                vb = 0.0
                for c in range(4):
                    vb += w2[c] * f[q, s0 + a, s1 + b, s2 + c]
                va += w1[b] * vb
            v += w0[a] * va
        if bounded:
            lo = f[q, c0, c1, c2]
            hi = lo
            for a in range(2):
                for b in range(2):
                    for c in range(2):
                        z = f[q, c0 + a, c1 + b, c2 + c]
                        lo = min(lo, z)
                        hi = max(hi, z)
            v = min(max(v, lo), hi)
        out[q] = v


@njit(cache=True)
def linear_at(f: np.ndarray, x0: float, x1: float, x2: float) -> float:
    """Trilinear interpolation of ``f`` (n0, n1, n2) at lattice coordinates (clamped)."""
    n0, n1, n2 = f.shape
    x0 = min(max(x0, 0.0), n0 - 1.0)
    x1 = min(max(x1, 0.0), n1 - 1.0)
    x2 = min(max(x2, 0.0), n2 - 1.0)
    c0 = _cell(x0, n0)
    c1 = _cell(x1, n1)
    c2 = _cell(x2, n2)
    t0 = x0 - c0
    t1 = x1 - c1
    t2 = x2 - c2
    v = 0.0
    for a in range(2):
        wa = t0 if a else 1.0 - t0
        for b in range(2):
            wb = t1 if b else 1.0 - t1
            for c in range(2):
                wc = t2 if c else 1.0 - t2
                v += wa * wb * wc * f[c0 + a, c1 + b, c2 + c]
    return v


@njit(cache=True)
def cubic_field(f: np.ndarray, pts: np.ndarray, i0: int, i1: int, bounded: bool,
                out: np.ndarray) -> None:
    """Interpolate ``f`` (m, NI, nj, nk), m fields on one lattice, at ``pts`` (3, NI, nj,
    nk) for axial rows i0..i1-1.

    ``pts[:, i, j, k]`` are the lattice coordinates (array indices) of the point that
    belongs to node (i, j, k); the result goes to ``out[:, i, j, k]``. The m fields share
    each point's window and weights (the velocity's components; k and epsilon).
    """
    m, _, nj, nk = f.shape
    w0 = np.empty(4)
    w1 = np.empty(4)
    w2 = np.empty(4)
    v = np.empty(m)
    for i in range(i0, i1):
        for j in range(nj):
            for k in range(nk):
                _cubic_into(f, pts[0, i, j, k], pts[1, i, j, k], pts[2, i, j, k], bounded,
                            w0, w1, w2, v)
                for q in range(m):
                    out[q, i, j, k] = v[q]
