"""The communicator type the rest of segsim is written against.

An ``mpi4py.MPI.Comm`` satisfies it; code outside ``solver/parallel`` only passes one
around (to a ``SlabTopology`` or a halo exchanger) and never calls MPI on it itself.
"""

from __future__ import annotations

from typing import Any, Protocol


class Communicator(Protocol):
    """The slice of ``mpi4py.MPI.Comm`` that segsim relies on."""

    def Get_rank(self) -> int: ...

    def Get_size(self) -> int: ...

    def bcast(self, obj: Any, root: int = 0) -> Any: ...

    def allreduce(self, obj: Any, op: Any = ...) -> Any: ...

    def Abort(self, errorcode: int = 0) -> None: ...
