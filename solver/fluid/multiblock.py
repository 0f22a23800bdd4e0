"""Pipes made of axial grid blocks with different cross-section lattices (non-matching).

A periodic pipe is cut along its axis into blocks; block b has its own section lattice
(``n_cross[b]`` cells per section side) and is split over ``ranks_per_block[b]`` MPI
ranks. All blocks share the axial node positions, so the ghost layers of one block lie on
node layers of its neighbour and are filled by the grid package's local-cubic face
interpolation within a layer (``solver.grid.interface.FaceInterpolator``), with the
interface mass flux made single-valued (``operators.match_interface_flux``).

This needs the interface to sit on a prismatic stretch of the duct (every node layer the
same section), which :func:`nonmatching_pipe` checks.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .geometry import FluidGrid


def interpolation_matrix(donor_section: np.ndarray, receiver_section: np.ndarray
                         ) -> sp.csr_matrix:
    """Sparse (m_r, m_d) local-cubic interpolation between two section lattices.

    ``donor_section`` (nj_d, nk_d, 3), ``receiver_section`` (nj_r, nk_r, 3) node
    coordinates [m] of the same cross-section plane; values are flattened in C order.
    Rows sum to one (constants are reproduced exactly).
    """
    from solver.grid.interface import FaceInterpolator

    if np.array_equal(donor_section, receiver_section):
        return sp.identity(donor_section.shape[0] * donor_section.shape[1], format="csr")
    fi = FaceInterpolator(donor_section, receiver_section)
    m = fi.stencil.shape[0]
    nk_d = donor_section.shape[1]
    a, b = np.meshgrid(np.arange(4), np.arange(4), indexing="ij")
    cols = ((fi.stencil[:, 0, None, None] + a) * nk_d + fi.stencil[:, 1, None, None] + b)
    rows = np.repeat(np.arange(m), 16)
    n_d = donor_section.shape[0] * nk_d
    return sp.csr_matrix((fi.weights.ravel(), (rows, cols.ravel())), shape=(m, n_d))


@dataclass(frozen=True, eq=False)
class ReferenceLattice:
    """One section lattice along the whole axis, for the pressure preconditioner.

    ``grid``: the coarsest block's lattice over this rank's axial layers (same halo);
    ``from_ref`` (m, m_ref) and ``to_ref`` (m_ref, m): local-cubic interpolation between
    the reference section and this rank's (identities on the coarsest block).
    """

    grid: FluidGrid
    from_ref: sp.csr_matrix
    to_ref: sp.csr_matrix


def _section(nodes: np.ndarray) -> np.ndarray:
    """A block's cross-section lattice (nj, nk, 3) with x set to 0; checks it is a prism.

    ``nodes`` (n, nj, nk, 3): the block's node planes.
    """
    scale = np.abs(nodes).max()
    if not np.allclose(nodes[:, :, :, 1:], nodes[:1, :, :, 1:], rtol=0.0, atol=1e-12 * scale):
        raise ValueError("non-matching interfaces need a prismatic stretch: the node layers "
                         "of this grid differ in their cross-section")
    sec = nodes[0].copy()
    sec[..., 0] = 0.0
    return sec


def nonmatching_pipe(comm, n_cross: Sequence[int], ranks_per_block: Sequence[int],
                     n_axial: int, halo: int = 3, **pipe_kw) -> tuple[FluidGrid, object]:
    """This rank's part of a periodic pipe whose axial blocks have different sections.

    Parameters
    ----------
    comm : mpi4py communicator, sum(ranks_per_block) ranks.
    n_cross : section cells per side of each block, e.g. (8, 12); the blocks have equal
        axial cell counts (``solver.grid.blocks.make_pipe_blocks``).
    ranks_per_block : MPI ranks per block (each block split into near-equal axial parts).
    n_axial : axial node layers of the whole period (a multiple of the block count).
    halo : ghost layers.
    pipe_kw : ``solver.grid.pipe.make_pipe`` arguments shared by all blocks (diameter,
        length, beta, first_cell, ...).

    Returns
    -------
    (grid, exchange): the rank's ``FluidGrid`` (i_offset = global axial index) and its
    ``solver.parallel.halo.MPIBlockExchange``, whose neighbours come from the grid
    package's block connectivity and whose ``reference`` is the coarsest block's lattice
    along this rank's layers (for the pressure preconditioner).
    """
    from solver.grid.blocks import connectivity_table, make_pipe_blocks
    from solver.parallel.halo import MPIBlockExchange

    from .geometry import from_block

    nb = len(n_cross)
    if nb < 2:
        raise ValueError("n_cross: a non-matching pipe needs at least two blocks")
    if len(ranks_per_block) != nb:
        raise ValueError(f"ranks_per_block: {len(ranks_per_block)} entries for {nb} blocks")
    if n_axial % nb:
        raise ValueError(f"n_axial: {n_axial} layers do not split into {nb} equal blocks")
    blocks = make_pipe_blocks(nb, [int(n) for n in n_cross], n_axial, **pipe_kw)
    sections = [_section(blk.nodes) for blk in blocks]
    table = connectivity_table(blocks)
    interp = {}
    for b in range(nb):
        for c in table[b]:
            interp[(int(c), b)] = interpolation_matrix(sections[int(c)], sections[b])
    ex = MPIBlockExchange(comm, [blk.n_cells for blk in blocks],
                          [s.shape[:2] for s in sections], ranks_per_block, table, halo,
                          interp)
    me = ex.block_id
    offset = ex.i_offset - blocks[me].i_start
    grid = from_block(blocks, me, halo, offset, ex.ni)
    ref = int(np.argmin([s.shape[0] * s.shape[1] for s in sections]))
    # the reference lattice over this rank's layers: the coarsest block's section, as
    # that block would have it here (a pipe of that section alone)
    ref_blocks = make_pipe_blocks(nb, int(n_cross[ref]), n_axial, **pipe_kw)
    ex.reference = ReferenceLattice(from_block(ref_blocks, me, halo, offset, ex.ni),
                                    interpolation_matrix(sections[ref], sections[me]),
                                    interpolation_matrix(sections[me], sections[ref]))
    return grid, ex
