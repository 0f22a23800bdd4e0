"""``segsim run`` end to end, through the real CLI in a subprocess.

Bad cases must fail with exit code 2, name the field, and create nothing; a tiny real run on
1 and 2 ranks must leave a complete, readable particles.h5 with the right particle count.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from solver.io.snapshots import read_snapshot, snapshot_times

TINY = """
[case]
name = "tiny"

[geometry]
{geometry}
[[species]]
name = "S"
diameter = 0.002
density = 2000.0
count = {n_s}

[[species]]
name = "L"
diameter = 0.003
density = 2000.0
count = {n_l}

[contact]
k_n = 5000.0
restitution = {e}
friction = 0.5

[run]
end_time = 0.01
snapshot_interval = 0.0025
seed = 3
"""


# A coarse grid (its wall faces are the walls): generated in 0.1 s, not the default's 3 s.
COARSE = "n_cross = 16\nn_axial = 24\n"


def write_case(path: Path, n_s: int = 24, n_l: int = 12, e: float = 0.5, extra: str = "",
               geometry: str = COARSE) -> Path:
    path.write_text(TINY.format(n_s=n_s, n_l=n_l, e=e, geometry=geometry) + extra)
    return path


def segsim_run(*args: str, cwd: Path, timeout: float = 120, python: str = sys.executable,
               env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([python, "-m", "solver.cli", "run", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout, env=env)


def tree(d: Path) -> dict[str, bytes]:
    """Every file under ``d`` (relative path -> contents)."""
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


@pytest.mark.parametrize(("kw", "extra", "expected"), [
    ({"e": 1.5}, "", "contact.restitution: must be <= 1"),
    ({"n_s": 60_000}, "", "species: "),
    ({}, "\n[output]\ndirectory = 'x'\n", "output.directory: unknown field"),
    ({"geometry": "wall_faces_around = 64\n"}, "", "geometry.wall_faces_around: removed"),
])
def test_bad_case_exits_2_names_field_and_writes_nothing(tmp_path, kw, extra, expected):
    case = write_case(tmp_path / "bad.toml", extra=extra, **kw)
    before = sorted(p.name for p in tmp_path.iterdir())
    proc = segsim_run(str(case), "--out", "out", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert expected in proc.stderr
    assert str(case) in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == before   # no out/, no runs/


def test_bad_toml_exits_2(tmp_path):
    case = tmp_path / "broken.toml"
    case.write_text("[case\nname = 'x'\n")
    proc = segsim_run(str(case), cwd=tmp_path)
    assert proc.returncode == 2 and "invalid TOML" in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.toml"]


@pytest.mark.parametrize("sub", ["", "sub"])
def test_output_path_that_is_a_file_exits_2_and_writes_nothing(tmp_path, sub):
    # --out names a file, or a directory inside a file (mkdir would fail mid-run)
    case = write_case(tmp_path / "case.toml")
    target = tmp_path / "results"
    target.write_text("my notes")
    before = tree(tmp_path)
    out = target / sub if sub else target
    proc = segsim_run(str(case), "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert f"{case}: output: " in proc.stderr and str(out) in proc.stderr
    assert "is not a directory" in proc.stderr
    assert tree(tmp_path) == before


def test_an_error_report_alone_does_not_block_the_directory(tmp_path):
    # A start that failed before writing anything else leaves only error.json: the next
    # run may use the directory (and removes the report when it starts writing).
    from solver.cases.run import check_output_dir
    from solver.cases.schema import load_case

    case = write_case(tmp_path / "case.toml")
    out = tmp_path / "out"
    out.mkdir()
    (out / "error.json").write_text("{}")
    (out / ".error.json.1.tmp").write_text("{")
    spec = load_case(case)
    assert check_output_dir(out, spec, str(case)) == "empty"
    (out / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="is not empty"):
        check_output_dir(out, spec, str(case))


def venv_without_mpiexec(root: Path) -> Path:
    """A venv sharing this one's packages but with no mpiexec in bin/; returns its python."""
    env = root / "venv-without-mpiexec"
    (env / "bin").mkdir(parents=True)
    shutil.copy(Path(sys.prefix) / "pyvenv.cfg", env / "pyvenv.cfg")
    (env / "bin" / "python").symlink_to(Path(sys.executable).resolve())
    (env / "lib").symlink_to(Path(sys.prefix) / "lib")
    return env / "bin" / "python"


# The mpiexec-less environment is a copy of the running venv (CI and the README run in
# .venv, so CI always runs it); from a bare interpreter there is no venv to copy.
@pytest.mark.skipif(sys.prefix == sys.base_prefix,
                    reason="builds its mpiexec-less environment from the running venv")
def test_missing_mpiexec_exits_3_and_writes_nothing(tmp_path):
    python = venv_without_mpiexec(tmp_path / "env")
    case = write_case(tmp_path / "case.toml")
    env = {k: v for k, v in os.environ.items() if k != "SEGSIM_MPIEXEC"}
    before = tree(tmp_path)
    proc = segsim_run(str(case), "--out", "out", cwd=tmp_path, python=str(python), env=env)
    assert proc.returncode == 3, proc.stderr
    assert f"cannot start MPI: no mpiexec beside {python}" in proc.stderr
    assert "pip install mpich" in proc.stderr
    assert tree(tmp_path) == before


@pytest.mark.parametrize("executable", [False, True])
def test_segsim_mpiexec_that_cannot_run_exits_3(tmp_path, monkeypatch, executable):
    case = write_case(tmp_path / "case.toml")
    fake = tmp_path / "bin" / "mpiexec"
    if executable:   # there and executable, but not a program the kernel can start
        fake.parent.mkdir()
        fake.write_bytes(b"\x7fELF-not-really")
        fake.chmod(0o755)
    monkeypatch.setenv("SEGSIM_MPIEXEC", str(fake))
    before = tree(tmp_path)
    proc = segsim_run(str(case), "--out", "out", cwd=tmp_path)
    assert proc.returncode == 3, proc.stderr
    assert "cannot start MPI: " in proc.stderr
    if not executable:
        assert f"no mpiexec SEGSIM_MPIEXEC={fake}" in proc.stderr
    assert tree(tmp_path) == before


def test_foreign_output_dir_is_refused(tmp_path):
    case = write_case(tmp_path / "case.toml")
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    proc = segsim_run(str(case), "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 2 and "is not empty" in proc.stderr
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


@pytest.mark.mpi
def test_mix_that_cannot_be_inserted_exits_2_and_writes_nothing(tmp_path):
    # 2 mm spheres at 45% of a small pipe: below the 64% schema bound, so the case passes
    # validation, but random sequential insertion jams (~38%): the worker must say
    # "species" and create nothing.
    geometry = COARSE + "pipe_diameter = 0.02\npipe_length = 0.02\n"
    case = write_case(tmp_path / "dense.toml", n_s=675, n_l=0, geometry=geometry)
    proc = segsim_run(str(case), "--ranks", "1", "--out", "out", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "species" in proc.stderr
    assert not (tmp_path / "out").exists()


def check_run(out: Path, n: int, ranks: int) -> None:
    # a run to a set end keeps the checkpoint at its end, to be extended from
    assert sorted(p.name for p in out.iterdir()) == ["case.toml", "checkpoint.h5",
                                                     "particles.h5", "summary.json"]
    times = snapshot_times(out / "particles.h5")
    assert times[0] == 0.0 and np.all(np.diff(times) > 0)
    assert len(times) == 5 and times[-1] == pytest.approx(0.01, abs=1e-4)
    with h5py.File(out / "particles.h5") as f:
        assert f.attrs["case_name"] == "tiny" and bool(f.attrs["complete"])
        assert f.attrs["ranks"] == ranks
        assert list(f.attrs["species_names"]) == ["S", "L"]
        for key in f["snapshots"]:
            g = f["snapshots"][key]
            assert g["pos"].shape == (n, 3) and g["vel"].shape == (n, 3)
            assert g["omega"].shape == (n, 3) and g["gid"].shape == (n,)
            assert g["pos"].attrs["units"] == "m"
    last = read_snapshot(out / "particles.h5")
    assert np.array_equal(last["gid"], np.arange(n))
    assert np.all(np.isfinite(last["pos"]))
    assert set(np.unique(last["diameter"])) == {0.002, 0.003}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_particles"] == n and summary["ranks"] == ranks
    assert summary["time_simulated_s"] == pytest.approx(0.01, abs=1e-4)
    assert summary["n_snapshots"] == 5 and summary["final_kinetic_energy_J"] > 0
    assert summary["settle"] is False and summary["settled"] is None
    assert summary["stop_reason"] == "end_time" and summary["settling_time_s"] is None


@pytest.mark.mpi
def test_tiny_run_on_1_then_2_ranks(tmp_path):
    case = write_case(tmp_path / "case.toml")
    out = tmp_path / "out"
    proc = segsim_run(str(case), "--ranks", "1", "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "t 0.010/0.010 s" in proc.stderr   # the progress bar reached the end
    check_run(out, 36, 1)
    assert (out / "case.toml").read_text() == case.read_text()
    first = read_snapshot(out / "particles.h5", 0)

    # The same case again into the same directory: a rerun, said so, and replaced.
    proc = segsim_run(str(case), "--ranks", "2", "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "previous run" in proc.stderr
    check_run(out, 36, 2)
    # Same seed, same insertion, whatever the rank count.
    assert np.array_equal(read_snapshot(out / "particles.h5", 0)["pos"], first["pos"])


@pytest.mark.mpi
def test_default_output_dir_is_runs_case_name(tmp_path):
    case = write_case(tmp_path / "case.toml")
    proc = segsim_run(str(case), "--ranks", "1", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "runs" / "tiny" / "particles.h5").is_file()
    # Another case into that directory is refused, and the run is left as it was.
    other = write_case(tmp_path / "other.toml", e=0.9)
    proc = segsim_run(str(other), "--out", str(tmp_path / "runs" / "tiny"), cwd=tmp_path)
    assert proc.returncode == 2 and "different case" in proc.stderr
    assert (tmp_path / "runs" / "tiny" / "particles.h5").is_file()


CRASH = """
# Test-only fault injection, loaded by every rank through PYTHONPATH: rank {rank} fails in
# its {after}th call of DemSystem.run, after some snapshots were written.
from solver.dem import system as _system

_run = _system.DemSystem.run
_calls = [0]


def _failing_run(self, n_steps):
    _calls[0] += 1
    if _calls[0] >= {after} and self.topo.rank == {rank}:
        raise RuntimeError("injected failure")
    return _run(self, n_steps)


_system.DemSystem.run = _failing_run
"""


@pytest.mark.mpi
@pytest.mark.parametrize("failing_rank", [0, 1])
def test_crash_keeps_a_readable_partial_file(tmp_path, monkeypatch, failing_rank):
    # Rank 0 is the writer; rank 1 failing leaves rank 0 waiting in a collective, so only
    # the Abort stops it. Either way the failing rank's report is in error.json.
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(CRASH.format(after=3, rank=failing_rank))
    monkeypatch.setenv("PYTHONPATH", str(hook))
    case = write_case(tmp_path / "case.toml")
    out = tmp_path / "out"
    proc = segsim_run(str(case), "--ranks", "2", "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == ["case.toml", "error.json",
                                                     "particles.h5.partial"]
    partial = out / "particles.h5.partial"
    times = snapshot_times(partial)
    assert len(times) == 3 and np.all(np.diff(times) > 0)   # t = 0 and two checks
    with h5py.File(partial) as f:
        assert not bool(f.attrs["complete"])

    report = json.loads((out / "error.json").read_text())
    assert report["status"] == "failed" and report["exit_code"] == 1
    assert report["error_type"] == "RuntimeError" and report["message"] == "injected failure"
    assert "RuntimeError: injected failure" in report["traceback"]
    assert "_failing_run" in report["traceback"]     # the frame that raised
    assert report["rank"] == failing_rank and report["ranks"] == 2
    assert report["case"] == "tiny" and report["checkpoint_time_s"] is None
    # It failed at the start of the third check: where the last snapshot was taken.
    last = read_snapshot(partial)
    assert report["time_s"] == last["time"] and report["step"] == last["step"]
    assert not list(out.glob(".error.json.*"))        # no temporary file left
    # segsim run itself reports it, from the file (not from the ranks' stderr)
    assert (f"the run failed on rank {failing_rank} at t = {last['time']:.6g} s "
            f"(step {last['step']}): RuntimeError: injected failure") in proc.stderr
    assert "particles.h5.partial" in proc.stderr, proc.stderr

    if failing_rank == 1:
        return
    # The same case again: a re-run, which must not leave the old report beside its results.
    monkeypatch.delenv("PYTHONPATH")
    proc = segsim_run(str(case), "--ranks", "1", "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    check_run(out, 36, 1)   # exactly case.toml, the end checkpoint, particles.h5, summary


def test_bare_name_finds_the_shipped_case(tmp_path, monkeypatch):
    from solver.cases.run import resolve_case_path

    monkeypatch.chdir(tmp_path)
    found = resolve_case_path("settling_bed")
    assert found.name == "settling_bed.toml" and found.is_file()
    assert resolve_case_path("settling_bed.toml") == found
    (tmp_path / "settling_bed.toml").write_text("# mine")
    assert resolve_case_path("settling_bed.toml") == Path("settling_bed.toml")   # cwd first
    assert resolve_case_path("nope") == Path("nope")
