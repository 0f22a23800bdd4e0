"""Slab decomposition of a domain along x: one slab per MPI rank.

Rank r owns x in [x0 + r L/N, x0 + (r+1) L/N) by default, or [bounds[r], bounds[r+1])
with explicit slab edges (e.g. co-located with the liquid's axial dual cells, see
:mod:`solver.coupling.layout`). Messages go only to the left and right neighbour slabs;
across the periodic seam a message carries a shift of ±L in x.
With one rank on a periodic axis, the left and right neighbours are the rank itself and
messages are local copies, so serial and parallel runs share every code path but MPI.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from solver.parallel.comm import Communicator

LEFTWARD, RIGHTWARD = 11, 12   # message tags by direction of travel


@dataclass
class SlabTopology:
    """Where this rank's slab is and who its neighbours are.

    Parameters
    ----------
    x0, length : the decomposed interval x0 <= x < x0 + length along x, m.
    periodic : whether x is periodic with period ``length``.
    comm : an mpi4py communicator or None (one rank, no MPI).
    bounds : optional (N + 1,) increasing slab edges, m, for N ranks: rank r owns
        [bounds[r], bounds[r+1]); bounds[0] = x0 and bounds[-1] = x0 + length (to
        1e-12 length; snapped to them exactly). None: N equal slabs.

    Attributes
    ----------
    edges : (N + 1,) slab edges, m. xlo, xhi : this rank's slab, m.
    width : the smallest slab width, m (what the ghost exchange's range is checked
        against: every slab must hold two contact ranges).
    """

    x0: float
    length: float
    periodic: bool
    comm: Communicator | None = None
    bounds: Sequence[float] | None = None

    def __post_init__(self) -> None:
        if not self.length > 0.0:
            raise ValueError(f"domain length must be > 0, got {self.length}")
        self.rank = 0 if self.comm is None else self.comm.Get_rank()
        self.size = 1 if self.comm is None else self.comm.Get_size()
        if self.bounds is None:
            w = self.length / self.size
            self.width = w
            self.xlo = self.x0 + self.rank * w
            self.xhi = self.x0 + (self.rank + 1) * w if self.rank < self.size - 1 else (
                self.x0 + self.length)
            self.edges = self.x0 + w * np.arange(self.size + 1, dtype=np.float64)
            self.edges[-1] = self.x0 + self.length
        else:
            self.edges = self._checked_edges(self.bounds)
            self.bounds = tuple(float(b) for b in self.edges)
            self.width = float(np.min(np.diff(self.edges)))
            self.xlo = float(self.edges[self.rank])
            self.xhi = float(self.edges[self.rank + 1])
        r, n = self.rank, self.size
        self.left = (r - 1) % n if (self.periodic or r > 0) else None
        self.right = (r + 1) % n if (self.periodic or r < n - 1) else None
        # A particle sent left from the first slab reappears one period further on.
        self.shift_left = self.length if (self.periodic and r == 0) else 0.0
        self.shift_right = -self.length if (self.periodic and r == n - 1) else 0.0
        self._one = np.zeros(1)

    @property
    def parallel(self) -> bool:
        return self.size > 1

    def _checked_edges(self, bounds: Sequence[float]) -> np.ndarray:
        """``bounds`` as a float64 array after checking count, order and ends."""
        edges = np.array(bounds, dtype=np.float64).reshape(-1)
        if len(edges) != self.size + 1:
            raise ValueError(f"{self.size} rank(s) need {self.size + 1} slab bounds, "
                             f"got {len(edges)}")
        if not np.all(np.isfinite(edges)):
            raise ValueError(f"slab bounds must be finite, got {edges.tolist()}")
        if not np.all(np.diff(edges) > 0.0):
            raise ValueError(f"slab bounds must increase strictly, got {edges.tolist()}")
        end = self.x0 + self.length
        tol = 1e-12 * self.length
        if abs(edges[0] - self.x0) > tol or abs(edges[-1] - end) > tol:
            raise ValueError(f"slab bounds must run from x0 = {self.x0!r} to x0 + length = "
                             f"{end!r}, got {edges[0]!r} .. {edges[-1]!r}")
        # Exact ends: the periodic wrap puts x in [x0, x0 + length), which must be owned.
        edges[0], edges[-1] = self.x0, end
        return edges

    def slab_of(self, x: np.ndarray) -> np.ndarray:
        """(n,) owning rank of each x (m); x outside the domain goes to the end slabs."""
        if self.bounds is None:
            # equal slabs: the arithmetic of the uniform split, as runs before explicit
            # bounds did it (a searchsorted could differ by one ulp at a face)
            idx = np.floor((x - self.x0) / self.width).astype(np.int64)
        else:
            idx = np.searchsorted(self.edges, x, side="right").astype(np.int64) - 1
        return np.clip(idx, 0, self.size - 1)

    # ------------------------------------------------------------------ messages
    def exchange(self, to_left: np.ndarray, to_right: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Send rows to both neighbours; return (rows from left, rows from right).

        Row counts may differ per message: sizes travel first. Arrays are 2D, C-contiguous.
        """
        if not self.parallel:
            empty = to_left[:0]
            from_left = to_right if self.left is not None else empty
            from_right = to_left if self.right is not None else empty
            return from_left.copy(), from_right.copy()
        from mpi4py import MPI

        proc = MPI.PROC_NULL
        left = self.left if self.left is not None else proc
        right = self.right if self.right is not None else proc
        ncol = to_left.shape[1]
        counts = np.zeros(2, dtype=np.int64)
        sent = np.array([len(to_left), len(to_right)], dtype=np.int64)
        self.comm.Sendrecv(sent[0:1], dest=left, sendtag=LEFTWARD, recvbuf=counts[1:2],
                           source=right, recvtag=LEFTWARD)
        self.comm.Sendrecv(sent[1:2], dest=right, sendtag=RIGHTWARD, recvbuf=counts[0:1],
                           source=left, recvtag=RIGHTWARD)
        from_left = np.empty((counts[0], ncol), dtype=to_left.dtype)
        from_right = np.empty((counts[1], ncol), dtype=to_left.dtype)
        self.sendrecv_fixed(to_left, to_right, from_left, from_right)
        return from_left, from_right

    def sendrecv_fixed(self, to_left, to_right, from_left, from_right) -> None:
        """Exchange with buffers whose sizes both sides already know (every step; MPI only:
        one rank refreshes its periodic images in compiled code instead)."""
        from mpi4py import MPI

        proc = MPI.PROC_NULL
        left = self.left if self.left is not None else proc
        right = self.right if self.right is not None else proc
        self.comm.Sendrecv(to_left, dest=left, sendtag=LEFTWARD, recvbuf=from_right,
                           source=right, recvtag=LEFTWARD)
        self.comm.Sendrecv(to_right, dest=right, sendtag=RIGHTWARD, recvbuf=from_left,
                           source=left, recvtag=RIGHTWARD)

    def sendrecv_whole(self, send: np.ndarray, recv: np.ndarray) -> None:
        """Two ranks: swap one buffer with the other rank (its left and right neighbour)."""
        other = 1 - self.rank
        self.comm.Sendrecv(send, dest=other, sendtag=LEFTWARD, recvbuf=recv, source=other,
                           recvtag=LEFTWARD)

    def max(self, value: float) -> float:
        if not self.parallel:
            return value
        from mpi4py import MPI

        self._one[0] = value      # a preallocated buffer: this runs every step
        self.comm.Allreduce(MPI.IN_PLACE, self._one, op=MPI.MAX)
        return float(self._one[0])

    def sum(self, values: np.ndarray) -> np.ndarray:
        values = np.ascontiguousarray(values, dtype=np.float64)
        if not self.parallel:
            return values.copy()
        from mpi4py import MPI

        out = np.empty_like(values)
        self.comm.Allreduce(values, out, op=MPI.SUM)
        return out

    def gather_rows(self, rows: np.ndarray) -> np.ndarray | None:
        """Concatenate every rank's rows on rank 0 (None elsewhere)."""
        fields = self.gather_fields({"rows": rows})
        return None if fields is None else fields["rows"]

    def gather_fields(self, fields: dict[str, np.ndarray]) -> dict[str, np.ndarray] | None:
        """Every rank's per-particle arrays, concatenated rank by rank on rank 0.

        ``fields``: name -> (n_rank, ...) arrays, the same names on every rank. Returns
        None on the other ranks; with one rank, copies.
        """
        if not self.parallel:
            return {k: np.array(v, copy=True) for k, v in fields.items()}
        parts = self.comm.gather(fields, root=0)
        if self.rank != 0:
            return None
        return {k: np.concatenate([d[k] for d in parts]) for k in fields}
