"""The ``bedload`` case's parts (solver/studies/bedload.py): the levels' design, the
measurement from a run's metrics, the exponent's fit; the case itself at full size only
(six steady levels, about 20 s of simulated time on a bed of 946 grains)."""

import math

import numpy as np
import pytest
from helpers import Range

from solver import studies
from solver.studies import bedload as bl
from solver.studies.bed import segment_area
from solver.validation import sediment as sd

RHO_F, NU, S = 998.2, 1.004e-6, 1996.4 / 998.2


def test_the_design_gradient_reproduces_the_design_table():
    """docs/validation-bed.md, "What G gives θ" (the 8 mm bed, rough-bed column): 3 mm
    grains at θ = 0.1, 0.2, 0.4, 0.8 need G = 0.099, 0.191, 0.372, 0.724 m/s²."""
    for theta, g in ((0.1, 0.099), (0.2, 0.191), (0.4, 0.372), (0.8, 0.724)):
        assert bl.design_gradient(theta, 0.003, 0.008, RHO_F, NU, 1996.4 / 998.2) == \
            pytest.approx(g, abs=6e-4)


def test_the_design_matches_the_models_stress_on_the_7_8_mm_bed():
    """docs/data/steady_levels_3mm.json: θ_s = 0.101 at G = 0.12 and 0.202 at G = 0.2 with
    20% and 10% of the drive still accelerating the liquid; the design's G for those θ_s
    is 1.8% and 6.1% above the part of G the bed and the wall took."""
    for g, theta, accel in ((0.12, 0.1006, 0.196), (0.2, 0.2020, 0.099)):
        design = bl.design_gradient(theta, 0.003, 0.0078, RHO_F, NU, S)
        assert design == pytest.approx(g * (1 - accel), rel=0.07)


def test_the_levels_aim_at_the_range_by_the_cases_own_estimate():
    """Every target inside the checked range with a margin of 10% either way (the
    estimate's error on the model above is 2–6%), at least ``MIN_POINTS`` of them, each
    G above the last and inside the schema's bound, and S_G, the drive's own load on
    the grains, below a tenth of their submerged weight."""
    data, gradients, plateaus = bl.bedload_case(0.003, 0.045, bl.BED_DEPTH, bl.FIXED_DEPTH,
                                                bl.THETA_TARGETS, 3.0, 2.0, 2.5, 0.2, 16,
                                                0.004)
    lo, hi = bl.THETA_RANGE
    targets = np.array(bl.THETA_TARGETS)
    assert len(targets) >= bl.MIN_POINTS + 1
    assert np.all((targets > 1.1 * lo) & (targets < hi / 1.1))
    assert np.all(np.diff(gradients) > 0) and max(gradients) < 9.81
    assert max(gradients) / ((S - 1) * 9.81) < 0.1
    assert data["bed"] == {"max_time": 1.0, "hold_time": 3.0, "fixed_depth": bl.FIXED_DEPTH}
    assert data["run"]["end_time"] == pytest.approx(18.5)
    assert plateaus[0] == (0.0, 5.0) and plateaus[1] == (5.2, 7.7)
    assert data["drive"]["mean_gradient_ramp"][2] == [5.2, gradients[1]]
    (sp,) = data["species"]
    assert sp["diameter"] == 0.003 and sp["count"] == 946
    # the base stays below the free layer and above the pipe bottom: 6 mm of it fixed
    assert 2 * 0.003 <= bl.BED_DEPTH - bl.FIXED_DEPTH


def test_the_axial_cells_and_the_eddy_lifetime_are_the_cases_to_set():
    plain, _, _ = bl.bedload_case(0.003, 0.045, bl.BED_DEPTH, bl.FIXED_DEPTH,
                                  bl.THETA_TARGETS, 3.0, 2.0, 2.5, 0.2, 16, 0.004)
    finer, _, _ = bl.bedload_case(0.003, 0.045, bl.BED_DEPTH, bl.FIXED_DEPTH,
                                  bl.THETA_TARGETS, 3.0, 2.0, 2.5, 0.2, 32, 0.0025, True,
                                  True, axial_refinement=2, dispersion_lifetime=0.45)
    # the reference's 5.6 mm axial cells over the half-length pipe, then halved
    assert (plain["geometry"]["n_axial"], finer["geometry"]["n_axial"]) == (8, 16)
    assert plain["coupling"]["dispersion_lifetime"] == 0.15
    assert finer["coupling"]["dispersion_lifetime"] == 0.45
    assert finer["geometry"]["n_cross"] == 32 and finer["coupling"]["bandwidth"] == 0.0025


def test_the_exponent_of_a_power_law_comes_back():
    theta = np.array([0.03, 0.1, 0.2, 0.4, 0.8])
    q = 2.0 * (theta - 0.0495).clip(0) ** 1.7
    m, a = bl.fitted_exponent(theta, q)
    assert m == pytest.approx(1.7, rel=1e-12) and a == pytest.approx(2.0, rel=1e-12)
    assert math.isnan(bl.fitted_exponent(theta[:2], q[:2])[0])


def made_up_metrics(data, plateaus, factor):
    """Metrics of a run that had exactly the design's θ_s at each level (the surface
    stress plus the pore load as estimate (a)) and q* = ``factor`` × Wong–Parker."""
    t = np.arange(0.0, plateaus[-1][1] + 1e-9, 0.05)
    ramp = np.array(data["drive"]["mean_gradient_ramp"])
    gradient = np.interp(t, *ramp.T)
    theta = np.interp(gradient, sorted(ramp[::2, 1]), sorted(bl.THETA_TARGETS))
    h = np.full(t.size, bl.BED_DEPTH)
    w = np.full(t.size, 2 * math.sqrt(bl.BED_DEPTH * (0.05 - bl.BED_DEPTH)))
    (sp,) = data["species"]
    porosity = 1 - sp["count"] * math.pi / 6 * 0.003**3 / (0.045 * segment_area(0.025,
                                                                                 bl.BED_DEPTH))
    sub = (1996.4 - RHO_F) * 9.81 * 0.003
    pore = RHO_F * gradient * porosity * segment_area(0.025, bl.BED_DEPTH) / w
    return {"time": t, "bed_height": h, "bed_width": w, "bed_shear_stress": theta * sub + pore,
            "bed_shear_stress_balance": theta * sub,
            "bedload_flux_star": (factor * sd.wong_parker_flux(theta))[:, None],
            "liquid_momentum_rate": 0.01 * gradient, "liquid_drive_force": gradient}


@pytest.mark.parametrize("factor, passes", [(1.9, True), (0.55, True), (2.1, False),
                                            (0.45, False)])
def test_the_measurements_of_one_run(factor, passes):
    data, gradients, plateaus = bl.bedload_case(0.003, 0.045, bl.BED_DEPTH, bl.FIXED_DEPTH,
                                                bl.THETA_TARGETS, 3.0, 2.0, 2.5, 0.2, 16,
                                                0.004)
    m = made_up_metrics(data, plateaus, factor)
    ms = bl.bedload_measurements(data, m, plateaus, 1.0)
    by = {x.name: x for x in ms}
    level = [x for x in ms if x.name.startswith("wong_parker_d3mm_level")]
    assert len(level) == len(bl.THETA_TARGETS)
    for x in level:
        assert x.measured == pytest.approx(factor, rel=1e-9) and x.passed == passes
    assert by["points_d3mm"].measured == 6 and by["points_d3mm"].passed
    # q* = c (θ − 0.0495)^1.5 exactly: the fit gives 1.5 whatever c
    assert by["exponent_d3mm"].measured == pytest.approx(1.5, rel=1e-9)
    assert by["exponent_d3mm"].passed
    levels = by["points_d3mm"].params["levels"]
    assert level[0].params["level"] == {k: v for k, v in levels[0].items()
                                        if not isinstance(v, list | dict)}
    assert "series" in by["points_d3mm"].params and "series" not in level[0].params
    np.testing.assert_allclose([r["theta"] for r in levels], bl.THETA_TARGETS, rtol=1e-9)
    assert all(r["accel_share"] == pytest.approx(0.01) for r in levels)
    assert all(abs(r["qstar_drift"]) < 1e-9 and r["samples"] == 21 for r in levels)


def test_a_flux_of_the_wrong_slope_fails_the_exponent():
    data, _, plateaus = bl.bedload_case(0.003, 0.045, bl.BED_DEPTH, bl.FIXED_DEPTH,
                                        bl.THETA_TARGETS, 3.0, 2.0, 2.5, 0.2, 16, 0.004)
    m = made_up_metrics(data, plateaus, 1.0)
    th = (m["bed_shear_stress_balance"] / ((1996.4 - RHO_F) * 9.81 * 0.003))
    m["bedload_flux_star"] = (0.5 * (th - 0.0495) ** 2.5)[:, None]
    by = {x.name: x for x in bl.bedload_measurements(data, m, plateaus, 1.0)}
    assert by["exponent_d3mm"].measured == pytest.approx(2.5, rel=1e-6)
    assert not by["exponent_d3mm"].passed


def test_the_mobile_velocity_profile_by_band():
    pos = np.array([[0.0, 0.0, -0.025 + z] for z in (0.004, 0.0065, 0.007, 0.0095, 0.013)])
    vel = np.array([0.0, 0.01, 0.03, 0.1, 0.2])
    mobile = np.array([False, True, True, True, True])
    rows = bl.layer_velocities(pos, vel, mobile, 0.006, 0.003, 0.025, 0.012)
    assert [r["grains"] for r in rows] == [2, 1]
    assert rows[0]["u_x_m_s"] == pytest.approx(0.02) and rows[1]["u_x_m_s"] == 0.1
    assert rows[0]["z_lo_m"] == 0.006 and rows[-1]["z_hi_m"] == pytest.approx(0.012)


@pytest.mark.mpi
@pytest.mark.validation
def test_bedload_reduced(reduced_runs):
    """Half the pipe, two steady levels aimed at θ 0.27 and 0.55 (θ_s 0.21 and 0.39 with
    the case's default model), 1.5 s plateaus, one rank: q* within a factor 2 of
    Wong–Parker at both (the spread of grain-unresolved CFD-DEM results about the laws,
    Pähtz et al.), the fixed base unmoved. Measured 0.62 and 1.46 × in 116 s; the full case's
    levels below θ 0.2 miss (its slow test). Run by ``segsim validate bedload --reduced
    --json`` beside other tests (conftest.py)."""
    from helpers import check_measurements

    ms = reduced_runs.measurements("bedload")
    check_measurements(ms, {"wong_parker_d3mm_level0": Range(1 / bl.FACTOR, bl.FACTOR),
                            "wong_parker_d3mm_level1": Range(1 / bl.FACTOR, bl.FACTOR),
                            "points_d3mm": Range(2, math.inf),
                            "fixed_base_d3mm": Range(0.0, 0.0)})
    # no exponent from two levels (any two points fit a power law)
    assert not any(m.name == "bedload" and "exponent" in m.params.get("quantity", "")
                   for m in ms)


@pytest.mark.slow
@pytest.mark.validation
@pytest.mark.xfail(strict=True, reason="with the dispersion and the pores' limit the 3 mm "
                   "bed carries 0.32-1.79 x Wong-Parker's q* at θ_s 0.11-0.58: the two lowest "
                   "levels below the factor 2, the fitted exponent 2.37 above 1.9 "
                   "(docs/validation-bed.md, 'The bedload case')")
def test_bedload_full():
    """The tolerances, stated here again: q* within a factor 2 of Wong–Parker at every
    level with θ_s in 0.1–0.8 (the spread of the grain-unresolved CFD-DEM results about
    the bedload laws in Pähtz et al.'s compilation, arXiv 2404.07689), at least 5 such
    levels, the fitted exponent in 1.2–1.9 about the laws' 1.5, and not a fixed grain
    moved."""
    from helpers import check_measurements, quantity

    from solver.validation.registry import run_case

    studies.load()
    ms = run_case("bedload")
    pins = {quantity(m): Range(1 / bl.FACTOR, bl.FACTOR) for m in ms
            if quantity(m).startswith("wong_parker_")}
    pins.update(points_d3mm=Range(bl.MIN_POINTS, math.inf),
                exponent_d3mm=Range(*bl.EXPONENT_RANGE), fixed_base_d3mm=Range(0.0, 0.0))
    check_measurements(ms, pins)


def test_a_kept_run_of_the_same_case_is_measured_again_not_run(tmp_path, monkeypatch):
    """``reuse``: the finished run in the work directory is read when its case file is the
    same text; a changed case runs anew."""
    import solver.cases.run as run_mod
    import solver.io.metrics as metrics_mod
    from solver.cases.schema import dump_toml
    from solver.studies.bed import run_case_data

    data, _, _ = bl.bedload_case(0.003, 0.045, bl.BED_DEPTH, bl.FIXED_DEPTH,
                                 bl.THETA_TARGETS, 3.0, 2.0, 2.5, 0.2, 16, 0.004)
    runs, reads = [], []
    monkeypatch.setattr(run_mod, "run_case_file", lambda path, ranks, out: runs.append(out)
                        or 0)
    monkeypatch.setattr(metrics_mod, "read_metrics", lambda path: reads.append(path) or {})
    # the kept run's case file, as run_case_data wrote it: with the ranks it ran on
    (tmp_path / "case.toml").write_text(dump_toml({**data, "run": {**data["run"], "ranks": 2}}),
                                        encoding="utf-8")
    (tmp_path / "case").mkdir()
    (tmp_path / "case" / "summary.json").write_text("{}")
    run_case_data(data, tmp_path, "case", 2, reuse=True)
    assert runs == [] and reads == [tmp_path / "case" / "metrics.zarr"]
    run_case_data(data, tmp_path, "case", 2)                 # without reuse: run
    assert runs == [tmp_path / "case"]
    data["run"]["end_time"] = 1.0
    run_case_data(data, tmp_path, "case", 2, reuse=True)     # another case: run
    assert len(runs) == 2
