"""The reference case's bed against the laws of sediment transport, run as whole cases
(docs/validation-bed.md).

``plug-flow``: the Sleath number S = ρf U0 ω / ((ρs − ρf) g) at which the bed first fails
as a block under the oscillating pressure gradient. Sleath (1999, Continental Shelf
Research 19, 1643–1664) shows analytically that plug formation has a lower bound in S; a
bed of bulk porosity n held by a Coulomb friction tan φ under the pressure gradient's
load on grains and pore liquid (ρf U0 ω per unit bed volume, at the acceleration's peak)
fails when

    ρf U0 ω V_bed > tan φ (ρs − ρf) g (1 − n) V_bed,  i.e.  S > S_c = (1 − n) tan φ,

about 0.3 for sand (n ≈ 0.4, tan φ ≈ 0.5–0.6;
:func:`solver.validation.sediment.sleath_plug_threshold`). The case measures both sides in
the model:

- the bed's own friction tan φ_bed: the settled bed of the case, DEM only, under its
  submerged weight and an axial body force β of it (the pipe tilted by atan β, without
  liquid); β_c, the smallest β at which the bed's base slips, by bisection;
- S_c: the coupled case at a drive amplitude U0 = S (s − 1) g / ω, the bed's base watched
  over the first full half period of load (t/T 0.25 → 0.75); S_c by bisection.

S_c against (1 − n) β_c is the check (does the coupled model load the held bed as the
liquid's pressure gradient should, through its pores and grains, so that it fails where
its friction says); S_c against Sleath's 0.3 is reported beside it, since the model's
spheres (no rolling resistance) have their own tan φ.

"The base slips" is the mean axial velocity of the grains touching the pipe wall
(:func:`solver.diagnostics.bed.bed_base_velocity`) exceeding ``SLIP_VELOCITY`` × √(g d)
(d of the smallest species, 1.4 mm/s for 2 mm grains) at some time during the load: a bed
that holds creeps at a few tenths of a mm/s (the contacts' elastic give and
rearrangement), one that fails slides at cm/s within the half period.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from solver.reference import GRAVITY, PIPE_DIAMETER, PIPE_LENGTH
from solver.validation.registry import Measurement, validation_case
from solver.validation.sediment import SLEATH_PLUG, sleath_plug_threshold

#: The base velocity, in units of √(g d_min), beyond which the bed counts as failed.
SLIP_VELOCITY = 0.01
#: The load's window in the coupled run: the first full half period of one sign.
HALF_CYCLE = (0.25, 0.75)


def _specific_gravity(spec) -> float:
    """s = ρs / ρf of the case's (single-density) mix."""
    from solver.cases.schema import LiquidSection

    return spec.species[0].density / (spec.liquid or LiquidSection()).density


def sleath_amplitude(spec, sleath: float) -> float:
    """The drive amplitude U0 (m/s) of Sleath number ``sleath`` for the case's mix and
    period: U0 = S (s − 1) g / ω (the inverse of
    :func:`solver.diagnostics.bed.sleath_number`)."""
    omega = 2.0 * math.pi / spec.drive.period
    return sleath * (_specific_gravity(spec) - 1.0) * GRAVITY / omega


#: The coupling the bed cases run, whatever the reference case's: the sequential one,
#: co-located, with which they were measured (docs/validation-bed.md). The lagged one the
#: reference case runs blows up in the ``bedload`` case (its held bed: docs/coupling.md,
#: "Time coupling"), and the case check refuses it for a held bed.
BED_CASE_COUPLING = {"coupling.time_coupling": "sequential", "coupling.layout": "colocated"}


def reference_data(changes: dict[str, Any]) -> dict[str, Any]:
    """The shipped reference case (``oscillating_pipe``) on the bed cases' coupling
    (:data:`BED_CASE_COUPLING`) with ``changes`` set by dotted name (as ``--set``),
    validated."""
    from solver.cases.run import resolve_case_path
    from solver.cases.schema import apply_overrides, read_case_data

    source = resolve_case_path("oscillating_pipe")
    return apply_overrides(read_case_data(source), {**BED_CASE_COUPLING, **changes},
                           str(source))


def bisect(failed, lo: float, hi: float, steps: int) -> tuple[float, float, list]:
    """The threshold of a monotone ``failed(x) -> (bool, info)`` in [lo, hi] after
    ``steps`` halvings: (the final bracket's centre, its half width, every (x, failed,
    info) tried). NaN if ``failed(lo)`` or not ``failed(hi)``: no threshold inside."""
    tried = []

    def look(x: float) -> bool:
        f, info = failed(x)
        tried.append((x, bool(f), info))
        return bool(f)

    if look(lo) or not look(hi):
        return math.nan, math.nan, tried
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        if look(mid):
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi), 0.5 * (hi - lo), tried


def segment_area(radius: float, height: float) -> float:
    """Area (m²) of the circular segment of ``radius`` below a chord ``height`` above the
    circle's bottom."""
    return (radius**2 * math.acos((radius - height) / radius)
            - (radius - height) * math.sqrt(max(2 * radius * height - height**2, 0.0)))


#: The solid fraction of the settled random packing a bed's grain count is taken at.
PACKING = 0.60


def bed_grid_fields(pipe_length: float, n_cross: int = 16, axial_refinement: int = 1
                    ) -> dict[str, Any]:
    """The grid of the bed cases, as ``--set`` overrides: ``n_cross`` section cells with
    the first cell 3 mm × 12 / n_cross (the reference's 2.25 mm at 16, to round-off),
    and the reference's 5.6 mm axial cells over a pipe ``pipe_length`` (m) long divided
    into ``axial_refinement`` each."""
    n_axial = reference_in_pipe(pipe_length)["geometry"]["n_axial"]
    return {"geometry.n_cross": n_cross, "geometry.first_cell": 0.003 * 12 / n_cross,
            "geometry.n_axial": axial_refinement * n_axial}


def steady_bed_fields(diameter: float, bandwidth: float, dispersion: bool,
                      pore_limit: bool) -> dict[str, Any]:
    """The fields the steady-flow bed cases (``threshold``, ``bedload``) set alike, as
    ``--set`` overrides: the kernel ``bandwidth`` (m), no figures, the turbulent
    dispersion and the pores' limit on the turbulence as asked, no oscillation, and the
    liquid step of the reference case (0.93 ms) for grains of either size (``diameter``,
    m)."""
    return {"coupling.bandwidth": bandwidth, "output.figures": False,
            "coupling.turbulent_dispersion": dispersion,
            "coupling.turbulence_pore_limit": pore_limit, "drive.u0": 0.0,
            "coupling.substeps": 200 if diameter < 0.0025 else 100}


def single_size_bed(diameter: float, pipe_length: float, depth: float, source: str,
                    changes: dict[str, Any]) -> dict[str, Any]:
    """The reference case in a pipe ``pipe_length`` long with a bed of grains of one
    ``diameter`` (m) ``depth`` (m) deep (count = ``PACKING`` × segment volume / grain
    volume), then ``changes`` (dotted names); validated, errors naming ``source``."""
    from solver.cases.schema import apply_overrides

    data = reference_in_pipe(pipe_length, source=source)
    grain = dict(data["species"][0])
    volume = math.pi / 6.0 * diameter**3
    count = round(PACKING * segment_area(0.5 * PIPE_DIAMETER, depth) * pipe_length / volume)
    grain.update(name="S" if diameter < 0.0025 else "L", diameter=diameter, count=count)
    data["species"] = [grain]
    data["case"]["description"] = (
        f"{count} grains of {1e3 * diameter:g} mm (density {grain['density']:g} kg/m³), "
        f"{1e3 * depth:g} mm deep, in the {1e3 * PIPE_DIAMETER:g} x {1e3 * pipe_length:g} "
        f"mm pipe: the {source} case's bed")
    return apply_overrides(data, {**changes, "case.description":
                                  data["case"]["description"]}, source)


def surface_stress(m: dict[str, np.ndarray], gradient: np.ndarray, porosity: float,
                   rho_f: float, radius: float) -> np.ndarray:
    """τ_s(t) (Pa), the bed surface's shear stress: estimate (a) (``bed_shear_stress``,
    the drag and lift on every grain over the plan area) less the mean gradient's load
    ρf G n A_seg/W on the pore liquid, which reaches the grains as drag through the whole
    depth (n the bed's porosity, A_seg/W its mean depth); ``gradient`` G(t) (m/s²) at the
    metrics' times ``m["time"]``, ``radius`` the pipe's (m). Shape (time,)."""
    h = m["bed_height"]
    seg = np.array([segment_area(radius, float(x)) for x in h])
    return m["bed_shear_stress"] - rho_f * gradient * porosity * seg / m["bed_width"]


def steady_series(data: dict[str, Any], m: dict[str, np.ndarray], source: str
                  ) -> dict[str, Any]:
    """What a steady-drive run of a bed of one size (the case ``data``, its metrics
    ``m``) measured, as time series on the metrics' times (s):

    ``gradient`` G(t) (m/s², the drive's ramp or constant), ``tau_s`` the surface stress
    (:func:`surface_stress`, Pa) and ``theta`` = τ_s / ((ρs − ρf) g d), ``qstar`` the
    species' q* (``bedload_flux_star``); beside them ``spec`` (the parsed case),
    ``species`` (its one species), ``rho_f`` (kg/m³), ``viscosity`` (m²/s), ``porosity``
    (the bed's, over the segment below its surface at t = 0) and ``bed_height`` (m, at
    t = 0)."""
    from solver.cases.schema import LiquidSection, parse_case

    spec = parse_case(data, source)
    sp = spec.species[0]
    liquid = spec.liquid or LiquidSection()
    t = m["time"]
    ramp = spec.drive.mean_gradient_ramp
    gradient = (np.interp(t, *np.array(ramp).T) if ramp
                else np.full(t.shape, spec.drive.mean_gradient))
    h0 = float(m["bed_height"][0])
    radius = 0.5 * spec.geometry.pipe_diameter
    solid = sp.count * math.pi / 6.0 * sp.diameter**3
    porosity = 1.0 - solid / (spec.geometry.pipe_length * segment_area(radius, h0))
    tau_s = surface_stress(m, gradient, porosity, liquid.density, radius)
    theta = tau_s / ((sp.density - liquid.density) * GRAVITY * sp.diameter)
    return {"spec": spec, "species": sp, "rho_f": liquid.density,
            "viscosity": liquid.viscosity, "porosity": porosity, "bed_height": h0,
            "time": t, "gradient": gradient, "tau_s": tau_s, "theta": theta,
            "qstar": m["bedload_flux_star"][:, 0]}


def _bed_porosity(state, spec, grid) -> tuple[float, float]:
    """(n, h): the settled bed's bulk porosity 1 − V_solid / (L A_segment(h)), h its
    surface height above the pipe bottom (docs/bed-quantities.md)."""
    from solver.cases.beds import surface_height
    from solver.grid.walls import periodic_extent

    _, length = periodic_extent(grid)
    h = surface_height(state, spec, grid)
    d = np.array([s.diameter for s in spec.species])
    solid = float(np.sum(np.pi / 6 * d[state.fields["species"]] ** 3))
    return 1.0 - solid / (length * segment_area(0.5 * spec.geometry.pipe_diameter, h)), h


def tilt_peak_slip(spec, grid, state, beta: float, hold: float, every: float = 2e-3
                   ) -> float:
    """The largest |base velocity| (m/s) of the settled bed ``state`` over ``hold`` s,
    DEM only, under its submerged weight and an axial body force ``beta`` times it."""
    from solver.cases.setup import dem_arguments
    from solver.diagnostics.bed import bed_base_velocity
    from solver.model import Model

    args = dem_arguments(spec)
    g = -args["gravity"][2] * (1.0 - 1.0 / _specific_gravity(spec))   # submerged, as settled
    args["gravity"] = (beta * g, 0.0, -g)
    model = Model.dem(grid, **args)
    model.particles.restore(state)
    d = np.array([sp.diameter for sp in spec.species])
    steps = max(1, round(every / model.dt))
    peak = 0.0
    for _ in range(max(1, round(hold / every))):
        model.particles.advance(steps)
        f = model.particles.gather()
        v = bed_base_velocity(f["pos"], f["vel"][:, 0], f["species"], d,
                              0.5 * spec.geometry.pipe_diameter)
        peak = max(peak, abs(v))
    return peak


def run_case_data(data: dict[str, Any], out: Path, name: str, ranks: int,
                  reuse: bool = False) -> dict[str, np.ndarray]:
    """Run the case ``data`` (a case dict) as ``out/name.toml`` into ``out/name`` on
    ``ranks`` ranks; its metrics (:func:`solver.io.metrics.read_metrics`). ``data`` gets
    ``run.ranks = ranks``: the case says the ranks it ran on, so that read back for its
    measurement it passes the same rank checks (a 4-cell axis fits 1 rank, not the
    default 2). Raises
    RuntimeError naming the run directory if the run fails. ``reuse``: a finished run of
    the same case already there (``out/name.toml`` the same text, ``out/name/summary.json``
    written) is read instead of run again, so that a kept run can be measured anew."""
    from solver.cases.run import run_case_file
    from solver.cases.schema import dump_toml
    from solver.io.metrics import read_metrics

    out.mkdir(parents=True, exist_ok=True)
    data.setdefault("run", {})["ranks"] = ranks
    path = out / f"{name}.toml"
    text = dump_toml(data)
    run_dir = out / name
    if (reuse and path.is_file() and path.read_text(encoding="utf-8") == text
            and (run_dir / "summary.json").is_file()):
        return read_metrics(run_dir / "metrics.zarr")
    path.write_text(text, encoding="utf-8")
    code = run_case_file(path, ranks=ranks, out=run_dir)
    if code != 0:
        raise RuntimeError(f"the run {name} failed (exit {code}); see {run_dir}")
    return read_metrics(run_dir / "metrics.zarr")


def oscillating_peak_slip(data: dict[str, Any], period: float, u0: float, out: Path,
                          ranks: int) -> float:
    """The largest |base velocity| (m/s) in t/T ``HALF_CYCLE`` of the case ``data`` (drive
    period ``period`` s) run to t/T 0.75 at the drive amplitude ``u0``, on ``ranks``
    ranks."""
    from solver.cases.schema import apply_overrides

    case = apply_overrides(data, {"drive.u0": u0, "run.periods": HALF_CYCLE[1],
                                  "run.metrics_interval": period / 40,
                                  "run.snapshot_interval": period * HALF_CYCLE[1],
                                  "run.checkpoint_interval": period * HALF_CYCLE[1]})
    m = run_case_data(case, out, f"u{u0:.5f}", ranks)
    window = (m["t_over_T"] >= HALF_CYCLE[0] - 1e-9) & (m["t_over_T"] <= HALF_CYCLE[1] + 1e-9)
    return float(np.nanmax(np.abs(m["bed_base_velocity"][window])))


def reference_in_pipe(pipe_length: float, changes: dict[str, Any] | None = None,
                      source: str = "reference") -> dict[str, Any]:
    """The reference case in a pipe ``pipe_length`` long, its grain counts and axial
    cells scaled with the length (the same bed depth and cell size), then ``changes``
    (dotted names, as ``--set``) applied; validated."""
    from solver.cases.schema import apply_overrides

    scale = pipe_length / PIPE_LENGTH
    base = reference_data({})
    scaled: dict[str, Any] = {"geometry.pipe_length": pipe_length}
    for i, sp in enumerate(base["species"]):
        scaled[f"species[{i}].count"] = max(1, round(sp["count"] * scale))
    if scale != 1.0:   # the reference's axial cells (5.6 mm), fewer of them
        scaled["geometry.n_axial"] = max(4, round(base["geometry"]["n_axial"] * scale))
    return apply_overrides(base, {**scaled, **(changes or {})}, source)


@validation_case("plug-flow",
                 reduced={"pipe_length": 0.045, "bracket": True, "ranks": 1},
                 pipe_length=PIPE_LENGTH, tilt_range=(0.05, 0.6), tilt_steps=5,
                 sleath_range=(0.05, 0.4), sleath_steps=4, bracket=False, n_cross=16,
                 axial_refinement=1, ranks=2, tolerance=0.25, workdir="")
def plug_flow(pipe_length: float, tilt_range: tuple, tilt_steps: int, sleath_range: tuple,
              sleath_steps: int, bracket: bool, n_cross: int, axial_refinement: int,
              ranks: int, tolerance: float, workdir: str) -> list[Measurement]:
    """The bed fails as a block at Sleath's S_c = (1 − n) tan φ, tan φ the bed's own.

    The reference case (its mix, contact law, grid and drive period) in a pipe
    ``pipe_length`` long, the grain counts and axial cells scaled to it (the reduced
    case halves them: the same bed depth and cells), on the grid of
    :func:`bed_grid_fields` (``n_cross``, ``axial_refinement``). Full: S_c by bisection in
    ``sleath_range`` (``sleath_steps`` halvings), against (1 − n) β_c within
    ``tolerance`` (relative). ``bracket`` (the reduced check): two runs only, at
    (1 ∓ ``tolerance``) (1 − n) β_c; the bed must hold at the first and fail at the
    second, which is the full check's statement without its bisection.

    The tolerance: each bisection leaves ±(range / 2^(steps + 1)) (±0.009 in β, ±0.011
    in S at the defaults), and the two loads differ in what the comparison cannot see:
    the coupled load oscillates (its peak lasts a moment, the tilt's the whole hold) and
    carries the liquid's shear on the bed's top beside the pressure gradient's load.
    0.25 allows for these; more would not tell a model that loads the held bed right
    from one that loads it by a factor 1.5 off.
    """
    from solver.cases.beds import settled_bed
    from solver.cases.schema import parse_case
    from solver.cases.setup import build_grid

    # the reference grid itself unless asked otherwise (bed_grid_fields' first cell is
    # the reference's to round-off only, and a changed grid would settle a new bed)
    refined = (n_cross, axial_refinement) != (16, 1)
    data = reference_in_pipe(pipe_length, bed_grid_fields(pipe_length, n_cross,
                                                          axial_refinement)
                             if refined else {}, "plug-flow")
    spec = parse_case(data, "plug-flow")
    grid = build_grid(spec)
    state, _ = settled_bed(spec, grid)
    porosity, height = _bed_porosity(state, spec, grid)
    d_min = min(s.diameter for s in spec.species)
    v_slip = SLIP_VELOCITY * math.sqrt(GRAVITY * d_min)
    hold = 0.5 * spec.drive.period                     # the half period of one load

    def tilt_failed(beta: float):
        v = tilt_peak_slip(spec, grid, state, beta, hold)
        return v > v_slip, {"peak_base_velocity": v}

    beta_c, beta_err, tilts = bisect(tilt_failed, *tilt_range, tilt_steps)
    expected = sleath_plug_threshold(porosity, math.atan(beta_c)) \
        if math.isfinite(beta_c) else math.nan
    params = {"porosity": porosity, "bed_height_m": height, "beta_c": beta_c,
              "n_cross": n_cross, "n_axial": spec.geometry.n_axial,
              "beta_c_half_width": beta_err, "friction_angle_deg": math.degrees(
                  math.atan(beta_c)) if math.isfinite(beta_c) else math.nan,
              "slip_velocity_m_s": v_slip, "hold_s": hold, "particles": spec.n_particles,
              "tilts": [{"beta": x, "failed": f, **i} for x, f, i in tilts],
              "contact_friction": spec.contact.friction,
              # reported, not checked: Sleath's 0.3 is for sand's tan φ (0.5–0.6)
              "sleath_1999_onset": SLEATH_PLUG}

    with tempfile.TemporaryDirectory(prefix="segsim-plug-") as tmp:
        out = Path(workdir) if workdir else Path(tmp)

        def flow(sleath: float) -> dict[str, Any]:
            u0 = sleath_amplitude(spec, sleath)
            v = oscillating_peak_slip(data, spec.drive.period, u0, out, ranks)
            return {"sleath": sleath, "u0": u0, "peak_base_velocity": v,
                    "failed": v > v_slip}

        if bracket:
            if not math.isfinite(expected):
                return [Measurement("sleath_onset", math.nan, expected, tolerance, params)]
            below, above = flow((1 - tolerance) * expected), flow((1 + tolerance) * expected)
            params["runs"] = [below, above]
            return [
                Measurement("slip_below_onset", below["peak_base_velocity"] / v_slip, 1.0,
                            tolerance, params, passed_override=not below["failed"]),
                Measurement("slip_above_onset", above["peak_base_velocity"] / v_slip, 1.0,
                            tolerance, params, passed_override=above["failed"])]

        def flow_failed(sleath: float):
            run = flow(sleath)
            return run.pop("failed"), run

        s_c, s_err, runs = bisect(flow_failed, *sleath_range, sleath_steps)
    params.update(sleath_c_half_width=s_err, ratio_to_sleath_1999=s_c / SLEATH_PLUG,
                  runs=[{"sleath": x, "failed": f, **i} for x, f, i in runs])
    return [Measurement("sleath_onset", s_c, expected, tolerance, params)]
