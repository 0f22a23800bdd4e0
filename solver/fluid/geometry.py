"""The fluid's view of one structured block: metric arrays with an axial halo.

The grid package (``solver.grid``) generates nodes and metrics; this module only re-lays
them out for the fluid kernels (component-first, contiguous float64) and adds the
vertex-centred dual-cell weights. Nothing here generates or differentiates a grid.

Layout (``NI = ni + 2 * halo``; index 0 is axial, periodic or connected to neighbours;
indices 1 and 2 span the cross-section, whose four sides ``j = 0, nj-1, k = 0, nk-1`` are
no-slip walls):

- scalar field ``(NI, nj, nk)``; vector field ``(3, NI, nj, nk)``;
- ``xi_x[m, a]`` = dxi^m/dx_a, ``s_x[m, a]`` = J dxi^m/dx_a (the grid's GCL-consistent,
  conservative form), both ``(3, 3, NI, nj, nk)``;
- ``jac`` = J = det(dx/dxi) ``(NI, nj, nk)`` [m^3 per unit computational cell].

The discretization is a vertex-centred finite-difference/finite-volume scheme in
computational space: node p owns the dual cell [p - 1/2, p + 1/2] in each direction,
clipped to the block, so boundary nodes own half (edge nodes a quarter) of a cell. The
transverse weights ``wj``, ``wk`` (1 inside, 1/2 on a wall index) scale dual volumes and
dual faces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class FluidGrid:
    """Metric arrays of one block, with ``halo`` axial ghost layers on each side.

    Attributes
    ----------
    x : (3, NI, nj, nk) node coordinates [m].
    jac : (NI, nj, nk) Jacobian J [m^3].
    xi_x : (3, 3, NI, nj, nk) dxi^m/dx_a [1/m].
    s_x : (3, 3, NI, nj, nk) J dxi^m/dx_a [m^2].
    halo : number of axial ghost layers on each side.
    wj, wk : (nj,), (nk,) dual-cell weights (1/2 on walls).
    i_offset : global axial index of the first owned node (0 for a single block).
    ni_global : number of axial nodes of the whole periodic domain.
    """

    x: np.ndarray
    jac: np.ndarray
    xi_x: np.ndarray
    s_x: np.ndarray
    halo: int
    wj: np.ndarray
    wk: np.ndarray
    i_offset: int = 0
    ni_global: int = 0

    @property
    def shape(self) -> tuple[int, int, int]:
        """Array shape ``(NI, nj, nk)`` including the halo."""
        return self.jac.shape

    @property
    def ni(self) -> int:
        """Number of owned axial nodes."""
        return self.jac.shape[0] - 2 * self.halo

    @property
    def owned(self) -> slice:
        """Axial slice of the owned nodes."""
        return slice(self.halo, self.halo + self.ni)

    @property
    def volume(self) -> np.ndarray:
        """Dual-cell volumes ``(NI, nj, nk)`` [m^3]: J times the transverse weights."""
        return self.jac * self.wj[None, :, None] * self.wk[None, None, :]

    def interior_mask(self) -> np.ndarray:
        """``(nj, nk)`` True on the nodes that are not on a wall."""
        nj, nk = self.jac.shape[1:]
        m = np.zeros((nj, nk), dtype=bool)
        m[1:-1, 1:-1] = True
        return m


def dual_weights(n: int) -> np.ndarray:
    """Dual-cell weights along a walled direction: 1/2 at both ends, 1 inside."""
    w = np.ones(n)
    w[0] = w[-1] = 0.5
    return w


def from_node_arrays(x: np.ndarray, jac: np.ndarray, dxi_dx: np.ndarray,
                     s_x: np.ndarray | None = None, *, halo: int, i_offset: int = 0,
                     ni_global: int | None = None) -> FluidGrid:
    """Build a :class:`FluidGrid` from node arrays in the grid package's layout.

    Parameters
    ----------
    x : (NI, nj, nk, 3) node coordinates [m], axial halo included.
    jac : (NI, nj, nk) Jacobian [m^3].
    dxi_dx : (NI, nj, nk, 3, 3) with ``[..., m, a]`` = dxi^m/dx_a [1/m].
    s_x : optional (NI, nj, nk, 3, 3) J dxi^m/dx_a in the grid's conservative form
        [m^2]; defaults to ``jac * dxi_dx``.
    halo : axial ghost layers included in the arrays.
    """
    x = np.ascontiguousarray(np.moveaxis(np.asarray(x, float), -1, 0))
    jac = np.ascontiguousarray(jac, dtype=float)
    xi = np.ascontiguousarray(np.moveaxis(np.asarray(dxi_dx, float), (-2, -1), (0, 1)))
    if s_x is None:
        sx = np.ascontiguousarray(xi * jac[None, None])
    else:
        sx = np.ascontiguousarray(np.moveaxis(np.asarray(s_x, float), (-2, -1), (0, 1)))
    if np.any(jac <= 0):
        raise ValueError("J <= 0 somewhere: the fluid needs a valid (right-handed) grid")
    nj, nk = jac.shape[1:]
    ni = jac.shape[0] - 2 * halo
    return FluidGrid(x, jac, xi, sx, halo, dual_weights(nj), dual_weights(nk), i_offset,
                     ni if ni_global is None else ni_global)


def affine_box(ni: int, nj: int, nk: int, lengths: tuple[float, float, float],
               shear: float = 0.0, halo: int = 3) -> FluidGrid:
    """A periodic channel with an affine (optionally sheared) map, for unit tests only.

    x = L_x xi/ni, y = L_y eta/(nj-1) + shear * z, z = L_z zeta/(nk-1); walls at the four
    transverse sides. Its metrics are exact constants, so operators can be checked against
    analytic answers independently of the curvilinear grid package.
    """
    lx, ly, lz = lengths
    hx, hy, hz = lx / ni, ly / (nj - 1), lz / (nk - 1)
    ii = np.arange(-halo, ni + halo)
    xi, eta, zeta = np.meshgrid(ii, np.arange(nj), np.arange(nk), indexing="ij")
    z = zeta * hz
    x = np.stack([xi * hx, eta * hy + shear * z, z], axis=-1)
    dx_dxi = np.array([[hx, 0.0, 0.0], [0.0, hy, shear * hz], [0.0, 0.0, hz]])
    inv = np.linalg.inv(dx_dxi)
    shape = xi.shape
    jac = np.full(shape, np.linalg.det(dx_dxi))
    dxi_dx = np.broadcast_to(inv, shape + (3, 3)).copy()
    return from_node_arrays(x, jac, dxi_dx, halo=halo)


def from_periodic_grid(pgrid, halo: int = 3, i_offset: int = 0,
                       ni: int | None = None) -> FluidGrid:
    """The fluid view of axial layers ``i_offset .. i_offset + ni - 1`` of a periodic grid.

    Parameters
    ----------
    pgrid : ``solver.grid.domain.PeriodicGrid`` (nodes (n_axial + 1, nj, nk, 3), the last
        plane the periodic image of the first).
    halo : axial ghost layers of the fluid arrays.
    i_offset, ni : the block's owned layers (default: the whole period, one block).

    Metrics come from ``solver.grid.metrics.compute_metrics`` on the periodically
    extended node lattice, two planes wider than the halo and then trimmed, so the halo
    metrics are the interior (central-difference) values of the neighbouring layers.
    """
    from solver.grid.metrics import compute_metrics

    n = pgrid.n_axial
    ni = n if ni is None else ni
    pad = halo + 2
    ext = pgrid.extended(pad + n)  # plane i of the period sits at index pad + n + i
    start = pad + n + i_offset - halo
    nodes = ext[start - 2:start + ni + 2 * halo + 2]
    met = compute_metrics(nodes, halo=halo + 2)
    sl = slice(2, 2 + ni + 2 * halo)
    return from_node_arrays(nodes[sl], met.jacobian[sl], met.dxi_dx[sl], met.j_dxi_dx[sl],
                            halo=halo, i_offset=i_offset, ni_global=n)


def from_block(blocks, b: int, halo: int = 3, offset: int = 0,
               ni: int | None = None) -> FluidGrid:
    """The fluid view of node layers ``offset .. offset + ni - 1`` of grid block ``b``.

    Parameters
    ----------
    blocks : ``solver.grid.blocks`` blocks of a periodic duct (e.g. ``make_pipe_blocks``).
    b : the block.
    halo : axial ghost layers of the fluid arrays.
    offset, ni : the part of the block's axial layers this view owns (default: all).

    Like :func:`from_periodic_grid`, but the ghost nodes come from the grid package's
    block halos (``halo_nodes``): across a non-matching face they are this block's own
    section at the neighbour's plane positions, so the metrics of a block never mix two
    lattices.
    """
    from solver.grid.blocks import halo_nodes
    from solver.grid.metrics import compute_metrics

    blk = blocks[b]
    ni = blk.n_cells if ni is None else ni
    if offset < 0 or offset + ni > blk.n_cells:
        raise ValueError(f"layers {offset}..{offset + ni - 1} are not in block {b} "
                         f"({blk.n_cells} layers)")
    pad = halo + 2
    ext = halo_nodes(blocks, b, pad)  # plane i of the block at index pad + i
    nodes = ext[offset:offset + ni + 2 * pad]
    met = compute_metrics(nodes, halo=pad)
    sl = slice(2, 2 + ni + 2 * halo)
    n_axial = sum(blk_.n_cells for blk_ in blocks)
    return from_node_arrays(nodes[sl], met.jacobian[sl], met.dxi_dx[sl], met.j_dxi_dx[sl],
                            halo=halo, i_offset=blk.i_start + offset, ni_global=n_axial)
