"""MPI from compiled code: the two-rank buffer swap a DEM step loop makes without leaving numba.

On two ranks a DEM step is about 100 µs of contact kernel and, from Python, some 20 µs
of everything around it: the dispatch of the step kernel (40 arguments, 8 µs), packing
and unpacking the ghost rows (two more compiled calls), mpi4py's ``Sendrecv`` and the
loop's own bookkeeping (docs/dem.md, "Two ranks without Python between the steps"). A
step loop compiled with its swap pays none of it.

:func:`ghost_swap` returns a compiled ``swap(send, recv, other, status)`` (``MPI_Sendrecv`` of two
float64 buffers with rank ``other`` of the communicator given) and a compiled ``clock()``
(``MPI_Wtime``, s, for the loop's phase timers), or None when ``SEGSIM_COMPILED_EXCHANGE=0``
asks for the Python path, when the communicator is not an mpi4py one of two ranks, or when
the MPI library mpi4py loaded cannot be found (the caller then swaps through mpi4py). They
call the library through ctypes with the communicator's and the datatype's handles as
mpi4py holds them, so they speak on any communicator (numba-mpi, which does the same, took
5.7 s to compile its ``sendrecv`` here; this takes a fraction of a second). Nothing here
is cached by numba: the compiled code holds the addresses of this process's MPI library.
"""

from __future__ import annotations

import ctypes
import functools
import os
from collections.abc import Callable
from typing import Any, NamedTuple

#: tag of the compiled swap's messages: apart from every tag the Python paths use
SWAP_TAG = 21

#: the compiled path unless ``SEGSIM_COMPILED_EXCHANGE=0`` (to compare the two, or to
#: rule it out)
ENABLED: bool = os.environ.get("SEGSIM_COMPILED_EXCHANGE", "1").strip() != "0"


class CompiledSwap(NamedTuple):
    """Compiled functions for a step loop: ``swap(send, recv, other, status)``,
    ``clock() -> s``, and ``status_ints``, the int32 length of the ``status`` buffer the
    caller allocates once (MPI writes the receive's status there; ``MPI_STATUS_IGNORE``'s
    value differs by library)."""

    swap: Callable
    clock: Callable
    status_ints: int


def ghost_swap(comm: Any) -> CompiledSwap | None:
    """The compiled swap on ``comm`` (an mpi4py communicator of two ranks), or None."""
    # (a stand-in communicator of a test must not start MPI in its process)
    if (not ENABLED or not type(comm).__module__.startswith("mpi4py")
            or comm.Get_size() != 2):
        return None
    from mpi4py import MPI

    if not isinstance(comm, MPI.Comm):
        return None
    library = _mpi_library()
    if library is None:
        return None
    return _compiled_swap(library, int(MPI._handleof(comm)))


def _mpi_library() -> str | None:
    """The path of the MPI library this process loaded with mpi4py (Linux: from its maps)."""
    try:
        with open("/proc/self/maps") as maps:
            for line in maps:
                path = line.rsplit(maxsplit=1)[-1]
                if os.path.basename(path).startswith(("libmpi.so", "libmpich.so")):
                    return path
    except OSError:
        pass
    return None


def _handle_type(size: int) -> type:
    """The ctypes type of an MPI handle of ``size`` bytes (an int in MPICH, a pointer in
    Open MPI)."""
    return ctypes.c_int if size == ctypes.sizeof(ctypes.c_int) else ctypes.c_void_p


@functools.cache
def _compiled_swap(library: str, comm_handle: int) -> CompiledSwap:
    from mpi4py import MPI
    from numba import njit

    lib = ctypes.CDLL(library)
    comm_t = _handle_type(MPI._sizeof(MPI.Comm))
    type_t = _handle_type(MPI._sizeof(MPI.Datatype))
    sendrecv = lib.MPI_Sendrecv
    sendrecv.restype = ctypes.c_int
    sendrecv.argtypes = [ctypes.c_void_p, ctypes.c_int, type_t, ctypes.c_int, ctypes.c_int,
                         ctypes.c_void_p, ctypes.c_int, type_t, ctypes.c_int, ctypes.c_int,
                         comm_t, ctypes.c_void_p]
    wtime = lib.MPI_Wtime
    wtime.restype = ctypes.c_double
    wtime.argtypes = []
    double, tag = int(MPI._handleof(MPI.DOUBLE)), SWAP_TAG

    @njit(cache=False)
    def swap(send, recv, other, status):
        """Send ``send`` (float64, C-contiguous) to rank ``other``; receive into ``recv``
        (``status``: int32, ``status_ints`` long)."""
        err = sendrecv(send.ctypes.data, send.size, double, other, tag,
                       recv.ctypes.data, recv.size, double, other, tag,
                       comm_handle, status.ctypes.data)
        if err != 0:
            raise RuntimeError("MPI_Sendrecv of the ghost rows failed")

    @njit(cache=False)
    def clock():
        """MPI_Wtime, s."""
        return wtime()

    return CompiledSwap(swap, clock, MPI._sizeof(MPI.Status) // 4 + 1)
