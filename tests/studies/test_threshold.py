"""The ``threshold`` case's parts (solver/studies/threshold.py): the bed of one size, the
surface stress, the flux threshold; the case itself at full size only (a ramp of 12 s of
simulated time, about 10 min a size on 2 cores)."""

import math

import numpy as np
import pytest
from helpers import Range, check_case, check_measurements

from solver import studies
from solver.studies.bed import segment_area, single_size_bed, surface_stress
from solver.studies.threshold import BED_DEPTH, flux_threshold


def test_segment_area_against_the_half_and_the_whole_circle():
    r = 0.025
    assert segment_area(r, r) == pytest.approx(math.pi * r * r / 2, rel=1e-14)
    assert segment_area(r, 2 * r) == pytest.approx(math.pi * r * r, rel=1e-14)
    assert segment_area(r, 0.0) == 0.0
    # the 8 mm bed of docs/validation-bed.md: 203 mm²
    assert segment_area(r, BED_DEPTH) == pytest.approx(2.03e-4, rel=2e-3)


def test_single_size_beds_hold_the_counts_of_the_design():
    """docs/validation-bed.md: 2,614 grains of 2 mm or 775 of 3 mm in 90 mm; half here."""
    for d, count in ((0.002, 1307), (0.003, 387)):
        data = single_size_bed(d, 0.045, BED_DEPTH, "threshold", {})
        (sp,) = data["species"]
        assert sp["diameter"] == d and abs(sp["count"] - count) <= 1
        assert data["geometry"]["pipe_length"] == 0.045


def test_the_surface_stress_takes_the_pore_liquids_load_out():
    """τ_s = τ_a − ρf G n A_seg/W: on a bed 8 mm deep (A_seg/W = 5.53 mm), n = 0.4,
    G = 0.5 m/s², that is 1.10 Pa off."""
    r, h = 0.025, 0.008
    w = 2 * math.sqrt(h * (2 * r - h))
    m = {"bed_height": np.full(3, h), "bed_width": np.full(3, w),
         "bed_shear_stress": np.array([1.0, 2.0, 3.0])}
    tau = surface_stress(m, np.full(3, 0.5), 0.4, 998.2, r)
    np.testing.assert_allclose(3.0 - tau[2], 998.2 * 0.5 * 0.4 * segment_area(r, h) / w)
    assert 3.0 - tau[2] == pytest.approx(1.10, abs=0.01)


def test_the_flux_threshold_is_where_the_flux_leaves_zero_for_good():
    t = np.arange(0.0, 10.0, 0.05)
    theta = 0.01 * t                              # a ramp of θ
    q = np.where(t > 6.0, 0.01 * (t - 6.0), 0.0)  # transport from t = 6 s
    q[(t > 2.0) & (t < 2.4)] = 0.05               # a burst that stops again
    theta_c, t_c = flux_threshold(t, theta, q)
    # the window [6.0, 6.5) has mean q* 2.25e-3 > 1e-3, and every later one more
    assert t_c == pytest.approx(6.0) and theta_c == pytest.approx(0.06225, rel=1e-9)
    assert math.isnan(flux_threshold(t, theta, np.zeros_like(t))[0])


@pytest.mark.mpi
@pytest.mark.validation
def test_threshold_reduced(reduced_runs):
    """Half the pipe (194 grains of 3 mm), the ramp to 0.3 m/s² in 8 s instead of 12, one
    rank, the case's default model (dispersion and the pores' limit): θ_c within the
    factor 2 of Soulsby–Whitehouse that the scatter of the data behind the Shields curve
    allows, and the bed released below half of it. Measured 1.01 × in 170 s (run by
    ``segsim validate threshold --reduced --json`` beside other tests, conftest.py)."""
    check_measurements(reduced_runs.measurements("threshold"),
                       {"threshold_d3mm": Range(0.5, 2.0), "held_below_d3mm": Range(0.0, 0.5)})


@pytest.mark.slow
@pytest.mark.validation
def test_threshold_full():
    """Both sizes, the full ramp, with the case's default model (the turbulent dispersion
    and the pores' limit on the turbulence): measured 1.59 × (2 mm) and 1.49 × (3 mm)
    Soulsby–Whitehouse (docs/validation-bed.md)."""
    studies.load()
    pins = {q: Range(0.5, 2.0) for q in ("threshold_d2mm", "threshold_d3mm")}
    pins.update({q: Range(0.0, 0.5) for q in ("held_below_d2mm", "held_below_d3mm")})
    check_case("threshold", pins, reduced=False)


def test_the_measurements_of_one_run():
    """θ_c / θ_c,SW and the release check from a run's metrics, here made up: a surface
    stress rising linearly in time, transport from t = 6 s."""
    from solver.studies.threshold import threshold_measurements
    from solver.validation import sediment as sd

    ramp = [[0.0, 0.02], [12.0, 0.3]]
    data = single_size_bed(0.003, 0.045, BED_DEPTH, "threshold", {
        "drive.u0": 0.0, "drive.mean_gradient_ramp": ramp, "bed.hold_time": 1.0,
        "run.periods": None, "run.end_time": 12.0, "run.metrics_interval": 0.05,
        "run.snapshot_interval": 1.0, "run.checkpoint_interval": 2.0})
    t = np.arange(0.0, 12.0 + 1e-9, 0.05)
    h = np.full(t.size, BED_DEPTH)
    w = np.full(t.size, 2 * math.sqrt(BED_DEPTH * (0.05 - BED_DEPTH)))
    sub = (1996.4 - 998.2) * 9.81 * 0.003
    porosity = 1 - 387 * math.pi / 6 * 0.003**3 / (0.045 * segment_area(0.025, BED_DEPTH))
    gradient = np.interp(t, *np.array(ramp).T)
    pore = 998.2 * gradient * porosity * segment_area(0.025, BED_DEPTH) / w
    theta = 0.02 * t                                   # the surface stress's θ
    m = {"time": t, "bed_height": h, "bed_width": w, "bed_shear_stress": theta * sub + pore,
         "bedload_flux_star": np.where(t > 6.0, 0.01, 0.0)[:, None],
         "bed_shear_stress_balance": theta * sub, "bed_base_velocity": np.zeros(t.size)}
    ratio, held = threshold_measurements(data, m)
    expected = sd.soulsby_whitehouse_critical_shields(
        sd.dimensionless_grain_size(0.003, 2.0, 1.004e-6, 9.81))
    # the first window of transport for good is [6.0, 6.5): the mean θ over it, 0.1245
    assert ratio.params["theta_c"] == pytest.approx(0.1245, rel=1e-9)
    assert ratio.measured == pytest.approx(0.1245 / expected, rel=1e-9) and not ratio.passed
    assert ratio.params["porosity"] == pytest.approx(porosity, rel=1e-12)
    assert held.measured == pytest.approx(0.02 / expected, rel=1e-9) and held.passed


def test_the_threshold_case_takes_the_finer_cells_it_is_given():
    """The refinement study's grid (docs/validation-bed.md): the section cells and first
    cell as ``n_cross`` says, the reference's 5.6 mm axial cells divided by
    ``axial_refinement``; the ramp and hold as asked."""
    from solver.studies.threshold import RAMP_END, RAMP_START, threshold_case

    plain = threshold_case(0.003, 0.045, 12.0, 1.0, 16, 1, 0.004, True, True)
    finer = threshold_case(0.003, 0.045, 12.0, 1.0, 32, 2, 0.004, True, True)
    assert (plain["geometry"]["n_axial"], finer["geometry"]["n_axial"]) == (8, 16)
    assert (plain["geometry"]["n_cross"], finer["geometry"]["n_cross"]) == (16, 32)
    assert finer["geometry"]["first_cell"] == pytest.approx(0.001125)
    assert finer["drive"]["mean_gradient_ramp"] == [[0.0, RAMP_START], [12.0, RAMP_END[0.003]]]
    assert finer["bed"]["hold_time"] == 1.0 and finer["run"]["end_time"] == 12.0


def test_the_bed_cases_grid_is_the_references_or_its_halved_cells():
    from solver.studies.bed import bed_grid_fields, reference_in_pipe

    ref = reference_in_pipe(0.09)["geometry"]
    plain, finer = bed_grid_fields(0.09), bed_grid_fields(0.09, 32, 2)
    assert plain["geometry.n_cross"] == ref["n_cross"] == 16
    assert plain["geometry.n_axial"] == ref["n_axial"] == 16
    assert plain["geometry.first_cell"] == pytest.approx(ref["first_cell"], rel=1e-12)
    assert finer == {"geometry.n_cross": 32, "geometry.n_axial": 32,
                     "geometry.first_cell": pytest.approx(0.5 * ref["first_cell"])}
    assert bed_grid_fields(0.045, 32, 2)["geometry.n_axial"] == 16
