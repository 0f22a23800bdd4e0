"""``coupling.layout``: the phase-concurrent layout as a case option, end to end.

The tiny oscillating case runs on 2 ranks co-located (both phases on each rank) and
concurrent (one particle rank, one liquid rank, the lagged time coupling); both write the
whole output directory, and their metrics agree to within what the time coupling moves.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from tiny_case import tiny_case, tiny_case_toml

from solver.cases.schema import CaseError, parse_case
from solver.io.metrics import read_metrics


def _run(root: Path, out: str, *extra: str, ranks: int = 2) -> subprocess.CompletedProcess:
    env = {**os.environ, "SEGSIM_CACHE": str(root / "cache")}
    return subprocess.run([sys.executable, "-m", "solver.cli", "run", "case.toml", "--ranks",
                           str(ranks), "--out", out, *extra], cwd=root, capture_output=True,
                          text=True, timeout=600, env=env)


@pytest.mark.mpi
def test_the_concurrent_layout_runs_a_case_like_the_colocated_one(tmp_path):
    (tmp_path / "case.toml").write_text(tiny_case_toml(drive={"u0": 0.3},
                                                       run={"periods": 0.3}))
    colocated = _run(tmp_path, "colocated")
    assert colocated.returncode == 0, colocated.stderr[-3000:]
    concurrent = _run(tmp_path, "concurrent", "--set", "coupling.layout=concurrent")
    assert concurrent.returncode == 0, concurrent.stderr[-3000:]
    out = tmp_path / "concurrent"
    # (the tiny case draws no figures: segsim run draws them the same for any layout)
    assert {"metrics.zarr", "snapshots.h5", "snapshots.xmf", "particles.h5",
            "summary.json"} <= {p.name for p in out.iterdir()}
    a = read_metrics(tmp_path / "colocated" / "metrics.zarr")
    b = read_metrics(out / "metrics.zarr")
    # the same output times (the two layouts sum the clock in another order: round-off)
    np.testing.assert_allclose(a["time"], b["time"], rtol=1e-12, atol=0.0)
    # Both start from the same settled bed (the layout is not part of the bed's key).
    assert np.array_equal(a["mean_height"][0], b["mean_height"][0])
    # The lagged coupling gives the grains the liquid of one liquid step before (0.47 ms;
    # the run is 58 of them): the layouts may differ by a small part of how far the run
    # moved each metric, here at most a tenth (measured: 0.4% of the mean heights' change,
    # 1.8% of the index's).
    moved_h = np.abs(a["mean_height"] - a["mean_height"][0]).max()
    moved_i = np.abs(a["segregation_index"] - a["segregation_index"][0]).max()
    assert moved_h > 5e-5 and moved_i > 5e-3            # the bed did move under the drive
    assert np.abs(a["mean_height"] - b["mean_height"]).max() < 0.1 * moved_h
    assert np.abs(a["segregation_index"] - b["segregation_index"]).max() < 0.1 * moved_i
    assert not np.array_equal(a["mean_height"][-1], b["mean_height"][-1])   # not one run
    # The bed quantities through both layouts' collectives (the grains' forces gathered
    # from the particle ranks, the liquid's balance reduced over the liquid ranks and, in
    # the concurrent layout, sent on to world rank 0): the budget closes in each as on one
    # rank (tests/cases/test_coupled_case.py, 1e-4 of the drive's peak), and the drive on
    # the liquid, which the grains barely change, agrees between them to 1e-3 of its peak.
    for m in (a, b):
        drive = m["liquid_drive_force"][1:]
        residual = (m["liquid_momentum_rate"] - m["liquid_drive_force"]
                    - m["liquid_wall_force"] - m["liquid_particle_force"])[1:]
        assert np.all(np.abs(residual) <= 1e-4 * np.abs(drive).max())
        assert np.all(m["bed_shear_stress"][1:] > 0) and np.all(m["bedload_flux"][1:] > 0)
    np.testing.assert_allclose(a["liquid_drive_force"][1:], b["liquid_drive_force"][1:],
                               rtol=0, atol=1e-3 * np.abs(a["liquid_drive_force"][1:]).max())


@pytest.mark.mpi
def test_the_auto_layout_gives_one_and_two_ranks_the_same_lagged_run(tmp_path):
    """``layout = "auto"`` with the lagged time coupling (the reference case's setting):
    one rank runs the serial lagged step, two ranks a particle rank beside a liquid rank,
    whose arithmetic is the same, so every metric is bit for bit the same."""
    (tmp_path / "case.toml").write_text(tiny_case_toml(
        drive={"u0": 0.3}, run={"periods": 0.1},
        coupling={"time_coupling": "lagged", "layout": "auto"}))
    runs = {}
    for ranks in (1, 2):
        proc = _run(tmp_path, f"ranks{ranks}", ranks=ranks)
        assert proc.returncode == 0, proc.stderr[-3000:]
        summary = json.loads((tmp_path / f"ranks{ranks}" / "summary.json").read_text())
        assert summary["time_coupling"] == "lagged"
        assert summary["layout"] == ("colocated" if ranks == 1 else "concurrent")
        runs[ranks] = read_metrics(tmp_path / f"ranks{ranks}" / "metrics.zarr")
    one, two = runs[1], runs[2]
    assert set(one) == set(two)
    moved = np.abs(one["mean_height"] - one["mean_height"][0]).max()
    assert moved > 0.0                                   # the grains did move
    for name in set(one) - {"attrs"}:                     # attrs: provenance, rank count
        a, b = np.asarray(one[name]), np.asarray(two[name])
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), name


def test_the_auto_layout_and_the_time_coupling_resolve_by_rank_count():
    from solver.cases.schema import case_layout, case_time_coupling

    lagged = parse_case(tiny_case(coupling={"time_coupling": "lagged", "layout": "auto"}),
                        "case.toml", ranks=3)
    assert [case_layout(lagged, n) for n in (1, 2, 3, 4)] == [
        "colocated", "concurrent", "colocated", "concurrent"]
    assert {case_time_coupling(lagged, n) for n in (1, 2, 3, 4)} == {"lagged"}
    # the implicit drag needs both phases on one rank: "auto" keeps them there
    implicit = parse_case(tiny_case(coupling={"time_coupling": "lagged", "layout": "auto",
                                              "implicit_drag": True}), "case.toml", ranks=2)
    assert case_layout(implicit, 2) == "colocated"
    sequential = parse_case(tiny_case(coupling={"layout": "auto"}), "case.toml", ranks=2)
    assert case_layout(sequential, 2) == "colocated"
    assert case_time_coupling(sequential, 2) == "sequential"
    # the concurrent layout's default time coupling is the lagged one it needs
    concurrent = parse_case(tiny_case(coupling={"layout": "concurrent"}), "case.toml", ranks=2)
    assert case_time_coupling(concurrent, 2) == "lagged"
    with pytest.raises(CaseError, match="coupling.time_coupling.*lagged"):
        parse_case(tiny_case(coupling={"layout": "concurrent", "time_coupling": "sequential"}),
                   "case.toml", ranks=2)
    with pytest.raises(CaseError, match="coupling.time_coupling"):
        parse_case(tiny_case(coupling={"time_coupling": "late"}), "case.toml", ranks=2)


def test_the_lagged_coupling_is_refused_for_a_held_bed():
    """A held bed (bed.hold_time) under the lagged coupling blew up (the held grains'
    added-mass reaction to the liquid's acceleration, one liquid step late: the bedload
    case at t = 0.18 s; docs/coupling.md): refused before anything runs, naming the
    field; the sequential coupling, or the added mass off, is accepted."""
    held = {"bed": {"max_time": 0.3, "hold_time": 0.05}}
    with pytest.raises(CaseError, match="coupling.time_coupling.*held bed"):
        parse_case(tiny_case(coupling={"time_coupling": "lagged"}, **held), "case.toml",
                   ranks=1)
    with pytest.raises(CaseError, match="coupling.time_coupling.*held bed"):
        parse_case(tiny_case(coupling={"layout": "concurrent"}, **held), "case.toml",
                   ranks=2)
    assert parse_case(tiny_case(**held), "case.toml", ranks=2).bed.hold_time == 0.05
    no_added_mass = tiny_case(coupling={"time_coupling": "lagged",
                                        "forces": {"added_mass": False}}, **held)
    assert parse_case(no_added_mass, "case.toml", ranks=1).bed.hold_time == 0.05


def test_the_concurrent_layout_needs_an_even_rank_count():
    data = tiny_case(coupling={"layout": "concurrent"})
    with pytest.raises(CaseError, match="--ranks.*even number"):
        parse_case(data, "case.toml", ranks=3)
    data["coupling"]["layout"] = "sideways"
    with pytest.raises(CaseError, match="coupling.layout"):
        parse_case(data, "case.toml", ranks=2)


@pytest.mark.slow
@pytest.mark.mpi
def test_the_lagged_reference_run_stays_inside_the_seed_spread(tmp_path):
    """The reference case on 2 ranks as shipped (the lagged time coupling, so the
    concurrent layout: one particle rank, one liquid rank) and with the sequential time
    coupling co-located: the growth of the segregation index differs by less than its
    spread over three seeds of the sequential run (+0.417, +0.426, +0.456 at t/T = 5.6:
    docs/reference-case.md), since only the time coupling differs (the grains see the
    liquid one liquid step back, extrapolated)."""
    env = {**os.environ, "SEGSIM_CACHE": str(tmp_path / "cache")}
    growth = {}
    for name, extra in (("shipped", ()),
                        ("sequential", ("--set", "coupling.time_coupling=sequential",
                                        "--set", "coupling.layout=colocated"))):
        proc = subprocess.run([sys.executable, "-m", "solver.cli", "run", "oscillating_pipe",
                               "--ranks", "2", "--out", name, *extra], cwd=tmp_path,
                              capture_output=True, text=True, timeout=3000, env=env)
        assert proc.returncode == 0, proc.stderr[-3000:]
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        assert summary["layout"] == ("concurrent" if name == "shipped" else "colocated")
        index = read_metrics(tmp_path / name / "metrics.zarr")["segregation_index"]
        growth[name] = index[-1] - index[0]
    assert growth["sequential"] > 0.3                      # the reference case segregates
    assert abs(growth["shipped"] - growth["sequential"]) < 0.456 - 0.417
