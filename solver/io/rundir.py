"""A run's output directory: every file name in it, and the run's state read from them.

One object owns the contract between the run that writes a directory and everything that
reads it (``segsim run`` and ``segsim plot``, the sweep's tasks and store, the service):
nobody else spells a file name. Layout (docs/cli.md, "The output directory")::

    OUT/
      case.toml                 the case as run (the file, with --set applied)
      particles.h5[.partial]    particle snapshots (a DEM-only run; ``.partial`` until done)
      snapshots.h5[.partial]    particles and liquid fields (an oscillating-flow run)
      snapshots.xmf             its XDMF description, for ParaView
      metrics.zarr/             the segregation metrics (an oscillating-flow run)
      checkpoint.h5             the last checkpoint (``.tmp`` while being written); a run
                                to a set end keeps one at its end, to be extended
      progress.json             how far the run is (rewritten while it runs; final at the end)
      summary.json              written last: its presence means the run finished
      error.json                why the last start did not finish (failed / interrupted)
      figures/                  PNG figures (drawn after the run by whoever started it)
      run.lock                  held (flock) by the launcher and its ranks while they live
                                (solver.io.runlock); who holds it is written in it

:meth:`RunDirectory.state` reads the state from these files alone, so that a directory
copied elsewhere still says what it holds.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

CASE_COPY = "case.toml"
PARTICLES = "particles.h5"
FIELD_SNAPSHOTS = "snapshots.h5"
XDMF = "snapshots.xmf"
METRICS = "metrics.zarr"
CHECKPOINT = "checkpoint.h5"
PROGRESS = "progress.json"
SUMMARY = "summary.json"
ERROR = "error.json"
FIGURES = "figures"
RUN_LOCK = "run.lock"
#: Suffix of a file still being written (renamed to its final name when complete).
PARTIAL_SUFFIX = ".partial"
#: Suffix of a checkpoint being written (renamed over the last one when synced).
TMP_SUFFIX = ".tmp"

#: The states :meth:`RunDirectory.state` tells apart.
FINISHED, INTERRUPTED, FAILED, PENDING = "finished", "interrupted", "failed", "pending"


@dataclass(frozen=True)
class RunDirectory:
    """The output directory ``path`` of one run (it need not exist yet)."""

    path: Path

    def __init__(self, path: str | os.PathLike[str]):
        object.__setattr__(self, "path", Path(path))

    def __truediv__(self, name: str) -> Path:
        return self.path / name

    def __fspath__(self) -> str:
        return os.fspath(self.path)

    # -- the files --------------------------------------------------------------------------
    @property
    def case_copy(self) -> Path:
        return self.path / CASE_COPY

    @property
    def particles(self) -> Path:
        return self.path / PARTICLES

    @property
    def field_snapshots(self) -> Path:
        return self.path / FIELD_SNAPSHOTS

    @property
    def xdmf(self) -> Path:
        return self.path / XDMF

    @property
    def metrics(self) -> Path:
        return self.path / METRICS

    @property
    def checkpoint(self) -> Path:
        return self.path / CHECKPOINT

    @property
    def progress(self) -> Path:
        return self.path / PROGRESS

    @property
    def summary(self) -> Path:
        return self.path / SUMMARY

    @property
    def error(self) -> Path:
        return self.path / ERROR

    @property
    def figures(self) -> Path:
        return self.path / FIGURES

    @property
    def lock(self) -> Path:
        return self.path / RUN_LOCK

    @staticmethod
    def partial(path: Path) -> Path:
        """The name ``path`` has while it is being written."""
        return path.with_name(path.name + PARTIAL_SUFFIX)

    def outputs(self) -> tuple[Path, ...]:
        """Every file a start of a run replaces (not the case copy, not the figures)."""
        files = (self.particles, self.field_snapshots)
        return (*files, *(self.partial(p) for p in files), self.xdmf, self.summary,
                self.checkpoint, self.checkpoint.with_name(CHECKPOINT + TMP_SUFFIX),
                self.progress)

    # -- the state --------------------------------------------------------------------------
    def state(self) -> str:
        """What the files say: ``finished`` (a summary), ``interrupted`` (a checkpoint to
        resume from), ``failed`` (an error report and no checkpoint), else ``pending``."""
        if self.summary.is_file():
            return FINISHED
        if self.checkpoint.is_file():
            return INTERRUPTED
        if self.error.is_file():
            return FAILED
        return PENDING

    def snapshot_file(self) -> Path | None:
        """The file holding the run's particle snapshots, or None: the finished DEM file,
        the unfinished one, then the coupled snapshots (finished, unfinished)."""
        for p in (self.particles, self.partial(self.particles), self.field_snapshots,
                  self.partial(self.field_snapshots)):
            if p.is_file():
                return p
        return None
