"""A sweep on real ``dask scheduler`` and ``dask worker`` processes on loopback: cases go
only to workers with enough MPI slots, and a worker killed in the middle of a case is
replaced, the case resumes from its checkpoint and ends with the numbers of an
uninterrupted run."""

from __future__ import annotations

import json
import os
import signal
import threading
import time

import numpy as np
import psutil
import pytest

from solver.io.metrics import VARIABLES, read_metrics
from solver.sweep import load_sweep, run_sweep
from solver.sweep.runner import case_dir
from tests.dask_processes import Cluster
from tests.sweep.conftest import write_sweep

pytestmark = pytest.mark.mpi


@pytest.fixture
def cluster(tmp_path):
    c = Cluster(tmp_path)
    yield c
    c.close()


def test_a_two_rank_case_goes_only_to_a_worker_with_two_slots(cluster, tmp_path):
    cluster.worker("one", 1)
    cluster.worker("two", 2)
    client = cluster.client(2)
    try:
        slots = {w["name"]: (addr, w["resources"]["MPI_SLOTS"])
                 for addr, w in client.scheduler_info(n_workers=-1)["workers"].items()}
        path = write_sweep(tmp_path / "s", """
[sweep]
name = "two-ranks"
base = "base.toml"
ranks = 2

[[axis]]
field = "drive.u0"
values = [0.1, 0.2]
""")
        result = run_sweep(path, tmp_path / "out", client, progress=False)
    finally:
        client.close()
    assert result.ok, result.results
    workers = {r["worker"] for r in result.results.values()}
    assert workers == {slots["two"][0]}
    for case in load_sweep(path).cases:   # and they did run on 2 ranks
        summary = json.loads((case_dir(tmp_path / "out", case) / "out" /
                              "summary.json").read_text())
        assert summary["ranks"] == 2


def test_a_killed_worker_is_replaced_and_the_case_resumes(cluster, tmp_path):
    """SIGKILL to the worker process (its nanny restarts it) once the case has a
    checkpoint: the scheduler reschedules the task, the new attempt waits for the old
    run to stop, resumes it, and the metrics equal an uninterrupted run's.

    The case's ranks are stopped (SIGSTOP) before the kill and continued only after the
    orphaned launcher has had time to pass its SIGTERM on: a run this short (about 3 s on
    one rank) could otherwise reach its end between the kill and the SIGTERM, and finish
    instead of being interrupted (a CI run saw exactly that)."""
    cluster.worker("w", 1)
    client = cluster.client(1)
    body = """
[sweep]
name = "killed"
base = "base.toml"
ranks = 1                 # the worker has one slot

[set]
"run.periods" = 0.6

[[axis]]
field = "drive.u0"
values = [0.15]
"""
    path = write_sweep(tmp_path / "s", body)
    sweep = load_sweep(path)
    out = tmp_path / "out"
    run = case_dir(out, sweep.cases[0]) / "out"
    killed: list[int] = []

    def kill_when_checkpointed() -> None:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            if (run / "checkpoint.h5").is_file():
                break
            time.sleep(0.05)
        pids = client.run(os.getpid)   # the worker processes, not their nannies
        for pid in pids.values():
            # the leaves under the worker: the ranks (the launcher and mpiexec have children)
            ranks = [p for p in psutil.Process(pid).children(recursive=True)
                     if not p.children()]
            for rank in ranks:
                rank.send_signal(signal.SIGSTOP)
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)
            time.sleep(3.0)   # the launcher notices its parent gone within 1 s
            for rank in ranks:
                rank.send_signal(signal.SIGCONT)

    killer = threading.Thread(target=kill_when_checkpointed, daemon=True)
    try:
        killer.start()
        result = run_sweep(sweep, out, client, progress=False)
        killer.join(timeout=30)
    finally:
        client.close()
    assert killed, "the worker was never killed"
    assert result.ok, result.results
    log = (run.parent / "run.log").read_text()
    assert log.count("$ ") == 2 and "--resume" in log.split("$ ")[-1]
    assert json.loads((run / "summary.json").read_text())["resumed_from"] is not None

    # the same case uninterrupted, in a sweep directory of its own on a local cluster
    reference = run_sweep(load_sweep(write_sweep(tmp_path / "r", body)), tmp_path / "ref",
                          progress=False)
    assert reference.ok
    ref = read_metrics(case_dir(tmp_path / "ref", sweep.cases[0]) / "out" / "metrics.zarr")
    got = read_metrics(run / "metrics.zarr")
    for name in ("time", *VARIABLES):
        np.testing.assert_array_equal(got[name], ref[name], err_msg=name)
