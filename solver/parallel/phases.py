"""Ranks split by phase: a particle group and a liquid group, paired rank by rank.

The phase-concurrent coupled layout (``solver.coupling.concurrent``) runs the particles on
the first half of the ranks and the liquid on the second half. World rank r < N/2 is
particle rank r of its group, world rank N/2 + r is liquid rank r, and the two are
partners: they cover the same axial node planes and exchange with each other only. The
particle group comes first so that world rank 0 is the particle group's rank 0, where
``DemSystem.gather_state`` collects the particles (the rank checkpoints are written from).

:class:`PhaseLink` is all the coupling asks of MPI: the one-off start-up messages, the
per-interval exchange with the partner (non-blocking, both directions in flight at once)
and sharing a value the particle group computed with the liquid ranks.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from solver.parallel.comm import Communicator

PARTICLES, LIQUID = "particles", "liquid"
#: message tags by direction
TO_LIQUID, TO_PARTICLES = 31, 32


class PhaseLink:
    """This rank's place in a phase split and its line to its partner.

    Parameters
    ----------
    world : the communicator of all the ranks (an even number N >= 2).

    Attributes
    ----------
    role : ``"particles"`` or ``"liquid"``.
    group : this rank's phase group (N/2 ranks), or None when it has one rank (the
        physics' convention for "one rank, no MPI").
    group_rank, group_size : this rank's place in its group.
    partner : world rank of the paired rank of the other phase.
    """

    def __init__(self, world: Communicator):
        size = world.Get_size()
        if size < 2 or size % 2:
            raise ValueError(f"the phase-concurrent layout pairs a particle rank with a "
                             f"liquid rank: it needs an even number of ranks >= 2, got {size}")
        self.world = world
        rank = world.Get_rank()
        half = size // 2
        self.role = PARTICLES if rank < half else LIQUID
        self.group_rank = rank % half
        self.group_size = half
        self.partner = rank + half if self.role == PARTICLES else rank - half
        group = world.Split(color=0 if self.role == PARTICLES else 1, key=rank)
        if half == 1:
            group.Free()
            group = None
        self.group = group
        self._out_tag, self._in_tag = ((TO_LIQUID, TO_PARTICLES) if self.role == PARTICLES
                                       else (TO_PARTICLES, TO_LIQUID))

    def send(self, buf: np.ndarray) -> None:
        """Blocking send of a contiguous float64 buffer to the partner."""
        self.world.Send(np.ascontiguousarray(buf, dtype=float), dest=self.partner,
                        tag=self._out_tag)

    def recv(self, buf: np.ndarray) -> None:
        """Blocking receive from the partner into ``buf`` (its size known to both)."""
        self.world.Recv(buf, source=self.partner, tag=self._in_tag)

    def exchange(self, send: np.ndarray, recv: np.ndarray) -> None:
        """Send ``send`` to the partner and receive its message into ``recv``.

        Both directions are posted before either is waited for (receive first, so the
        partner's data lands in ``recv`` as it arrives), so the pair never serialises:
        the rank that finishes its interval first waits only for the other.
        """
        from mpi4py import MPI

        send = np.ascontiguousarray(send, dtype=float)
        reqs = [self.world.Irecv(recv, source=self.partner, tag=self._in_tag),
                self.world.Isend(send, dest=self.partner, tag=self._out_tag)]
        MPI.Request.Waitall(reqs)

    def share_from_particles(self, value: Any) -> Any:
        """``value`` as the particle group's rank 0 has it, on every rank (collective)."""
        return self.world.bcast(value, root=0)
