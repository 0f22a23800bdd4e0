"""Boundary-fitted curvilinear multi-block grids (see docs/grid.md).

Axes: x axial (periodic), y horizontal transverse, z vertical up; SI units. A block's
nodes are (ni, nj, nk, 3) float64, i along the axis (ξ¹), j, k across the section.

Facade of the public API; each name lives in the module that owns it.
"""

from solver.grid.blocks import (
    Block,
    Connection,
    connectivity_table,
    exchange_halos,
    halo_nodes,
    locate_in_blocks,
    make_pipe_blocks,
    split_axial,
)
from solver.grid.domain import PeriodicGrid
from solver.grid.elliptic import EllipticResult, solve_elliptic
from solver.grid.interface import FaceInterpolator, conservative_scale
from solver.grid.locate import (
    flat_cells,
    interpolate_cubic,
    interpolate_trilinear,
    locate,
    locate_points,
)
from solver.grid.metrics import (
    BlockMetrics,
    cell_metrics,
    cell_volumes,
    compute_metrics,
    divergence,
    divergence_kernel,
    face_area_vectors,
)
from solver.grid.pipe import make_pipe
from solver.grid.shapes import make_constriction
from solver.grid.walls import periodic_extent, wall_quads
from solver.grid.xdmf import write_grid

__all__ = [
    "Block",
    "BlockMetrics",
    "Connection",
    "EllipticResult",
    "FaceInterpolator",
    "PeriodicGrid",
    "cell_metrics",
    "cell_volumes",
    "compute_metrics",
    "conservative_scale",
    "connectivity_table",
    "divergence",
    "divergence_kernel",
    "exchange_halos",
    "face_area_vectors",
    "flat_cells",
    "halo_nodes",
    "interpolate_cubic",
    "interpolate_trilinear",
    "locate",
    "locate_in_blocks",
    "locate_points",
    "make_constriction",
    "make_pipe",
    "make_pipe_blocks",
    "periodic_extent",
    "solve_elliptic",
    "split_axial",
    "wall_quads",
    "write_grid",
]
