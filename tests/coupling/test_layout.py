"""DEM slabs co-located with the liquid's dual cells (solver.coupling.layout).

For coarse pipe grids and the liquid's own split over 1-4 ranks, every node's dual cell
(from the node lattice itself, node by node) lies inside the slab of the rank that owns
the node, and the slabs tile one period. The walls of a box that starts half a cell
before the grid's seam still cover every particle's reach.
"""

from __future__ import annotations

import numpy as np
import pytest

from solver.coupling.layout import colocated_box, liquid_counts, node_plane_x
from solver.dem.walls import WallMesh, prepare_triangles
from solver.grid.domain import PeriodicGrid
from solver.grid.pipe import make_pipe
from solver.grid.walls import wall_quads
from solver.parallel.halo import MPIAxialExchange, split_axis
from solver.parallel.slab import SlabTopology


@pytest.fixture(scope="module", params=[24, 23], ids=["24 cells", "23 cells"])
def pipe(request) -> PeriodicGrid:
    return make_pipe(diameter=0.05, length=0.09, n_axial=request.param, n_cross=16,
                     first_cell=1e-3)


class FakeComm:
    """Rank and size only: what SlabTopology and MPIAxialExchange ask at construction."""

    def __init__(self, rank: int, size: int):
        self.rank, self.size = rank, size

    def Get_rank(self) -> int:
        return self.rank

    def Get_size(self) -> int:
        return self.size


@pytest.mark.parametrize("ranks", [1, 2, 3, 4])
def test_dual_cells_lie_in_their_owners_slab(pipe, ranks):
    counts = liquid_counts(pipe, ranks)
    assert counts == split_axis(pipe.n_axial, ranks)[1]
    box, bounds = colocated_box(pipe, counts)
    n, length = pipe.n_axial, pipe.length
    assert bounds.shape == (ranks + 1,)
    # one period from the box origin, half the seam cell before node plane 0
    assert box.periodic and box.length == length and box.x0 == bounds[0]
    assert bounds[-1] == box.x0 + box.length
    dx0 = pipe.nodes[0, 0, 0, 0] - (pipe.nodes[n - 1, 0, 0, 0] - length)
    assert box.x0 == pytest.approx(pipe.x0 - 0.5 * dx0, abs=1e-15)
    assert np.all(np.diff(bounds) > 0.0)
    # every node's dual cell, from its own neighbours along i (the last plane is the
    # first one's periodic image)
    x = pipe.extended(1)[..., 0]                       # (n + 3, nj, nk); [1 + i] is plane i
    lo = 0.5 * (x[0:n] + x[1:n + 1])
    hi = 0.5 * (x[1:n + 1] + x[2:n + 2])
    tol = 1e-12 * length
    for r in range(ranks):
        ex = MPIAxialExchange(FakeComm(r, ranks), n, 1, counts=counts)
        mine = slice(ex.i_offset, ex.i_offset + ex.ni)
        assert lo[mine].min() >= bounds[r] - tol
        assert hi[mine].max() <= bounds[r + 1] + tol
        # and the faces are the slab's: its end nodes' dual cells reach the edges
        assert lo[mine].min() == pytest.approx(bounds[r], abs=tol)
        assert hi[mine].max() == pytest.approx(bounds[r + 1], abs=tol)
        topo = SlabTopology(box.x0, box.length, True, FakeComm(r, ranks), bounds=bounds)
        assert (topo.xlo, topo.xhi) == (bounds[r], bounds[r + 1])
        # the node planes themselves (the dual cells' centres) are owned by this rank
        planes = x[1 + ex.i_offset:1 + ex.i_offset + ex.ni].reshape(-1)
        assert np.all(topo.slab_of(planes) == r)


def test_slabs_tile_the_period(pipe):
    for ranks in (1, 2, 3, 4):
        box, bounds = colocated_box(pipe, liquid_counts(pipe, ranks))
        widths = np.diff(bounds)
        assert widths.sum() == pytest.approx(pipe.length, rel=1e-14)
        # uniform axial spacing: each slab holds its rank's node count of cells
        dx = pipe.length / pipe.n_axial
        assert widths == pytest.approx(dx * np.array(liquid_counts(pipe, ranks)), rel=1e-12)


def test_explicit_counts_and_bad_counts(pipe):
    n = pipe.n_axial
    counts = [1, n - 3, 2]
    _, bounds = colocated_box(pipe, counts)
    faces = node_plane_x(pipe) - 0.5 * pipe.length / n
    assert bounds[:3] == pytest.approx([faces[0], faces[1], faces[n - 2]], abs=1e-15)
    with pytest.raises(ValueError, match="sum to"):
        colocated_box(pipe, [n, 1])
    with pytest.raises(ValueError, match="at least one node plane"):
        colocated_box(pipe, [n, 0])
    with pytest.raises(ValueError, match="at least one rank"):
        liquid_counts(pipe, 0)


def test_curved_node_plane_is_refused(pipe):
    nodes = pipe.nodes.copy()
    nodes[3, 0, 0, 0] += 1e-6                   # one node off its plane
    bent = PeriodicGrid(nodes, pipe.length, pipe.x0)
    with pytest.raises(ValueError, match="plane 3 is not normal to x"):
        colocated_box(bent, liquid_counts(bent, 2))
    nodes = pipe.nodes.copy()
    nodes[3, 0, 0, 0] += 1e-13                  # round-off: accepted
    colocated_box(PeriodicGrid(nodes, pipe.length, pipe.x0), [pipe.n_axial])


def test_non_uniform_planes():
    """Stretched axial spacing: faces half-way between neighbouring planes, seam included."""
    xs = np.array([0.0, 0.01, 0.03, 0.06, 0.1])           # 4 cells over L = 0.1
    nodes = np.stack(np.meshgrid(xs, [0.0, 1.0], [0.0, 1.0], indexing="ij"), axis=-1)
    grid = PeriodicGrid(np.ascontiguousarray(nodes), 0.1)
    box, bounds = colocated_box(grid, [2, 2])
    assert box.x0 == pytest.approx(-0.02)                  # half of the 0.06 -> 0.1 cell
    assert bounds == pytest.approx([-0.02, 0.02, 0.08])


def test_walls_cover_the_shifted_box(pipe):
    """The box starts before the wall mesh's seam; the prepared walls (periodic images
    included) must still reach every particle's reach on both sides of the box."""
    box, _ = colocated_box(pipe, liquid_counts(pipe, 2))
    reach = 0.004
    tri = prepare_triangles(WallMesh(*wall_quads(pipe)), x0=box.x0, length=box.length,
                            reach=reach)
    xmin = tri.points[:, :, 0].min(axis=1)
    xmax = tri.points[:, :, 0].max(axis=1)
    order = np.argsort(xmin)
    covered = box.x0 - reach
    for lo, hi in zip(xmin[order], xmax[order], strict=True):
        if lo > covered + 1e-12:
            break
        covered = max(covered, hi)
    assert covered >= box.x0 + box.length + reach
    assert xmin.min() <= box.x0 - reach
