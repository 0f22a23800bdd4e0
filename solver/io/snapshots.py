"""Particle snapshots in HDF5, and the other files of a run's output directory.

Layout of ``particles.h5``::

    /                      attrs: case_name, case_kind, description, segsim_version, units
                                  (JSON: field -> unit), species_names, species_diameter (m),
                                  species_density (kg/m³), n_particles, dt (s), created (UTC)
    /snapshots/000000      attrs: time (s), step
        gid       (n,)   int64    global particle id; rows sorted by it
        species   (n,)   int32    index into species_names
        diameter  (n,)   float64  m
        pos       (n, 3) float64  m
        vel       (n, 3) float64  m/s
        omega     (n, 3) float64  rad/s
    /snapshots/000001  ...

One writer only (h5py wheels have no parallel HDF5): the ranks gather to rank 0, which writes.
The file is written as ``particles.h5.partial`` and renamed to ``particles.h5`` only when the
run finishes, so a file under the final name is always complete. The partial file is flushed
after every snapshot, so after a crash it stays readable up to the last snapshot written.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import h5py
import numpy as np

import solver

PARTICLES = "particles.h5"
PARTIAL_SUFFIX = ".partial"
CASE_COPY = "case.toml"
SUMMARY = "summary.json"
OUTPUT_FILES = (PARTICLES, PARTICLES + PARTIAL_SUFFIX, CASE_COPY, SUMMARY)

UNITS = {"time": "s", "pos": "m", "vel": "m/s", "omega": "rad/s", "diameter": "m",
         "gid": "1", "species": "1", "dt": "s", "species_diameter": "m",
         "species_density": "kg/m^3"}


class SnapshotWriter:
    """Write particle snapshots to ``<dir>/particles.h5.partial``; rename when done.

    Use as a context manager: leaving the block normally renames the file to
    ``particles.h5``; leaving it by an exception closes the file and keeps the ``.partial``
    name, so an unfinished run is never mistaken for a finished one.

    Parameters
    ----------
    directory : output directory (must exist)
    attrs : root attributes (case name, species, dt, ...); values must be HDF5-storable
    """

    def __init__(self, directory: str | os.PathLike[str], attrs: Mapping[str, Any]):
        self.final = Path(directory) / PARTICLES
        self.partial = self.final.with_name(self.final.name + PARTIAL_SUFFIX)
        self.count = 0
        self._file: h5py.File | None = h5py.File(self.partial, "w")
        root = self._file.attrs
        root["segsim_version"] = solver.__version__
        root["units"] = json.dumps(UNITS)
        root["created"] = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
        for key, value in attrs.items():
            root[key] = value
        # False until close(complete=True): also in a file whose writer was killed.
        root["complete"] = False
        self._snaps = self._file.create_group("snapshots")
        self._file.flush()

    @classmethod
    def resume(cls, directory: str | os.PathLike[str], count: int, time: float
               ) -> SnapshotWriter:
        """Reopen an unfinished run's ``particles.h5.partial`` to append after snapshot
        ``count - 1``.

        Snapshots from ``count`` on were written after the checkpoint being resumed from
        (time ``time``, s) and will be written again: they are deleted, so none is
        duplicated. The root attribute ``resumed_at`` lists the times (s) resumed from.

        Raises
        ------
        ValueError
            if the file is missing, unreadable, or holds fewer than ``count`` snapshots.
        """
        self = cls.__new__(cls)
        self.final = Path(directory) / PARTICLES
        self.partial = self.final.with_name(self.final.name + PARTIAL_SUFFIX)
        try:
            f = h5py.File(self.partial, "r+")
        except OSError as exc:   # missing (FileNotFoundError) or not HDF5
            raise ValueError(f"cannot reopen {self.partial} ({exc})") from None
        snaps = f["snapshots"]
        keys = sorted(snaps)
        if len(keys) < count:
            f.close()
            raise ValueError(f"{self.partial} holds {len(keys)} snapshots, fewer than the "
                             f"{count} the checkpoint was taken after")
        for key in keys[count:]:
            del snaps[key]
        f.attrs["resumed_at"] = np.append(f.attrs.get("resumed_at", np.zeros(0)), time)
        f.attrs["complete"] = False
        self._file, self._snaps, self.count = f, snaps, count
        f.flush()
        return self

    def write(self, time: float, step: int, particles: Mapping[str, np.ndarray]) -> None:
        """Append one snapshot.

        Parameters
        ----------
        time : simulated time (s)
        step : time-step count
        particles : as :meth:`DemSystem.gather` gives it: gid (n,), species (n,),
            radius (n,) m, pos, vel (n, 3) m, m/s, omega (n, 3) rad/s
        """
        if self._file is None:
            raise RuntimeError("the snapshot file is closed")
        g = self._snaps.create_group(f"{self.count:06d}")
        g.attrs["time"] = float(time)
        g.attrs["step"] = int(step)
        cols = {
            "gid": np.asarray(particles["gid"], dtype=np.int64),
            "species": np.asarray(particles["species"], dtype=np.int32),
            "diameter": 2.0 * np.asarray(particles["radius"], dtype=np.float64),
            "pos": np.asarray(particles["pos"], dtype=np.float64),
            "vel": np.asarray(particles["vel"], dtype=np.float64),
            "omega": np.asarray(particles["omega"], dtype=np.float64),
        }
        for name, data in cols.items():
            ds = g.create_dataset(name, data=data)
            ds.attrs["units"] = UNITS[name]
        self.count += 1
        # Flushed per snapshot: a crash later still leaves a readable partial file.
        self._file.flush()

    def close(self, complete: bool) -> Path:
        """Close the file; rename it to ``particles.h5`` if ``complete``. Returns its path."""
        if self._file is not None:
            self._file.attrs["complete"] = bool(complete)
            self._file.close()
            self._file = None
        if complete:
            os.replace(self.partial, self.final)
            return self.final
        return self.partial

    def __enter__(self) -> SnapshotWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close(complete=exc_type is None)


def snapshot_times(path: str | os.PathLike[str]) -> np.ndarray:
    """Times (s) of the snapshots in a ``particles.h5`` (or ``.partial``) file, in order."""
    with h5py.File(path, "r") as f:
        snaps = f["snapshots"]
        return np.array([snaps[k].attrs["time"] for k in sorted(snaps)])


def read_snapshot(path: str | os.PathLike[str], index: int = -1) -> dict[str, Any]:
    """One snapshot as a dict of arrays plus ``time`` (s) and ``step``; -1 is the last."""
    with h5py.File(path, "r") as f:
        keys = sorted(f["snapshots"])
        g = f["snapshots"][keys[index]]
        out: dict[str, Any] = {name: g[name][()] for name in g}
        out["time"] = float(g.attrs["time"])
        out["step"] = int(g.attrs["step"])
        return out


def write_json_atomic(path: str | os.PathLike[str], data: Mapping[str, Any]) -> None:
    """Write JSON through a temporary name, so a reader never sees half a file."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=float) + "\n", encoding="utf-8")
    os.replace(tmp, p)


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write text through a temporary name (see :func:`write_json_atomic`)."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, p)
