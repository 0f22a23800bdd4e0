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

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from solver.grid.domain import PeriodicGrid
from solver.grid.interface import FaceInterpolator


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
    #: cached face interpolators of non-matching faces (filled on first use)
    cache: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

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


def _planar(nodes: np.ndarray) -> bool:
    """Every node plane at one x (a prism block, where sections can be swapped)."""
    x = nodes[..., 0]
    return bool(np.all(np.abs(x - x[:, :1, :1]) <= 1e-12 * (1 + np.abs(x).max())))


def _interpolator(blocks: list[Block], b: int, face: str) -> FaceInterpolator:
    """Donor (neighbour) section → this block's section, in the y–z plane."""
    blk = blocks[b]
    if face not in blk.cache:
        nb = blocks[blk.connections[face].neighbour]
        if not (_planar(blk.nodes) and _planar(nb.nodes)):
            raise NotImplementedError("non-matching faces need planar (prismatic) blocks")
        donor = nb.nodes[0].copy()
        recv = blk.nodes[0].copy()
        donor[..., 0] = 0.0
        recv[..., 0] = 0.0
        blk.cache[face] = FaceInterpolator(donor, recv)
    return blk.cache[face]


def _neighbour_planes(arr: np.ndarray, c: Connection, width: int) -> np.ndarray:
    n_nb = arr.shape[0] - 1
    if width > n_nb:
        # deeper halos would need the neighbour's neighbour; keep blocks >= w cells
        raise ValueError(f"halo width {width} exceeds block {c.neighbour}'s {n_nb} cells")
    if c.neighbour_face == "i+":
        return arr[n_nb - width: n_nb]
    return arr[1: 1 + width]


def _with_halo(arrays: list[np.ndarray], blocks: list[Block], b: int, width: int,
               coords: bool) -> np.ndarray:
    blk = blocks[b]
    own = arrays[b]
    parts = []
    for face in ("i-", "i+"):
        c = blk.connections[face]
        part = _neighbour_planes(arrays[c.neighbour], c, width)
        if coords:
            part = part + c.shift
            if not c.matching:
                # this block's own section, placed at the neighbour's plane positions
                sec = np.broadcast_to(blk.nodes[0], (width,) + blk.nodes.shape[1:]).copy()
                sec[..., 0] = part[:, :1, :1, 0]
                part = sec
        elif not c.matching:
            fi = _interpolator(blocks, b, face)
            part = np.stack([fi(plane) for plane in part])
        parts.append(part)
    out = np.concatenate([parts[0], own, parts[1]], axis=0)
    return np.ascontiguousarray(out)


def halo_nodes(blocks: list[Block], b: int, width: int) -> np.ndarray:
    """Node coordinates of block ``b`` with ``width`` halo planes at each axial end.

    Returns
    -------
    (n_cells + 1 + 2 width, nj, nk, 3) float64, m; entry [width + i] is owned plane i.
    """
    return _with_halo([blk.nodes for blk in blocks], blocks, b, width, coords=True)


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
    return [_with_halo(fields, blocks, b, width, coords=False) for b in range(len(blocks))]


def make_pipe_blocks(n_blocks: int, n_cross: int | list[int], n_axial: int = 48,
                     **pipe_kwargs: Any) -> list[Block]:
    """The periodic pipe as ``n_blocks`` axial blocks, each with its own section lattice.

    Parameters
    ----------
    n_blocks : number of blocks (must divide ``n_axial``).
    n_cross : cells per section side, one value or one per block; neighbours with
        different values get non-matching faces (``Connection.matching = False``), whose
        halo values :func:`exchange_halos` interpolates by local bicubic interpolation
        (:mod:`solver.grid.interface`). Halo *coordinates* of such a face are this block's
        own section at the neighbour's plane positions.
    n_axial : total axial cells (same axial spacing in every block).
    pipe_kwargs : passed to :func:`solver.grid.pipe.make_pipe`.

    Returns
    -------
    list of Block.
    """
    from solver.grid.pipe import make_pipe

    ns = [n_cross] * n_blocks if isinstance(n_cross, int) else list(n_cross)
    if len(ns) != n_blocks:
        raise ValueError("one n_cross per block")
    grids = {n: make_pipe(n_cross=n, n_axial=n_axial, **pipe_kwargs) for n in set(ns)}
    blocks = []
    for b, n in enumerate(ns):
        ref = split_axial(grids[n], n_blocks)[b]
        conns = {}
        for face, c in ref.connections.items():
            conns[face] = Connection(c.face, c.neighbour, c.neighbour_face, c.shift,
                                     matching=ns[c.neighbour] == n)
        blocks.append(Block(b, ref.nodes, ref.i_start, conns))
    return blocks


def locate_in_blocks(blocks: list[Block], points: np.ndarray, length: float,
                     prev_block: np.ndarray | None = None,
                     prev_cells: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Containing block, cell and local coordinates of points in an axial block ring.

    Each block is searched with :func:`solver.grid.locate.locate_points` on its own
    lattice (non-periodic); a point that leaves a block through an axial face is handed
    to the neighbour across it. Python loops run over blocks and passes only.

    Parameters
    ----------
    blocks : axial blocks along +x covering one period (matching or not).
    points : (n, 3) positions, m (any x; wrapped into the period).
    length : period L, m.
    prev_block, prev_cells : (n,) int64 warm start (block id and the flat cell index of
        that block), −1 for none.

    Returns
    -------
    block (n,), cells (n, 3) local to the block, xi (n, 3), status (n,) (0 found,
    −1 outside the wall, −2 not converged).
    """
    from solver.grid.locate import locate_points

    pts = np.ascontiguousarray(points, dtype=np.float64).copy()
    n = pts.shape[0]
    x0 = blocks[0].nodes[0, 0, 0, 0]
    pts[:, 0] -= length * np.floor((pts[:, 0] - x0) / length)
    starts = np.array([b.nodes[0, b.nodes.shape[1] // 2, b.nodes.shape[2] // 2, 0]
                       for b in blocks])
    guess = np.clip(np.searchsorted(starts, pts[:, 0], side="right") - 1, 0, len(blocks) - 1)
    block = guess if prev_block is None else np.where(prev_block >= 0, prev_block, guess)
    block = block.astype(np.int64)
    prev = (np.full(n, -1, dtype=np.int64) if prev_cells is None
            else np.asarray(prev_cells, dtype=np.int64).copy())
    cells = np.zeros((n, 3), dtype=np.int64)
    xi = np.zeros((n, 3))
    status = np.full(n, -2, dtype=np.int64)
    todo = np.ones(n, dtype=bool)
    for _ in range(len(blocks) + 1):
        if not todo.any():
            break
        for b, blk in enumerate(blocks):
            sel = np.flatnonzero(todo & (block == b))
            if sel.size == 0:
                continue
            c = np.empty((sel.size, 3), dtype=np.int64)
            x = np.empty((sel.size, 3))
            p = np.ascontiguousarray(pts[sel])
            st = locate_points(blk.nodes, p, prev[sel], 0.0, c, x)
            cells[sel], xi[sel], status[sel] = c, x, st
            xc = blk.nodes[:, blk.nodes.shape[1] // 2, blk.nodes.shape[2] // 2, 0]
            below = (st == -1) & (p[:, 0] < xc[0])
            above = (st == -1) & (p[:, 0] > xc[-1])
            todo[sel[~(below | above)]] = False
            # beyond an axial end: hand over to the neighbour (cold start there)
            block[sel[below]] = blk.connections["i-"].neighbour
            block[sel[above]] = blk.connections["i+"].neighbour
            prev[sel[below | above]] = -1
    return block, cells, xi, status
