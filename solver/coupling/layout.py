"""DEM slabs co-located with the liquid's axial decomposition.

The liquid is vertex-centred: axial node plane i owns the dual cell between the mid-planes
x_{i-1/2} and x_{i+1/2}, and rank r of ``MPIAxialExchange`` owns the node planes
``offsets[r] .. offsets[r] + counts[r] - 1``. For the coupling, each rank's particles must
lie in the dual cells of its own nodes, so the DEM slab of rank r runs from the mid-plane
before its first node plane to the mid-plane after its last one. Rank 0's first dual cell
straddles the grid's seam (node plane 0), so the particles' periodic box starts half a
cell before it, at x_0 - dx_0 / 2; the period is the grid's.

Assumption, checked: the axial node planes are planar and normal to x (true of the
straight pipe, whose section is extruded along x), so a dual-cell face is the plane
x = const half-way between two node planes' x. A curved or tilted plane raises a
ValueError.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from solver.dem.particles import ParticleBox
from solver.grid.domain import PeriodicGrid
from solver.parallel.halo import split_axis

#: How flat a node plane must be: the spread of its nodes' x, relative to the period.
PLANE_FLATNESS = 1e-9


def liquid_counts(grid: PeriodicGrid, ranks: int) -> list[int]:
    """Axial node planes per rank, in ring order, as ``MPIAxialExchange`` splits them.

    Parameters
    ----------
    grid : the periodic grid (``grid.n_axial`` distinct node planes).
    ranks : number of ranks N.

    Returns
    -------
    N counts summing to ``grid.n_axial`` (``split_axis``: the first ranks get one more).
    """
    if ranks < 1:
        raise ValueError(f"need at least one rank, got {ranks}")
    return split_axis(grid.n_axial, ranks)[1]


def node_plane_x(grid: PeriodicGrid) -> np.ndarray:
    """(n_axial,) x of the node planes 0 .. n_axial - 1, m: each plane's mean x.

    Raises
    ------
    ValueError
        if a plane's nodes spread in x by more than ``PLANE_FLATNESS`` times the period
        (the plane is not normal to x), or the planes do not increase in x within one
        period.
    """
    n = grid.n_axial
    x = grid.nodes[:n, :, :, 0].reshape(n, -1)
    mean = x.mean(axis=1)
    spread = x.max(axis=1) - x.min(axis=1)
    worst = int(np.argmax(spread))
    if spread[worst] > PLANE_FLATNESS * grid.length:
        raise ValueError(f"axial node plane {worst} is not normal to x: its nodes' x spread "
                         f"over {spread[worst]:.3g} m (> {PLANE_FLATNESS:g} of the period "
                         f"{grid.length:g} m); co-located slabs need planar node planes")
    gaps = np.diff(np.append(mean, mean[0] + grid.length))
    if not np.all(gaps > 0.0):
        raise ValueError("axial node planes must increase in x within one period")
    return mean


def colocated_box(grid: PeriodicGrid, counts: Sequence[int]
                  ) -> tuple[ParticleBox, np.ndarray]:
    """The particles' periodic box and the DEM slab edges at the liquid's dual-cell faces.

    Parameters
    ----------
    grid : the liquid's periodic grid, x axial (nodes (n_axial + 1, nj, nk, 3), m).
    counts : node planes per rank, in ring order, as ``MPIAxialExchange(counts=...)``
        takes them (:func:`liquid_counts` for its default split); N entries >= 1 summing to
        ``grid.n_axial``.

    Returns
    -------
    box : ``ParticleBox(x_{-1/2}, grid.length, periodic=True)``, x_{-1/2} the mid-plane
        between node plane n_axial - 1 (shifted back one period) and node plane 0.
    bounds : (N + 1,) slab edges, m: bounds[r] is the mid-plane before rank r's first node
        plane, bounds[0] = box.x0, bounds[N] = box.x0 + box.length exactly. Pass them as
        ``DemSystem(..., box=box, slab_bounds=bounds)``.
    """
    counts = [int(c) for c in counts]
    if not counts or min(counts) < 1:
        raise ValueError(f"every rank needs at least one node plane, got counts {counts}")
    if sum(counts) != grid.n_axial:
        raise ValueError(f"counts {counts} sum to {sum(counts)}, but the grid has "
                         f"{grid.n_axial} axial node planes")
    x = node_plane_x(grid)
    before = np.concatenate([[x[-1] - grid.length], x[:-1]])   # plane i - 1, periodic
    faces = 0.5 * (before + x)                                  # x_{i-1/2}, i = 0 .. n-1
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    bounds = np.append(faces[first], 0.0)
    bounds[-1] = bounds[0] + grid.length    # the same sum SlabTopology checks against
    return ParticleBox(float(bounds[0]), float(grid.length), True), bounds
