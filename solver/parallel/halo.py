"""Axial halo exchange between blocks of a periodic pipe, serial or over mpi4py.

Each block owns ``ni`` consecutive axial node layers of a periodic domain of ``ni_global``
layers; its arrays carry ``halo`` ghost layers on each side along the axial axis, which is
axis ``-3`` of every exchanged array (scalars ``(NI, nj, nk)``, vectors ``(3, NI, nj, nk)``,
metric tensors ``(3, 3, NI, nj, nk)``). An exchanger also provides the global reductions
and the axial gather the fluid's Krylov solver and preconditioner need, so the fluid code
never touches MPI itself.

Two implementations share one interface:
- :class:`PeriodicExchange`: one block holding the whole periodic axis (copies its own
  ends into its halos);
- :class:`MPIAxialExchange`: one block per rank on a ring (rank r owns layers
  ``offsets[r] : offsets[r] + counts[r]``), ghosts by ``Sendrecv`` with both neighbours.
"""

from __future__ import annotations

import numpy as np


def split_axis(ni_global: int, nblocks: int) -> tuple[list[int], list[int]]:
    """Offsets and counts of ``nblocks`` near-equal axial blocks of ``ni_global`` layers."""
    base, extra = divmod(ni_global, nblocks)
    counts = [base + (1 if b < extra else 0) for b in range(nblocks)]
    offsets = [int(v) for v in np.concatenate([[0], np.cumsum(counts)[:-1]])]
    return offsets, counts


class PeriodicExchange:
    """Halo filling, reductions and gathers for a single periodic block (no MPI)."""

    def __init__(self, ni: int, halo: int):
        if ni < halo:
            raise ValueError(f"periodic block of {ni} layers cannot fill a halo of {halo}")
        self.ni = ni
        self.halo = halo
        self.ni_global = ni
        self.i_offset = 0
        self.rank = 0
        self.size = 1

    def fill(self, a: np.ndarray) -> None:
        """Fill the ghost layers of ``a`` (axial axis -3) from the periodic images."""
        h, n = self.halo, self.ni
        a[..., :h, :, :] = a[..., n:n + h, :, :]
        a[..., h + n:, :, :] = a[..., h:2 * h, :, :]

    def sum(self, x):
        """Global sum (identity for one block)."""
        return x

    def max(self, x):
        """Global maximum (identity for one block)."""
        return x

    def gather(self, owned: np.ndarray) -> np.ndarray:
        """All owned layers of the domain, in axial order: (ni_global, ...)."""
        return owned


class MPIAxialExchange:
    """One axial block per rank of ``comm``, periodic ring of neighbours.

    Parameters
    ----------
    comm : mpi4py communicator.
    ni_global : axial node layers of the whole domain.
    halo : ghost layers per side (must not exceed the smallest block).
    """

    def __init__(self, comm, ni_global: int, halo: int):
        self.comm = comm
        self.rank = comm.Get_rank()
        self.size = comm.Get_size()
        self.offsets, self.counts = split_axis(ni_global, self.size)
        self.ni = self.counts[self.rank]
        self.i_offset = self.offsets[self.rank]
        self.ni_global = ni_global
        self.halo = halo
        if min(self.counts) < halo:
            raise ValueError(f"axial blocks of {min(self.counts)} layers are thinner than "
                             f"the halo ({halo}); use fewer ranks or a finer axis")
        self.left = (self.rank - 1) % self.size
        self.right = (self.rank + 1) % self.size

    def fill(self, a: np.ndarray) -> None:
        """Fill ghost layers from the neighbours (two ``Sendrecv`` calls)."""
        h, n = self.halo, self.ni
        # my last h owned layers go to the right neighbour's left halo, and vice versa
        send = np.ascontiguousarray(a[..., n:n + h, :, :])
        recv = np.empty_like(send)
        self.comm.Sendrecv(send, dest=self.right, sendtag=1, recvbuf=recv, source=self.left,
                           recvtag=1)
        a[..., :h, :, :] = recv
        send = np.ascontiguousarray(a[..., h:2 * h, :, :])
        self.comm.Sendrecv(send, dest=self.left, sendtag=2, recvbuf=recv, source=self.right,
                           recvtag=2)
        a[..., h + n:, :, :] = recv

    def sum(self, x):
        """Global sum over ranks of a scalar or array."""
        from mpi4py import MPI

        if np.isscalar(x):
            return self.comm.allreduce(float(x), op=MPI.SUM)
        x = np.ascontiguousarray(x, dtype=float)
        out = np.empty_like(x)
        self.comm.Allreduce(x, out, op=MPI.SUM)
        return out

    def max(self, x):
        """Global maximum over ranks of a scalar."""
        from mpi4py import MPI

        return self.comm.allreduce(float(x), op=MPI.MAX)

    def gather(self, owned: np.ndarray) -> np.ndarray:
        """All ranks' owned layers in axial order: (ni_global, ...)."""
        owned = np.ascontiguousarray(owned, dtype=float)
        per = int(np.prod(owned.shape[1:]))
        out = np.empty((self.ni_global,) + owned.shape[1:])
        self.comm.Allgatherv(owned, [out, [c * per for c in self.counts],
                                     [o * per for o in self.offsets], _mpi_double()])
        return out


def _mpi_double():
    from mpi4py import MPI

    return MPI.DOUBLE


def world_comm():
    """``MPI.COMM_WORLD`` (kept here so that only solver.parallel imports mpi4py)."""
    from mpi4py import MPI

    return MPI.COMM_WORLD
