"""``segsim plot OUT``: PNG figures of a run's segregation metrics and top views.

Reads ``OUT/metrics.zarr`` (:mod:`solver.io.metrics`) and the particle snapshots
(:mod:`solver.io.particle_files`) and writes into ``OUT/figures/``:

- ``top_view.png``: the bed seen from above at the first and the last particle snapshot,
  coloured by species (the paper's Fig. 3);
- ``distribution_<species>.png``: each species' vertical distribution (% per band against
  height) at the first and the last metrics time (Figs. 4–5);
- ``distribution_change.png``: their change from the first time (Fig. 6);
- ``segregation.png``: the segregation index and the visible fractions against t/T (or t);
- ``surface_profile.png``: the bed-surface height along the axis, first and last time.

For a sweep's directory, ``sweep_<dim>.png`` per axis from its ``sweep.zarr``
(:mod:`solver.io.sweeps`).

Only the figures are made here: every number comes from the store or from
:mod:`solver.diagnostics.segregation`. matplotlib is used through its object API with the
Agg canvas (no pyplot), so nothing depends on a display or a global backend.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from solver.diagnostics import segregation as seg
from solver.io.metrics import read_metrics
from solver.io.particle_files import particle_file, particle_snapshot_count, read_particles
from solver.io.rundir import FIGURES, RunDirectory
from solver.io.sweeps import STORE, open_sweep

DPI = 150

#: Species colours by index (S blue, L orange, then more).
COLOURS = ((0.16, 0.42, 0.75), (0.93, 0.49, 0.11), (0.30, 0.65, 0.30), (0.65, 0.30, 0.65))

#: Top-view pixels per smallest diameter in the figure: finer than the metric's 16, so that
#: the discs' outlines are smooth at the figure's resolution.
FIGURE_PIXELS_PER_DIAMETER = 24

BACKGROUND = (0.94, 0.94, 0.94)


def _colour(s: int) -> tuple[float, float, float]:
    return COLOURS[s % len(COLOURS)]


def _when(time: float, period: float | None) -> str:
    if period:
        return f"t/T = {time / period:.2f}"
    return f"t = {time:.3g} s"


def png_metadata(attrs: Mapping[str, Any] | None) -> dict[str, str]:
    """PNG text chunks that tie a figure to what it shows: the case (name, description),
    and the provenance of the store it is drawn from (``provenance`` in the metrics or
    sweep store's attributes, :func:`solver.provenance.provenance`)."""
    attrs = attrs or {}
    prov = attrs.get("provenance") or {}
    if isinstance(prov, str):
        prov = json.loads(prov)
    case = attrs.get("case") or {}
    name = (case.get("case") or {}).get("name") if isinstance(case, dict) else None
    version = prov.get("segsim_version", attrs.get("segsim_version", "?"))
    out = {"Software": f"segsim {version} (source {prov.get('source_digest', '?')}, "
                       f"commit {prov.get('git_commit') or 'none'})"}
    title = name or attrs.get("sweep")          # a run's case, or a sweep store's name
    if title:
        out["Title"] = str(title)
    if isinstance(case, dict) and (case.get("case") or {}).get("description"):
        out["Description"] = str(case["case"]["description"])
    if prov:
        out["Source"] = json.dumps(prov, sort_keys=True)
    return out


def _save(fig: Figure, path: Path, attrs: Mapping[str, Any] | None = None) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=DPI, metadata=png_metadata(attrs))
    return path


def _band_edges_mm(band: np.ndarray) -> np.ndarray:
    width = band[1] - band[0] if band.size > 1 else 2.0 * band[0]
    return 1e3 * np.append(band - 0.5 * width, band[-1] + 0.5 * width)


def _height_limits(data: dict[str, Any]) -> tuple[float, float]:
    """Height range (mm) of the bands holding grains at any time, with a 2 mm margin."""
    edges = _band_edges_mm(data["band"])
    used = np.nonzero(np.nan_to_num(data["distribution"]).max(axis=(0, 1)) > 0)[0]
    if used.size == 0:
        return edges[0], edges[-1]
    return max(edges[0], edges[used[0]] - 2.0), min(edges[-1], edges[used[-1] + 1] + 2.0)


# ------------------------------------------------------------------------------ figures
def top_view_image(particles: dict[str, Any], pipe_radius: float, pipe_length: float,
                   pixel: float | None = None) -> tuple[np.ndarray, seg.TopView]:
    """An RGB image (ny, nx, 3) of the bed seen from above, and the top view it shows.

    Each pixel has its grain's species colour, darkened towards the grain's rim by the
    vertical component of the sphere's surface normal (so the discs read as spheres);
    pixels with no grain are light grey. Row 0 is y = −R, column 0 is x = 0.
    """
    diam = particles["species_diameter"]
    pos, species = particles["pos"], particles["species"]
    if pixel is None:
        pixel = float(np.min(diam)) / FIGURE_PIXELS_PER_DIAMETER
    view = seg.top_view(pos, species, diam, pipe_radius, pipe_length, pixel)
    seen = view.owner >= 0
    who = view.owner[seen]
    r = 0.5 * diam[species[who]]
    nz = np.clip((view.height[seen] - (pos[who, 2] + pipe_radius)) / r, 0.0, 1.0)
    rgb = np.empty((*view.owner.shape, 3))
    rgb[...] = BACKGROUND
    palette = np.array([_colour(s) for s in range(len(diam))])
    rgb[seen] = palette[species[who]] * (0.35 + 0.65 * np.sqrt(nz))[:, None]
    return rgb.transpose(1, 0, 2), view


def figure_top_views(particle_path: Path, figdir: Path, pipe_radius: float,
                     pipe_length: float, period: float | None,
                     attrs: Mapping[str, Any] | None = None) -> Path:
    """``top_view.png``: the first and the last snapshot seen from above (Fig. 3)."""
    count = particle_snapshot_count(particle_path)
    snaps = [read_particles(particle_path, 0)]
    if count > 1:
        snaps.append(read_particles(particle_path, -1))
    width = 9.0
    panel = width * 0.85 * (2.0 * pipe_radius) / pipe_length
    fig = Figure(figsize=(width, len(snaps) * (panel + 0.8) + 0.6), layout="constrained")
    axes = fig.subplots(len(snaps), 1, squeeze=False)[:, 0]
    names = snaps[0]["species_names"]
    extent = (0.0, 1e3 * pipe_length, -1e3 * pipe_radius, 1e3 * pipe_radius)
    for ax, p in zip(axes, snaps, strict=True):
        rgb, view = top_view_image(p, pipe_radius, pipe_length)
        ax.imshow(rgb, origin="lower", extent=extent, interpolation="nearest")
        ax.set_aspect("equal")
        frac = seg.visible_fraction(view, p["pos"], p["species"], len(names))
        shares = ", ".join(f"{n} {100 * f:.0f} %" for n, f in zip(names, frac, strict=True))
        ax.set_title(f"{_when(p['time'], period)}: seen from above "
                     f"(visible grains: {shares})", fontsize=10)
        ax.set_ylabel("y (mm)")
    axes[-1].set_xlabel("x along the pipe axis (mm)")
    d = snaps[0]["species_diameter"]
    fig.legend(handles=[Patch(color=_colour(s), label=f"{n} ({1e3 * d[s]:g} mm)")
                        for s, n in enumerate(names)],
               loc="outside upper right", ncols=len(names), fontsize=9)
    return _save(fig, figdir / "top_view.png", attrs)


def figure_distribution(data: dict[str, Any], s: int, figdir: Path) -> Path:
    """``distribution_<name>.png``: species ``s``'s % per band against height, first and
    last time (Figs. 4–5)."""
    name, period = data["species"][s], data["attrs"].get("period")
    edges = _band_edges_mm(data["band"])
    fig = Figure(figsize=(4.5, 5.0), layout="constrained")
    ax = fig.subplots()
    for k, style in ((0, "--"), (-1, "-")):
        ax.stairs(data["distribution"][k, s], edges, orientation="horizontal",
                  color=_colour(s), linestyle=style, linewidth=1.6,
                  label=_when(data["time"][k], period))
    ax.set_ylim(*_height_limits(data))
    ax.set_xlim(left=0.0)
    ax.set_xlabel(f"share of {name} grains per {edges[1] - edges[0]:g} mm band (%)")
    ax.set_ylabel("height above the pipe bottom, $z_b$ (mm)")
    ax.set_title(f"{name} ({1e3 * data['diameter'][s]:g} mm): vertical distribution",
                 fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=9)
    return _save(fig, figdir / f"distribution_{name}.png", data["attrs"])


def figure_distribution_change(data: dict[str, Any], figdir: Path) -> Path:
    """``distribution_change.png``: each species' change per band from the first to the
    last time (Fig. 6)."""
    period = data["attrs"].get("period")
    edges = _band_edges_mm(data["band"])
    fig = Figure(figsize=(4.5, 5.0), layout="constrained")
    ax = fig.subplots()
    for s, name in enumerate(data["species"]):
        ax.stairs(data["distribution_change"][-1, s], edges, orientation="horizontal",
                  color=_colour(s), linewidth=1.6, label=name)
    ax.axvline(0.0, color="k", linewidth=0.8)
    ax.set_ylim(*_height_limits(data))
    ax.set_xlabel(f"change per {edges[1] - edges[0]:g} mm band (percentage points)")
    ax.set_ylabel("height above the pipe bottom, $z_b$ (mm)")
    ax.set_title(f"change of the vertical distributions\n"
                 f"{_when(data['time'][0], period)} → {_when(data['time'][-1], period)}",
                 fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=9)
    return _save(fig, figdir / "distribution_change.png", data["attrs"])


def figure_segregation(data: dict[str, Any], figdir: Path) -> Path:
    """``segregation.png``: the segregation index and each species' share of the grains
    visible from above, against t/T (or t without a period)."""
    attrs = data["attrs"]
    if "t_over_T" in data:
        t, tlabel = data["t_over_T"], "t/T"
    else:
        t, tlabel = data["time"], "t (s)"
    large, small = attrs.get("large_species"), attrs.get("small_species")
    fig = Figure(figsize=(6.0, 5.6), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(t, data["segregation_index"], "o-", color="k", markersize=3)
    ax1.axhline(0.0, color="k", linewidth=0.6, alpha=0.5)
    ax1.set_ylabel("segregation index (1)")
    pair = f" ({large} vs {small})" if large and small else ""
    ax1.set_title(f"(mean height large − small) / mean diameter{pair}", fontsize=10)
    for s, name in enumerate(data["species"]):
        ax2.plot(t, 100 * data["visible_fraction"][:, s], "o-", color=_colour(s),
                 markersize=3, label=f"{name}: share of visible grains")
        ax2.plot(t, 100 * data["visible_area_fraction"][:, s], ":", color=_colour(s),
                 label=f"{name}: share of visible area")
    ax2.set_ylim(0.0, 100.0)
    ax2.set_ylabel("seen from above (%)")
    ax2.set_xlabel(tlabel)
    fig.legend(*ax2.get_legend_handles_labels(), loc="outside lower center", ncols=2,
               fontsize=8)
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    return _save(fig, figdir / "segregation.png", data["attrs"])


def figure_surface(data: dict[str, Any], figdir: Path) -> Path:
    """``surface_profile.png``: the bed-surface height along the axis, first and last
    time."""
    period = data["attrs"].get("period")
    length = 1e3 * data["attrs"]["pipe_length"]
    # One bin repeated beyond each end: the axis is periodic, so the profile runs on
    # across x = 0 and x = L instead of stopping half a bin short.
    x = 1e3 * np.concatenate([data["x"][-1:] - data["attrs"]["pipe_length"], data["x"],
                              data["x"][:1] + data["attrs"]["pipe_length"]])
    h = 1e3 * data["surface_height"]
    h = np.concatenate([h[:, -1:], h, h[:, :1]], axis=1)
    fig = Figure(figsize=(7.0, 3.2), layout="constrained")
    ax = fig.subplots()
    for k, style, fill in ((0, "--", False), (-1, "-", True)):
        ax.plot(x, h[k], style, color="k", label=_when(data["time"][k], period))
        if fill:
            ax.fill_between(x, 0.0, h[k], color=(0.85, 0.78, 0.62), alpha=0.7)
    # From the pipe bottom up: an undulation reads against the bed's depth, and the
    # grain-scale scatter of a flat bed is not blown up to look like dunes.
    top = np.nanmax(h) if np.isfinite(h).any() else 1e3 * data["attrs"]["pipe_diameter"]
    ax.set_ylim(0.0, 1.3 * top)
    ax.set_xlim(0.0, length)
    ax.set_xlabel("x along the pipe axis (mm)")
    ax.set_ylabel("bed surface height above\nthe pipe bottom (mm)")
    ax.set_title("bed surface (median height seen from above per axial bin)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=9, loc="lower right")
    return _save(fig, figdir / "surface_profile.png", data["attrs"])


def plot_run(out: str | os.PathLike[str]) -> list[Path]:
    """Write the figures of the run in ``out`` into ``out/figures/``; returns their paths.

    The top view needs a particle file (:func:`solver.io.particle_files.particle_file`);
    without one it is left out.

    Raises
    ------
    FileNotFoundError
        naming the path, if ``out`` has no metrics store or the store has no times yet.
    """
    out = Path(out)
    run_dir = RunDirectory(out)
    store = run_dir.metrics
    if not store.is_dir():
        raise FileNotFoundError(f"{store}: no metrics store (segsim plot needs the "
                                "metrics.zarr a run writes into its output directory)")
    data = read_metrics(store)
    if data["time"].size == 0:
        raise FileNotFoundError(f"{store}: the metrics store holds no times yet")
    figdir = run_dir.figures
    figdir.mkdir(exist_ok=True)
    attrs = data["attrs"]
    paths = []
    parts = particle_file(out)
    if parts is not None:
        paths.append(figure_top_views(parts, figdir, 0.5 * attrs["pipe_diameter"],
                                      attrs["pipe_length"], attrs.get("period"), attrs))
    paths += [figure_distribution(data, s, figdir) for s in range(len(data["species"]))]
    paths += [figure_distribution_change(data, figdir), figure_segregation(data, figdir),
              figure_surface(data, figdir)]
    return paths


# ---------------------------------------------------------------------- sweeps
def _unit_suffix(coord: Any) -> str:
    """" m/s" for a coordinate with units, "" without (or for "1")."""
    units = coord.attrs.get("units")
    return "" if units in (None, "1") else f" {units}"


def axis_label(coord: Any) -> str:
    """The label of a sweep axis: the case field it sets and its units, from the store's
    coordinate attributes (``drive.u0 (m/s)``; ``mix.large_fraction`` for a number of
    units "1")."""
    field = coord.attrs.get("long_name", coord.name)
    units = _unit_suffix(coord).strip()
    return f"{field} ({units})" if units else str(field)


def figure_sweep_axis(ds: Any, dim: str, figdir: Path) -> Path:
    """``sweep_<dim>.png``: the final segregation index (and its value at t = 0, dashed)
    against one axis of a sweep, a line for each combination of the other axes."""
    others = [d for d in ds["segregation_index"].dims if d != dim]
    final = ds["segregation_index"].transpose(dim, *others).values
    initial = ds["segregation_index_initial"].transpose(dim, *others).values
    x = ds[dim].values
    numeric = x.dtype.kind in "fi"
    pos = x if numeric else np.arange(x.size)
    final, initial = final.reshape(x.size, -1), initial.reshape(x.size, -1)
    combos = list(np.ndindex(*(ds.sizes[d] for d in others))) or [()]
    fig = Figure(figsize=(6.0, 4.0), layout="constrained")
    ax = fig.subplots()
    for j, combo in enumerate(combos):
        label = ", ".join(f"{d} = {ds[d].values[i]:g}{_unit_suffix(ds[d])}"
                          if ds[d].dtype.kind in "fi" else f"{d} = {ds[d].values[i]}"
                          for d, i in zip(others, combo, strict=True)) or "final"
        colour = COLOURS[j % len(COLOURS)] if len(combos) <= len(COLOURS) else None
        line = ax.plot(pos, final[:, j], "o-", color=colour, label=label)[0]
        ax.plot(pos, initial[:, j], "--", color=line.get_color(), alpha=0.6, linewidth=0.8)
    if not numeric:
        ax.set_xticks(pos, [str(v) for v in x])
    ax.set_xlabel(axis_label(ds[dim]))
    ax.set_ylabel("segregation index (1)")
    n_done = int((ds["state"].values == "finished").sum())
    ax.set_title(f"at the end of each case (dashed: t = 0); {n_done} of "
                 f"{ds['state'].size} cases finished", fontsize=9)
    ax.grid(alpha=0.3)
    if len(combos) > 1 or others:
        ax.legend(fontsize=7, ncols=2 if len(combos) > 4 else 1)
    return _save(fig, figdir / f"sweep_{dim}.png", dict(ds.attrs))


def plot_sweep(out: str | os.PathLike[str]) -> list[Path]:
    """Write a figure per axis of the sweep in ``out`` (its ``sweep.zarr``) into
    ``out/figures/``; returns their paths. For a list of points, one figure against the
    point number. Raises FileNotFoundError naming the path if there is no sweep store."""
    out = Path(out)
    ds = open_sweep(out / STORE).load()
    figdir = out / FIGURES
    figdir.mkdir(exist_ok=True)
    return [figure_sweep_axis(ds, dim, figdir) for dim in ds["segregation_index"].dims]
