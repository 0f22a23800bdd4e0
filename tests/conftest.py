"""Shared pytest set-up.

Guard: a test that starts ``mpiexec`` must carry ``@pytest.mark.mpi``. For every test
without the marker, ``SEGSIM_MPIEXEC`` (solver.parallel.launch.mpiexec_path) points at a
wrapper that notes each start and then runs the real mpiexec, in this process and in any
``segsim run`` it starts; the test fails at teardown if the wrapper ran. (A module-scoped
fixture that launches, set up before this fixture, is not seen.)
"""

from __future__ import annotations

import os

# Numba threads: the suite runs on 2 cores and MPI tests start their own ranks. Set before
# anything below imports numba.
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import stat
from pathlib import Path

import pytest

from solver.parallel.launch import MPIEXEC_ENV, mpiexec_path


@pytest.fixture(autouse=True)
def _mpiexec_needs_the_mpi_marker(request, tmp_path_factory, monkeypatch):
    if request.node.get_closest_marker("mpi") is not None or MPIEXEC_ENV in os.environ:
        yield
        return
    d = tmp_path_factory.mktemp("mpiexec-guard")
    log = d / "started"
    wrapper = d / "mpiexec"
    wrapper.write_text(f'#!/bin/sh\nprintf "%s\\n" "$*" >> "{log}"\n'
                       f'exec "{mpiexec_path()}" "$@"\n')
    wrapper.chmod(wrapper.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv(MPIEXEC_ENV, str(wrapper))
    yield
    if Path(log).exists():
        pytest.fail(f"{request.node.nodeid} started mpiexec ({log.read_text().strip()}) but "
                    "has no @pytest.mark.mpi")


#: The test directories whose modules each get a bed cache of their own (_own_bed_cache).
OWN_BED_CACHE = ("sweep", "service")


@pytest.fixture(scope="module", autouse=True)
def _own_bed_cache(request, tmp_path_factory):
    """Each module of tests/sweep and tests/service a bed cache of its own
    (``SEGSIM_CACHE``, which ``segsim run``, sweeps and the service share), so that they
    neither touch ~/.cache nor find beds another module settled."""
    if request.path.parent.name not in OWN_BED_CACHE:
        yield
        return
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SEGSIM_CACHE", str(tmp_path_factory.mktemp("bed-cache")))
        yield
