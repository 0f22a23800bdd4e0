"""The MPI launcher's environment and a real mpiexec round trip."""

import os
import sys

import pytest

from solver.parallel.launch import MpiexecNotFound, mpi_env, mpiexec_path, run_mpi


def test_mpiexec_is_the_wheels(monkeypatch):
    monkeypatch.delenv("SEGSIM_MPIEXEC", raising=False)
    assert os.path.dirname(mpiexec_path()) == os.path.dirname(sys.executable)


def test_segsim_mpiexec_overrides_the_lookup(tmp_path, monkeypatch):
    monkeypatch.setenv("SEGSIM_MPIEXEC", str(tmp_path / "nowhere"))
    with pytest.raises(MpiexecNotFound, match="no mpiexec SEGSIM_MPIEXEC=.*nowhere"):
        run_mpi(["mpi4py.bench", "helloworld"], 1)   # refused before anything starts
    wrapper = tmp_path / "mpiexec"
    wrapper.write_text("#!/bin/sh\n")
    monkeypatch.setenv("SEGSIM_MPIEXEC", str(wrapper))
    with pytest.raises(MpiexecNotFound, match="is not executable"):
        mpiexec_path()
    wrapper.chmod(0o755)
    assert mpiexec_path() == str(wrapper)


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


def test_threads_per_rank_from_the_environment(monkeypatch):
    """A sweep task beside others on a worker gives its ranks its own share of cores."""
    monkeypatch.setattr(os, "cpu_count", lambda: 8)
    monkeypatch.delenv("SEGSIM_THREADS_PER_RANK", raising=False)
    assert mpi_env(2)["NUMBA_NUM_THREADS"] == "4"
    monkeypatch.setenv("SEGSIM_THREADS_PER_RANK", "1")
    assert mpi_env(2)["NUMBA_NUM_THREADS"] == "1"
    assert mpi_env(2, threads_per_rank=3)["NUMBA_NUM_THREADS"] == "3"   # explicit wins


@pytest.mark.mpi
def test_two_ranks_see_each_other():
    proc = run_mpi(["mpi4py.bench", "helloworld"], 2, timeout=60)
    assert proc.stdout.count("Hello, World!") == 2


@pytest.mark.mpi
def test_a_timeout_stops_the_ranks(tmp_path):
    import subprocess
    import time

    token = f"segsim-timeout-{tmp_path.name}"
    start = time.monotonic()
    with pytest.raises(subprocess.TimeoutExpired):
        run_mpi(["timeit", "-n", "1", "-r", "1", f"import time; time.sleep(60)  # {token}"], 2,
                timeout=2)
    assert time.monotonic() - start < 20
    time.sleep(0.5)
    left = [p for p in os.listdir("/proc") if p.isdigit() and _cmdline_has(p, token)]
    assert not left   # mpiexec passed the SIGTERM on: no rank sleeps on


def _cmdline_has(pid: str, text: str) -> bool:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return text.encode() in f.read()
    except OSError:
        return False
