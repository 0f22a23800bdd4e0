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
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from helpers import sigint_as_at_a_terminal

from solver.io.checkpoint import CHECKPOINT, read_checkpoint
from solver.io.snapshots import read_snapshot, snapshot_times

# 200 particles settling in a short 20 mm pipe: contacts with springs and wall springs
# exist at the checkpoint (t = 0.03 s). Checks every 5 ms, snapshots every 10 ms.
CASE = """
[case]
name = "resumable"

[geometry]
n_cross = 16               # a coarse grid: its wall faces are the walls
n_axial = 24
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
    # a run to a set end keeps the checkpoint at its end, to be extended from
    assert sorted(p.name for p in out.iterdir()) == ["case.toml", CHECKPOINT, "particles.h5",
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
    # no checkpoint: a directory that does not exist; a finished run given no later end
    proc = segsim_run("case.toml", "--out", "nothing-here", "--resume", cwd=work)
    assert proc.returncode == 2 and "no checkpoint to resume from" in proc.stderr
    assert not (work / "nothing-here").exists()
    before = files(work / "ref1")
    proc = segsim_run("case.toml", "--out", "ref1", "--resume", cwd=work)
    assert proc.returncode == 2 and re.search(   # the DEM step's nearest to 0.06 s
        r"the run finished at t = 0\.06\d* s: give a later end to extend it \(--set "
        r"run\.end_time=\.\.\.\)", proc.stderr), proc.stderr
    assert files(work / "ref1") == before
    # the checkpoint of another case
    out = fresh_copy(work, "killed1", "othercase")
    before = files(out)
    proc = segsim_run("other.toml", "--out", str(out), "--resume", cwd=work)
    assert proc.returncode == 2
    assert "belongs to another case" in proc.stderr and "contact.restitution" in proc.stderr
    assert files(out) == before


@pytest.mark.mpi
def test_resume_with_a_missing_short_or_truncated_partial_file_exits_2(work):
    # The checkpoint says 4 snapshots were written before it; particles.h5.partial must
    # hold them. Each damaged copy is refused before anything runs, and left as it was.
    def refused(out: Path, expected: str) -> None:
        before = files(out)
        proc = segsim_run("case.toml", "--out", str(out), "--resume", cwd=work)
        assert proc.returncode == 2, proc.stderr
        assert "--resume" in proc.stderr and expected in proc.stderr, proc.stderr
        assert "particles.h5.partial" in proc.stderr
        assert files(out) == before

    out = fresh_copy(work, "killed1", "nopartial")
    (out / "particles.h5.partial").unlink()
    refused(out, "is missing")

    out = fresh_copy(work, "killed1", "shortpartial")
    with h5py.File(out / "particles.h5.partial", "r+") as f:
        for key in sorted(f["snapshots"])[3:]:   # keep 3 of 5
            del f["snapshots"][key]
    refused(out, "holds 3 snapshots, fewer than the 4 written before the checkpoint")

    out = fresh_copy(work, "killed1", "truncatedpartial")
    partial = out / "particles.h5.partial"
    partial.write_bytes(partial.read_bytes()[: partial.stat().st_size // 2])
    refused(out, "is unreadable")


@pytest.mark.mpi
def test_resume_with_another_time_step_exits_2(work):
    # As if the checkpoint came from a segsim whose default dt differed: the case file
    # (default dt, same hash) now gives another step. Found by check_resume, before anything
    # is written.
    out = fresh_copy(work, "killed1", "otherdt")
    with h5py.File(out / CHECKPOINT, "r+") as f:
        dt = float(f.attrs["dt"])
        f.attrs["dt"] = dt * 1.01
    before = files(out)
    proc = segsim_run("case.toml", "--ranks", "1", "--out", str(out), "--resume", cwd=work)
    assert proc.returncode == 2, proc.stderr
    assert "run.dt" in proc.stderr and f"dt = {dt * 1.01!r} s" in proc.stderr, proc.stderr
    assert f"{dt!r} s" in proc.stderr
    assert files(out) == before


PAUSE = """
# Test-only: rank 0 pauses at the start of its {at}th call of DemSystem.run (after touching
# {flag!r}) until the worker's SIGINT/SIGTERM handler (solver.cases.worker.StopRequest) has
# recorded a signal, so that a signal sent meanwhile arrives at a known step.
import signal
import time
from pathlib import Path

from solver.dem import system as _system

_run = _system.DemSystem.run
_calls = [0]


def _paused_run(self, n_steps):
    _calls[0] += 1
    if _calls[0] == {at} and self.topo.rank == 0:
        Path({flag!r}).touch()
        handler = signal.getsignal(signal.SIGINT)
        deadline = time.monotonic() + 120
        while getattr(handler, "signum", None) is None and time.monotonic() < deadline:
            time.sleep(0.01)
    return _run(self, n_steps)


_system.DemSystem.run = _paused_run
"""


def processes_mentioning(text: str) -> list[str]:
    """Command lines of the live processes that contain ``text``."""
    found = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode("utf-8", "replace")
            except OSError:
                continue
            if text in cmd:
                found.append(cmd)
    return found


@pytest.mark.mpi
@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)],
                         ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_run_stops_cleanly_and_resumes(work, sig, code):
    # Paused in the 9th check (t 0.040 -> 0.045 s), after the checkpoint at 0.03 s, and
    # signalled there: SIGINT to the whole process group, as a terminal's Ctrl-C is;
    # SIGTERM to `segsim run` alone, as a service would stop it.
    out, flag, hook = (work / f"{w}-{sig.name}" for w in ("interrupted", "paused", "hook"))
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(PAUSE.format(at=KILL_AT, flag=str(flag)))
    env = {**os.environ, "PYTHONPATH": str(hook)}
    proc = subprocess.Popen([sys.executable, "-m", "solver.cli", "run", "case.toml", "--ranks",
                             "2", "--out", str(out)], cwd=work, env=env, text=True,
                            stderr=subprocess.PIPE, start_new_session=True,
                            preexec_fn=sigint_as_at_a_terminal)
    deadline = time.monotonic() + 120
    while not flag.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert flag.exists(), proc.communicate()[1]
    if sig == signal.SIGINT:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    deadline = time.monotonic() + 10
    while processes_mentioning(str(out)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not processes_mentioning(str(out))   # no rank left running
    _, meta = read_checkpoint(out / CHECKPOINT)
    assert meta["time"] == pytest.approx(0.03, abs=1e-5)
    assert f"continue it with --resume (from its checkpoint at t = {meta['time']:.6g} s)" in err

    # Stopped together at the end of that check: the partial file closed cleanly with the
    # snapshots up to 0.04 s, the checkpoint of 0.03 s as it was, and the reason.
    assert sorted(p.name for p in out.iterdir()) == ["case.toml", CHECKPOINT, "error.json",
                                                     "particles.h5.partial"]
    np.testing.assert_allclose(snapshot_times(out / "particles.h5.partial"), TIMES[:5],
                               atol=1e-5)
    with h5py.File(out / "particles.h5.partial") as f:
        assert not bool(f.attrs["complete"])
    report = json.loads((out / "error.json").read_text())
    assert report["status"] == "interrupted" and report["exit_code"] == code
    assert report["signal"] == sig.name and report["traceback"] is None
    assert report["time_s"] == pytest.approx(0.045, abs=1e-5)
    assert report["step"] == round(KILL_AT * 0.005 / meta["dt"])
    assert report["checkpoint_time_s"] == meta["time"]
    if sig != signal.SIGINT:
        return

    # --resume continues it (and removes the report): as if never interrupted.
    proc2 = segsim_run("case.toml", "--ranks", "2", "--out", str(out), "--resume", cwd=work)
    assert proc2.returncode == 0, proc2.stderr
    check_finished(out, 2)   # exactly case.toml, particles.h5, summary.json
    ref = work / "ref2" / "particles.h5"
    for i in range(len(TIMES)):
        got, want = read_snapshot(out / "particles.h5", i), read_snapshot(ref, i)
        assert got["step"] == want["step"]
        assert np.max(np.abs(got["pos"] - want["pos"])) <= 1e-10 * np.max(np.abs(want["pos"]))
