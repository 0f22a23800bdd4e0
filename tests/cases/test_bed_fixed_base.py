"""``bed.fixed_depth``: the grains deeper than it below the settled bed's surface are fixed
for the whole run (the bedload case's rough fixed base, docs/validation-bed.md)."""

from __future__ import annotations

import numpy as np
import pytest
from tiny_case import tiny_case, tiny_case_toml

from solver.io.metrics import read_metrics
from solver.io.particle_files import particle_file, read_particles

#: m: the tiny case's bed is about one layer on the pipe bottom, its surface 2.7 mm above
#: it; this fixes the 34 of its 90 grains with centres below 1.5 mm (2 mm grains on the wall)
DEPTH = 0.0012


def test_fixed_depth_is_checked_and_not_part_of_the_bed():
    from solver.cases.beds import bed_key
    from solver.cases.schema import CaseError, parse_case

    with pytest.raises(CaseError, match="bed.fixed_depth: must be >= 0"):
        parse_case(tiny_case(bed={"fixed_depth": -1e-3}))
    with pytest.raises(CaseError, match="bed.fixed_depth"):
        parse_case(tiny_case(bed={"fixed_depth": float("inf")}))
    assert bed_key(parse_case(tiny_case(bed={"fixed_depth": 0.004}))) == \
        bed_key(parse_case(tiny_case()))


def test_fix_base_marks_the_grains_below_the_depth():
    """A made-up bed of two rows of 3 mm grains along the 50 mm pipe's bottom, centres
    2.5 and 5.2 mm above it: the surface is on the top row's caps, and a depth that puts
    the cut at 4 mm (from the surface, not from the pipe bottom) fixes the lower row only,
    and sets it at rest; depth 0 fixes none."""
    from solver.cases.beds import fix_base, surface_height
    from solver.cases.schema import parse_case
    from solver.cases.setup import build_grid
    from solver.dem.particles import FIELDS, DemState

    def spec(**bed):
        return parse_case(tiny_case(bed=bed, species=[
            {"name": "L", "diameter": 0.003, "density": 1996.4, "count": 60}]))

    grid = build_grid(spec())
    r = 0.025
    x = np.arange(30) * 0.003 + 0.0015
    rows = [np.stack([x, np.zeros(30), np.full(30, -r + z)], axis=1) for z in (0.0025, 0.0052)]
    pos = np.concatenate(rows)
    n = len(pos)
    fields = {k: np.zeros((n, *shape), dtype=t) for k, (t, shape) in FIELDS.items()}
    fields.update(pos=pos, gid=np.arange(n), radius=np.full(n, 0.0015))
    fields["vel"][:, 0] = 0.1
    state = DemState(0.0, 0, fields)
    h = surface_height(state, spec(), grid)
    assert 0.0052 < h < 0.0067, h
    fixed, cut = fix_base(state, spec(fixed_depth=h - 0.004), grid)
    assert cut == pytest.approx(0.004, abs=1e-12)
    assert np.array_equal(fixed.fields["fixed"], np.r_[np.ones(30), np.zeros(30)])
    assert not np.any(fixed.fields["vel"][:30]) and np.all(fixed.fields["vel"][30:, 0] == 0.1)
    none, _ = fix_base(state, spec(), grid)
    assert not np.any(none.fields["fixed"])


def test_a_fixed_base_stays_put_and_the_rest_moves(tmp_path):
    """The tiny case with its base fixed: the fixed grains' positions are bit for bit
    those at t = 0 in every snapshot, while the others move and the liquid still feels
    every grain."""
    from solver.cases.beds import fix_base, settled_bed
    from solver.cases.driver import run_here
    from solver.cases.schema import parse_case
    from solver.cases.setup import build_grid

    case = tmp_path / "case.toml"
    case.write_text(tiny_case_toml(bed={"fixed_depth": DEPTH}))
    assert run_here(case, tmp_path / "out") == 0
    spec = parse_case(tiny_case(bed={"fixed_depth": DEPTH}))
    grid = build_grid(spec)
    bed, cached = settled_bed(spec, grid)
    assert cached
    base = fix_base(bed, spec, grid)[0].fields
    fixed = base["fixed"][np.argsort(base["gid"])] != 0
    assert 10 <= fixed.sum() <= 60, fixed.sum()
    path = particle_file(tmp_path / "out")
    start = read_particles(path, 0)["pos"]
    last = read_particles(path, -1)
    assert last["time"] > 0.03
    assert np.array_equal(last["pos"][fixed], start[fixed])
    moved = np.linalg.norm(last["pos"][~fixed] - start[~fixed], axis=1)
    assert np.median(moved) > 1e-5
    m = read_metrics(tmp_path / "out" / "metrics.zarr")
    assert np.all(np.abs(m["liquid_particle_force"][1:]) > 0.0)
