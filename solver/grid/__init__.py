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
    split_axial,
)
from solver.grid.domain import PeriodicGrid
from solver.grid.elliptic import EllipticResult, solve_elliptic
from solver.grid.metrics import (
    BlockMetrics,
    cell_volumes,
    compute_metrics,
    divergence,
    divergence_kernel,
)
from solver.grid.pipe import make_pipe

__all__ = [
    "Block",
    "BlockMetrics",
    "Connection",
    "EllipticResult",
    "PeriodicGrid",
    "cell_volumes",
    "compute_metrics",
    "connectivity_table",
    "divergence",
    "divergence_kernel",
    "exchange_halos",
    "halo_nodes",
    "make_pipe",
    "solve_elliptic",
    "split_axial",
]
