"""``drive.mean_gradient``: its bounds, a steady case (u0 = 0) without a period, the drive
the case layer builds, and the mean gradient reaching the grains as ρf V_p G."""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from solver.cases.schema import CaseError, apply_overrides, dump_toml, parse_case


def reference_case() -> dict:
    from solver.cases.schema import read_case_data

    return read_case_data(resources.files("solver.cases") / "oscillating_pipe.toml")


def steady(data: dict, g: float = 0.2, **more) -> dict:
    """The reference case turned steady: no oscillation, mean gradient g, 1 s, its
    cadence per period given in seconds (the shipped T/20, T/4, T/2 of T = 0.18 s)."""
    return apply_overrides(data, {"drive.u0": 0.0, "drive.mean_gradient": g,
                                  "run.periods": None, "run.end_time": 1.0,
                                  "run.metrics_interval": 0.009,
                                  "run.snapshot_interval": 0.045,
                                  "run.checkpoint_interval": 0.09, **more})


def error_of(data: dict) -> str:
    with pytest.raises(CaseError) as info:
        parse_case(data, "case.toml")
    return str(info.value)


@pytest.mark.parametrize(("value", "expected"), [
    (-0.1, "drive.mean_gradient: must be >= 0 (got -0.1)"),
    (200.0, "drive.mean_gradient: must be <= 9.81 (got 200.0)"),   # Pa/m given for m/s²
    (float("inf"), "drive.mean_gradient: must be a finite number"),
    ("0.1", "drive.mean_gradient: must be a number"),
])
def test_mean_gradient_bounds(value, expected):
    data = apply_overrides(reference_case(), {"drive.mean_gradient": value})
    assert f"case.toml: {expected}" in error_of(data)


def test_a_mean_gradient_under_the_oscillation_keeps_the_period():
    spec = parse_case(apply_overrides(reference_case(), {"drive.mean_gradient": 0.1}))
    assert spec.drive.mean_gradient == 0.1 and spec.period == 0.18
    assert spec.target_time == pytest.approx(5.6 * 0.18)
    assert parse_case(reference_case()).drive.mean_gradient == 0.0    # the default


def test_a_steady_drive_has_no_period_and_runs_for_end_time():
    data = apply_overrides(reference_case(), {"drive.u0": 0.0, "drive.mean_gradient": 0.2})
    assert ("case.toml: run.periods: the drive is steady (drive.u0 = 0, "
            "drive.mean_gradient = 0.2 m/s²): it has no period to count; give run.end_time"
            in error_of(data))
    spec = parse_case(steady(reference_case()))
    assert spec.period is None and spec.target_time == 1.0
    assert spec.metrics_interval == 0.009                      # given in the file
    spec = parse_case(steady(reference_case(), **{"run.metrics_interval": None}))
    assert spec.metrics_interval == spec.run.snapshot_interval  # no T/20 without a T


def test_a_liquid_at_rest_keeps_its_period():
    # u0 = 0 without a mean gradient: the zero-amplitude member of a sweep over U0, still
    # counted in periods (docs/reference-case.md runs it so)
    spec = parse_case(apply_overrides(reference_case(), {"drive.u0": 0.0}))
    assert spec.period == 0.18 and spec.target_time == pytest.approx(5.6 * 0.18)


def test_none_override_removes_the_field():
    data = steady(reference_case())
    assert "periods" not in data["run"] and "periods" in reference_case()["run"]
    assert tomllib.loads(dump_toml(data)) == data          # the case as run, written back
    assert parse_case(tomllib.loads(dump_toml(data))).run.end_time == 1.0


def test_the_case_layer_drive_and_initial_turbulence():
    from solver.cases.setup import coupled_arguments, velocity_scale
    from solver.fluid.analytic import friction_bulk_velocity

    spec = parse_case(apply_overrides(reference_case(), {"drive.mean_gradient": 0.3}))
    drive = coupled_arguments(spec)["drive"]
    omega = 2 * math.pi / 0.18
    u0 = spec.drive.u0
    for t in (0.0, 0.03, 0.5):
        assert drive(t)[0] == pytest.approx(0.3 + u0 * omega * math.cos(omega * t),
                                            rel=1e-14, abs=1e-14)
    # velocity scale of the initial k: the larger of U0 and the steady bulk velocity
    u_g = friction_bulk_velocity(0.3, 0.05, 1.004e-6)
    assert 1.2 < u_g < 1.4                                      # Colebrook at Re ~ 6e4
    assert velocity_scale(spec) == pytest.approx(max(u0, u_g))
    spec = parse_case(steady(reference_case(), g=0.05))
    assert coupled_arguments(spec)["drive"](0.7).tolist() == [0.05, 0.0, 0.0]
    assert velocity_scale(spec) == pytest.approx(friction_bulk_velocity(0.05, 0.05,
                                                                        1.004e-6))


@pytest.mark.parametrize(("ramp", "expected"), [
    ([[0.0, 0.1]], "drive: mean_gradient_ramp needs two or more [t, G] points"),
    ([[0.0, 0.1], [2.0, 0.2], [2.0, 0.3]],
     "drive: mean_gradient_ramp: its times must increase (2 s then 2 s)"),
    ([[0.0, 0.1], [1.0, 200.0]], "drive: mean_gradient_ramp[1] = [1.0, 200.0]: t must be in "
                                 "[0, 1e4] s (as run.end_time) and G in [0, 9.81] m/s² "
                                 "(as mean_gradient)"),
    ([[-1.0, 0.1], [1.0, 0.2]], "drive: mean_gradient_ramp[0] = [-1.0, 0.1]: t must be"),
    ([[0.0, 0.1], [1e300, 0.2]], "drive: mean_gradient_ramp[1] = [1e+300, 0.2]: t must be"),
    ([[0.0, 0.1, 3.0], [1.0, 0.2]], "drive: mean_gradient_ramp[0] = [0.0, 0.1, 3.0]: give "
                                    "[t (s), G (m/s²)], two finite numbers"),
])
def test_a_bad_ramp_is_refused_naming_the_point(ramp, expected):
    data = steady(reference_case(), 0.0, **{"drive.mean_gradient_ramp": ramp})
    assert f"case.toml: {expected}" in error_of(data)


def test_a_ramp_is_a_steady_drive_that_starts_from_its_first_value():
    from solver.cases.setup import velocity_scale
    from solver.fluid.analytic import friction_bulk_velocity

    ramp = [[2.0, 0.05], [12.0, 0.3]]
    data = steady(reference_case(), 0.0, **{"drive.mean_gradient_ramp": ramp})
    spec = parse_case(data)
    assert spec.period is None and spec.drive.steady_gradient == 0.05
    assert velocity_scale(spec) == friction_bulk_velocity(0.05, 0.05, 1.004e-6)
    both = apply_overrides(data, {"drive.mean_gradient": 0.1})
    assert "case.toml: drive: give mean_gradient or mean_gradient_ramp, not both" \
        in error_of(both)
    assert parse_case(tomllib.loads(dump_toml(data))).drive.mean_gradient_ramp == ramp
    counted = apply_overrides(reference_case(), {"drive.u0": 0.0,
                                                 "drive.mean_gradient_ramp": ramp})
    assert ("case.toml: run.periods: the drive is steady (drive.u0 = 0, "
            "drive.mean_gradient_ramp from 0.05 m/s²): it has no period to count"
            in error_of(counted))


def test_the_grains_feel_the_mean_gradient():
    """A grain in the liquid gets ρf V_p F(t) along the axis from the drive: with drag,
    lift, added mass and torque off and a one-way coupling (Φ = 1, so the liquid's own
    pressure stays uniform), m dv_x/dt = ρf V_p (G + U0 ω cos ωt), and v_x(t) =
    (ρf/ρp) (G t + U0 sin ωt). The forces are held over chunks of 10 DEM steps at their
    midpoints, a midpoint rule of relative error (ω τ)²/24 ~ 1e-7 here."""
    from solver.cases.setup import build_coupled_model, build_grid

    off = {f"coupling.forces.{f}": False
           for f in ("drag", "added_mass", "saffman", "magnus", "torque")}
    g, u0 = 1.0, 0.05
    data = apply_overrides(reference_case(), {
        "drive.mean_gradient": g, "drive.u0": u0, "liquid.turbulence": "laminar",
        "coupling.turbulent_dispersion": False, "coupling.turbulence_pore_limit": False,
        "geometry.n_cross": 8, "geometry.n_axial": 8, "geometry.first_cell": 0.003,
        "coupling.two_way": False,
        "coupling.substeps": 20, "coupling.force_updates": 2, "coupling.bandwidth": 0.01,
        **off})
    spec = parse_case(data)
    model = build_coupled_model(spec, build_grid(spec))
    model.particles.add_particles(np.array([[0.045, 0.001, 0.002]]), np.array([0]))
    model.advance(6)
    ratio = spec.liquid.density / spec.species[0].density
    omega = 2 * math.pi / 0.18
    t = model.time
    v = model.particles.p.vel[0, 0]
    assert t > 0 and v == pytest.approx(ratio * (g * t + u0 * math.sin(omega * t)), rel=1e-5)
    # the mean gradient's part alone (here 36% of v_x), so a lost G cannot pass
    assert (v - ratio * u0 * math.sin(omega * t)) / (ratio * g * t) == pytest.approx(1.0,
                                                                                     rel=1e-4)

    # a ramp G = a t from 0: v_x = (ρf/ρp) a t² / 2
    a = 9.0 / 0.01
    ramped = steady(data, 0.0, **{"drive.mean_gradient_ramp": [[0.0, 0.0], [0.01, 9.0]]})
    spec = parse_case(ramped)
    model = build_coupled_model(spec, build_grid(spec))
    model.particles.add_particles(np.array([[0.045, 0.001, 0.002]]), np.array([0]))
    model.advance(6)
    t = model.time
    assert model.particles.p.vel[0, 0] == pytest.approx(ratio * a * t * t / 2, rel=1e-4)


def test_a_steady_case_runs_and_writes_times_in_seconds(tmp_path, monkeypatch):
    """The tiny case turned steady, through the run driver on one rank: it stops at
    end_time, writes no period anywhere (HDF5 attributes cannot hold None), its metrics
    store has no t_over_T, its figures are drawn against t, and the liquid flows along +x
    under G (u ≈ G t in the core this early)."""
    import json
    import sys

    import h5py
    import xarray as xr

    sys.path.insert(0, str(Path(__file__).parent))
    from tiny_case import tiny_case

    from solver.cases.driver import run_here
    from solver.cli import main

    monkeypatch.setenv("SEGSIM_CACHE", str(tmp_path / "cache"))
    data = apply_overrides(tiny_case(drive={"u0": 0.0}), {
        "drive.mean_gradient": 0.5, "run.periods": None, "run.end_time": 0.02,
        "run.metrics_interval": None, "run.snapshot_interval": 0.01,
        "run.checkpoint_interval": 0.01})
    case = tmp_path / "steady.toml"
    case.write_text(dump_toml(data), encoding="utf-8")
    out = tmp_path / "run"
    assert run_here(case, out) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["periods"] is None and summary["stop_reason"] == "end_time"
    assert summary["time_simulated_s"] == pytest.approx(0.02, abs=summary["dt_liquid_s"])
    assert json.loads((out / "progress.json").read_text())["t_over_T"] is None
    ds = xr.open_zarr(out / "metrics.zarr")
    assert "t_over_T" not in ds and "period" not in ds.attrs
    np.testing.assert_allclose(ds["time"], [0.0, 0.01, 0.02], atol=1e-3)  # snapshot_interval
    with h5py.File(out / "snapshots.h5") as f:
        assert "period" not in f.attrs
        last = sorted(f["snapshots"])[-1]
        u = f[f"snapshots/{last}/liquid/velocity"][..., 0]
        t = float(f[f"snapshots/{last}"].attrs["time"])
    mid_j, mid_k = u.shape[1] // 2, u.shape[2] // 2      # the section's middle nodes
    core = float(np.median(u[:, mid_j - 1:mid_j + 2, mid_k - 1:mid_k + 2]))
    assert 0.8 * 0.5 * t < core <= 0.5 * t * 1.001          # near plug acceleration G t
    assert main(["plot", str(out)]) == 0
    assert len(list((out / "figures").glob("*.png"))) >= 4
