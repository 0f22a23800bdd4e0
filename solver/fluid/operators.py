"""Discrete operators of the vertex-centred scheme in computational space.

Faces: ``F[m, i, j, k]`` is the flux through the dual face between node p = (i, j, k) and
p + e_m (m = 0 axial, 1 and 2 transverse). A transverse face whose upper node would lie
beyond the wall does not exist and carries zero. Dual faces are weighted by the transverse
dual weights (a face lying on a wall index is half a face).

- ``face_flux``: momentum interpolation F^m = w Phi_f <J dxi^m/dx_a u_a>_f, the face
  average of the contravariant volume flux of the node velocities (Zang, Street & Koseff
  1994). The pressure correction of the same faces uses the compact face gradient, so the
  projection has no checkerboard null modes.
- ``divergence``: (D F)_p = sum_m F^m(p) - F^m(p - e_m), the outflow of the dual cell
  [m^3/s]; D applied to the ``face_flux`` of a uniform flow vanishes on interior nodes when
  the metrics satisfy the discrete GCL (central differences of J dxi/dx sum to zero).
- ``assemble_face_gradient``: the sparse matrix G with (G phi)_f = w Phi_f
  <J g^{mn}>_f (d phi/d xi^n)_f, compact in n = m and the average of the two nodal central
  (one-sided second-order at walls) differences in n != m. The pressure operator is
  A = D G, so D(F - dt G phi) = D F - dt A phi holds to round-off by construction.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from numba import njit

if TYPE_CHECKING:
    from solver.parallel.halo import HaloExchange


@njit(cache=True, inline="always")
def dnode(f: np.ndarray, n: int, i: int, j: int, k: int) -> float:
    """d f / d xi^n at node (i, j, k): central, one-sided 2nd order on transverse ends."""
    n0, n1, n2 = f.shape
    if n == 0:
        return 0.5 * (f[i + 1, j, k] - f[i - 1, j, k])
    if n == 1:
        if j == 0:
            return -1.5 * f[i, 0, k] + 2.0 * f[i, 1, k] - 0.5 * f[i, 2, k]
        if j == n1 - 1:
            return 1.5 * f[i, j, k] - 2.0 * f[i, j - 1, k] + 0.5 * f[i, j - 2, k]
        return 0.5 * (f[i, j + 1, k] - f[i, j - 1, k])
    if k == 0:
        return -1.5 * f[i, j, 0] + 2.0 * f[i, j, 1] - 0.5 * f[i, j, 2]
    if k == n2 - 1:
        return 1.5 * f[i, j, k] - 2.0 * f[i, j, k - 1] + 0.5 * f[i, j, k - 2]
    return 0.5 * (f[i, j, k + 1] - f[i, j, k - 1])


@njit(cache=True, inline="always")
def face_exists(m: int, i: int, j: int, k: int, ni: int, nj: int, nk: int) -> bool:
    if m == 0:
        return i < ni - 1
    if m == 1:
        return j < nj - 1
    return k < nk - 1


@njit(cache=True, inline="always")
def face_neighbour(m: int, i: int, j: int, k: int) -> tuple[int, int, int]:
    """The node across dual face (m, p) from p = (i, j, k): one step along direction m."""
    if m == 0:
        return i + 1, j, k
    if m == 1:
        return i, j + 1, k
    return i, j, k + 1


@njit(cache=True, inline="always")
def face_weight(m: int, j: int, k: int, wj: np.ndarray, wk: np.ndarray) -> float:
    """Area weight of the dual face (m, p): product of the weights of the other directions."""
    if m == 0:
        return wj[j] * wk[k]
    if m == 1:
        return wk[k]
    return wj[j]


@njit(cache=True)
def face_flux(u: np.ndarray, s_x: np.ndarray, liquid_fraction: np.ndarray, wj: np.ndarray,
              wk: np.ndarray, i0: int, i1: int, out: np.ndarray) -> None:
    """Momentum-interpolated volume fluxes ``out`` (3, NI, nj, nk) [m^3/s].

    Axial faces are computed for rows i0-1..i1-1 (the face below the first owned row is
    needed by the divergence), transverse faces for rows i0..i1-1.
    """
    _, ni, nj, nk = u.shape
    out[:] = 0.0
    for m in range(3):
        lo = i0 - 1 if m == 0 else i0
        for i in range(lo, i1):
            for j in range(nj):
                for k in range(nk):
                    if not face_exists(m, i, j, k, ni, nj, nk):
                        continue
                    i2, j2, k2 = face_neighbour(m, i, j, k)
                    up = 0.0
                    uq = 0.0
                    for a in range(3):
                        up += s_x[m, a, i, j, k] * u[a, i, j, k]
                        uq += s_x[m, a, i2, j2, k2] * u[a, i2, j2, k2]
                    lf_face = 0.5 * (liquid_fraction[i, j, k] + liquid_fraction[i2, j2, k2])
                    out[m, i, j, k] = face_weight(m, j, k, wj, wk) * lf_face * 0.5 * (up + uq)


@njit(cache=True)
def divergence(f: np.ndarray, i0: int, i1: int, out: np.ndarray) -> None:
    """Net outflow of each dual cell, ``out`` (NI, nj, nk) on rows i0..i1-1 [flux units]."""
    _, ni, nj, nk = f.shape
    for i in range(i0, i1):
        for j in range(nj):
            for k in range(nk):
                d = f[0, i, j, k] - f[0, i - 1, j, k]
                d += f[1, i, j, k] - (f[1, i, j - 1, k] if j > 0 else 0.0)
                d += f[2, i, j, k] - (f[2, i, j, k - 1] if k > 0 else 0.0)
                out[i, j, k] = d


@njit(cache=True)
def node_gradient(f: np.ndarray, xi_x: np.ndarray, i0: int, i1: int, out: np.ndarray) -> None:
    """Physical gradient d f/dx_a = dxi^m/dx_a df/dxi^m at nodes, ``out`` (3, NI, nj, nk)."""
    _, nj, nk = f.shape
    for i in range(i0, i1):
        for j in range(nj):
            for k in range(nk):
                d0 = dnode(f, 0, i, j, k)
                d1 = dnode(f, 1, i, j, k)
                d2 = dnode(f, 2, i, j, k)
                for a in range(3):
                    out[a, i, j, k] = (xi_x[0, a, i, j, k] * d0 + xi_x[1, a, i, j, k] * d1
                                       + xi_x[2, a, i, j, k] * d2)


@njit(cache=True)
def face_metric(s_x: np.ndarray, xi_x: np.ndarray, coef: np.ndarray, wj: np.ndarray,
                wk: np.ndarray, i0: int, i1: int, out: np.ndarray) -> None:
    """Face coefficients ``out[m, n]`` (3, 3, NI, nj, nk) = w c_f <J dxi^m/dx_a>_f <dxi^n/dx_a>_f.

    ``coef`` (NI, nj, nk) is a nodal factor (Phi for the pressure) averaged to the face.
    The product of face averages approximates J g^{mn} at the face to second order.
    """
    _, _, ni, nj, nk = s_x.shape
    out[:] = 0.0
    for m in range(3):
        lo = i0 - 1 if m == 0 else i0
        for i in range(lo, i1):
            for j in range(nj):
                for k in range(nk):
                    if not face_exists(m, i, j, k, ni, nj, nk):
                        continue
                    i2, j2, k2 = face_neighbour(m, i, j, k)
                    w = face_weight(m, j, k, wj, wk) * 0.5 * (coef[i, j, k] + coef[i2, j2, k2])
                    for n in range(3):
                        g = 0.0
                        for a in range(3):
                            g += ((s_x[m, a, i, j, k] + s_x[m, a, i2, j2, k2])
                                  * (xi_x[n, a, i, j, k] + xi_x[n, a, i2, j2, k2]))
                        out[m, n, i, j, k] = 0.25 * w * g


@njit(cache=True, inline="always")
def _flat(i: int, j: int, k: int, nj: int, nk: int) -> int:
    return (i * nj + j) * nk + k


@njit(cache=True)
def _deriv_stencil(n: int, i: int, j: int, k: int, ni: int, nj: int, nk: int,
                   idx: np.ndarray, cf: np.ndarray) -> int:
    """Nodes and weights of ``dnode(., n, i, j, k)``; returns the number of entries."""
    if n == 0:
        idx[0] = _flat(i + 1, j, k, nj, nk)
        cf[0] = 0.5
        idx[1] = _flat(i - 1, j, k, nj, nk)
        cf[1] = -0.5
        return 2
    if n == 1:
        if j == 0:
            idx[0] = _flat(i, 0, k, nj, nk)
            idx[1] = _flat(i, 1, k, nj, nk)
            idx[2] = _flat(i, 2, k, nj, nk)
            cf[0], cf[1], cf[2] = -1.5, 2.0, -0.5
            return 3
        if j == nj - 1:
            idx[0] = _flat(i, j, k, nj, nk)
            idx[1] = _flat(i, j - 1, k, nj, nk)
            idx[2] = _flat(i, j - 2, k, nj, nk)
            cf[0], cf[1], cf[2] = 1.5, -2.0, 0.5
            return 3
        idx[0] = _flat(i, j + 1, k, nj, nk)
        cf[0] = 0.5
        idx[1] = _flat(i, j - 1, k, nj, nk)
        cf[1] = -0.5
        return 2
    if k == 0:
        idx[0] = _flat(i, j, 0, nj, nk)
        idx[1] = _flat(i, j, 1, nj, nk)
        idx[2] = _flat(i, j, 2, nj, nk)
        cf[0], cf[1], cf[2] = -1.5, 2.0, -0.5
        return 3
    if k == nk - 1:
        idx[0] = _flat(i, j, k, nj, nk)
        idx[1] = _flat(i, j, k - 1, nj, nk)
        idx[2] = _flat(i, j, k - 2, nj, nk)
        cf[0], cf[1], cf[2] = 1.5, -2.0, 0.5
        return 3
    idx[0] = _flat(i, j, k + 1, nj, nk)
    cf[0] = 0.5
    idx[1] = _flat(i, j, k - 1, nj, nk)
    cf[1] = -0.5
    return 2


@njit(cache=True)
def _face_gradient_triplets(cfm: np.ndarray, i0: int, i1: int):
    _, _, ni, nj, nk = cfm.shape
    nmax = 3 * ni * nj * nk * 14
    rows = np.empty(nmax, np.int64)
    cols = np.empty(nmax, np.int64)
    vals = np.empty(nmax)
    idx = np.empty(3, np.int64)
    cf = np.empty(3)
    nent = 0
    nnode = ni * nj * nk
    for m in range(3):
        lo = i0 - 1 if m == 0 else i0
        for i in range(lo, i1):
            for j in range(nj):
                for k in range(nk):
                    if not face_exists(m, i, j, k, ni, nj, nk):
                        continue
                    i2, j2, k2 = face_neighbour(m, i, j, k)
                    row = m * nnode + _flat(i, j, k, nj, nk)
                    for n in range(3):
                        c = cfm[m, n, i, j, k]
                        if c == 0.0:
                            continue
                        if n == m:
                            rows[nent] = row
                            cols[nent] = _flat(i2, j2, k2, nj, nk)
                            vals[nent] = c
                            rows[nent + 1] = row
                            cols[nent + 1] = _flat(i, j, k, nj, nk)
                            vals[nent + 1] = -c
                            nent += 2
                            continue
                        for (a0, a1, a2) in ((i, j, k), (i2, j2, k2)):
                            cnt = _deriv_stencil(n, a0, a1, a2, ni, nj, nk, idx, cf)
                            for e in range(cnt):
                                rows[nent] = row
                                cols[nent] = idx[e]
                                vals[nent] = 0.5 * c * cf[e]
                                nent += 1
    return rows[:nent], cols[:nent], vals[:nent]


def assemble_face_gradient(cfm: np.ndarray, i0: int, i1: int) -> sp.csr_matrix:
    """Sparse G (3 N, N) from face coefficients ``cfm`` (3, 3, NI, nj, nk); N = NI nj nk."""
    shape = cfm.shape[2:]
    n = int(np.prod(shape))
    r, c, v = _face_gradient_triplets(cfm, i0, i1)
    return sp.csr_matrix((v, (r, c)), shape=(3 * n, n))


def assemble_divergence(shape: tuple[int, int, int], i0: int, i1: int) -> sp.csr_matrix:
    """Sparse D (N_owned, 3 N) of ``divergence`` for owned rows i0..i1-1."""
    ni, nj, nk = shape
    n = ni * nj * nk
    ii, jj, kk = np.meshgrid(np.arange(i0, i1), np.arange(nj), np.arange(nk), indexing="ij")
    row = np.arange(ii.size).reshape(ii.shape)
    flat = (ii * nj + jj) * nk + kk
    rows, cols, vals = [], [], []
    for m, (di, dj, dk) in enumerate(((1, 0, 0), (0, 1, 0), (0, 0, 1))):
        rows.append(row.ravel())
        cols.append((m * n + flat).ravel())
        vals.append(np.ones(row.size))
        lower = (ii - di, jj - dj, kk - dk)
        ok = (lower[1] >= 0) & (lower[2] >= 0)
        lf = (lower[0] * nj + lower[1]) * nk + lower[2]
        rows.append(row[ok])
        cols.append(m * n + lf[ok])
        vals.append(-np.ones(int(ok.sum())))
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(ii.size, 3 * n))


def axial_face_share(grid, i: int) -> np.ndarray:
    """Area fractions (nj, nk) of the axial dual faces between layers i and i + 1.

    |<J dxi^0/dx>_f| times the dual-face weights, normalized to sum to one: how an
    interface flux mismatch is shared out over the face (``match_interface_flux``).
    """
    area = 0.5 * (grid.s_x[0, :, i] + grid.s_x[0, :, i + 1])
    a = np.sqrt((area**2).sum(axis=0)) * grid.wj[:, None] * grid.wk[None, :]
    return a / a.sum()


def match_interface_flux(exchange: HaloExchange, flux: np.ndarray, i0: int, i1: int,
                         share: np.ndarray) -> None:
    """Make the axial flux through a non-matching block interface single-valued, in place.

    ``flux`` (3, NI, nj, nk) face fluxes; ``share`` (nj, nk) from ``axial_face_share`` of
    the last owned face. Across an interface the right-hand block's flux is the
    interface flux (``solver.parallel.halo.MPIBlockExchange``): the left-hand rank adds
    share * (its total - own total) to its last face, a correction of the order of the
    interpolation error. Collective over the ring; nothing happens without interfaces.
    """
    if not exchange.interfaces:
        return
    right = exchange.interface_totals(float(flux[0, i0 - 1].sum()))
    if right is not None:
        face = flux[0, i1 - 1]
        face += share * (float(right) - float(face.sum()))
