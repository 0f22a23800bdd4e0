"""``segsim run --resume``: a killed run continues from its last checkpoint.

A real run is killed (SIGKILL of rank 0, injected through a test-only sitecustomize as in
test_case_run.py) after a checkpoint and after one more snapshot, then resumed. The finished
``particles.h5`` must hold every snapshot once, in order, and on the same rank count equal
an uninterrupted run of the same case (to 1e-10 relative; it is in fact bit for bit, since
the checkpoint holds the whole state and the uninterrupted run rebuilds its lists at the
checkpoint too). Bad resumes exit 2 and leave the directory as it was.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from solver.io.checkpoint import CHECKPOINT, read_checkpoint
from solver.io.snapshots import read_snapshot, snapshot_times

# 200 particles settling in a short 20 mm pipe: contacts with springs and wall springs
# exist at the checkpoint (t = 0.03 s). Checks every 5 ms, snapshots every 10 ms.
CASE = """
[case]
name = "resumable"

[geometry]
pipe_diameter = 0.02
pipe_length = 0.03

[[species]]
name = "S"
diameter = 0.002
density = 2000.0
count = 150

[[species]]
name = "L"
diameter = 0.003
density = 2000.0
count = 50

[contact]
k_n = 5000.0
restitution = {e}
friction = 0.5

[run]
end_time = 0.06
snapshot_interval = 0.01
checkpoint_interval = 0.03
seed = 3
"""

KILL = """
# Test-only fault injection, loaded by every rank through PYTHONPATH: rank 0 is killed
# (SIGKILL: no clean-up of any kind) in its {after}th call of DemSystem.run.
import os
import signal

from solver.dem import system as _system

_run = _system.DemSystem.run
_calls = [0]


def _killed_run(self, n_steps):
    _calls[0] += 1
    if _calls[0] >= {after} and self.topo.rank == 0:
        os.kill(os.getpid(), signal.SIGKILL)
    return _run(self, n_steps)


_system.DemSystem.run = _killed_run
"""
# Killed in the 9th check (t 0.040 -> 0.045 s): the checkpoint is at 0.03 s, after the
# 4th snapshot; the 5th (0.04 s) was written after it and must be dropped on resume.
KILL_AT = 9
TIMES = np.arange(7) * 0.01


def segsim_run(*args: str, cwd: Path, env: dict[str, str] | None = None
               ) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "solver.cli", "run", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=180, env=env)


def files(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    """Case file, hook, and the uninterrupted and killed runs on 1 and 2 ranks."""
    import os

    root = tmp_path_factory.mktemp("resume")
    (root / "case.toml").write_text(CASE.format(e=0.5))
    (root / "other.toml").write_text(CASE.format(e=0.9))
    (root / "hook").mkdir()
    (root / "hook" / "sitecustomize.py").write_text(KILL.format(after=KILL_AT))
    env = {**os.environ, "PYTHONPATH": str(root / "hook")}
    for ranks in ("1", "2"):
        proc = segsim_run("case.toml", "--ranks", ranks, "--out", f"ref{ranks}", cwd=root)
        assert proc.returncode == 0, proc.stderr
        proc = segsim_run("case.toml", "--ranks", ranks, "--out", f"killed{ranks}", cwd=root,
                          env=env)
        assert proc.returncode == 1, proc.stderr
    return root


def fresh_copy(work: Path, name: str, to: str) -> Path:
    dst = work / to
    shutil.rmtree(dst, ignore_errors=True)
    shutil.copytree(work / name, dst)
    return dst


def check_finished(out: Path, ranks_resumed_from: int) -> None:
    assert sorted(p.name for p in out.iterdir()) == ["case.toml", "particles.h5",
                                                     "summary.json"]
    times = snapshot_times(out / "particles.h5")
    assert len(times) == len(TIMES) and np.all(np.diff(times) > 0)   # once each, in order
    np.testing.assert_allclose(times, TIMES, atol=1e-5)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_snapshots"] == len(TIMES) and summary["n_particles"] == 200
    assert summary["resumed_from"]["time_s"] == pytest.approx(0.03, abs=1e-5)
    assert summary["resumed_from"]["ranks"] == ranks_resumed_from
    for i in range(len(TIMES)):
        snap = read_snapshot(out / "particles.h5", i)
        assert np.array_equal(snap["gid"], np.arange(200))


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@pytest.mark.mpi
def test_the_killed_run_left_a_checkpoint_with_springs(work):
    out = work / "killed1"
    assert sorted(p.name for p in out.iterdir()) == ["case.toml", CHECKPOINT,
                                                     "particles.h5.partial"]
    state, meta = read_checkpoint(out / CHECKPOINT)
    assert meta["time"] == pytest.approx(0.03, abs=1e-5) and meta["n_snapshots"] == 4
    assert state.n_particles == 200
    # Tangential springs (particle-particle and wall) are part of the state.
    assert state.fields["partner_n"].max() > 0 and np.abs(state.fields["slot_hist"]).max() > 0
    assert len(snapshot_times(out / "particles.h5.partial")) == 5   # one past the checkpoint


@pytest.mark.mpi
@pytest.mark.parametrize("ranks", ["1", "2"])
def test_resume_equals_the_uninterrupted_run(work, ranks):
    out = fresh_copy(work, f"killed{ranks}", f"resumed{ranks}")
    proc = segsim_run("case.toml", "--ranks", ranks, "--out", str(out), "--resume", cwd=work)
    assert proc.returncode == 0, proc.stderr
    assert "resuming case 'resumable'" in proc.stderr
    check_finished(out, int(ranks))
    ref = work / f"ref{ranks}" / "particles.h5"
    for i in range(len(TIMES)):
        got, want = read_snapshot(out / "particles.h5", i), read_snapshot(ref, i)
        assert got["step"] == want["step"]
        for k in ("pos", "vel", "omega"):
            # omega is exactly 0 at t = 0: compare absolutely there
            assert np.max(np.abs(got[k] - want[k])) <= 1e-10 * max(np.max(np.abs(want[k])),
                                                                  1e-30), (i, k)


@pytest.mark.mpi
def test_resume_on_another_rank_count(work):
    # Killed on 2 ranks, resumed on 1: the particles are redistributed with all their
    # state. Summation order then differs (as between any 1- and 2-rank runs), so the
    # chaotic bed drifts from the 2-rank run; 10 ms after the checkpoint it is still close.
    out = fresh_copy(work, "killed2", "resumed2to1")
    proc = segsim_run("case.toml", "--ranks", "1", "--out", str(out), "--resume", cwd=work)
    assert proc.returncode == 0, proc.stderr
    check_finished(out, 2)
    after = read_snapshot(out / "particles.h5", 4)
    want = read_snapshot(work / "ref2" / "particles.h5", 4)
    assert rel(after["pos"], want["pos"]) < 1e-9


@pytest.mark.mpi
def test_without_resume_an_unfinished_run_is_not_replaced(work):
    out = fresh_copy(work, "killed1", "norerun")
    before = files(out)
    proc = segsim_run("case.toml", "--ranks", "1", "--out", str(out), cwd=work)
    assert proc.returncode == 2
    assert "unfinished run" in proc.stderr and "--resume" in proc.stderr
    assert files(out) == before


@pytest.mark.mpi
def test_resume_errors_exit_2_and_write_nothing(work):
    # no checkpoint: a directory that does not exist, and a finished run
    proc = segsim_run("case.toml", "--out", "nothing-here", "--resume", cwd=work)
    assert proc.returncode == 2 and "no checkpoint to resume from" in proc.stderr
    assert not (work / "nothing-here").exists()
    before = files(work / "ref1")
    proc = segsim_run("case.toml", "--out", "ref1", "--resume", cwd=work)
    assert proc.returncode == 2 and "no checkpoint" in proc.stderr
    assert files(work / "ref1") == before
    # the checkpoint of another case
    out = fresh_copy(work, "killed1", "othercase")
    before = files(out)
    proc = segsim_run("other.toml", "--out", str(out), "--resume", cwd=work)
    assert proc.returncode == 2
    assert "belongs to another case" in proc.stderr and "contact.restitution" in proc.stderr
    assert files(out) == before
