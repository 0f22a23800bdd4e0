"""Fixtures of the service tests: a real LocalCluster and apps over it; ``segsim serve``
as a real uvicorn process against real ``dask scheduler`` and ``dask worker`` processes.
(Their request body is the tiny case of tests/cases/tiny_case.py.)"""

from __future__ import annotations

import os
import socket
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from tests.dask_processes import Cluster, start, stop

#: The queue of the shared ``segsim serve`` (test_e2e.py's load test fills it).
MAX_QUEUED = 12


def wait_for(predicate: Callable[[], Any], timeout: float, what: str, every: float = 0.2):
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(every)


@pytest.fixture(scope="session")
def dask_cluster():
    """A real LocalCluster: one worker, 2 threads, MPI_SLOTS 2 (as the service's own)."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=2, processes=True,
                      resources={"MPI_SLOTS": 2}, dashboard_address=None) as cluster:
        yield cluster


@pytest.fixture
def make_client(tmp_path, dask_cluster):
    """``make_client(**settings)``: a TestClient over a fresh app on the LocalCluster (the
    lifespan runs, so the service's Dask client connects); closed at the end."""
    from fastapi.testclient import TestClient

    from service.app import create_app
    from service.settings import Settings

    made = []

    def make(**settings: Any) -> TestClient:
        settings.setdefault("data", tmp_path / "data")
        settings.setdefault("scheduler", dask_cluster.scheduler_address)
        client = TestClient(create_app(Settings(**settings)))
        client.__enter__()
        made.append(client)
        return client

    yield make
    for c in made:
        c.__exit__(None, None, None)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def serving(d: Path, env: dict[str, str] | None = None, slots: int = 2
            ) -> Iterator[tuple[str, Path, Cluster]]:
    """(base URL, data directory, the cluster): a scheduler, one worker of ``slots`` MPI
    slots, and ``segsim serve`` on a free loopback port with ``env`` (SEGSIM_* settings)
    beside the environment; all stopped at the end."""
    cluster = Cluster(d)
    cluster.worker("w", slots)
    port = free_port()
    serve = start([sys.executable, "-m", "solver.cli", "serve", "--port", str(port),
                   "--scheduler", cluster.address, "--data", str(d / "data")],
                  d / "serve.log", env={**os.environ, **(env or {})})
    url = f"http://127.0.0.1:{port}"

    def up() -> bool:
        import httpx

        try:
            return httpx.get(f"{url}/health", timeout=2).json()["status"] == "ok"
        except (httpx.HTTPError, ValueError):
            assert serve.poll() is None, (d / "serve.log").read_text()
            return False

    try:
        wait_for(up, 90, "the service to come up", every=0.3)
        yield url, d / "data", cluster
    finally:
        stop([serve])
        cluster.close()


@pytest.fixture(scope="session")
def server(tmp_path_factory):
    """The shared ``segsim serve`` of the end-to-end and client tests: one worker of 2
    slots, a queue of ``MAX_QUEUED``."""
    with serving(tmp_path_factory.mktemp("e2e"), {"SEGSIM_MAX_QUEUED": str(MAX_QUEUED)}) as s:
        yield s
