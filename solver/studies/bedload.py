"""``bedload``: the bedload flux of a bed of one grain size under steady levels of the mean
pressure gradient, against Wong & Parker (2006) (docs/validation-bed.md).

The set-up follows the ``threshold`` case (docs/validation-bed.md): the reference pipe
(50 mm) shortened to ``pipe_length``, a bed of one size (:func:`~solver.studies.bed.
single_size_bed`), the grid ``n_cross`` 16 with the kernel b = 4 mm that ``wave-friction``
validates, the liquid step of the reference case. Two things differ:

- **A fixed base.** A bedload experiment runs over a rough fixed bottom; without one the
  model's bed, 2.7 grains deep on the smooth pipe wall, fails as a block from θ ≈ 0.25
  (its base load reaches its wall friction). Here the bed is ``BED_DEPTH`` deep and every
  grain whose centre lies more than ``FIXED_DEPTH`` (3 d) below its settled surface is
  fixed for the whole run (``bed.fixed_depth``): the layers above move over a bed of
  grains that cannot slide.
- **Steady levels.** The mean gradient is held at one level per target Shields number
  (``THETA_TARGETS``, 0.12–0.72), each G from the case's own estimate of the stress
  (:func:`design_gradient`), with 0.2 s ramps between the levels; the bed is held
  (``bed.hold_time``) while the liquid spins up over it at the first level.

What is measured, per level, as means over its last ``average`` s (metrics every 0.05 s):
θ_s from the surface stress τ_s (:func:`~solver.studies.bed.surface_stress`, as
``threshold`` defines it) and q* (``bedload_flux_star``, every grain, the fixed ones adding
nothing). The pairs are measured together: a grain answers a change of the flow in tens of
ms, the flow a change of G in about a second (the friction time), so a level whose flow
still drifts slowly gives a point on the bed's own q*(θ) all the same; the share of the
drive still accelerating the liquid and the drift of q* over the window are reported.

The checks (per size):

- q* within ``FACTOR`` (2) of Wong–Parker's q* = 3.97 (θ − 0.0495)^1.5 at every level with
  θ_s in ``THETA_RANGE`` (0.1–0.8). The factor is the spread of the grain-unresolved CFD-DEM
  results about the bedload laws in Pähtz et al.'s compilation (arXiv 2404.07689), as the
  issue states it: a model that does what those models do lies within it; Wong–Parker and
  Meyer-Peter–Müller themselves differ by 2.
- at least ``MIN_POINTS`` (5) levels with θ_s in ``THETA_RANGE``: the levels were aimed by
  an estimate and the check is on the measured θ_s;
- the exponent m of q* = a (θ − 0.0495)^m fitted over the levels with θ_s > 0.0495 and
  q* > 0, in ``EXPONENT_RANGE`` (1.2–1.9) about the laws' 1.5;
- the fixed base held: no fixed grain moved between the first and the last snapshot.

Reported beside them, to say where the flux comes from: per level the mobile grains'
mean axial velocity by height band (does the motion reach the fixed base?), the liquid's
velocity and liquid fraction on the vertical mid-plane, Meyer-Peter–Müller's q*, the
drive's own load on the grains S_G = G / ((s − 1) g); at the end of the run (the highest
level) the drag and lift on the grains by height band and the top grains' mean drag
against their submerged weight.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from solver.cases.schema import LIFETIME_CONSTANT
from solver.reference import GRAVITY, PIPE_DIAMETER
from solver.studies.bed import (
    bed_grid_fields,
    run_case_data,
    segment_area,
    single_size_bed,
    steady_bed_fields,
    steady_series,
)
from solver.validation import sediment as sed
from solver.validation.registry import Measurement, validation_case

#: The bed's depth (m): 5 grains of 3 mm, deep enough for a free layer of 3 d over a fixed
#: base about 2 d thick at the pipe's bottom.
BED_DEPTH = 0.015
#: Grains whose centres lie deeper than this below the settled surface (m) are fixed.
FIXED_DEPTH = 0.009
#: The Shields numbers the levels aim at, by :func:`design_gradient` (a geometric series).
THETA_TARGETS = (0.12, 0.18, 0.27, 0.40, 0.55, 0.72)
#: The Shields numbers (surface stress) whose points are checked.
THETA_RANGE = (0.1, 0.8)
#: At least this many checked points.
MIN_POINTS = 5
#: q* / q*_WP must lie in [1 / FACTOR, FACTOR].
FACTOR = 2.0
#: The fitted exponent must lie here.
EXPONENT_RANGE = (1.2, 1.9)
#: Nikuradse roughness of a flat bed of grains, in d (the design's rough-bed law).
ROUGHNESS = 2.5
#: Height bands of the mobile grains' velocity profile (m, in d): from the fixed base up.
BAND = 1.0


def design_gradient(theta: float, diameter: float, depth: float, rho_f: float, nu: float,
                    s: float, radius: float = 0.5 * PIPE_DIAMETER) -> float:
    """The mean gradient G (m/s²) that gives the Shields number ``theta`` on a flat bed of
    grains of ``diameter`` (m) ``depth`` (m) deep in the pipe of ``radius`` (m), by the
    sidewall split of docs/validation-bed.md ("What G gives θ"): the liquid section above
    the bed, A_f, bounded by the bed's chord B and the wetted wall P_w, both at one bulk
    velocity U; the bed's stress from Colebrook with k_s = ``ROUGHNESS`` d at the
    hydraulic diameter 4 R_h, the wall smooth; then ρf G A_f = τ_b B + τ_w P_w.

    ``rho_f`` (kg/m³), ``nu`` (m²/s), ``s`` = ρs/ρf. The relative roughness k_s / 4R_h
    (0.07–0.2) lies beyond Colebrook's data, so this is an estimate; on the 7.8 mm bed
    it gave G 2% and 6% above the part of the drive that the model's bed and wall took
    at θ_s = 0.10 and 0.20 (G less the share still accelerating the liquid, the steady
    levels of docs/validation-bed.md).
    """
    from scipy.optimize import brentq

    from solver.fluid.analytic import colebrook_friction

    arc = 2.0 * math.acos((radius - depth) / radius)
    chord = 2.0 * radius * math.sin(0.5 * arc)
    a_f = math.pi * radius**2 - segment_area(radius, depth)
    wall = radius * (2.0 * math.pi - arc)
    d_h = 4.0 * a_f / (chord + wall)
    tau_b = theta * (s - 1.0) * rho_f * GRAVITY * diameter
    u = brentq(lambda u: colebrook_friction(u * d_h / nu, ROUGHNESS * diameter / d_h)
               * u * u / 8.0 - tau_b / rho_f, 1e-3, 20.0)
    tau_w = rho_f * colebrook_friction(u * d_h / nu) * u * u / 8.0
    return (tau_b * chord + tau_w * wall) / (rho_f * a_f)


def level_schedule(gradients: list[float], hold: float, first: float, each: float,
                   ramp: float) -> tuple[list[list[float]], list[tuple[float, float]]]:
    """The ramp of steady levels: (``drive.mean_gradient_ramp`` points [[t, G], ...], the
    (start, end) times of each level's plateau, s). The first level lasts ``hold`` +
    ``first`` s (the bed held over ``hold``), each later one ``ramp`` s of linear change
    from the level before, then ``each`` s at its G."""
    points = [[0.0, gradients[0]], [hold + first, gradients[0]]]
    plateaus = [(0.0, hold + first)]
    t = hold + first
    for g in gradients[1:]:
        # rounded to the ns: the times are sums of decimals, written to the case file
        start, end = round(t + ramp, 9), round(t + ramp + each, 9)
        points += [[start, g], [end, g]]
        plateaus.append((start, end))
        t = end
    return points, plateaus


def window_means(time: np.ndarray, values: dict[str, np.ndarray], start: float, end: float
                 ) -> dict[str, float]:
    """The means of ``values`` (each on ``time``, s) over start ≤ t ≤ end, and for
    ``qstar`` the drift: the mean over the window's second half less the first's, over
    the whole window's mean."""
    sel = (time >= start - 1e-9) & (time <= end + 1e-9)
    out = {k: float(np.nanmean(v[sel])) for k, v in values.items()}
    if "qstar" in values:
        mid = 0.5 * (start + end)
        q = values["qstar"]
        late, early = np.nanmean(q[sel & (time > mid)]), np.nanmean(q[sel & (time <= mid)])
        out["qstar_drift"] = float((late - early) / out["qstar"]) if out["qstar"] else math.nan
    out["samples"] = int(sel.sum())
    return out


def fitted_exponent(theta: np.ndarray, qstar: np.ndarray,
                    theta_c: float = sed.WONG_PARKER[1]) -> tuple[float, float]:
    """(m, a) of the least-squares fit of log q* = log a + m log(θ − θ_c) over the points
    with θ > θ_c and q* > 0; NaN with fewer than two."""
    theta, qstar = np.asarray(theta, float), np.asarray(qstar, float)
    use = (theta > theta_c) & (qstar > 0)
    if use.sum() < 2:
        return math.nan, math.nan
    m, log_a = np.polyfit(np.log(theta[use] - theta_c), np.log(qstar[use]), 1)
    return float(m), float(math.exp(log_a))


def layer_velocities(pos: np.ndarray, vel_x: np.ndarray, mobile: np.ndarray, base: float,
                     diameter: float, radius: float, top: float) -> list[dict[str, float]]:
    """The mobile grains' mean axial velocity (m/s) and count by height band of ``BAND``
    d, from the fixed base's cut ``base`` (m above the pipe bottom) to ``top`` (m):
    ``pos`` (n, 3) m, ``vel_x`` (n,) m/s, ``mobile`` (n,) bool."""
    z_b = pos[:, 2] + radius
    width = BAND * diameter
    rows = []
    lo = base
    while lo < top:
        sel = mobile & (z_b >= lo) & (z_b < lo + width)
        rows.append({"z_lo_m": lo, "z_hi_m": lo + width, "grains": int(sel.sum()),
                     "u_x_m_s": float(vel_x[sel].mean()) if sel.any() else math.nan})
        lo += width
    return rows


def midplane_liquid(xyz: np.ndarray, liquid: dict[str, np.ndarray], radius: float,
                    half_width: float = 0.002) -> dict[str, list[float]]:
    """The liquid on the pipe's vertical mid-plane (nodes with |y| < ``half_width``, m),
    averaged along the axis: ``z_m`` (height above the pipe bottom), ``u_x`` (m/s),
    ``liquid_fraction``, ``k`` (m²/s²), ordered by height. ``xyz`` (n_axial + 1, nj, nk,
    3) the periodic grid's nodes (m), the last plane the first's copy; the fields
    (n_axial + 1, nj, nk[, 3]) of one snapshot on them."""
    y, z = xyz[0, :, :, 1], xyz[0, :, :, 2]
    j, k = np.nonzero(np.abs(y) < half_width)
    order = np.argsort(z[j, k])
    j, k = j[order], k[order]
    return {"z_m": (z[j, k] + radius).tolist(),
            "u_x": liquid["velocity"][:-1, j, k, 0].mean(axis=0).tolist(),
            "liquid_fraction": liquid["liquid_fraction"][:-1, j, k].mean(axis=0).tolist(),
            "k": liquid["k"][:-1, j, k].mean(axis=0).tolist()}


def _finite_mean(values: list[float]) -> float:
    """The mean of the finite ``values``; NaN if none (a band with no grain)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else math.nan


def grain_drag(grid, nodes_fields: dict[str, np.ndarray], pos: np.ndarray, vel: np.ndarray,
               diameter: np.ndarray, rho_f: float, mu: float) -> tuple[np.ndarray, np.ndarray]:
    """The drag on each grain (n, 3) N and the liquid velocity at its centre (n, 3) m/s,
    from one snapshot: the model's drag law (Gidaspow, :func:`~solver.coupling.forces.
    fluid_forces` with the lifts off) on the slip between the liquid, interpolated as the
    coupling interpolates it, and the grain. ``nodes_fields``: the snapshot's ``velocity``
    (n_axial + 1, nj, nk, 3) and ``liquid_fraction`` (n_axial + 1, nj, nk) on ``grid``'s
    nodes; ``pos``, ``vel`` (n, 3) m, m/s; ``diameter`` (n,) m. The run itself used the
    force of its last update, on liquid levels interpolated in time, and the lifts: this
    is the same law on the snapshot's level."""
    from solver.coupling.forces import fluid_forces
    from solver.coupling.sampling import ParticleLocator, sample

    n_axial = grid.n_axial
    stacked = np.concatenate([nodes_fields["velocity"],
                              nodes_fields["liquid_fraction"][..., None]], axis=-1)
    # one halo plane each side: the last owned plane before, the periodic copy after
    fields = np.ascontiguousarray(np.concatenate([stacked[n_axial - 1:n_axial], stacked]))
    locator = ParticleLocator(grid, 0, n_axial, 1)
    cells, xi = locator.locate(pos, np.full(len(pos), -1, dtype=np.int64))
    f = sample(fields, locator.local_cells(cells), xi)
    u = f[:, :3]
    force, torque = np.zeros((len(pos), 3)), np.zeros((len(pos), 3))
    fluid_forces(np.ascontiguousarray(u - vel), np.zeros((len(pos), 3)),
                 np.zeros((len(pos), 3)), np.ascontiguousarray(f[:, 3]), diameter, rho_f, mu,
                 force, torque, True, False, False, False)
    return force, u


def run_details(run_dir: Path, data: dict[str, Any], plateaus: list[tuple[float, float]],
                average: float, bed_height: float) -> dict[str, Any]:
    """What the run's snapshots say about the grains and the liquid near them (module
    docstring), per level from the snapshots in its last ``average`` s: the mobile
    grains' mean axial velocity by height band (and the lowest band's over the fastest
    band's), the drag (recomputed, :func:`grain_drag`)
    by height band as a stress over the plan area, the top grains' (centres above
    h − d/2) mean drag over their submerged weight and the liquid velocity at their
    centres, the mid-plane liquid of the level's last snapshot; and whether the fixed
    grains moved (first against last snapshot). ``bed_height`` h at t = 0 (m)."""
    import h5py

    from solver.cases.beds import fix_base, settled_bed
    from solver.cases.schema import LiquidSection, parse_case
    from solver.cases.setup import build_grid

    spec = parse_case(data, "bedload")
    sp = spec.species[0]
    d, radius, length = sp.diameter, 0.5 * spec.geometry.pipe_diameter, \
        spec.geometry.pipe_length
    liquid = spec.liquid or LiquidSection()
    rho_f = liquid.density
    grid = build_grid(spec)
    bed, _ = settled_bed(spec, grid)              # the run's, from the cache
    fields = fix_base(bed, spec, grid)[0].fields
    fixed = fields["fixed"][np.argsort(fields["gid"])] != 0   # snapshot rows are by gid
    base = float(bed_height - spec.bed.fixed_depth)
    width = float(2.0 * math.sqrt(bed_height * (2 * radius - bed_height)))
    weight = (sp.density - rho_f) * GRAVITY * math.pi / 6 * d**3
    top_of = bed_height + 2 * d
    levels = []
    with h5py.File(run_dir / "snapshots.h5", "r") as h5:
        snaps = [h5["snapshots"][k] for k in sorted(h5["snapshots"])]
        times = np.array([g.attrs["time"] for g in snaps])
        moved = (float(np.max(np.abs(snaps[-1]["pos"][()][fixed]
                                     - snaps[0]["pos"][()][fixed])))
                 if fixed.any() else math.nan)
        xyz = grid.nodes
        for _, end in plateaus:
            picks = [g for g, t in zip(snaps, times, strict=True)
                     if end - average - 1e-9 <= t <= end + 1e-9]
            profiles, drags, tops = [], [], []
            mid = None
            for g in picks:
                pos, vel = g["pos"][()], g["vel"][()]
                node = {k: g["liquid"][k][()] for k in ("velocity", "liquid_fraction", "k")}
                profiles.append(layer_velocities(pos, vel[:, 0], ~fixed, base, d, radius,
                                                 top_of))
                drag, u = grain_drag(grid, node, pos, vel, np.full(len(pos), d), rho_f,
                                     rho_f * liquid.viscosity)
                z_b = pos[:, 2] + radius
                rows, lo = [], base - 2 * d
                while lo < top_of:
                    sel = (z_b >= lo) & (z_b < lo + d)
                    rows.append({"z_lo_m": lo, "z_hi_m": lo + d,
                                 "stress_Pa": float(drag[sel, 0].sum() / (length * width))})
                    lo += d
                drags.append(rows)
                top = z_b > bed_height - 0.5 * d
                tops.append((int(top.sum()), float(drag[top, 0].mean() / weight),
                             float(u[top, 0].mean()), float(vel[top, 0].mean())))
                mid = midplane_liquid(xyz, node, radius)
            profile = [{**rows[0], "u_x_m_s": _finite_mean([r["u_x_m_s"] for r in rows]),
                        "grains": float(np.mean([r["grains"] for r in rows]))}
                       for rows in zip(*profiles, strict=True)]
            speeds = [r["u_x_m_s"] for r in profile if math.isfinite(r["u_x_m_s"])]
            levels.append({
                "snapshots": len(picks),
                "mobile_profile": profile,
                # does the motion reach the fixed base: the lowest band's speed over the
                # fastest band's
                "base_band_over_fastest": (profile[0]["u_x_m_s"] / max(speeds)
                                           if speeds and max(speeds) > 0 else math.nan),
                "drag_by_band": [{**rows[0], "stress_Pa": float(np.mean(
                    [r["stress_Pa"] for r in rows]))} for rows in zip(*drags, strict=True)],
                "top_grains": float(np.mean([x[0] for x in tops])) if tops else math.nan,
                "top_drag_over_weight": float(np.mean([x[1] for x in tops]))
                if tops else math.nan,
                "top_liquid_u_x": float(np.mean([x[2] for x in tops])) if tops else math.nan,
                "top_grain_u_x": float(np.mean([x[3] for x in tops])) if tops else math.nan,
                "liquid": mid})
    return {"fixed_grains": int(fixed.sum()), "base_cut_m": base,
            "fixed_max_displacement_m": moved, "levels": levels}


def bedload_measurements(data: dict[str, Any], m: dict[str, np.ndarray],
                         plateaus: list[tuple[float, float]], average: float,
                         details: dict[str, Any] | None = None,
                         design: list[dict[str, float]] | None = None,
                         min_points: int = MIN_POINTS) -> list[Measurement]:
    """The measurements of one size's run (the case ``data``, its metrics ``m``, the
    levels' ``plateaus`` (start, end) s, means over their last ``average`` s;
    ``details`` from :func:`run_details`, ``design`` per level (its target θ and G), or
    None): per level q* / q*_WP, the count of points in ``THETA_RANGE`` (at least
    ``min_points``), the fitted exponent (from three points on: through two a power law
    fits exactly, which tests nothing), and (with ``details``) the fixed base's largest
    displacement."""
    run = steady_series(data, m, "bedload")
    spec, sp = run["spec"], run["species"]
    d, s = sp.diameter, sp.density / run["rho_f"]
    t = run["time"]
    with np.errstate(invalid="ignore", divide="ignore"):
        accel = m["liquid_momentum_rate"] / m["liquid_drive_force"]
    series = {"theta": run["theta"], "qstar": run["qstar"], "gradient": run["gradient"],
              "theta_balance": m["bed_shear_stress_balance"]
              / ((sp.density - run["rho_f"]) * GRAVITY * d),
              "accel_share": accel, "bed_height": m["bed_height"]}
    levels = []
    for i, (start, end) in enumerate(plateaus):
        row = {"level": i, "start_s": start, "end_s": end,
               **window_means(t, series, end - average, end)}
        row["wong_parker"] = float(sed.wong_parker_flux(row["theta"]))
        row["meyer_peter_muller"] = float(sed.meyer_peter_muller_flux(row["theta"]))
        row["ratio_to_wong_parker"] = (row["qstar"] / row["wong_parker"]
                                       if row["wong_parker"] > 0 else math.inf)
        row["drive_load_on_grains"] = row["gradient"] / ((s - 1.0) * GRAVITY)
        if details is not None:
            row.update(details["levels"][i])
        if design is not None:
            row.update(design[i])
        levels.append(row)
    theta = np.array([r["theta"] for r in levels])
    qstar = np.array([r["qstar"] for r in levels])
    exponent, coefficient = fitted_exponent(theta, qstar)
    lo, hi = THETA_RANGE
    checked = [r for r in levels if lo <= r["theta"] <= hi]
    tag = f"d{1e3 * d:g}mm"
    params = {"diameter_m": d, "particles": sp.count, "porosity": run["porosity"],
              "bed_height_m": run["bed_height"], "fixed_depth_m": spec.bed.fixed_depth,
              "hold_s": spec.bed.hold_time, "ramp": spec.drive.mean_gradient_ramp,
              "average_s": average, "n_cross": spec.geometry.n_cross,
              "first_cell_m": spec.geometry.first_cell, "n_axial": spec.geometry.n_axial,
              "bandwidth_m": spec.coupling.bandwidth,
              "turbulent_dispersion": spec.coupling.turbulent_dispersion,
              "dispersion_lifetime": spec.coupling.dispersion_lifetime,
              "turbulence_pore_limit": spec.coupling.turbulence_pore_limit,
              "exponent": exponent, "coefficient": coefficient, "factor": FACTOR,
              "theta_range": THETA_RANGE}
    if details is not None:
        params.update({k: v for k, v in details.items() if k != "levels"})
    # every line of --json carries its params: the levels' profiles and the time series
    # go with the count of points alone, the other measurements get the levels' numbers
    numbers = [{k: v for k, v in r.items() if not isinstance(v, list | dict)}
               for r in levels]
    out = []
    for r, row in zip(levels, numbers, strict=True):
        if not lo <= r["theta"] <= hi:
            continue
        ratio = r["ratio_to_wong_parker"]
        out.append(Measurement(f"wong_parker_{tag}_level{r['level']}", ratio, 1.0,
                               FACTOR - 1.0, {**params, "theta": r["theta"], "level": row},
                               passed_override=1.0 / FACTOR <= ratio <= FACTOR))
    series_out = {"time": t, **{k: series[k] for k in ("theta", "qstar", "theta_balance",
                                                        "accel_share")}}
    out.append(Measurement(f"points_{tag}", len(checked), min_points, 0.0,
                           {**params, "levels": levels, "series": series_out},
                           passed_override=len(checked) >= min_points))
    e_lo, e_hi = EXPONENT_RANGE
    if len(checked) >= 3:
        out.append(Measurement(f"exponent_{tag}", exponent, 0.5 * (e_lo + e_hi),
                               0.5 * (e_hi - e_lo), {**params, "levels": numbers},
                               absolute=True, passed_override=e_lo <= exponent <= e_hi))
    if details is not None:
        moved = details["fixed_max_displacement_m"]
        out.append(Measurement(f"fixed_base_{tag}", moved, 0.0, 0.0, params, absolute=True,
                               passed_override=moved == 0.0))
    return out


def bedload_case(diameter: float, pipe_length: float, depth: float, fixed_depth: float,
                 thetas: tuple, hold: float, first: float, each: float, ramp: float,
                 n_cross: int, bandwidth: float, dispersion: bool = False,
                 pore_limit: bool = False, axial_refinement: int = 1,
                 dispersion_lifetime: float = LIFETIME_CONSTANT
                 ) -> tuple[dict[str, Any], list, list]:
    """The case of one size: (its data, the levels' G (m/s²), their plateaus (s));
    ``dispersion``: the grains see the liquid's velocity fluctuation
    (``coupling.turbulent_dispersion``) with the Lagrangian time ``dispersion_lifetime``
    k/ε; ``pore_limit``: k–ε's eddies do not reach into the bed
    (``coupling.turbulence_pore_limit``); ``axial_refinement``: the reference's axial
    cells (5.6 mm) divided into that many."""
    from solver.cases.schema import LiquidSection

    liquid = LiquidSection()
    base = single_size_bed(diameter, pipe_length, depth, "bedload", {})
    s = base["species"][0]["density"] / liquid.density
    gradients = [design_gradient(th, diameter, depth, liquid.density, liquid.viscosity, s)
                 for th in thetas]
    points, plateaus = level_schedule(gradients, hold, first, each, ramp)
    data = single_size_bed(diameter, pipe_length, depth, "bedload", {
        **bed_grid_fields(pipe_length, n_cross, axial_refinement),
        **steady_bed_fields(diameter, bandwidth, dispersion, pore_limit),
        "coupling.dispersion_lifetime": dispersion_lifetime,
        "drive.mean_gradient_ramp": points, "bed.hold_time": hold,
        "bed.fixed_depth": fixed_depth,
        "run.periods": None, "run.end_time": plateaus[-1][1],
        "run.metrics_interval": 0.05, "run.snapshot_interval": 0.25,
        "run.checkpoint_interval": 2.0})
    return data, gradients, plateaus


@validation_case("bedload",
                 # half the pipe, two levels (θ ≈ 0.21, 0.39), shorter plateaus, one rank:
                 # measured 0.50 and 1.48 x Wong-Parker (θ_s 0.20, 0.39) in 187 s
                 reduced={"pipe_length": 0.0225, "thetas": (0.27, 0.55), "hold": 1.0,
                          "first": 1.5, "each": 1.5, "average": 0.5, "ranks": 1},
                 diameters=(0.003,), pipe_length=0.045, depth=BED_DEPTH,
                 fixed_depth=FIXED_DEPTH, thetas=THETA_TARGETS, hold=3.0, first=2.0,
                 each=2.5, ramp=0.2, average=1.0, n_cross=16, axial_refinement=1,
                 bandwidth=0.004, dispersion=True, dispersion_lifetime=LIFETIME_CONSTANT,
                 pore_limit=True, ranks=2, workdir="", reuse=False)
def bedload(diameters: tuple, pipe_length: float, depth: float, fixed_depth: float,
            thetas: tuple, hold: float, first: float, each: float, ramp: float,
            average: float, n_cross: int, axial_refinement: int, bandwidth: float,
            dispersion: bool, dispersion_lifetime: float, pore_limit: bool, ranks: int,
            workdir: str, reuse: bool) -> list[Measurement]:
    """q* of a bed of one size at steady levels of θ 0.1–0.8 against Wong–Parker.

    Per diameter (m): the bed ``depth`` (m) deep with its base below ``fixed_depth``
    fixed, one level per target θ of ``thetas`` (:func:`bedload_case`, the first
    ``hold`` + ``first`` s with the bed held for ``hold``, the others ``ramp`` + ``each``
    s), means over each level's last ``average`` s; :func:`bedload_measurements`. On
    ``n_cross`` section cells (first cell 3 mm × 12 / n_cross) and the reference's axial
    cells divided by ``axial_refinement``, with the kernel ``bandwidth`` (m), with the
    turbulent dispersion if ``dispersion`` (Lagrangian time ``dispersion_lifetime`` k/ε)
    and the pores' limit on the turbulence if ``pore_limit`` (both by default: the model
    the bed cases validate, docs/validation-bed.md), on ``ranks``
    ranks; the runs kept in ``workdir`` if given, and with ``reuse`` a finished run of
    the same case there measured again instead of run
    (:func:`~solver.studies.bed.run_case_data`).
    """
    out_ms: list[Measurement] = []
    with tempfile.TemporaryDirectory(prefix="segsim-bedload-") as tmp:
        out = Path(workdir) if workdir else Path(tmp)
        for d in diameters:
            data, gradients, plateaus = bedload_case(d, pipe_length, depth, fixed_depth,
                                                     thetas, hold, first, each, ramp,
                                                     n_cross, bandwidth, dispersion,
                                                     pore_limit, axial_refinement,
                                                     dispersion_lifetime)
            lifetime = dispersion_lifetime != LIFETIME_CONSTANT
            name = (f"bedload_d{1e3 * d:g}mm_n{n_cross}{'_dispersion' if dispersion else ''}"
                    f"{'_pore' if pore_limit else ''}"
                    f"{f'_axial{axial_refinement}' if axial_refinement != 1 else ''}"
                    f"{f'_lifetime{dispersion_lifetime:g}' if lifetime else ''}")
            m = run_case_data(data, out, name, ranks, reuse)
            details = run_details(out / name, data, plateaus, average,
                                  float(m["bed_height"][0]))
            design = [{"design_theta": th, "design_gradient": g}
                      for th, g in zip(thetas, gradients, strict=True)]
            out_ms += bedload_measurements(data, m, plateaus, average, details, design,
                                           min(MIN_POINTS, len(thetas)))
    return out_ms
