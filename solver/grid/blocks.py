"""Axial block decomposition of a periodic duct grid: blocks, connectivity, halos.

A :class:`Block` owns the axial cells ``i_start … i_start + n_cells − 1`` of the global
lattice and stores their node planes *including both end planes*, so neighbouring blocks
share (duplicate) the interface plane; ``nodes`` is (n_cells + 1, nj, nk, 3).

Connectivity (:class:`Connection`, one per axial face): the neighbour's block id and face,
and the translation that maps the neighbour's coordinates into this block's frame (±L
along x across the periodic seam, 0 otherwise). Faces are ``"i-"`` (low axial end) and
``"i+"``; the four cross-section faces are walls.

Halos: ``halo_nodes(blocks, b, w)`` and ``exchange_halos(fields, blocks, w)`` give w
planes beyond each axial end, taken from the neighbour's interior planes next to the
shared plane (never the duplicated plane itself), so block arrays with halos are exactly
windows of the periodic global array. The fluid solver needs w >= 2 (cubic stencils);
metrics computed on halo nodes (w >= 2) equal the global ones on owned planes.

Everything here is serial and in memory; MPI exchange (solver.parallel) sends the same
planes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.grid.domain import PeriodicGrid


@dataclass(frozen=True)
class Connection:
    """One axial face of a block and what lies beyond it.

    Attributes
    ----------
    face : "i-" or "i+".
    neighbour : block id beyond the face.
    neighbour_face : the neighbour's face that touches this one.
    shift : (3,) m; neighbour coordinates + shift = coordinates in this block's frame.
    matching : the two faces have identical node lattices (nj, nk and positions).
    """

    face: str
    neighbour: int
    neighbour_face: str
    shift: np.ndarray
    matching: bool = True


@dataclass(frozen=True)
class Block:
    """A structured block cut from a periodic duct.

    Attributes
    ----------
    index : block id (0 … n_blocks − 1 along +x).
    nodes : (n_cells + 1, nj, nk, 3) owned node planes including both end planes, m.
    i_start : global axial cell index of local cell 0.
    connections : {"i-": Connection, "i+": Connection}.
    """

    index: int
    nodes: np.ndarray
    i_start: int
    connections: dict[str, Connection]

    @property
    def n_cells(self) -> int:
        """Axial cells owned."""
        return self.nodes.shape[0] - 1

    @property
    def shape(self) -> tuple[int, int, int]:
        """Node lattice shape."""
        return tuple(self.nodes.shape[:3])  # type: ignore[return-value]


def split_axial(grid: PeriodicGrid, n_blocks: int) -> list[Block]:
    """Split a periodic grid into ``n_blocks`` blocks of equal axial cell count.

    Parameters
    ----------
    grid : the global periodic lattice.
    n_blocks : must divide ``grid.n_axial``.

    Returns
    -------
    list of Block, ordered along +x; block b's "i+" face connects to block (b+1) mod n's
    "i-". Across the seam the shifts are +L (block n−1 looking at block 0) and −L
    (block 0 looking at block n−1), see :class:`Connection`.
    """
    n = grid.n_axial
    if n_blocks < 1 or n % n_blocks:
        raise ValueError(f"{n_blocks} blocks do not split {n} axial cells equally")
    m = n // n_blocks
    L = grid.length
    ex = np.array([1.0, 0.0, 0.0])
    blocks = []
    for b in range(n_blocks):
        lo = (b - 1) % n_blocks
        hi = (b + 1) % n_blocks
        # the low neighbour of block 0 is the last block, one period further in −x
        shift_lo = -L * ex if b == 0 else np.zeros(3)
        shift_hi = L * ex if b == n_blocks - 1 else np.zeros(3)
        conns = {"i-": Connection("i-", lo, "i+", shift_lo),
                 "i+": Connection("i+", hi, "i-", shift_hi)}
        nodes = np.ascontiguousarray(grid.nodes[b * m: (b + 1) * m + 1])
        blocks.append(Block(b, nodes, b * m, conns))
    return blocks


def connectivity_table(blocks: list[Block]) -> np.ndarray:
    """Integer table (n_blocks, 2): neighbour id across the "i-" and "i+" faces."""
    return np.array([[b.connections["i-"].neighbour, b.connections["i+"].neighbour]
                     for b in blocks], dtype=np.int64)


def _with_halo(arrays: list[np.ndarray], blocks: list[Block], b: int, width: int,
               shifts: bool) -> np.ndarray:
    blk = blocks[b]
    own = arrays[b]
    parts = []
    for face in ("i-", "i+"):
        c = blk.connections[face]
        nb = arrays[c.neighbour]
        n_nb = nb.shape[0] - 1
        if width > n_nb:
            # deeper halos would need the neighbour's neighbour; keep blocks >= w cells
            raise ValueError(f"halo width {width} exceeds block {c.neighbour}'s "
                             f"{n_nb} cells")
        if c.neighbour_face == "i+":
            part = nb[n_nb - width: n_nb]
        else:
            part = nb[1: 1 + width]
        if shifts:
            part = part + c.shift
        parts.append(part)
    out = np.concatenate([parts[0], own, parts[1]], axis=0)
    return np.ascontiguousarray(out)


def halo_nodes(blocks: list[Block], b: int, width: int) -> np.ndarray:
    """Node coordinates of block ``b`` with ``width`` halo planes at each axial end.

    Returns
    -------
    (n_cells + 1 + 2 width, nj, nk, 3) float64, m; entry [width + i] is owned plane i.
    """
    return _with_halo([blk.nodes for blk in blocks], blocks, b, width, shifts=True)


def exchange_halos(fields: list[np.ndarray], blocks: list[Block],
                   width: int) -> list[np.ndarray]:
    """Node fields of every block, each extended by ``width`` halo planes per axial end.

    Parameters
    ----------
    fields : per block, (n_cells + 1, nj, nk, ...) owned node values (shared planes
        duplicated and assumed consistent).
    blocks : from :func:`split_axial`.
    width : halo planes.

    Returns
    -------
    list of (n_cells + 1 + 2 width, nj, nk, ...) arrays (fields are not translated).
    """
    return [_with_halo(fields, blocks, b, width, shifts=False) for b in range(len(blocks))]
