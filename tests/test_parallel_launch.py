"""The MPI launcher's environment and a real mpiexec round trip."""

import os
import sys

import pytest

from solver.parallel.launch import mpi_env, mpiexec_path, run_mpi


def test_mpiexec_is_the_wheels():
    assert os.path.dirname(mpiexec_path()) == os.path.dirname(sys.executable)


def test_threads_and_yield(monkeypatch):
    monkeypatch.delenv("SEGSIM_MPI_HEAVY_YIELD", raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    monkeypatch.setenv("PMI_RANK", "3")
    env = mpi_env(4)
    assert env["NUMBA_NUM_THREADS"] == "1"
    assert env["MPIR_CVAR_ENABLE_HEAVY_YIELD"] == "1"      # 4 ranks on 2 cores
    assert "PMI_RANK" not in env                          # an outer launcher's variables go
    assert "MPIR_CVAR_ENABLE_HEAVY_YIELD" not in mpi_env(2)
    monkeypatch.setenv("SEGSIM_MPI_HEAVY_YIELD", "1")
    assert mpi_env(2)["MPIR_CVAR_ENABLE_HEAVY_YIELD"] == "1"
    monkeypatch.setenv("SEGSIM_MPI_HEAVY_YIELD", "0")
    assert "MPIR_CVAR_ENABLE_HEAVY_YIELD" not in mpi_env(4)


@pytest.mark.mpi
def test_two_ranks_see_each_other():
    proc = run_mpi(["mpi4py.bench", "helloworld"], 2, timeout=60)
    assert proc.stdout.count("Hello, World!") == 2
