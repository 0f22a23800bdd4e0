"""The consolidated store on its own: its layout for a product and for a list of points,
and a case's metrics copied into its chunks exactly (metrics from random grain positions,
written by the real MetricsWriter; no run needed)."""

from __future__ import annotations

import numpy as np
import pytest

from solver.diagnostics import segregation as seg
from solver.io.metrics import VARIABLES, MetricsWriter, read_metrics
from solver.sweep import load_sweep, open_sweep
from solver.sweep.store import create_store, write_case
from tests.sweep.conftest import write_sweep

POINTS = """
[sweep]
name = "points"
base = "base.toml"

[[point]]
"drive.u0" = 0.1
"contact.friction" = 0.3

[[point]]
"drive.u0" = 0.2
"contact.friction" = 0.5

[[point]]
"drive.u0" = 0.3
"contact.friction" = 0.4
"""


def _case_store(directory, spec, rng, n_times=4):
    """A metrics store of the case's layout, from random positions in the pipe's lower
    half: (path, the metrics appended, time by time)."""
    radius, length = 0.5 * spec.geometry.pipe_diameter, spec.geometry.pipe_length
    diam = np.array([s.diameter for s in spec.species])
    directory.mkdir(parents=True)
    rows = []
    with MetricsWriter(directory, species=[s.name for s in spec.species],
                       species_diameter=diam, pipe_diameter=2 * radius, pipe_length=length,
                       band=seg.band_centres(radius),
                       x=seg.axial_bin_centres(length, diam.max()), case={}) as w:
        initial = None
        for k in range(n_times):
            n = 60
            pos = np.column_stack([rng.uniform(0, length, n), rng.uniform(-0.01, 0.01, n),
                                   rng.uniform(-radius + 0.002, -0.01, n)])
            m = seg.segregation_metrics(pos, rng.integers(0, 2, n), diam, radius, length,
                                        initial=initial)
            initial = m["distribution"] if initial is None else initial
            w.append(0.01 * k, m)
            rows.append(m)
    return directory / "metrics.zarr", rows


def test_a_list_of_points_has_one_dimension_and_its_fields_as_coordinates(tmp_path):
    sweep = load_sweep(write_sweep(tmp_path, POINTS))
    create_store(tmp_path / "out", sweep)
    ds = open_sweep(tmp_path / "out")
    assert ds["segregation_index"].dims == ("point",)
    assert list(ds["point"].values) == [0, 1, 2]
    assert list(ds["u0"].values) == [0.1, 0.2, 0.3]
    assert list(ds["friction"].values) == [0.3, 0.5, 0.4]
    assert set(ds["segregation_index"].coords) >= {"u0", "friction", "point"}
    assert list(ds["state"].values) == ["pending"] * 3
    assert np.isnan(ds["segregation_index"].values).all()
    assert list(ds["case_id"].values) == [c.case_id for c in sweep.cases]


def test_a_case_lands_exactly_and_leaves_the_others_untouched(tmp_path):
    sweep = load_sweep(write_sweep(tmp_path, POINTS))
    out = tmp_path / "out"
    create_store(out, sweep)
    rng = np.random.default_rng(5)
    case = sweep.cases[1]
    store, rows = _case_store(tmp_path / "case", case.spec, rng)
    write_case(out, case, {"state": "finished", "host": "h", "run_wall_s": 1.5}, store)
    write_case(out, sweep.cases[2], {"state": "failed", "reason": "it blew up"}, None)
    ds = open_sweep(out).load()
    m = read_metrics(store)
    row = ds.isel(point=1)
    for name in VARIABLES:
        np.testing.assert_array_equal(row[name].values, m[name][-1], err_msg=name)
        np.testing.assert_array_equal(row[name].values, rows[-1][name], err_msg=name)
    assert float(row["segregation_index_initial"]) == rows[0]["segregation_index"]
    assert float(row["wall_s"]) == 1.5 and str(row["host"].values) == "h"
    assert list(ds["state"].values) == ["pending", "finished", "failed"]
    assert str(ds["reason"].values[2]) == "it blew up"
    for other in (0, 2):   # the neighbours, in the same chunk, are untouched
        assert np.isnan(ds["segregation_index"].values[other])


def test_a_sweep_store_of_120_cases_holds_one_data_file_per_array(tmp_path):
    """A store's file count does not grow with its cases (HPC file quotas): 12 x 10 cases,
    every one written (finished, failed, with its metrics), give at most 50 files, one
    metadata and one data file per array, and each case reads back in its place."""
    u0 = [round(0.05 + 0.025 * k, 3) for k in range(12)]
    friction = [round(0.1 + 0.05 * k, 2) for k in range(10)]
    sweep = load_sweep(write_sweep(tmp_path, f"""
[sweep]
name = "many"
base = "base.toml"

[[axis]]
field = "drive.u0"
values = {u0}

[[axis]]
field = "contact.friction"
values = {friction}
"""))
    assert len(sweep.cases) == 120
    out = tmp_path / "out"
    create_store(out, sweep)
    store, rows = _case_store(tmp_path / "case", sweep.cases[0].spec,
                              np.random.default_rng(3))
    for k, case in enumerate(sweep.cases):
        if k % 7 == 3:
            write_case(out, case, {"state": "failed", "reason": f"case {k}"}, None)
        else:
            write_case(out, case, {"state": "finished", "host": "h", "run_wall_s": k},
                       store)
    files = [p for p in (out / "sweep.zarr").rglob("*") if p.is_file()]
    arrays = [p for p in files if p.name == "zarr.json" and p.parent != out / "sweep.zarr"]
    assert len(files) == 2 * len(arrays) + 1, sorted(map(str, files))
    assert len(files) <= 50, len(files)
    ds = open_sweep(out).load()
    assert ds["segregation_index"].shape == (12, 10)
    wall = ds["wall_s"].values.ravel()
    state = ds["state"].values.ravel()
    for k in range(120):
        if k % 7 == 3:
            assert state[k] == "failed" and np.isnan(wall[k])
            assert ds["reason"].values.ravel()[k] == f"case {k}"
        else:
            assert state[k] == "finished" and wall[k] == k
    last = ds["distribution"].values.reshape(120, *rows[-1]["distribution"].shape)
    np.testing.assert_array_equal(last[0], rows[-1]["distribution"])
    np.testing.assert_array_equal(last[119], rows[-1]["distribution"])
    assert np.isnan(last[3]).all()


def test_a_store_of_another_layout_is_refused(tmp_path):
    sweep = load_sweep(write_sweep(tmp_path, POINTS))
    out = tmp_path / "out"
    create_store(out, sweep)
    other = sweep.cases[0].spec.model_copy(update={"geometry": sweep.cases[0].spec.geometry
                                                   .model_copy(update={"pipe_length": 0.06})})
    store, _ = _case_store(tmp_path / "case", other, np.random.default_rng(1))
    with pytest.raises(ValueError, match="differ from the sweep store"):
        write_case(out, sweep.cases[0], {"state": "finished"}, store)


def test_axis_coordinates_carry_their_fields_units_and_the_figures_say_them(tmp_path):
    """Each axis coordinate names its case field and its units, from the case schema's
    one table (mix.large_fraction "1"; a string axis none); the figures label the axis
    so ("drive.u0 (m/s)")."""
    from solver.cases.schema import FIELD_UNITS
    from solver.plot import axis_label, plot_sweep

    sweep = load_sweep(write_sweep(tmp_path, """
[sweep]
name = "units"
base = "base.toml"

[[axis]]
field = "drive.u0"
values = [0.1, 0.2]

[[axis]]
field = "species[*].density"
values = [1996.4, 2650.0]

[[axis]]
field = "mix.large_fraction"
values = [0.4, 0.6]

[[axis]]
field = "liquid.turbulence"
values = ["k-epsilon", "laminar"]
"""))
    out = tmp_path / "out"
    create_store(out, sweep)
    ds = open_sweep(out)
    assert {d: ds[d].attrs.get("units") for d in sweep.dims} == {
        "u0": "m/s", "density": "kg/m³", "large_fraction": "1", "turbulence": None}
    assert ds["density"].attrs["long_name"] == "species[*].density"
    assert [axis_label(ds[d]) for d in sweep.dims] == [
        "drive.u0 (m/s)", "species[*].density (kg/m³)", "mix.large_fraction",
        "liquid.turbulence"]
    assert FIELD_UNITS["drive.period"] == "s" and FIELD_UNITS["contact.k_n"] == "N/m"
    assert FIELD_UNITS["liquid.viscosity"] == "m²/s" and FIELD_UNITS["run.periods"] == "1"
    points = load_sweep(write_sweep(tmp_path / "p", POINTS))
    create_store(tmp_path / "pout", points)
    pds = open_sweep(tmp_path / "pout")
    assert (pds["u0"].attrs["units"], pds["friction"].attrs["units"]) == ("m/s", "1")
    assert len(plot_sweep(out)) == 4   # drawn from the pending store too (NaN)
