"""deploy/local: start.sh really starts a scheduler and one worker with its MPI_SLOTS, a
task round-trips through them, and stop.sh really stops them (docs/deploy.md)."""

from __future__ import annotations

import os
import socket
import stat
import subprocess
import sys
from pathlib import Path

import psutil
import pytest

LOCAL = Path(__file__).resolve().parents[2] / "deploy" / "local"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _gone(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


@pytest.fixture
def run_dir(tmp_path):
    """A run directory; whatever start.sh left there is stopped afterwards, whatever the
    test's outcome."""
    d = tmp_path / "run"
    yield d
    if d.is_dir():
        subprocess.run([str(LOCAL / "stop.sh"), str(d)], capture_output=True, timeout=60)


@pytest.mark.timeout(90)
def test_start_submit_stop(run_dir, tmp_path):
    from distributed import Client

    # `segsim serve` does not exist (a stand-in whose `serve --help` fails): with
    # SEGSIM_API=auto the script must leave the API alone.
    no_serve = tmp_path / "segsim"
    no_serve.write_text("#!/bin/sh\nexit 2\n")
    no_serve.chmod(no_serve.stat().st_mode | stat.S_IXUSR)
    port = _free_port()
    env = {**os.environ, "SEGSIM_SCHEDULER_PORT": str(port), "SEGSIM_WORKER_SLOTS": "1",
           "SEGSIM_PYTHON": sys.executable, "SEGSIM_CLI": str(no_serve), "SEGSIM_API": "auto",
           "SEGSIM_START_TIMEOUT": "40", "SEGSIM_STOP_GRACE": "10"}
    env.pop("SEGSIM_DASHBOARD_PORT", None)
    started = subprocess.run([str(LOCAL / "start.sh"), str(run_dir)], env=env,
                             capture_output=True, text=True, timeout=60)
    assert started.returncode == 0, started.stderr
    addr = started.stdout.strip()
    assert addr == f"tcp://127.0.0.1:{port}"          # stdout is the address alone
    assert (run_dir / "scheduler.address").read_text().strip() == addr
    assert "api        not started" in started.stderr
    assert not (run_dir / "api.pid").exists()

    pids = {name: int((run_dir / f"{name}.pid").read_text()) for name in ("scheduler", "worker")}
    worker_tree = [p.pid for p in psutil.Process(pids["worker"]).children(recursive=True)]
    assert worker_tree                                  # the nanny's worker process

    with Client(addr, timeout=20) as client:
        workers = list(client.scheduler_info(n_workers=-1)["workers"].values())
        assert len(workers) == 1
        assert workers[0]["resources"] == {"MPI_SLOTS": 1}
        assert workers[0]["nthreads"] == 1
        assert client.submit(lambda: 1 + 1, resources={"MPI_SLOTS": 1}).result(timeout=20) == 2

    # Started twice from the same directory: refused, the running cluster untouched.
    again = subprocess.run([str(LOCAL / "start.sh"), str(run_dir)], env=env,
                           capture_output=True, text=True, timeout=60)
    assert again.returncode != 0 and "already running" in again.stderr
    assert not _gone(pids["scheduler"]) and not _gone(pids["worker"])

    stopped = subprocess.run([str(LOCAL / "stop.sh"), str(run_dir)], env=env,
                             capture_output=True, text=True, timeout=60)
    assert stopped.returncode == 0, stopped.stderr
    for name, pid in pids.items():
        assert _gone(pid), f"{name} (pid {pid}) still running"
        assert f"stopped {name} (pid {pid}" in stopped.stderr
    assert all(_gone(pid) for pid in worker_tree)
    assert not list(run_dir.glob("*.pid"))

    # Nothing left to stop: says so, and succeeds.
    again = subprocess.run([str(LOCAL / "stop.sh"), str(run_dir)], env=env,
                           capture_output=True, text=True, timeout=60)
    assert again.returncode == 0 and "nothing was running" in again.stderr
