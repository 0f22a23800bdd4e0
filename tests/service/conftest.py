"""Fixtures of the service tests: a real LocalCluster and apps over it. (Their request
body is the tiny case of tests/cases/tiny_case.py.)"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import pytest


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
