"""Wall boundary faces of a duct grid as quadrilaterals, for the DEM wall contacts.

The wall is the four side faces (j = 0, j = nj−1, k = 0, k = nk−1) of the lattice. Each
node plane contributes its ring of 4·n_cross perimeter nodes, traversed counter-clockwise
seen from +x (k = 0 side with j increasing, then j = nj−1, k = nk−1, j = 0); corner nodes
are shared by two sides and stored once. Quads are [v(i, p), v(i+1, p), v(i+1, p+1),
v(i, p+1)], so (v1 − v0) × (v3 − v0) ≈ e_x × tangent points into the fluid.

The quads span one period, x0 … x0 + L (the last node plane is the first shifted by L);
the DEM applies the periodic wrap itself.
"""

from __future__ import annotations

import numpy as np

from solver.grid.domain import PeriodicGrid


def perimeter_indices(nj: int, nk: int) -> np.ndarray:
    """(4·(n−1), 2) int64 (j, k) of the section perimeter, counter-clockwise from (0, 0)."""
    ring = [(j, 0) for j in range(nj - 1)]
    ring += [(nj - 1, k) for k in range(nk - 1)]
    ring += [(j, nk - 1) for j in range(nj - 1, 0, -1)]
    ring += [(0, k) for k in range(nk - 1, 0, -1)]
    return np.array(ring, dtype=np.int64)


def wall_quads(grid: PeriodicGrid) -> tuple[np.ndarray, np.ndarray]:
    """Wall faces of the grid.

    Returns
    -------
    vertices : (nv, 3) float64, m; nv = (n_axial + 1) · 4 n_cross, each wall node once.
    quads : (nq, 4) int64 vertex indices, nq = n_axial · 4 n_cross, ordered so that
        (v1 − v0) × (v3 − v0) points into the fluid.
    """
    ni, nj, nk, _ = grid.nodes.shape
    ring = perimeter_indices(nj, nk)
    P = ring.shape[0]
    vertices = np.ascontiguousarray(grid.nodes[:, ring[:, 0], ring[:, 1]].reshape(-1, 3))
    i = np.arange(ni - 1)[:, None]
    p = np.arange(P)[None, :]
    q = (p + 1) % P
    quads = np.stack([i * P + p, (i + 1) * P + p, (i + 1) * P + q, i * P + q], axis=-1)
    return vertices, np.ascontiguousarray(quads.reshape(-1, 4), dtype=np.int64)


def periodic_extent(grid: PeriodicGrid) -> tuple[float, float]:
    """(x0, L): the DEM's periodic axial interval is x0 ≤ x < x0 + L, m."""
    return float(grid.x0), float(grid.length)


def inscribed_radius(grid: PeriodicGrid) -> float:
    """Radius (m) of the largest axis-centred cylinder (axis y = z = 0) inside the wall faces.

    The wall nodes lie on the pipe's circle and the faces are the chords between them, so
    a sphere centred within ``inscribed_radius - r`` of the axis touches no wall face.
    Taken over every node plane's perimeter polygon (exact for a prism).
    """
    ni, nj, nk, _ = grid.nodes.shape
    ring = perimeter_indices(nj, nk)
    yz = grid.nodes[:, ring[:, 0], ring[:, 1], 1:]            # (ni, P, 2)
    a, b = yz, np.roll(yz, -1, axis=1)
    edge = b - a
    # closest point of each segment to the axis: a + t (b - a), t clipped to [0, 1]
    t = np.clip(-(a * edge).sum(-1) / np.maximum((edge * edge).sum(-1), 1e-300), 0.0, 1.0)
    closest = a + t[..., None] * edge
    return float(np.sqrt((closest**2).sum(-1)).min())
