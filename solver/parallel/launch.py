"""Start a Python module under the MPI of the installed ``mpich`` wheel.

Two platform facts shape this (see docs/internals.md):
- the ``mpiexec`` to use is the one beside ``sys.executable``; a system ``mpiexec`` of
  another MPI fails with these wheels;
- MPICH busy-polls, so with more ranks than cores every rank must yield
  (``MPIR_CVAR_ENABLE_HEAVY_YIELD=1``; ``SEGSIM_MPI_HEAVY_YIELD=1`` forces it, ``=0``
  forbids it), and numba threads per rank are capped so that ranks x threads <= cores.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

_INHERITED_MPI_PREFIXES = ("PMI_", "PMIX_", "HYDRA_", "OMPI_", "MPIR_CVAR_")


def mpiexec_path() -> str:
    """The ``mpiexec`` that belongs to this interpreter's MPI wheel."""
    candidate = Path(sys.executable).parent / "mpiexec"
    if not candidate.exists():
        raise FileNotFoundError(
            f"no mpiexec beside {sys.executable}; install the 'mpich' wheel "
            "(pip install mpich) into this environment"
        )
    return str(candidate)


def mpi_env(ranks: int, threads_per_rank: int | None = None) -> dict[str, str]:
    """Environment for ``ranks`` MPI processes on this machine."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(_INHERITED_MPI_PREFIXES)}
    cores = os.cpu_count() or 1
    if threads_per_rank is None:
        threads_per_rank = max(1, cores // ranks)
    env["NUMBA_NUM_THREADS"] = str(threads_per_rank)
    env["OMP_NUM_THREADS"] = str(threads_per_rank)
    # SEGSIM_MPI_HEAVY_YIELD=1 forces yielding, e.g. on a machine shared with other jobs.
    forced = os.environ.get("SEGSIM_MPI_HEAVY_YIELD")
    if forced == "1" or (forced is None and ranks * threads_per_rank > cores):
        env["MPIR_CVAR_ENABLE_HEAVY_YIELD"] = "1"
    return env


def run_mpi(module_args: list[str], ranks: int, *, timeout: float | None = None,
            threads_per_rank: int | None = None, check: bool = True,
            capture: bool = True) -> subprocess.CompletedProcess:
    """Run ``python -m <module_args...>`` on ``ranks`` MPI ranks and wait for it."""
    cmd = [mpiexec_path(), "-n", str(ranks), sys.executable, "-m", *module_args]
    proc = subprocess.run(cmd, env=mpi_env(ranks, threads_per_rank), timeout=timeout,
                          capture_output=capture, text=True)
    if check and proc.returncode != 0:
        raise RuntimeError(
            f"MPI run failed ({proc.returncode}): {' '.join(cmd)}\n"
            f"--- stdout ---\n{proc.stdout}\n--- stderr ---\n{proc.stderr}"
        )
    return proc
