"""Sweep files: cases made from the axes, derived fields, content addresses, and errors that
name the sweep file, the axis and the value."""

from __future__ import annotations

import math

import pytest

import solver
from solver.cases.schema import CaseError
from solver.sweep import case_id, load_sweep
from tests.sweep.conftest import write_sweep

PRODUCT = """
[sweep]
name = "mix-period-density"
base = "base.toml"

[[axis]]
field = "mix.large_fraction"
values = [0.4, 0.6]

[[axis]]
field = "drive.period"
values = [0.18, 0.36, 0.09]

[[axis]]
field = "species[*].density"
values = [1996.4, 2650.0]
"""


def test_a_product_has_every_combination_in_index_order(tmp_path):
    sweep = load_sweep(write_sweep(tmp_path, PRODUCT))
    assert sweep.dims == ("large_fraction", "period", "density")
    assert sweep.shape == (2, 3, 2)
    assert len(sweep.cases) == 12
    assert [c.index for c in sweep.cases][:3] == [(0, 0, 0), (0, 0, 1), (0, 1, 0)]
    case = sweep.cases[7]   # index (1, 0, 1)
    assert case.index == (1, 0, 1)
    assert case.spec.drive.period == 0.18
    assert [s.density for s in case.spec.species] == [2650.0, 2650.0]


def test_large_fraction_holds_the_solid_volume_of_the_base(tmp_path):
    sweep = load_sweep(write_sweep(tmp_path, PRODUCT))
    base = sweep.cases[0].spec   # any case; the base counts are 60 S + 30 L
    v = [math.pi / 6 * s.diameter**3 for s in base.species]
    total = 60 * v[0] + 30 * v[1]
    for case in sweep.cases:
        n_s, n_l = (s.count for s in case.spec.species)
        f = case.values["mix.large_fraction"]
        assert n_l == round(f * total / v[1])
        assert n_s == round((1 - f) * total / v[0])
        # rounding to whole grains moves the volume by at most half a grain of each
        assert abs(n_s * v[0] + n_l * v[1] - total) <= 0.5 * (v[0] + v[1])


def test_cases_of_one_mix_and_density_share_a_bed(tmp_path):
    sweep = load_sweep(write_sweep(tmp_path, PRODUCT))
    beds = {c.bed_key for c in sweep.cases}
    assert len(beds) == 4   # 2 mixes x 2 densities; the 3 periods share each
    for key in beds:
        periods = {c.spec.drive.period for c in sweep.cases if c.bed_key == key}
        assert periods == {0.18, 0.36, 0.09}


def test_case_ids_are_content_addresses(tmp_path, monkeypatch):
    sweep = load_sweep(write_sweep(tmp_path, PRODUCT))
    again = load_sweep(write_sweep(tmp_path / "again", PRODUCT.replace(
        'name = "mix-period-density"', 'name = "renamed"')))
    assert [c.case_id for c in sweep.cases] == [c.case_id for c in again.cases]
    assert len({c.case_id for c in sweep.cases}) == 12
    spec = sweep.cases[0].spec
    assert case_id(spec, 1) != case_id(spec, 2)   # rank counts agree only to round-off
    mine = case_id(spec, 1)
    monkeypatch.setattr(solver, "__version__", "99.0")
    assert case_id(spec, 1) != mine


def test_a_list_of_points(tmp_path):
    sweep = load_sweep(write_sweep(tmp_path, """
[sweep]
name = "points"
base = "base.toml"
ranks = 2

[[point]]
"drive.u0" = 0.1
"drive.period" = 0.18

[[point]]
"drive.u0" = 0.2
"drive.period" = 0.09
"""))
    assert sweep.dims == ("point",) and sweep.shape == (2,)
    assert sweep.coords == {"u0": [0.1, 0.2], "period": [0.18, 0.09]}
    assert [(c.spec.drive.u0, c.spec.drive.period) for c in sweep.cases] == [(0.1, 0.18),
                                                                             (0.2, 0.09)]
    assert sweep.ranks == 2


def test_the_rank_count_is_the_one_segsim_run_takes(tmp_path):
    """No sweep.ranks: each case runs on its run.ranks, else on 2 capped at the cores, as
    ``segsim run`` and the service (docs/sweeps.md); sweep.ranks overrides both."""
    from solver.cases.schema import DEFAULT_RANKS, case_ranks, default_ranks

    assert (default_ranks(1), default_ranks(2), default_ranks(64)) == (1, 2, DEFAULT_RANKS)
    axis = '[[axis]]\nfield = "drive.u0"\nvalues = [0.1, 0.2]\n'
    sweep = load_sweep(write_sweep(tmp_path, f'[sweep]\nname = "s"\nbase = "base.toml"\n{axis}'))
    assert [c.ranks for c in sweep.cases] == [default_ranks()] * 2
    assert all(c.ranks == case_ranks(c.spec) for c in sweep.cases)   # segsim run's rule
    assert sweep.cases[0].case_id == case_id(sweep.cases[0].spec, default_ranks())
    one = load_sweep(write_sweep(tmp_path, '[sweep]\nname = "s"\nbase = "base.toml"\n'
                                           f'[set]\n"run.ranks" = 1\n{axis}'))
    assert [c.ranks for c in one.cases] == [1, 1] and one.ranks == 1
    two = load_sweep(write_sweep(tmp_path, '[sweep]\nname = "s"\nbase = "base.toml"\n'
                                           f'ranks = 2\n[set]\n"run.ranks" = 1\n{axis}'))
    assert [c.ranks for c in two.cases] == [2, 2]


def test_set_applies_to_every_case(tmp_path):
    sweep = load_sweep(write_sweep(tmp_path, """
[sweep]
name = "s"
base = "base.toml"

[set]
"run.periods" = 0.5

[[axis]]
field = "drive.u0"
values = [0.1, 0.2]
"""))
    assert {c.spec.run.periods for c in sweep.cases} == {0.5}


def test_a_shipped_case_is_a_base(tmp_path):
    sweep = load_sweep(write_sweep(tmp_path, """
[sweep]
name = "s"
base = "oscillating_pipe"

[[axis]]
field = "drive.u0"
values = [0.1, 0.2]
"""))
    assert sweep.cases[0].spec.case.name == "oscillating_pipe"


@pytest.mark.parametrize(("body", "named"), [
    ('[sweep]\nname = "s"\nbase = "base.toml"\n[[axis]]\nfield = "drive.perod"\n'
     'values = [0.1]\n', "axis[0] drive.perod = 0.1: drive.perod: unknown field"),
    ('[sweep]\nname = "s"\nbase = "base.toml"\n[[axis]]\nfield = "species[0].diameter"\n'
     'values = [0.002, -0.001]\n', "axis[0] species[0].diameter = -0.001: "
                                   "species[0].diameter: must be > 0"),
    ('[sweep]\nname = "s"\nbase = "base.toml"\n[[axis]]\nfield = "mix.large_fraction"\n'
     'values = [1.5]\n', "mix.large_fraction: must be a number from 0 to 1"),
    ('[sweep]\nname = "s"\nbase = "base.toml"\nrank = 2\n[[axis]]\nfield = "drive.u0"\n'
     'values = [0.1]\n', "sweep.rank: unknown field"),
    ('[sweep]\nname = "s"\nbase = "base.toml"\n[[axis]]\nfield = "drive.u0"\n'
     'values = []\n', "axis[0].values: needs at least 1"),
    ('[sweep]\nname = "s"\nbase = "nothere.toml"\n[[axis]]\nfield = "drive.u0"\n'
     'values = [0.1]\n', "sweep.base: 'nothere.toml' is neither"),
    ('[sweep]\nname = "s"\nbase = "base.toml"\n', "either [[axis]] tables"),
    ('[sweep]\nname = "s"\nbase = "base.toml"\n[[axis]]\nfield = "drive.u0"\n'
     'values = [0.1, 0.1]\n', "axis[0].values: a value appears twice"),
    ('[sweep]\nname = "s"\nbase = "base.toml"\nranks = 0\n[[axis]]\nfield = "drive.u0"\n'
     'values = [0.1]\n', "sweep.ranks: must be >= 1"),
    ('[sweep]\nname = "s"\nbase = "base.toml"\n[[axis]]\nfield = "species[0].count"\n'
     'values = [100000]\n', "species: the 100030 particles fill"),
    ('[sweep\nname = "s"\n', "invalid TOML"),
    # species[*] is expanded by the case schema, as for --set: its errors, named by the axis
    ('[sweep]\nname = "s"\nbase = "base.toml"\n[[axis]]\nfield = "species*.density"\n'
     'values = [2650.0]\n', "axis[0] species*.density = 2650.0: species*.density: '*' is "
                             "allowed only as name[*].field"),
    ('[sweep]\nname = "s"\nbase = "base.toml"\n[[axis]]\nfield = "drive[*].u0"\n'
     'values = [0.1]\n', "drive[*].u0: the case has no drive entries"),
    ('[sweep]\nname = "s"\nbase = "base.toml"\n[[axis]]\nfield = "species[*].density"\n'
     'values = [2650.0]\n[[axis]]\nfield = "species[1].density"\nvalues = [3000.0]\n',
     "species[1].density = 3000.0: species[1].density sets species[1].density, which "
     "another field"),
])
def test_bad_sweep_files_name_the_field(tmp_path, body, named):
    path = write_sweep(tmp_path, body)
    with pytest.raises(CaseError) as err:
        load_sweep(path)
    assert str(path) in str(err.value)
    assert named in str(err.value), str(err.value)
