"""The case task on its own (solver.sweep.tasks), without a cluster: a cancel that comes
before ``segsim run`` has its SIGTERM handler is a cancel, not a failed run."""

from __future__ import annotations

import os

import pytest

from solver.sweep import tasks as T
from tests.cases.tiny_case import TINY_FLOW


@pytest.mark.mpi   # should the SIGTERM come late, the run gets as far as mpiexec
def test_a_cancel_at_the_start_is_cancelled_not_failed(tmp_path):
    """The STOP file is there when the task's ``segsim run`` starts (the request came a
    moment after the task began: a case whose bed is cached starts at once), so the
    task's SIGTERM reaches the run before Python has installed its handler and the run
    dies of it, exit -15: that is the cancel the task asked for."""
    d = tmp_path / "case"
    d.mkdir()
    fd = os.open(d / T.LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        (d / T.STOP).write_text("cancel")
        code = T._run(TINY_FLOW, d, str(tmp_path / "cache"), 1, 1, False, fd)
    finally:
        os.close(fd)
    assert code in T.EXIT_INTERRUPTED, code
