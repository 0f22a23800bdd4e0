"""Real ``dask scheduler`` and ``dask worker`` processes on loopback, for the tests that
need them (sweeps on a cluster, the service end to end)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path


def start(args: list[str], log: Path, env: dict[str, str] | None = None) -> subprocess.Popen:
    """``args`` as a process group of its own, its output to ``log``."""
    return subprocess.Popen(args, stdout=log.open("w"), stderr=subprocess.STDOUT,
                            start_new_session=True, env=env)


def stop(procs: list[subprocess.Popen]) -> None:
    """SIGTERM to each process group (last started first), SIGKILL after 20 s."""
    for p in reversed(procs):
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)


class Cluster:
    """A scheduler and named workers, each a process group of its own."""

    def __init__(self, d: Path):
        self.d, self.procs = d, []
        self.file = d / "scheduler.json"
        self.procs.append(start([sys.executable, "-m", "distributed.cli.dask_scheduler",
                                 "--scheduler-file", str(self.file), "--host", "127.0.0.1",
                                 "--port", "0", "--dashboard-address", ":0"],
                                d / "scheduler.log"))
        deadline = time.monotonic() + 60
        while not self.file.is_file():
            assert time.monotonic() < deadline, (d / "scheduler.log").read_text()
            time.sleep(0.2)

    @property
    def address(self) -> str:
        import json

        return json.loads(self.file.read_text())["address"]

    def worker(self, name: str, slots: int) -> None:
        self.procs.append(start([sys.executable, "-m", "distributed.cli.dask_worker",
                                 "--scheduler-file", str(self.file), "--name", name,
                                 "--nthreads", str(slots), "--resources",
                                 f"MPI_SLOTS={slots}", "--host", "127.0.0.1",
                                 "--no-dashboard"], self.d / f"worker-{name}.log"))

    def client(self, n_workers: int):
        from distributed import Client

        c = Client(scheduler_file=str(self.file), timeout=60)
        c.wait_for_workers(n_workers, timeout=60)
        return c

    def close(self) -> None:
        stop(self.procs)
