"""``threshold``: the Shields number at which a bed of one grain size starts to move under
a slowly rising steady drive, against Soulsby & Whitehouse's θ_c (docs/validation-bed.md).

The set-up is the design of docs/validation-bed.md: the reference pipe (50 mm) shortened
to ``pipe_length``, a bed of one size ``BED_DEPTH`` deep (its grain count from the
packing's solid fraction over the circular segment below a flat surface), the grid
``n_cross`` 16 with the kernel b = 4 mm that the ``wave-friction`` case validates. The
drive is a mean pressure gradient rising linearly from ``RAMP_START``
(``drive.mean_gradient_ramp``); the bed is held in place (``bed.hold_time``) over the
first ``hold`` seconds, while the stress is still far below any threshold, which saves
the DEM steps and changes nothing a bed at rest would do; the case checks that it was
below half of θ_c at the release.

What is measured, from the run's metrics:

- the bed surface's shear stress τ_s(t) = τ_a − ρf G n A_seg / W: the drag and lift on
  the grains over the bed's plan area (``bed_shear_stress``, estimate (a)) less the mean
  gradient's load on the liquid in the pores, which reaches the grains as drag through the
  whole depth (n the bed's porosity, A_seg / W the bed's mean depth); the liquid's own
  balance above the bed (estimate (b)) is reported beside it;
- θ(t) = τ_s / ((ρs − ρf) g d) and the dimensionless flux q*(t) (``bedload_flux_star``);
- the threshold: the θ of the first window (``WINDOW`` s) whose mean q* exceeds
  ``REFERENCE_FLUX`` and after which every window's does ("the flux leaves zero": a
  reference-transport threshold, 1e-3 is about two grains in motion over this bed, five
  times the creep of a bed at rest; Wong–Parker's law reaches it at 1.08 × its own
  threshold, so the reference value hardly shifts θ_c).

The check: θ_c within ``THRESHOLD_RANGE`` × Soulsby–Whitehouse's (D* 43 and 64 for 2 and
3 mm: 0.037 and 0.044). The data behind the Shields curve scatter by about a factor 1.5
either side; [0.5, 2] is the issue's statement of what a grain-unresolved model should
reach.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from solver.reference import GRAVITY
from solver.studies.bed import (
    bed_grid_fields,
    run_case_data,
    single_size_bed,
    steady_bed_fields,
    steady_series,
)
from solver.validation import sediment as sed
from solver.validation.registry import Measurement, validation_case

#: The bed's depth (m): 4 d of 2 mm grains, 2.7 d of 3 mm (the reference bed is as deep).
BED_DEPTH = 0.008
#: q* above which the bed counts as transporting.
REFERENCE_FLUX = 1e-3
#: Window of the means the threshold is read from (s).
WINDOW = 0.5
#: θ_c / θ_c,SW must lie in this range.
THRESHOLD_RANGE = (0.5, 2.0)
#: G at t = 0 (m/s²): a flow from rest under a small gradient, not under none (the
#: liquid's initial turbulence is scaled on the bulk velocity G(0) gives).
RAMP_START = 0.02
#: The ramps (m/s² at the end) by diameter: past the model's onset of motion, before its
#: bed fails as a block on the pipe wall (docs/validation-bed.md).
RAMP_END = {0.002: 0.25, 0.003: 0.3}


def flux_threshold(time: np.ndarray, theta: np.ndarray, qstar: np.ndarray,
                   q_ref: float = REFERENCE_FLUX, window: float = WINDOW
                   ) -> tuple[float, float]:
    """(θ_c, t_c): the mean θ and the start time of the first window of ``window`` s
    whose mean q* exceeds ``q_ref`` with every later window's too; NaN if none. Windows
    tile ``time`` from its start; a last partial window is left out."""
    edges = np.arange(time[0], time[-1] + 1e-12, window)
    means = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sel = (time >= a) & (time < b)
        if sel.any():
            means.append((a, float(np.nanmean(theta[sel])), float(np.nanmean(qstar[sel]))))
    above = [q > q_ref for _, _, q in means]
    for i in range(len(means)):
        if all(above[i:]):
            return means[i][1], means[i][0]
    return math.nan, math.nan


def threshold_case(diameter: float, pipe_length: float, ramp_time: float, hold: float,
                   n_cross: int, axial_refinement: int, bandwidth: float, dispersion: bool,
                   pore_limit: bool) -> dict[str, Any]:
    """The case data of one size (``diameter``, m): its bed alone in the pipe
    ``pipe_length`` (m) long, G from ``RAMP_START`` to ``RAMP_END[diameter]`` over
    ``ramp_time`` s, the bed held for the first ``hold`` s, on ``n_cross`` section cells
    and the reference's axial cells divided by ``axial_refinement``."""
    ramp = [[0.0, RAMP_START], [ramp_time, RAMP_END[diameter]]]
    return single_size_bed(diameter, pipe_length, BED_DEPTH, "threshold", {
        **bed_grid_fields(pipe_length, n_cross, axial_refinement),
        **steady_bed_fields(diameter, bandwidth, dispersion, pore_limit),
        "drive.mean_gradient_ramp": ramp, "bed.hold_time": hold,
        "run.periods": None, "run.end_time": ramp_time,
        "run.metrics_interval": 0.05, "run.snapshot_interval": 1.0,
        "run.checkpoint_interval": 2.0})


@validation_case("threshold",
                 # half the pipe, one size, a ramp two thirds as long, on one rank (a
                 # 4-cell axis cannot be cut in two): measured 1.01 x in 170 s
                 reduced={"diameters": (0.003,), "pipe_length": 0.0225, "ramp_time": 8.0,
                          "ranks": 1},
                 pipe_length=0.045, diameters=(0.002, 0.003), ramp_time=12.0,
                 hold=1.0, n_cross=16, axial_refinement=1, bandwidth=0.004,
                 dispersion=True, pore_limit=True, ranks=2, workdir="")
def threshold(pipe_length: float, diameters: tuple, ramp_time: float, hold: float,
              n_cross: int, axial_refinement: int, bandwidth: float, dispersion: bool,
              pore_limit: bool, ranks: int, workdir: str) -> list[Measurement]:
    """θ_c of each size from a ramp of the mean gradient, against Soulsby–Whitehouse.

    Per diameter, the case of :func:`threshold_case` (metrics every 0.05 s); θ_c by
    :func:`flux_threshold` on θ(t) from the surface stress.
    ``dispersion``: the grains see the liquid's velocity fluctuation
    (``coupling.turbulent_dispersion``); ``pore_limit``: k–ε's eddies do not reach into
    the bed (``coupling.turbulence_pore_limit``). Both on by default: the model the bed
    cases validate (without them the beds start at 3.5–5 × θ_c; docs/validation-bed.md).
    Two measurements per size: θ_c / θ_c,SW within ``THRESHOLD_RANGE``, and θ at the
    release below half θ_c,SW (else the hold could have hidden the onset).
    """
    out_ms: list[Measurement] = []
    with tempfile.TemporaryDirectory(prefix="segsim-threshold-") as tmp:
        out = Path(workdir) if workdir else Path(tmp)
        for d in diameters:
            data = threshold_case(d, pipe_length, ramp_time, hold, n_cross,
                                  axial_refinement, bandwidth, dispersion, pore_limit)
            name = (f"threshold_d{1e3 * d:g}mm"
                    f"{f'_n{n_cross}_axial{axial_refinement}' if axial_refinement != 1 else ''}")
            m = run_case_data(data, out, name, ranks)
            out_ms += threshold_measurements(data, m)
    return out_ms


def threshold_measurements(data: dict[str, Any], m: dict[str, np.ndarray]
                           ) -> list[Measurement]:
    """The two measurements of one size's run (the case ``data``, its metrics ``m``):
    θ_c / θ_c,SW within ``THRESHOLD_RANGE``, and θ at the release below half θ_c,SW."""
    run = steady_series(data, m, "threshold")
    spec, sp, t, theta, qstar = run["spec"], run["species"], run["time"], run["theta"], \
        run["qstar"]
    d, rho_f, porosity, h0 = sp.diameter, run["rho_f"], run["porosity"], run["bed_height"]
    ramp = spec.drive.mean_gradient_ramp
    hold = spec.bed.hold_time
    theta_c, t_c = flux_threshold(t, theta, qstar)
    expected = float(sed.soulsby_whitehouse_critical_shields(
        sed.dimensionless_grain_size(d, sp.density / rho_f, run["viscosity"], GRAVITY)))
    released = float(np.nanmax(theta[t <= hold + 1e-9]))
    params = {"diameter_m": d, "theta_c": theta_c, "soulsby_whitehouse_theta_c": expected,
              "particles": sp.count, "porosity": porosity, "bed_height_m": h0,
              "ramp": ramp, "hold_s": hold, "threshold_time_s": t_c,
              "theta_at_release": released, "reference_flux": REFERENCE_FLUX,
              "window_s": WINDOW, "n_cross": spec.geometry.n_cross,
              "n_axial": spec.geometry.n_axial,
              "bandwidth_m": spec.coupling.bandwidth,
              "turbulent_dispersion": spec.coupling.turbulent_dispersion,
              "turbulence_pore_limit": spec.coupling.turbulence_pore_limit,
              "series": {"time": t, "theta": theta, "qstar": qstar,
                         "tau_balance": m["bed_shear_stress_balance"],
                         "base_velocity": m["bed_base_velocity"]}}
    ratio = theta_c / expected
    lo, hi = THRESHOLD_RANGE
    return [Measurement(f"threshold_d{1e3 * d:g}mm", ratio, 1.0, hi - 1.0, params,
                        passed_override=lo <= ratio <= hi),
            Measurement(f"held_below_d{1e3 * d:g}mm", released / expected, 0.0, 0.5, params,
                        passed_override=released < 0.5 * expected)]
