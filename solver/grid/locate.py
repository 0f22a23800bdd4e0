"""Point location in a structured lattice and interpolation of node fields there.

Called for every particle every fluid step, so everything is an ``@njit(cache=True)``
kernel over contiguous float64 arrays, warm-started from each particle's previous cell.

Algorithm per point: take the previous cell (or, for −1, the cell whose axial index is
estimated from x and the section centre), solve the trilinear cell map X(ξ) = p for the
local coordinates ξ ∈ [0, 1]³ by Newton, and if ξ falls outside the cell step to the
neighbour in that direction (by up to ``max_jump`` cells when ξ says the point is far) and
repeat. If Newton does not converge (far points, the nearly flat corner cells) the step
direction comes from the map linearised at the cell centre instead; a wall blocks a step
only as evidence of "outside" when Newton has converged, otherwise the walk goes on
along the free directions or backs off the wall. Along a periodic axis the cell index
wraps and the point is translated by ∓L with it; leaving the lattice through a
non-periodic face returns status −1 (outside).

Outputs: ``cells`` (n, 3) int64 (i, j, k) of the containing cell; ``xi`` (n, 3) local
coordinates in [0, 1]³ (the computational coordinates are cells + xi); ``status`` (n,)
int64: 0 found, −1 outside the lattice (beyond a wall or a non-periodic end), −2 no
convergence within ``max_steps``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: a point counts as inside a cell if every local coordinate is within this of [0, 1]
INSIDE_TOL = 1e-10


@njit(cache=True)
def _trilinear(nodes, i, j, k, xi, out, jac):
    """X(ξ) of cell (i, j, k) into out (3,), ∂X/∂ξ into jac (3, 3)."""
    a, b, c = xi[0], xi[1], xi[2]
    for d in range(3):
        x000 = nodes[i, j, k, d]
        x100 = nodes[i + 1, j, k, d]
        x010 = nodes[i, j + 1, k, d]
        x110 = nodes[i + 1, j + 1, k, d]
        x001 = nodes[i, j, k + 1, d]
        x101 = nodes[i + 1, j, k + 1, d]
        x011 = nodes[i, j + 1, k + 1, d]
        x111 = nodes[i + 1, j + 1, k + 1, d]
        # bilinear in (b, c) at a = 0 and a = 1, then linear in a
        f0 = (1 - b) * (1 - c) * x000 + b * (1 - c) * x010 + (1 - b) * c * x001 + b * c * x011
        f1 = (1 - b) * (1 - c) * x100 + b * (1 - c) * x110 + (1 - b) * c * x101 + b * c * x111
        out[d] = (1 - a) * f0 + a * f1
        jac[d, 0] = f1 - f0
        g0 = (1 - c) * (x010 - x000) + c * (x011 - x001)
        g1 = (1 - c) * (x110 - x100) + c * (x111 - x101)
        jac[d, 1] = (1 - a) * g0 + a * g1
        h0 = (1 - b) * (x001 - x000) + b * (x011 - x010)
        h1 = (1 - b) * (x101 - x100) + b * (x111 - x110)
        jac[d, 2] = (1 - a) * h0 + a * h1


@njit(cache=True, inline="always")
def _det3(a00, a01, a02, a10, a11, a12, a20, a21, a22):
    """Determinant of a 3 x 3 matrix given row by row (the cofactor expansion on row 0)."""
    return (a00 * (a11 * a22 - a12 * a21)
            - a01 * (a10 * a22 - a12 * a20)
            + a02 * (a10 * a21 - a11 * a20))


@njit(cache=True)
def _solve3(A, r, out):
    """out = A⁻¹ r by Cramer's rule; returns False if A is singular.

    Scalars only: this runs for every particle several times a liquid step, and a copy of
    A per column (as a heap array) cost more than the arithmetic.
    """
    det = _det3(A[0, 0], A[0, 1], A[0, 2], A[1, 0], A[1, 1], A[1, 2],
                A[2, 0], A[2, 1], A[2, 2])
    if det == 0.0:
        return False
    out[0] = _det3(r[0], A[0, 1], A[0, 2], r[1], A[1, 1], A[1, 2],
                   r[2], A[2, 1], A[2, 2]) / det
    out[1] = _det3(A[0, 0], r[0], A[0, 2], A[1, 0], r[1], A[1, 2],
                   A[2, 0], r[2], A[2, 2]) / det
    out[2] = _det3(A[0, 0], A[0, 1], r[0], A[1, 0], A[1, 1], r[1],
                   A[2, 0], A[2, 1], r[2]) / det
    return True


@njit(cache=True)
def cell_newton(nodes: np.ndarray, i: int, j: int, k: int, p: np.ndarray,
                xi: np.ndarray) -> bool:
    """Local coordinates ξ (3,) of point p in cell (i, j, k) by Newton, in place.

    Returns True if converged (|ΔX| < 1e-13 of the cell size); ξ may lie outside
    [0, 1]³ (the point is then in another cell), and is clamped to [−2, 3] per step so a
    far point still yields a usable direction.
    """
    return _newton(nodes, i, j, k, p, xi, np.empty(3), np.empty((3, 3)), np.empty(3),
                   np.empty(3))


@njit(cache=True)
def _newton(nodes, i, j, k, p, xi, X, J, r, d):
    """:func:`cell_newton` with its work arrays X, r, d (3,) and J (3, 3) passed in, so
    the walk over many points allocates them once."""
    for q in range(3):
        xi[q] = 0.5
    for _ in range(30):
        _trilinear(nodes, i, j, k, xi, X, J)
        for q in range(3):
            r[q] = p[q] - X[q]
        if not _solve3(J, r, d):
            return False
        step = 0.0
        for q in range(3):
            xi[q] += d[q]
            if xi[q] < -2.0:
                xi[q] = -2.0
            elif xi[q] > 3.0:
                xi[q] = 3.0
            step = max(step, abs(d[q]))
        if step < 1e-13:
            return True
    return step < 1e-9


@njit(cache=True)
def _linear_guess(nodes, i, j, k, p, xi, X, J, r, d):
    """One Newton step from the cell centre: ξ of p under the map linearised there
    (work arrays as in :func:`_newton`)."""
    for q in range(3):
        xi[q] = 0.5
    _trilinear(nodes, i, j, k, xi, X, J)
    for q in range(3):
        r[q] = p[q] - X[q]
    if _solve3(J, r, d):
        for q in range(3):
            xi[q] = 0.5 + d[q]


@njit(cache=True)
def locate_points(nodes: np.ndarray, points: np.ndarray, prev_cells: np.ndarray,
                  period: float, cells: np.ndarray, xi: np.ndarray,
                  max_steps: int = 200, max_jump: int = 4) -> np.ndarray:
    """Containing cell and local coordinates of each point.

    Parameters
    ----------
    nodes : (ni, nj, nk, 3) float64 lattice, m. With ``period > 0`` it is a periodic
        ring: plane ni−1 is plane 0 shifted by ``period`` along x (a PeriodicGrid).
    points : (n, 3) float64 positions, m (any x when periodic).
    prev_cells : (n,) int64 flat index of the previous cell (i·(nj−1)(nk−1) + j·(nk−1)
        + k), or −1 for none.
    period : axial period L, m, or 0 for a non-periodic lattice.
    cells : (n, 3) int64 output cell indices.
    xi : (n, 3) float64 output local coordinates in [0, 1]³.
    max_steps : walk limit per point.
    max_jump : largest cell step of one walk move per direction.

    Returns
    -------
    status : (n,) int64, 0 found, −1 outside, −2 not converged.
    """
    ni, nj, nk, _ = nodes.shape
    ci, cj, ck = ni - 1, nj - 1, nk - 1
    n = points.shape[0]
    status = np.zeros(n, dtype=np.int64)
    x0 = nodes[0, nj // 2, nk // 2, 0]
    xlen = nodes[ni - 1, nj // 2, nk // 2, 0] - x0
    p = np.empty(3)
    loc = np.empty(3)
    X, J, r, d = np.empty(3), np.empty((3, 3)), np.empty(3), np.empty(3)
    for t in range(n):
        for q in range(3):
            p[q] = points[t, q]
        if period > 0.0:
            # wrap into the period of the lattice's centre line first
            p[0] -= period * np.floor((p[0] - x0) / period)
        pc = prev_cells[t]
        if pc >= 0:
            i = pc // (cj * ck)
            j = (pc // ck) % cj
            k = pc % ck
        else:
            i = int((p[0] - x0) / xlen * ci)
            j = cj // 2
            k = ck // 2
        i = min(max(i, 0), ci - 1)
        j = min(max(j, 0), cj - 1)
        k = min(max(k, 0), ck - 1)
        st = -2
        for _ in range(max_steps):
            ok = _newton(nodes, i, j, k, p, loc, X, J, r, d)
            if not ok:
                # a wandering Newton iterate is a poor compass; the linearised map is not
                _linear_guess(nodes, i, j, k, p, loc, X, J, r, d)
            di = 0
            dj = 0
            dk = 0
            if loc[0] < -INSIDE_TOL:
                di = max(int(np.floor(loc[0])), -max_jump)
            elif loc[0] > 1.0 + INSIDE_TOL:
                di = min(int(np.floor(loc[0])), max_jump)
            if loc[1] < -INSIDE_TOL:
                dj = max(int(np.floor(loc[1])), -max_jump)
            elif loc[1] > 1.0 + INSIDE_TOL:
                dj = min(int(np.floor(loc[1])), max_jump)
            if loc[2] < -INSIDE_TOL:
                dk = max(int(np.floor(loc[2])), -max_jump)
            elif loc[2] > 1.0 + INSIDE_TOL:
                dk = min(int(np.floor(loc[2])), max_jump)
            if di == 0 and dj == 0 and dk == 0:
                st = 0 if ok else -2
                break
            # a wall in the wanted direction. Only a converged Newton whose other
            # coordinates lie in the cell proves the point is beyond the wall; near the
            # degenerate corner cells the extrapolated map can point through a wall
            # wrongly, so then the blocked direction is dropped (or, if nothing else is
            # left, the walk backs off the wall by one cell) and the walk goes on.
            bj = (dj < 0 and j == 0) or (dj > 0 and j == cj - 1)
            bk = (dk < 0 and k == 0) or (dk > 0 and k == ck - 1)
            if bj or bk:
                if bj:
                    dj = 0
                if bk:
                    dk = 0
                if di == 0 and dj == 0 and dk == 0:
                    if ok:
                        st = -1
                        break
                    if bj:
                        dj = 1 if j == 0 else -1
                    if bk:
                        dk = 1 if k == 0 else -1
            j = min(max(j + dj, 0), cj - 1)
            k = min(max(k + dk, 0), ck - 1)
            ii = i + di
            if period > 0.0:
                if ii < 0:
                    ii += ci
                    p[0] += period
                elif ii > ci - 1:
                    ii -= ci
                    p[0] -= period
            elif ii < 0 or ii > ci - 1:
                if (ii < 0 and i == 0) or (ii > ci - 1 and i == ci - 1):
                    st = -1
                    break
                ii = min(max(ii, 0), ci - 1)
            i = ii
        status[t] = st
        cells[t, 0] = i
        cells[t, 1] = j
        cells[t, 2] = k
        for q in range(3):
            xi[t, q] = min(max(loc[q], 0.0), 1.0)
    return status


@njit(cache=True)
def flat_cells(cells: np.ndarray, nj: int, nk: int) -> np.ndarray:
    """Flat cell index i·(nj−1)(nk−1) + j·(nk−1) + k of (n, 3) cells (node counts nj, nk)."""
    n = cells.shape[0]
    out = np.empty(n, dtype=np.int64)
    for t in range(n):
        out[t] = (cells[t, 0] * (nj - 1) + cells[t, 1]) * (nk - 1) + cells[t, 2]
    return out


@njit(cache=True)
def scatter_trilinear(values: np.ndarray, cells: np.ndarray, xi: np.ndarray,
                      out: np.ndarray) -> None:
    """The transpose of :func:`interpolate_trilinear`: add each point's ``values`` (n, c)
    into ``out`` (ni, nj, nk, c) at its cell's eight nodes with the trilinear weights it
    would be interpolated with, so Σ_nodes out · f = Σ_points values · f(x_point) for any
    node field f."""
    n = cells.shape[0]
    nc = values.shape[1]
    for t in range(n):
        i, j, k = cells[t, 0], cells[t, 1], cells[t, 2]
        a, b, c = xi[t, 0], xi[t, 1], xi[t, 2]
        for di in range(2):
            wa = a if di else 1.0 - a
            for dj in range(2):
                wb = b if dj else 1.0 - b
                for dk in range(2):
                    w = wa * wb * (c if dk else 1.0 - c)
                    for q in range(nc):
                        out[i + di, j + dj, k + dk, q] += w * values[t, q]


@njit(cache=True)
def interpolate_trilinear(field: np.ndarray, cells: np.ndarray, xi: np.ndarray,
                          out: np.ndarray) -> None:
    """Trilinear interpolation of a node field at located points.

    Parameters
    ----------
    field : (ni, nj, nk, c) node values (same lattice as the location).
    cells, xi : from :func:`locate_points`.
    out : (n, c) output.

    Exact for fields linear in physical space, because ξ solves the same trilinear map.
    """
    n = cells.shape[0]
    nc = field.shape[3]
    for t in range(n):
        i, j, k = cells[t, 0], cells[t, 1], cells[t, 2]
        a, b, c = xi[t, 0], xi[t, 1], xi[t, 2]
        for q in range(nc):
            out[t, q] = ((1 - a) * ((1 - b) * ((1 - c) * field[i, j, k, q]
                                               + c * field[i, j, k + 1, q])
                                    + b * ((1 - c) * field[i, j + 1, k, q]
                                           + c * field[i, j + 1, k + 1, q]))
                         + a * ((1 - b) * ((1 - c) * field[i + 1, j, k, q]
                                           + c * field[i + 1, j, k + 1, q])
                                + b * ((1 - c) * field[i + 1, j + 1, k, q]
                                       + c * field[i + 1, j + 1, k + 1, q])))


@njit(cache=True)
def _lagrange4(u, w):
    """Cubic Lagrange weights at u for nodes 0, 1, 2, 3 into w (4,)."""
    w[0] = -(u - 1) * (u - 2) * (u - 3) / 6.0
    w[1] = u * (u - 2) * (u - 3) / 2.0
    w[2] = -u * (u - 1) * (u - 3) / 2.0
    w[3] = u * (u - 1) * (u - 2) / 6.0


@njit(cache=True)
def interpolate_cubic(field: np.ndarray, cells: np.ndarray, xi: np.ndarray,
                      periodic: bool, out: np.ndarray) -> None:
    """Local tensor cubic (4-point Lagrange per direction) interpolation in ξ.

    The stencil is cells i−1 … i+2 in each direction, shifted inward at walls (open j, k)
    and wrapped along a periodic i (node plane ni−1 ≡ plane 0). Fourth-order in the
    computational coordinates; note that ξ comes from the trilinear cell map, so a
    field linear in x is reproduced only up to the O(h²) difference of the two maps.

    Parameters
    ----------
    field : (ni, nj, nk, c); cells, xi : from :func:`locate_points`; periodic : ring in i.
    out : (n, c) output.
    """
    ni, nj, nk, nc = field.shape
    wa = np.empty(4)
    wb = np.empty(4)
    wc = np.empty(4)
    for t in range(cells.shape[0]):
        i, j, k = cells[t, 0], cells[t, 1], cells[t, 2]
        if periodic:
            si = i - 1
        else:
            si = min(max(i - 1, 0), ni - 4)
        sj = min(max(j - 1, 0), nj - 4)
        sk = min(max(k - 1, 0), nk - 4)
        _lagrange4(i + xi[t, 0] - si, wa)
        _lagrange4(j + xi[t, 1] - sj, wb)
        _lagrange4(k + xi[t, 2] - sk, wc)
        for q in range(nc):
            acc = 0.0
            for a in range(4):
                ia = si + a
                if periodic:
                    ia = ia % (ni - 1)
                for b in range(4):
                    for c in range(4):
                        acc += wa[a] * wb[b] * wc[c] * field[ia, sj + b, sk + c, q]
            out[t, q] = acc


def locate(nodes: np.ndarray, points: np.ndarray, prev_cells: np.ndarray | None = None,
           period: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Python convenience wrapper of :func:`locate_points`.

    Returns
    -------
    cells (n, 3) int64, xi (n, 3) float64, status (n,) int64.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    n = pts.shape[0]
    prev = (np.full(n, -1, dtype=np.int64) if prev_cells is None
            else np.ascontiguousarray(prev_cells, dtype=np.int64))
    cells = np.empty((n, 3), dtype=np.int64)
    xi = np.empty((n, 3))
    status = locate_points(np.ascontiguousarray(nodes, dtype=np.float64), pts, prev,
                           float(period), cells, xi)
    return cells, xi, status


@njit(cache=True)
def brute_force_cells(nodes: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Reference location by trying every cell (bounding box, then Newton): (n, 3),
    −1 rows for points in no cell. O(n × cells); for tests only."""
    ni, nj, nk, _ = nodes.shape
    n = points.shape[0]
    out = -np.ones((n, 3), dtype=np.int64)
    lo = np.empty((ni - 1, nj - 1, nk - 1, 3))
    hi = np.empty((ni - 1, nj - 1, nk - 1, 3))
    for i in range(ni - 1):
        for j in range(nj - 1):
            for k in range(nk - 1):
                for q in range(3):
                    a = 1e300
                    b = -1e300
                    for di in range(2):
                        for dj in range(2):
                            for dk in range(2):
                                v = nodes[i + di, j + dj, k + dk, q]
                                a = min(a, v)
                                b = max(b, v)
                    pad = 1e-9 * (b - a + 1e-12)
                    lo[i, j, k, q] = a - pad
                    hi[i, j, k, q] = b + pad
    loc = np.empty(3)
    for t in range(n):
        p = points[t]
        for i in range(ni - 1):
            for j in range(nj - 1):
                for k in range(nk - 1):
                    if (p[0] < lo[i, j, k, 0] or p[0] > hi[i, j, k, 0]
                            or p[1] < lo[i, j, k, 1] or p[1] > hi[i, j, k, 1]
                            or p[2] < lo[i, j, k, 2] or p[2] > hi[i, j, k, 2]):
                        continue
                    if cell_newton(nodes, i, j, k, p, loc) and \
                            -INSIDE_TOL <= loc[0] <= 1 + INSIDE_TOL and \
                            -INSIDE_TOL <= loc[1] <= 1 + INSIDE_TOL and \
                            -INSIDE_TOL <= loc[2] <= 1 + INSIDE_TOL:
                        out[t, 0] = i
                        out[t, 1] = j
                        out[t, 2] = k
                        break
                if out[t, 0] >= 0:
                    break
            if out[t, 0] >= 0:
                break
    return out
