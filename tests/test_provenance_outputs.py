"""solver.provenance.provenance: what every output records of the code and the machine."""

import subprocess
from pathlib import Path

import solver
from solver.provenance import CASE_SOURCE, git_commit, provenance, source_digest

ROOT = Path(solver.__file__).resolve().parent.parent


def test_provenance_names_the_code_the_libraries_and_the_machine():
    p = provenance(3)
    assert p["segsim_version"] == solver.__version__
    assert p["source_digest"] == source_digest(*CASE_SOURCE)
    assert p["ranks"] == 3 and "ranks" not in provenance()
    assert set(p["libraries"]) == {"numpy", "scipy", "numba", "mpi4py", "h5py", "zarr"}
    assert all(isinstance(v, str) and v for v in p["libraries"].values())
    assert p["python"].count(".") == 2 and p["cpu"]
    # numba's target, by which fastmath code rounds: LLVM's CPU name and a feature digest
    cpu, digest = p["instruction_set"].split("/")
    assert cpu and len(digest) == 8 and int(digest, 16) >= 0
    provenance(2)["libraries"]["numpy"] = "changed"     # a copy: the cache stays intact
    assert provenance()["libraries"]["numpy"] == p["libraries"]["numpy"]


def test_the_git_commit_is_the_checkout_s_or_none(tmp_path):
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                          text=True)
    if head.returncode == 0:     # a git checkout (CI's clean clone is one)
        assert git_commit(ROOT) == head.stdout.strip()
    assert git_commit(tmp_path) is None
    # a detached HEAD holds the commit itself
    (tmp_path / ".git").mkdir()
    (tmp_path / ".git" / "HEAD").write_text("0123456789abcdef0123456789abcdef01234567\n")
    assert git_commit(tmp_path) == "0123456789abcdef0123456789abcdef01234567"
    # a branch only in packed-refs
    (tmp_path / ".git" / "HEAD").write_text("ref: refs/heads/main\n")
    (tmp_path / ".git" / "packed-refs").write_text(
        "# pack-refs with: peeled\nfedcba9876543210fedcba9876543210fedcba98 refs/heads/main\n")
    assert git_commit(tmp_path) == "fedcba9876543210fedcba9876543210fedcba98"
