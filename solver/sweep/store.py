"""The consolidated store of a sweep, ``DIR/sweep.zarr``: one dataset over the sweep's axes.

Layout (zarr 3, xarray's conventions; ``D...`` are the sweep's dimensions, one per axis,
or ``point`` for a list of points)::

    sweep.zarr/        attrs: kind = "segsim-sweep", sweep (name), sweep_id, fields
                              (dimension -> case field), base (case name), sweep_file
                              (its text), segsim_version, created (UTC), layout_fixed
      <dim>                      (dim,)       the axis values (for points: the point number,
                                              and one coordinate per field along ``point``);
                                              attrs long_name (the case field), units (its
                                              units, from the case schema: "m/s", "1")
      species (species,), band (band,) m, x (x,) m        as in each case's metrics.zarr
      case_id, state, reason, host, spec   (D...)  str
      wall_s                     (D...)           s   the case run's wall time
      time_final                 (D...)           s   the last output time
      segregation_index          (D...)           1   at the last output time
      segregation_index_initial  (D...)           1   at t = 0
      mean_height, mean_height_initial (D..., species)  m
      visible_fraction, visible_area_fraction (D..., species)  1   at the last time
      distribution, distribution_change (D..., species, band)  %   at the last time
      surface_height             (D..., x)        m   at the last time

``state`` is "pending", "finished", "failed", "cancelled" or "interrupted"; the metrics of a
case that has not finished are NaN. The last-time values are copied from the case's own
``metrics.zarr`` without any arithmetic, so they equal it exactly. Band and axial-bin
variables exist only when no axis changes the pipe or the diameters (``layout_fixed``).

Each per-case array is one chunk, one file for the whole sweep: a store has two files per
array (its metadata and its chunk) whatever the number of cases, not one per case and
array (HPC file quotas). The write of a case (:func:`write_case`, by the one process that
runs the sweep) re-encodes and rewrites those chunks, which zarr's local store does by
renaming a temporary file over each (zarr >= 3.1.3); a reader reads a chunk in one read,
so it finds the old chunk or the new, both whole. (Not shards of one case per chunk: a
shard is read in two reads, its index and then a chunk's bytes, which a rewrite between
them would mismatch.) The shapes never change after :func:`create_store`, so its
consolidated metadata stays true and ``xarray.open_zarr`` reads the store while the sweep
runs. Its reader, :func:`~solver.io.sweeps.open_sweep`, is in :mod:`solver.io.sweeps`.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import zarr

import solver
from solver.io import metrics as M
from solver.io.sweeps import STORE
from solver.provenance import provenance
from solver.sweep.spec import Sweep, SweepCase, axis_units

STATES = ("pending", "finished", "failed", "cancelled", "interrupted")
#: Per-case text variables.
TEXT = {"case_id": "content address of the case (docs/sweeps.md)",
        "state": "pending, finished, failed, cancelled or interrupted",
        "reason": "why the case failed or stopped",
        "host": "the machine that ran the case",
        "spec": "the case as run (JSON)"}
#: Per-case numbers: name -> (dimensions after the sweep's, units, long name).
NUMBERS: dict[str, tuple[tuple[str, ...], str, str]] = {
    "wall_s": ((), "s", "wall time of the case run"),
    "time_final": ((), "s", "the last output time"),
    "segregation_index_initial": ((), "1", "segregation index at t = 0"),
    "mean_height_initial": (("species",), "m", "mean height at t = 0"),
    **{name: (dims, units, f"{long_name}, at the last output time")
       for name, (dims, units, long_name) in M.VARIABLES.items()},
}
_LAYOUT_DIMS = ("band", "x")


def _coordinate(values: list[Any]) -> np.ndarray:
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return np.asarray(values, dtype=np.float64)
    return np.asarray([str(v) for v in values], dtype=str)


def layout(sweep: Sweep) -> dict[str, np.ndarray]:
    """species, band and x of the metrics of the sweep's cases (from the first case)."""
    from solver.diagnostics import segregation as seg

    spec = sweep.cases[0].spec
    out = {"species": np.asarray([s.name for s in spec.species], dtype=str)}
    if sweep.layout_fixed:
        out["band"] = seg.band_centres(0.5 * spec.geometry.pipe_diameter)
        out["x"] = seg.axial_bin_centres(spec.geometry.pipe_length,
                                         max(s.diameter for s in spec.species))
    return out


def create_store(out_dir: str | os.PathLike[str], sweep: Sweep) -> Path:
    """Lay out ``out_dir``/sweep.zarr for ``sweep``, every case pending (replacing any
    store there). Built under a temporary name and renamed into place."""
    path = Path(out_dir) / STORE
    tmp = path.with_name(path.name + ".new")
    shutil.rmtree(tmp, ignore_errors=True)
    fixed = layout(sweep)
    attrs = {"kind": "segsim-sweep", "sweep": sweep.name, "sweep_id": sweep.sweep_id,
             "fields": dict(sweep.fields), "base": sweep.cases[0].spec.case.name,
             "sweep_file": sweep.text, "segsim_version": solver.__version__,
             "ranks": sweep.ranks, "layout_fixed": sweep.layout_fixed,
             "provenance": provenance(sweep.ranks),
             "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")}
    root = zarr.open_group(str(tmp), mode="w", zarr_format=3, attributes=attrs)
    dims, shape = sweep.dims, sweep.shape
    if dims == ("point",):
        a = root.create_array("point", shape=shape, dtype=np.int64, dimension_names=dims,
                              attributes={"long_name": "point number"})
        a[:] = np.arange(shape[0])
    for name, values in sweep.coords.items():
        data = _coordinate(values)
        dim = name if name in dims else "point"
        units = axis_units(sweep.fields[name]) if data.dtype.kind == "f" else None
        a = root.create_array(name, shape=data.shape, dtype=data.dtype if data.dtype.kind
                              == "f" else str, dimension_names=(dim,),
                              attributes={"long_name": sweep.fields[name],
                                          **({"units": units} if units else {})})
        a[:] = data
    for name, data in fixed.items():
        _, units, long_name = M.COORDINATES[name]
        a = root.create_array(name, shape=data.shape, dtype=str if name == "species"
                              else np.float64, dimension_names=(name,),
                              attributes={"units": units, "long_name": long_name})
        a[:] = data
    extra = [n for n in sweep.coords if n not in dims]   # a list of points' fields
    coords_attr = {"coordinates": " ".join(extra)} if extra else {}
    for name, long_name in TEXT.items():
        a = root.create_array(name, shape=shape, chunks=shape, dtype=str, fill_value="",
                              dimension_names=dims,
                              attributes={"long_name": long_name, **coords_attr})
        if name == "state":
            a[...] = "pending"
        if name == "case_id":
            a[...] = np.asarray([c.case_id for c in sweep.cases], dtype=str).reshape(shape)
        if name == "spec":
            a[...] = np.asarray([json.dumps(c.data, sort_keys=True) for c in sweep.cases],
                                dtype=str).reshape(shape)
    for name, (extra_dims, units, long_name) in NUMBERS.items():
        if any(d in _LAYOUT_DIMS for d in extra_dims) and not sweep.layout_fixed:
            continue
        tail = tuple(len(fixed[d]) for d in extra_dims)
        root.create_array(name, shape=(*shape, *tail), chunks=(*shape, *tail),
                          dtype=np.float64, fill_value=np.nan,
                          dimension_names=(*dims, *extra_dims),
                          attributes={"units": units, "long_name": long_name,
                                      **coords_attr})
    M.consolidate(tmp)
    if path.exists():
        shutil.rmtree(path)
    os.replace(tmp, path)
    return path


def store_sweep_id(out_dir: str | os.PathLike[str]) -> str | None:
    """The ``sweep_id`` of the store in ``out_dir``, or None if there is none."""
    path = Path(out_dir) / STORE
    if not path.exists():
        return None
    try:
        return M.open_consolidated(path, "r").attrs.get("sweep_id")
    except FileNotFoundError:
        return None


def write_case(out_dir: str | os.PathLike[str], case: SweepCase, result: dict[str, Any],
               metrics_path: str | os.PathLike[str] | None) -> None:
    """Write one case's state, provenance and (finished) metrics into the store's arrays
    (each one chunk: the whole array is rewritten, the other cases' values unchanged).

    ``result``: the case task's result (``state``, ``reason``, ``host``, ``run_wall_s``);
    ``metrics_path``: its ``metrics.zarr`` (read for a finished case).

    Raises
    ------
    ValueError
        if the case's metrics do not have the store's species, bands or bins.
    """
    root = zarr.open_group(str(Path(out_dir) / STORE), mode="r+", zarr_format=3)
    idx = case.index
    state = result.get("state", "failed")
    root["state"][idx] = state
    root["reason"][idx] = str(result.get("reason") or "")
    root["host"][idx] = str(result.get("host") or "")
    wall = result.get("run_wall_s")
    root["wall_s"][idx] = np.nan if wall is None else float(wall)
    if state != "finished" or metrics_path is None:
        return
    m = M.read_metrics(metrics_path)
    for name in ("species", *_LAYOUT_DIMS):
        if name in root:
            have = root[name][...]
            got = np.asarray(m[name], dtype=have.dtype)
            if have.shape != got.shape or not np.array_equal(have, got):
                raise ValueError(f"{metrics_path}: its {name} differ from the sweep store's")
    root["time_final"][idx] = m["time"][-1]
    root["segregation_index_initial"][idx] = m["segregation_index"][0]
    root["mean_height_initial"][idx] = m["mean_height"][0]
    for name in M.VARIABLES:
        if name in root:
            root[name][idx] = m[name][-1]
