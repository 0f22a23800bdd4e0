"""``wave-friction``: the peak bed shear stress of the oscillating flow over the reference
bed, held in place, against the rough-bed wave friction laws (docs/validation-bed.md).

The laws (Swart 1974, Jonsson 1966, Nielsen 1992, Soulsby 1997;
:mod:`solver.validation.sediment`) give τ = ½ ρf f_w(A/k_s) U0² for a bed that stays
put, A = U0 T/2π the orbital amplitude. The reference bed does not stay put: it slides as
a block every half period (Sleath number 2.1 against its onset 0.15, the ``plug-flow``
case). So the case holds it: its grains are made ``HELD_DENSITY_RATIO`` times denser
(Sleath number 0.01 at 0.6 m/s), with the reference's own DEM step so that the liquid step
stays the reference's; the liquid sees the same grains in the same places. Measured: the
peak of |``bed_shear_stress_balance``| (the momentum the liquid above the bed surface
hands down, docs/bed-quantities.md, estimate (b)) from the second period on. Estimate (a),
drag and lift over the bed's plan area, carries the pore liquid's share of the pressure
gradient (the load on the grains, not the boundary layer's stress) and is reported only.

The tolerance is the band the published laws span for this bed, nothing wider: each of
the four laws at k_s = 2.5 d (the flat-bed roughness of Nielsen and Soulsby) for d from
the smaller to the larger species (2 and 3 mm), i.e. 4 laws × the mix's range of k_s. At
0.6 m/s that is 22.4–38.6 Pa, 0.72–1.24 × Swart at the number-mean d. A measured stress
outside it is a model whose bed is rougher or smoother than any flat bed of these grains
in the data the laws were fitted to.

The grid: n_cross 16 (first cell 2.25 mm) with the kernel bandwidth b = 4 mm, which the
reference case now runs too, not its earlier n_cross 12 and b = 6 mm, over which the held
bed reads 1.5–1.6 × Swart: b = 6 mm smears the bed's top over 12 mm, deeper than the wave
boundary layer (docs/validation-bed.md, where the convergence in b and in the grid is measured).
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from solver.cases.schema import LIFETIME_CONSTANT
from solver.reference import GRAVITY, PIPE_LENGTH
from solver.studies.bed import SLIP_VELOCITY, bed_grid_fields, reference_in_pipe, run_case_data
from solver.validation import sediment as sed
from solver.validation.registry import Measurement, validation_case

#: The held bed's grains are this many times denser than the reference's.
HELD_DENSITY_RATIO = 100.0
#: The drive amplitudes of the full case (m/s): A/k_s 1.5–3.4 over the mix's k_s.
AMPLITUDES = (0.4, 0.5, 0.6)
#: The laws the stress is held against, by name.
LAWS = {"swart": sed.swart_friction_factor, "jonsson": sed.jonsson_friction_factor,
        "nielsen": sed.nielsen_friction_factor, "soulsby": sed.soulsby_friction_factor}
#: Flat-bed roughness k_s = FLAT_BED_ROUGHNESS × d (Nielsen 1992; Soulsby 1997).
FLAT_BED_ROUGHNESS = 2.5


def law_stresses(u0: float, period: float, diameters: list[float], d_mean: float,
                 rho_f: float) -> dict[str, Any]:
    """What the laws give at drive amplitude ``u0`` (m/s), period ``period`` (s): the
    band over every law at k_s = 2.5 d for each of ``diameters`` (m), and Swart's law at
    k_s = 2.5 ``d_mean`` (the reference value the ratios are taken to). Pa."""
    a = float(sed.orbital_amplitude(u0, period))
    by_law = {name: [float(sed.wave_shear_stress(u0, law(a, FLAT_BED_ROUGHNESS * d), rho_f))
                     for d in diameters] for name, law in LAWS.items()}
    every = [t for values in by_law.values() for t in values]
    swart = float(sed.wave_shear_stress(
        u0, sed.swart_friction_factor(a, FLAT_BED_ROUGHNESS * d_mean), rho_f))
    return {"orbital_amplitude_m": a, "A_over_ks_mean": a / (FLAT_BED_ROUGHNESS * d_mean),
            "by_law_Pa": by_law, "band_Pa": [min(every), max(every)], "swart_mean_Pa": swart}


def held(data: dict[str, Any], dem_step: float) -> dict[str, Any]:
    """``data`` with its grains ``HELD_DENSITY_RATIO`` times denser, at the DEM step
    ``dem_step`` (s)."""
    from solver.cases.schema import apply_overrides

    changes: dict[str, Any] = {"run.dt": dem_step}
    for i, sp in enumerate(data["species"]):
        changes[f"species[{i}].density"] = sp["density"] * HELD_DENSITY_RATIO
    return apply_overrides(data, changes, "wave-friction")


def peak_stresses(m: dict[str, np.ndarray], after: float) -> dict[str, float]:
    """The peaks of |τ_b| by both estimates and of the base velocity, t/T ≥ ``after``."""
    window = m["t_over_T"] >= after - 1e-9
    return {"tau_balance_peak_Pa": float(np.nanmax(np.abs(m["bed_shear_stress_balance"][window]))),
            "tau_drag_peak_Pa": float(np.nanmax(np.abs(m["bed_shear_stress"][window]))),
            "base_velocity_peak_m_s": float(np.nanmax(np.abs(m["bed_base_velocity"][window])))}


def wave_friction_case(pipe_length: float, n_cross: int, axial_refinement: int,
                       bandwidth: float, dispersion: bool, dispersion_lifetime: float,
                       pore_limit: bool) -> dict[str, Any]:
    """The case data of :func:`wave_friction` before the bed is held: the reference case
    in a pipe ``pipe_length`` long on ``n_cross`` section cells (first cell 3 mm ×
    12/n_cross), its axial cells divided by ``axial_refinement``, kernel ``bandwidth``
    (m), and the coupling options (see :func:`wave_friction`)."""
    return reference_in_pipe(pipe_length, {
        **bed_grid_fields(pipe_length, n_cross, axial_refinement),
        "coupling.bandwidth": bandwidth, "output.figures": False,
        "coupling.turbulent_dispersion": dispersion,
        "coupling.dispersion_lifetime": dispersion_lifetime,
        "coupling.turbulence_pore_limit": pore_limit}, "wave-friction")


@validation_case("wave-friction",
                 reduced={"pipe_length": 0.045, "amplitudes": (0.6,), "periods": 1.5,
                          "refine": False, "ranks": 1},
                 pipe_length=PIPE_LENGTH, amplitudes=AMPLITUDES, periods=2.0, n_cross=16,
                 axial_refinement=1, bandwidth=0.004, dispersion=True,
                 dispersion_lifetime=LIFETIME_CONSTANT, pore_limit=True, refine=True, ranks=2,
                 workdir="")
def wave_friction(pipe_length: float, amplitudes: tuple, periods: float, n_cross: int,
                  axial_refinement: int, bandwidth: float, dispersion: bool,
                  dispersion_lifetime: float, pore_limit: bool, refine: bool,
                  ranks: int, workdir: str) -> list[Measurement]:
    """The held bed's peak stress inside the band of the rough-bed wave friction laws.

    The reference case (mix, contact law, drive period) in a pipe ``pipe_length`` long
    (grain counts and axial cells scaled with it), on ``n_cross`` section cells (first
    cell 3 mm × 12/n_cross) with kernel bandwidth ``bandwidth`` (m), the bed held, run
    from rest for ``periods`` periods at each of ``amplitudes`` (m/s); the peaks from the
    second period on (the first carries the start from rest). One measurement per
    amplitude, τ/τ_Swart(d̄) within the laws' band (module docstring), and one that the
    bed was held (its base below the plug-flow case's slip velocity, else the comparison
    is not with a fixed bed). ``dispersion``: the grains see the liquid's velocity
    fluctuation (``coupling.turbulent_dispersion``); ``pore_limit``: k–ε's eddies do not
    reach into the bed (``coupling.turbulence_pore_limit``); both on by default, the
    model the bed cases validate (docs/validation-bed.md). ``axial_refinement``: the
    axial cells divided by it; ``dispersion_lifetime``: C_L in the fluctuation's
    Lagrangian time C_L k/ε (``coupling.dispersion_lifetime``), as in ``bedload``.
    ``refine``: the largest amplitude once more with the section cells doubled (the
    near-bed cells halved), its change reported, not checked.
    """
    from solver.cases.schema import LiquidSection, parse_case
    from solver.cases.setup import to_contact, to_species
    from solver.dem.contact import default_time_step, pair_tables

    data = wave_friction_case(pipe_length, n_cross, axial_refinement, bandwidth, dispersion,
                              dispersion_lifetime, pore_limit)
    spec = parse_case(data, "wave-friction")
    dem_step = spec.run.dt or default_time_step(pair_tables(to_species(spec),
                                                            to_contact(spec)))
    period = spec.drive.period
    diameters = [s.diameter for s in spec.species]
    d_mean = sum(s.diameter * s.count for s in spec.species) / spec.n_particles
    rho_f = (spec.liquid or LiquidSection()).density
    v_slip = SLIP_VELOCITY * math.sqrt(GRAVITY * min(diameters))
    base = held(data, dem_step)
    runs: list[dict[str, Any]] = []

    def run(u0: float, n: int, out: Path) -> dict[str, Any]:
        from solver.cases.schema import apply_overrides

        case = apply_overrides(base, {
            "drive.u0": u0, "run.periods": periods, "run.metrics_interval": period / 40,
            "run.snapshot_interval": period * periods, "run.checkpoint_interval": period,
            **bed_grid_fields(pipe_length, n, axial_refinement)}, "wave-friction")
        m = run_case_data(case, out, f"held_u{u0:g}_n{n}", ranks)
        row = {"u0": u0, "n_cross": n, **peak_stresses(m, 1.0),
               **law_stresses(u0, period, diameters, d_mean, rho_f)}
        row["ratio_to_swart"] = row["tau_balance_peak_Pa"] / row["swart_mean_Pa"]
        row["band_over_swart"] = [t / row["swart_mean_Pa"] for t in row["band_Pa"]]
        runs.append(row)
        return row

    with tempfile.TemporaryDirectory(prefix="segsim-wave-") as tmp:
        out = Path(workdir) if workdir else Path(tmp)
        for u0 in amplitudes:
            run(u0, n_cross, out)
        fine = run(max(amplitudes), 2 * n_cross, out) if refine else None
    params = {"n_cross": n_cross, "n_axial": data["geometry"]["n_axial"],
              "bandwidth_m": bandwidth, "particles": spec.n_particles,
              "turbulent_dispersion": dispersion, "dispersion_lifetime": dispersion_lifetime,
              "turbulence_pore_limit": pore_limit,
              "held_density_ratio": HELD_DENSITY_RATIO, "dem_step_s": dem_step,
              "d_mean_m": d_mean, "diameters_m": diameters, "period_s": period,
              "liquid_density": rho_f, "periods": periods, "slip_velocity_m_s": v_slip,
              "roughness_over_d": FLAT_BED_ROUGHNESS, "runs": runs}
    if fine is not None:
        coarse = next(r for r in runs if r["u0"] == fine["u0"] and r["n_cross"] == n_cross)
        params["refined_change"] = fine["tau_balance_peak_Pa"] / coarse["tau_balance_peak_Pa"] - 1
    out_ms = []
    for row in runs[:len(amplitudes)]:
        lo, hi = row["band_over_swart"]
        out_ms.append(Measurement(
            f"stress_over_swart_u{row['u0']:g}", row["ratio_to_swart"], 0.5 * (lo + hi),
            0.5 * (hi - lo) / (0.5 * (lo + hi)), params,
            passed_override=lo <= row["ratio_to_swart"] <= hi))
    slip = max(r["base_velocity_peak_m_s"] for r in runs) / v_slip
    out_ms.append(Measurement("held_bed_slip", slip, 0.0, 1.0, params,
                              passed_override=slip < 1.0))
    return out_ms
