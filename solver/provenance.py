"""What a result was computed by: a digest of the solver's own source, and the provenance
every output carries.

The version number alone does not change while the code does (in development, or a local
fix), so a settled bed or a finished sweep case computed by other code would be taken
for this code's. Cache keys and case ids therefore include a digest of the source files
that compute them; any edit to those files makes new keys. :func:`provenance` adds what
a reader of a result needs to judge and cite it: the git commit where there is one, the
versions of Python and the numerical libraries, the CPU, the rank count.
"""

from __future__ import annotations

import hashlib
import platform
from functools import cache
from importlib import metadata
from pathlib import Path
from typing import Any

from solver.build import FASTMATH

ROOT = Path(__file__).resolve().parent


@cache
def source_digest(*parts: str) -> str:
    """sha256 (16 hex digits) of the ``.py`` files under ``solver/<part>`` for each part
    (a package directory or a module file), in sorted order, paths included."""
    h = hashlib.sha256()
    for part in parts:
        p = ROOT / part
        files = sorted(p.rglob("*.py")) if p.is_dir() else [p]
        for f in files:
            h.update(str(f.relative_to(ROOT)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


#: The source a settled bed depends on: the grid (its walls), the DEM, the bed's set-up.
BED_SOURCE = ("grid", "dem", "cases/beds.py", "cases/setup.py", "cases/schema.py")
#: The source a case's results depend on: all of the solver but the service-side layers.
CASE_SOURCE = ("grid", "dem", "fluid", "coupling", "diagnostics", "io", "parallel",
               "cases", "model.py", "simulation.py", "reference.py")


#: The libraries whose versions a result records.
LIBRARIES = ("numpy", "scipy", "numba", "mpi4py", "h5py", "zarr")


def git_commit(root: Path = ROOT.parent) -> str | None:
    """The commit checked out in ``root`` (40 hex digits), read from ``.git`` without
    running git (a rank of an MPI job should not fork); None outside a git work tree."""
    git = root / ".git"
    if git.is_file():   # a worktree: "gitdir: <path>"
        text = git.read_text().strip()
        git = Path(text.removeprefix("gitdir: ")) if text.startswith("gitdir: ") else git
    try:
        head = (git / "HEAD").read_text().strip()
    except OSError:
        return None
    if not head.startswith("ref: "):
        return head or None
    ref = head.removeprefix("ref: ")
    common = git
    if (git / "commondir").is_file():
        common = (git / (git / "commondir").read_text().strip()).resolve()
    for base in (git, common):
        try:
            return (base / ref).read_text().strip()
        except OSError:
            pass
    try:
        for line in (common / "packed-refs").read_text().splitlines():
            if line.endswith(" " + ref):
                return line.split()[0]
    except OSError:
        pass
    return None


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo on Linux), else what :mod:`platform` says."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def instruction_set() -> str:
    """The instruction set numba compiles for: LLVM's name of the host CPU and a digest of
    its feature flags (``"znver3/1a2b3c4d"``). Fastmath code rounds alike on machines
    whose instruction sets are equal; on others it may not (docs/dem.md)."""
    import llvmlite.binding as llvm

    features = llvm.get_host_cpu_features().flatten()
    return f"{llvm.get_host_cpu_name()}/{hashlib.sha256(features.encode()).hexdigest()[:8]}"


@cache
def _machine() -> dict[str, Any]:
    import solver

    versions = {}
    for name in LIBRARIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {"segsim_version": solver.__version__, "source_digest": source_digest(*CASE_SOURCE),
            "git_commit": git_commit(), "python": platform.python_version(),
            "libraries": versions, "cpu": cpu_model(), "instruction_set": instruction_set(),
            "machine": platform.machine(),
            "system": platform.system(), "dem_fastmath": FASTMATH}


def provenance(ranks: int | None = None) -> dict[str, Any]:
    """What computed a result, as plain JSON data: ``segsim_version``, ``source_digest``
    (of :data:`CASE_SOURCE`), ``git_commit`` (None outside a git checkout), ``python``,
    ``libraries`` (name -> version), ``cpu``, ``instruction_set`` (:func:`instruction_set`),
    ``machine``, ``system``, ``dem_fastmath``
    (the DEM kernels' build, :mod:`solver.build`) and, if given, the MPI
    ``ranks``."""
    out = dict(_machine())
    out["libraries"] = dict(out["libraries"])
    if ranks is not None:
        out["ranks"] = int(ranks)
    return out
