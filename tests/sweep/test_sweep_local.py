"""A reduced sweep on a real LocalCluster: beds shared, the consolidated store equal to the
cases' own stores, a rerun that skips, a direct ``segsim run`` that agrees, the figures,
the example script, and Ctrl-C then a rerun that resumes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import sigint_as_at_a_terminal

from solver.io.metrics import VARIABLES, read_metrics
from solver.sweep import load_sweep, open_sweep, run_sweep
from solver.sweep.runner import case_dir
from tests.cases.tiny_case import TINY_FLOW
from tests.sweep.conftest import write_sweep

pytestmark = pytest.mark.mpi

ROOT = Path(__file__).resolve().parents[2]
SWEEP = """
[sweep]
name = "mix-period"
base = "base.toml"
ranks = 1                 # two cases at once on the 2 slots

[[axis]]
field = "mix.large_fraction"
values = [0.5, 0.7]

[[axis]]
field = "drive.period"
values = [0.18, 0.09]
"""


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=2, processes=True,
                      resources={"MPI_SLOTS": 2}, dashboard_address=None) as cluster, \
            Client(cluster) as c:
        yield c


@pytest.fixture(scope="module")
def finished(tmp_path_factory, client):
    """The sweep run once: (sweep, out dir, result)."""
    d = tmp_path_factory.mktemp("sweep")
    path = write_sweep(d, SWEEP)
    out = d / "out"
    result = run_sweep(path, out, client, progress=False)
    return load_sweep(path), out, result


def test_the_graph_shares_one_bed_per_mix(finished):
    sweep, out, result = finished
    assert result.ok, result.results
    assert result.case_tasks == 4
    assert result.bed_tasks == 2          # 2 mixes; both periods start from each
    # in the one bed cache (this module's SEGSIM_CACHE), not in the sweep's directory
    assert len(list((Path(os.environ["SEGSIM_CACHE"]) / "beds").glob("*.h5"))) == 2
    assert not (out / "cache").exists()
    # and the cases of one mix did start from the same grains
    by_mix = {}
    for case in sweep.cases:
        m = read_metrics(case_dir(out, case) / "out" / "metrics.zarr")
        by_mix.setdefault(case.index[0], []).append(m["mean_height"][0])
    for heights in by_mix.values():
        np.testing.assert_array_equal(heights[0], heights[1])


def test_the_consolidated_store_equals_the_case_stores(finished):
    sweep, out, _ = finished
    ds = open_sweep(out).load()
    assert ds.attrs["sweep_id"] == sweep.sweep_id
    assert list(ds["large_fraction"].values) == [0.5, 0.7]
    assert list(ds["period"].values) == [0.18, 0.09]
    for case in sweep.cases:
        m = read_metrics(case_dir(out, case) / "out" / "metrics.zarr")
        at = dict(zip(sweep.dims, case.index, strict=True))
        row = ds.isel(at)
        assert str(row["case_id"].values) == case.case_id
        assert str(row["state"].values) == "finished"
        assert json.loads(str(row["spec"].values)) == case.data
        for name in VARIABLES:
            np.testing.assert_array_equal(row[name].values, m[name][-1], err_msg=name)
        np.testing.assert_array_equal(row["segregation_index_initial"].values,
                                      m["segregation_index"][0])
        np.testing.assert_array_equal(row["mean_height_initial"].values, m["mean_height"][0])
        assert float(row["time_final"]) == m["time"][-1]
        summary = json.loads((case_dir(out, case) / "out" / "summary.json").read_text())
        assert float(row["wall_s"]) == summary["wall_time_s"]
    # the cases differ: a store that repeated one case would pass the loop above too
    assert len(set(ds["segregation_index"].values.ravel())) == 4


def test_a_rerun_skips_the_finished_cases(finished, client):
    sweep, out, _ = finished
    before = open_sweep(out).load()
    again = run_sweep(sweep, out, client, progress=False)
    assert (again.case_tasks, again.bed_tasks, again.skipped) == (0, 0, 4)
    after = open_sweep(out).load()
    for name in ("segregation_index", "mean_height", "distribution_change", "state"):
        np.testing.assert_array_equal(after[name].values, before[name].values)


def test_another_sweep_in_the_same_directory_is_refused(finished, tmp_path):
    from solver.sweep import SweepError

    _, out, _ = finished
    other = load_sweep(write_sweep(tmp_path, SWEEP.replace("0.7]", "0.6]")))
    with pytest.raises(SweepError, match="holds another sweep"):
        run_sweep(other, out, progress=False)


def test_a_direct_segsim_run_gives_the_same_numbers(finished, tmp_path):
    sweep, out, _ = finished
    case = sweep.cases[3]
    env = {**os.environ, "SEGSIM_CACHE": str(tmp_path / "cache")}   # a bed of its own
    proc = subprocess.run([sys.executable, "-m", "solver.cli", "run",
                           str(case_dir(out, case) / "case.toml"), "--ranks", "1", "--out",
                           str(tmp_path / "direct")], env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    direct = read_metrics(tmp_path / "direct" / "metrics.zarr")
    swept = read_metrics(case_dir(out, case) / "out" / "metrics.zarr")
    for name in ("time", *VARIABLES):
        np.testing.assert_array_equal(direct[name], swept[name], err_msg=name)


def test_the_sweep_figures_are_drawn(finished):
    _, out, _ = finished
    for dim in ("large_fraction", "period"):
        png = out / "figures" / f"sweep_{dim}.png"
        assert png.stat().st_size > 10_000


def test_the_example_script_runs_a_reduced_sweep(tmp_path, client):
    script = ROOT / "docs" / "examples" / "sweep_period_density.py"
    base = tmp_path / "tiny.toml"
    base.write_text(TINY_FLOW, encoding="utf-8")
    proc = subprocess.run([sys.executable, str(script), "--scheduler",
                           client.scheduler.address, "--out", str(tmp_path / "ex"), "--base",
                           str(base), "--periods", "0.1"],
                          capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ds = open_sweep(tmp_path / "ex").load()
    assert dict(ds["segregation_index"].sizes) == {"period": 2, "density": 2}
    assert (ds["state"].values == "finished").all()
    assert "segregation index" in proc.stdout


def _wait_for(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.2)


def test_ctrl_c_stops_the_sweep_and_a_rerun_resumes(tmp_path):
    """``segsim sweep`` with its own local cluster, interrupted by SIGINT to its whole
    process group (as a Ctrl-C at a terminal): exit 130, the running case interrupted
    with a checkpoint; the same command again finishes it with ``--resume``."""
    path = write_sweep(tmp_path, """
[sweep]
name = "long"
base = "base.toml"

[set]
"run.periods" = 0.8

[[axis]]
field = "drive.u0"
values = [0.15]
""")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "solver.cli", "sweep", str(path), "--out", str(out)]
    sweep = load_sweep(path)
    d = case_dir(out, sweep.cases[0]) / "out"
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=sigint_as_at_a_terminal)
    try:
        def checkpointed() -> bool:
            try:
                p = json.loads((d / "progress.json").read_text())
            except (OSError, ValueError):
                return False
            return (d / "checkpoint.h5").is_file() and p["t_over_T"] > 0.3

        _wait_for(checkpointed, 240, "a checkpoint")
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err[-3000:]
    assert not (d / "summary.json").exists()
    assert (d / "checkpoint.h5").is_file()
    ds = open_sweep(out).load()
    assert str(ds["state"].values[0]) == "interrupted"
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "--resume" in (d.parent / "run.log").read_text()
    ds = open_sweep(out).load()
    assert str(ds["state"].values[0]) == "finished"
    assert float(ds["time_final"].values[0]) == pytest.approx(0.8 * 0.18, abs=1e-3)
