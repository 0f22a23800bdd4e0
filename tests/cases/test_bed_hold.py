"""``bed.hold_time``: the settled bed held in place while the liquid spins up over it, then
released (the steady-flow bed cases start this way, docs/validation-bed.md)."""

from __future__ import annotations

import numpy as np
import pytest
from tiny_case import tiny_case, tiny_case_toml

from solver.io.metrics import read_metrics
from solver.io.particle_files import particle_file, read_particles

HOLD = 0.018      # s: T/10 of the tiny case, one snapshot interval


def test_a_dem_hold_keeps_the_packing_and_advances_the_clock():
    from solver.validation.problems import bed_system, flowing_bed

    system = bed_system(None)              # the flowing bed of the decomposition checks
    system.restore(flowing_bed())
    system.run(20)
    pos = system.p.pos[:system.p.n_own].copy()
    t, steps = system.time, system.step_count
    system.hold(50)
    assert system.time == pytest.approx(t + 50 * system.dt, rel=1e-14)
    assert system.step_count == steps + 50
    np.testing.assert_array_equal(system.p.pos[:system.p.n_own], pos)
    assert not np.any(system.p.vel[:system.p.n_own]) and not np.any(system.p.omega[:system.p.n_own])
    system.run(20)                                  # and it runs on from there
    assert np.any(system.p.pos[:system.p.n_own] != pos)


def test_a_held_bed_stands_still_and_the_liquid_still_feels_it(tmp_path):
    """The tiny case held for T/10: until then the grains do not move (bed velocity and
    flux exactly 0, positions bit for bit those at t = 0) while the liquid hands them
    momentum (its particle force nonzero); after it the bed moves."""
    from solver.cases.driver import run_here

    case = tmp_path / "case.toml"
    case.write_text(tiny_case_toml(bed={"hold_time": HOLD}))
    assert run_here(case, tmp_path / "out") == 0
    m = read_metrics(tmp_path / "out" / "metrics.zarr")
    # outputs fall on liquid steps (0.45 ms: 20 a metrics interval), and the hold lasts to
    # the end of the step it ends in
    held = m["time"] < HOLD + 0.005
    after = m["time"] > HOLD + 0.005
    assert held.sum() == 3 and after.sum() >= 2      # t = 0, 0.009, 0.018; then 0.027, ...
    assert np.all(m["bed_velocity"][held] == 0.0)
    assert np.all(m["bedload_flux"][held] == 0.0)
    assert np.all(np.abs(m["liquid_particle_force"][held][1:]) > 0.0)
    assert np.all(np.abs(m["bed_velocity"][after]) > 0.0)
    path = particle_file(tmp_path / "out")
    start, released = read_particles(path, 0), read_particles(path, 1)
    assert released["time"] == pytest.approx(HOLD, abs=1e-3)
    # the same positions, up to the periodic wrap (and its round-off) of the list rebuild
    # that starts the DEM
    from solver.cases.schema import parse_case

    length = parse_case(tiny_case()).geometry.pipe_length
    moved = released["pos"] - start["pos"]
    moved[:, 0] -= length * np.round(moved[:, 0] / length)
    assert np.max(np.abs(moved)) < 1e-15
    later = read_particles(path, 2)["pos"] - start["pos"]
    later[:, 0] -= length * np.round(later[:, 0] / length)
    assert np.max(np.abs(later)) > 1e-5


def test_hold_time_is_checked_and_not_part_of_the_bed():
    from solver.cases.beds import bed_key
    from solver.cases.schema import CaseError, parse_case

    with pytest.raises(CaseError, match="bed.hold_time: must be >= 0"):
        parse_case(tiny_case(bed={"hold_time": -1.0}))
    # the same settled bed, held or not
    assert bed_key(parse_case(tiny_case(bed={"hold_time": 0.5}))) == \
        bed_key(parse_case(tiny_case()))
