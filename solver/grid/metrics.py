"""Grid metrics at nodes and the GCL-consistent discrete divergence.

All derivatives are the same 1D operator D_m along lattice direction m: second-order
central differences in the interior, first-order one-sided differences at the two ends of
each line (unit computational spacing). Because the D_m act on different indices they
commute exactly, D_m D_n = D_n D_m, and that is all the geometric conservation law needs.

Why first order at the ends: at the four corner-derived wall lines of the square-to-disk
section the two wall directions meet at 180° (a smooth wall), so the exact Jacobian there
is zero and a second-order one-sided closure, which extrapolates to the tangent, returns
J ≈ 0 of either sign. The first-order closure uses the chords to the neighbouring nodes,
whose triple product is the (positive) corner-cell volume, so J > 0 at every node.

Fields of :class:`BlockMetrics` (shapes for a node lattice (ni, nj, nk)):

``jacobian`` (ni, nj, nk)
    J = det(∂x/∂ξ) = a₁·(a₂×a₃), m³ per unit computational volume.
``dx_dxi`` (ni, nj, nk, 3, 3)
    covariant base vectors, [..., a, m] = ∂x_a/∂ξ^m = D_m x_a.
``dxi_dx`` (ni, nj, nk, 3, 3)
    contravariant base vectors, [..., m, a] = ∂ξ^m/∂x_a, the pointwise inverse of dx_dxi.
``g_contra`` (ni, nj, nk, 3, 3)
    g^{mn} = Σ_a ∂ξ^m/∂x_a ∂ξ^n/∂x_a.
``j_dxi_dx`` (ni, nj, nk, 3, 3)
    [..., m, a] = J ∂ξ^m/∂x_a in the symmetric conservative (Thomas–Lombard/Vinokur)
    form: with (a, b, c) and (m, n, p) cyclic,
    J ∂ξ^m/∂x_a = ½ [D_p(x_c D_n x_b − x_b D_n x_c) − D_n(x_c D_p x_b − x_b D_p x_c)].
    Analytically equal to J·dxi_dx; discretely they differ at truncation level, and only
    this one satisfies Σ_m D_m(J ∂ξ^m/∂x_a) = 0 exactly. Use it for fluxes.

Discrete divergence (:func:`divergence`), the operator the fluid solver uses:

    (∇·u)_node = (1/J) Σ_m D_m( Σ_a J ∂ξ^m/∂x_a u_a ),

zero to round-off for uniform u on any grid, by construction.

Periodic and multi-block grids: compute metrics on the node array *with* axial halo
planes (``PeriodicGrid.extended(w)`` or ``Block`` halos); with w >= 2 the values on the
owned planes equal those of the periodic/global grid, and ``halo`` records w so that
``metrics.owned`` selects them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True)
class BlockMetrics:
    """Node metrics of one structured block (see module docstring for the definitions).

    Attributes
    ----------
    jacobian : (ni, nj, nk) m³.
    dx_dxi : (ni, nj, nk, 3, 3) m, [..., a, m] = ∂x_a/∂ξ^m.
    dxi_dx : (ni, nj, nk, 3, 3) 1/m, [..., m, a] = ∂ξ^m/∂x_a.
    g_contra : (ni, nj, nk, 3, 3) 1/m², g^{mn}.
    j_dxi_dx : (ni, nj, nk, 3, 3) m², conservative J ∂ξ^m/∂x_a, [..., m, a].
    halo : number of axial halo planes at each end of the arrays.
    """

    jacobian: np.ndarray
    dx_dxi: np.ndarray
    dxi_dx: np.ndarray
    g_contra: np.ndarray
    j_dxi_dx: np.ndarray
    halo: int = 0

    @property
    def owned(self) -> slice:
        """Axial slice of the owned (non-halo) planes."""
        n = self.jacobian.shape[0]
        return slice(self.halo, n - self.halo)


@njit(cache=True)
def metric_derivative(f: np.ndarray, axis: int, out: np.ndarray) -> None:
    """D_axis of f (ni, nj, nk, c) into out: central inside, first-order one-sided at ends.

    This is the operator of every metric and of :func:`divergence_kernel`."""
    n0, n1, n2, nc = f.shape
    n = f.shape[axis]
    di = 1 if axis == 0 else 0
    dj = 1 if axis == 1 else 0
    dk = 1 if axis == 2 else 0
    for i in range(n0):
        for j in range(n1):
            for k in range(n2):
                t = i if axis == 0 else (j if axis == 1 else k)
                for c in range(nc):
                    if t == 0:
                        out[i, j, k, c] = f[i + di, j + dj, k + dk, c] - f[i, j, k, c]
                    elif t == n - 1:
                        out[i, j, k, c] = f[i, j, k, c] - f[i - di, j - dj, k - dk, c]
                    else:
                        out[i, j, k, c] = 0.5 * (f[i + di, j + dj, k + dk, c]
                                                 - f[i - di, j - dj, k - dk, c])


def _d(f: np.ndarray, axis: int) -> np.ndarray:
    """D_axis of a (ni, nj, nk[, c]) array."""
    squeeze = f.ndim == 3
    g = np.ascontiguousarray(f[..., None] if squeeze else f)
    out = np.empty_like(g)
    metric_derivative(g, axis, out)
    return out[..., 0] if squeeze else out


def compute_metrics(nodes: np.ndarray, halo: int = 0) -> BlockMetrics:
    """Metrics of a block from its node lattice.

    Parameters
    ----------
    nodes : (ni, nj, nk, 3) float64 node coordinates, m; each direction needs >= 3 nodes.
    halo : axial halo planes included at each end (bookkeeping only).

    Returns
    -------
    BlockMetrics
    """
    x = np.asarray(nodes, dtype=np.float64)
    if x.ndim != 4 or x.shape[3] != 3 or min(x.shape[:3]) < 3:
        raise ValueError(f"nodes must be (ni, nj, nk, 3) with every n >= 3, got {x.shape}")
    # the metric identities are translation invariant; centring cuts round-off
    x = np.ascontiguousarray(x - x.reshape(-1, 3).mean(axis=0))
    dx = np.stack([_d(x, m) for m in range(3)], axis=-1)        # [..., a, m]
    jac = np.linalg.det(dx)
    dxi = np.linalg.inv(dx)                                       # [..., m, a]
    g = np.einsum("...ma,...na->...mn", dxi, dxi)
    jd = np.empty_like(dx)
    for m in range(3):
        n, p = (m + 1) % 3, (m + 2) % 3
        for a in range(3):
            b, c = (a + 1) % 3, (a + 2) % 3
            xb, xc = x[..., b], x[..., c]
            t_n = xc * dx[..., b, n] - xb * dx[..., c, n]
            t_p = xc * dx[..., b, p] - xb * dx[..., c, p]
            jd[..., m, a] = 0.5 * (_d(t_n, p) - _d(t_p, n))
    return BlockMetrics(np.ascontiguousarray(jac), np.ascontiguousarray(dx),
                        np.ascontiguousarray(dxi), np.ascontiguousarray(g),
                        np.ascontiguousarray(jd), int(halo))


@njit(cache=True)
def divergence_kernel(j_dxi_dx: np.ndarray, jacobian: np.ndarray, u: np.ndarray,
                      out: np.ndarray) -> None:
    """(1/J) Σ_m D_m(Σ_a J ∂ξ^m/∂x_a u_a) at every node.

    Parameters
    ----------
    j_dxi_dx : (ni, nj, nk, 3, 3) m², conservative metrics [..., m, a].
    jacobian : (ni, nj, nk) m³.
    u : (ni, nj, nk, 3) vector field (e.g. m/s).
    out : (ni, nj, nk), overwritten with the divergence (e.g. 1/s).
    """
    ni, nj, nk = jacobian.shape
    flux = np.empty((ni, nj, nk, 3))
    for i in range(ni):
        for j in range(nj):
            for k in range(nk):
                for m in range(3):
                    flux[i, j, k, m] = (j_dxi_dx[i, j, k, m, 0] * u[i, j, k, 0]
                                        + j_dxi_dx[i, j, k, m, 1] * u[i, j, k, 1]
                                        + j_dxi_dx[i, j, k, m, 2] * u[i, j, k, 2])
    dims = (ni, nj, nk)
    for i in range(ni):
        for j in range(nj):
            for k in range(nk):
                acc = 0.0
                for m in range(3):
                    t = i if m == 0 else (j if m == 1 else k)
                    n = dims[m]
                    di = 1 if m == 0 else 0
                    dj = 1 if m == 1 else 0
                    dk = 1 if m == 2 else 0
                    if t == 0:
                        acc += flux[i + di, j + dj, k + dk, m] - flux[i, j, k, m]
                    elif t == n - 1:
                        acc += flux[i, j, k, m] - flux[i - di, j - dj, k - dk, m]
                    else:
                        acc += 0.5 * (flux[i + di, j + dj, k + dk, m]
                                      - flux[i - di, j - dj, k - dk, m])
                out[i, j, k] = acc / jacobian[i, j, k]


def divergence(metrics: BlockMetrics, u: np.ndarray) -> np.ndarray:
    """Discrete divergence of a node vector field, (ni, nj, nk); see module docstring.

    Parameters
    ----------
    metrics : BlockMetrics of the same node lattice.
    u : (ni, nj, nk, 3) Cartesian components of the field.
    """
    u = np.ascontiguousarray(u, dtype=np.float64)
    if u.shape != metrics.jacobian.shape + (3,):
        raise ValueError(f"field shape {u.shape} != {metrics.jacobian.shape + (3,)}")
    out = np.empty(metrics.jacobian.shape)
    divergence_kernel(metrics.j_dxi_dx, metrics.jacobian, u, out)
    return out


def cell_metrics(nodes: np.ndarray) -> BlockMetrics:
    """Metrics at cell centres from the trilinear map of each cell, (ni−1, nj−1, nk−1).

    ``dx_dxi`` is the exact derivative of the trilinear map at the centre (the mean of
    the four edge vectors per direction), ``jacobian`` the exact cell volume (not the
    centre determinant: the two differ at O(h²) on curved cells), ``dxi_dx``, ``g_contra``
    the pointwise inverse quantities, and ``j_dxi_dx`` = jacobian · dxi_dx. For finite-
    volume fluxes use face areas of the bilinear faces, not these.
    """
    x = np.asarray(nodes, dtype=np.float64)
    e0 = 0.25 * (x[1:, :-1, :-1] + x[1:, 1:, :-1] + x[1:, :-1, 1:] + x[1:, 1:, 1:]
                 - x[:-1, :-1, :-1] - x[:-1, 1:, :-1] - x[:-1, :-1, 1:] - x[:-1, 1:, 1:])
    e1 = 0.25 * (x[:-1, 1:, :-1] + x[1:, 1:, :-1] + x[:-1, 1:, 1:] + x[1:, 1:, 1:]
                 - x[:-1, :-1, :-1] - x[1:, :-1, :-1] - x[:-1, :-1, 1:] - x[1:, :-1, 1:])
    e2 = 0.25 * (x[:-1, :-1, 1:] + x[1:, :-1, 1:] + x[:-1, 1:, 1:] + x[1:, 1:, 1:]
                 - x[:-1, :-1, :-1] - x[1:, :-1, :-1] - x[:-1, 1:, :-1] - x[1:, 1:, :-1])
    dx = np.stack([e0, e1, e2], axis=-1)
    dxi = np.linalg.inv(dx)
    g = np.einsum("...ma,...na->...mn", dxi, dxi)
    vol = cell_volumes(x)
    return BlockMetrics(np.ascontiguousarray(vol), np.ascontiguousarray(dx),
                        np.ascontiguousarray(dxi), np.ascontiguousarray(g),
                        np.ascontiguousarray(vol[..., None, None] * dxi), 0)


def face_area_vectors(nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Area vectors of the bilinear cell faces, for finite-volume fluxes, m².

    A face with corners p00, p10, p11, p01 gets S = ½ (p11 − p00) × (p01 − p10) (exact
    for the bilinear surface), oriented along +ξ^m. The six faces of every hexahedron
    then sum to zero identically — the finite-volume form of the GCL.

    Returns
    -------
    S0 (ni, nj−1, nk−1, 3), S1 (ni−1, nj, nk−1, 3), S2 (ni−1, nj−1, nk, 3): faces normal
    to ξ¹, ξ², ξ³ (index = the face's node plane).
    """
    x = np.asarray(nodes, dtype=np.float64)
    # (j, k) faces at every i: diagonals (j+1,k+1)-(j,k) and (j,k+1)-(j+1,k)
    s0 = 0.5 * np.cross(x[:, 1:, 1:] - x[:, :-1, :-1], x[:, :-1, 1:] - x[:, 1:, :-1])
    # (k, i) faces at every j
    s1 = 0.5 * np.cross(x[1:, :, 1:] - x[:-1, :, :-1], x[1:, :, :-1] - x[:-1, :, 1:])
    # (i, j) faces at every k
    s2 = 0.5 * np.cross(x[1:, 1:] - x[:-1, :-1], x[:-1, 1:] - x[1:, :-1])
    return (np.ascontiguousarray(s0), np.ascontiguousarray(s1), np.ascontiguousarray(s2))


def cell_volumes(nodes: np.ndarray) -> np.ndarray:
    """Exact volumes of the trilinear hexahedral cells, (ni−1, nj−1, nk−1), m³.

    The Jacobian of a trilinear map is at most quadratic in each local coordinate, so
    2×2×2 Gauss–Legendre quadrature integrates it exactly.
    """
    x = np.asarray(nodes, dtype=np.float64)
    c = [x[:-1, :-1, :-1], x[1:, :-1, :-1], x[:-1, 1:, :-1], x[1:, 1:, :-1],
         x[:-1, :-1, 1:], x[1:, :-1, 1:], x[:-1, 1:, 1:], x[1:, 1:, 1:]]
    g = 0.5 * (1.0 + np.array([-1.0, 1.0]) / np.sqrt(3.0))
    vol = 0.0
    for a in g:
        for b in g:
            for cc in g:
                # derivatives of the trilinear map at (a, b, cc)
                d0 = ((1 - b) * (1 - cc) * (c[1] - c[0]) + b * (1 - cc) * (c[3] - c[2])
                      + (1 - b) * cc * (c[5] - c[4]) + b * cc * (c[7] - c[6]))
                d1 = ((1 - a) * (1 - cc) * (c[2] - c[0]) + a * (1 - cc) * (c[3] - c[1])
                      + (1 - a) * cc * (c[6] - c[4]) + a * cc * (c[7] - c[5]))
                d2 = ((1 - a) * (1 - b) * (c[4] - c[0]) + a * (1 - b) * (c[5] - c[1])
                      + (1 - a) * b * (c[6] - c[2]) + a * b * (c[7] - c[3]))
                vol = vol + 0.125 * np.einsum("...a,...a->...", d0, np.cross(d1, d2))
    return vol
