"""Fixed grains (the per-particle field ``fixed``, ``bed.fixed_depth``): the DEM step
leaves them in place and at rest under any load, while they still act on their partners;
the field travels with checkpoints and across ranks.

The bed is the decomposition check's flowing bed (problems.flowing_bed: a settled
bidisperse bed sheared on a floor tilted by 20°, so it flows along the periodic x); its
grains with centres in the lowest ``FIXED_BELOW`` are fixed, a rough fixed base under a
flowing bed, as the bedload case's.
"""

from __future__ import annotations

import numpy as np
import pytest

from solver.validation.dem import state_difference
from solver.validation.problems import BED_LX, bed_system, flowing_bed, save_state

#: Grains with centres below this height (m) are fixed: the bed's lowest two layers or so.
FIXED_BELOW = 0.004
STEPS = 400


def fixed_bed():
    """The flowing bed with its base fixed (and set at rest, as ``fix_base`` does)."""
    state = flowing_bed()
    f = {k: v.copy() for k, v in state.fields.items()}
    fixed = f["pos"][:, 2] < FIXED_BELOW
    f["fixed"] = fixed.astype(np.int64)
    for k in ("vel", "vel_c", "omega", "omega_c"):
        f[k][fixed] = 0.0
    return type(state)(state.time, state.step_count, f), fixed


def by_gid(fields: dict, key: str) -> np.ndarray:
    return fields[key][np.argsort(fields["gid"], kind="stable")]


def test_fixed_grains_stay_put_under_load_and_the_rest_flows():
    state, fixed = fixed_bed()
    assert 40 < fixed.sum() < 0.5 * fixed.size     # a base, not the bed
    system = bed_system(None)
    system.restore(state)
    n = system.p.n_own
    # a load on the fixed grains far above their weight, along and across the axis
    system.p.ext_force[:n] = np.where(system.p.fixed[:n, None] != 0, [1e-2, 5e-3, 2e-2], 0.0)
    system.run(STEPS)
    got = system.state().fields
    start = {k: by_gid(state.fields, k) for k in ("pos", "fixed")}
    pos, vel, omega = (by_gid(got, k) for k in ("pos", "vel", "omega"))
    base = start["fixed"] != 0
    assert np.array_equal(by_gid(got, "fixed"), start["fixed"])
    # not a bit of motion
    assert np.array_equal(pos[base], start["pos"][base])
    assert not np.any(vel[base]) and not np.any(omega[base])
    assert not np.any(by_gid(got, "vel_c")[base]) and not np.any(by_gid(got, "omega_c")[base])
    # the fixed grains feel their load and their partners (the step's force sum)
    force = by_gid(got, "force_out")
    assert np.all(np.abs(force[base, 0]) > 0.0)
    # the rest flows down the tilt over them, and stays above them
    moved = pos[~base, 0] - start["pos"][~base, 0]
    moved -= BED_LX * np.round(moved / BED_LX)
    assert np.median(moved) > 1e-4
    top_of_base = np.max(start["pos"][base, 2])
    assert np.min(pos[~base, 2]) > top_of_base - 0.0005


def test_no_grain_fixed_runs_as_before():
    """All zeros is the field's meaning of a state saved before it existed: the same
    run, bit for bit, with the field given as zeros or missing."""
    state = flowing_bed()
    a, b = bed_system(None), bed_system(None)
    a.restore(state)
    old = {k: v for k, v in state.fields.items() if k != "fixed"}
    b.restore(type(state)(state.time, state.step_count, old))
    assert not np.any(b.p.fixed[:b.p.n_own])
    a.run(100)
    b.run(100)
    for k in ("pos", "vel", "omega"):
        assert np.array_equal(getattr(a.p, k)[:a.p.n_own], getattr(b.p, k)[:b.p.n_own]), k


def test_the_fixed_field_survives_a_checkpoint():
    state, _ = fixed_bed()
    a = bed_system(None)
    a.restore(state)
    a.run(100)
    saved = a.state()
    b = bed_system(None)
    b.restore(saved)
    a.run(100)
    b.run(100)
    for k in ("pos", "vel", "fixed"):
        assert np.array_equal(by_gid(a.state().fields, k), by_gid(b.state().fields, k)), k


@pytest.mark.mpi
def test_fixed_grains_on_two_ranks(tmp_path):
    """The decomposition check's equality run of the fixed bed on 1 and 2 ranks: the
    fixed grains unmoved on both (zero scale, zero error), the rest within the
    decomposition check's 1e-9 per particle."""
    from solver.parallel.launch import run_mpi

    state, fixed = fixed_bed()
    bed = tmp_path / "bed.npz"
    save_state(state, str(bed))
    runs = {}
    for n in (1, 2):
        out = tmp_path / f"eq{n}.npz"
        run_mpi(["solver.validation.mpi.dem", "equality", "--steps", str(STEPS), "--out",
                 str(out), "--bed", str(bed)], n, timeout=300)
        runs[n] = dict(np.load(out))
    base = by_gid(state.fields, "fixed") != 0
    for r in runs.values():
        assert np.array_equal(r["pos"][base], r["pos0"][base])
        assert not np.any(r["vel"][base])
    assert int(runs[2]["face_crossings"]) >= 1        # grains migrated over the fixed base
    assert state_difference(runs[2], runs[1], BED_LX) < 1e-9
