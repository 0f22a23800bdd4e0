"""An oscillating-flow case end to end: settled bed (cached), coupled run, metrics,
figures; killed and resumed it finishes with the metrics of an uninterrupted run."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from tiny_case import tiny_case_toml

from solver.io.metrics import BED_VARIABLES, VARIABLES, read_metrics

# The tiny case run to t/T = 0.3 (54 ms): metrics every 9 ms, checkpoints every 18 ms.
CASE = tiny_case_toml(run={"periods": 0.3}, output={"figures": True})

# Test-only fault injection (loaded by every rank through PYTHONPATH): rank 0 is killed by
# SIGKILL in its 61st coupled step (from t = 27 ms; liquid steps of 0.45 ms, the contact
# law's 0.465 shortened to fit the 9 ms metrics interval), after the checkpoint at t = 18
# ms and the metrics at 18 and 27 ms. Runs write their metrics in batches and before each
# checkpoint (solver.outputs.METRICS_BATCH): so killed, the row at 27 ms is lost with the
# process, and the resume writes it. KILL_ROW_BY_ROW writes every row as it comes, so
# the one at 27 ms reaches the store after the checkpoint and the resume must drop it and
# write it again.
KILL = """
import os
import signal

from solver.coupling import coupled as _coupled

_step = _coupled.Coupling.step
_calls = [0]


def _killed_step(self):
    _calls[0] += 1
    if _calls[0] >= 61 and self.particles.topo.rank == 0:
        os.kill(os.getpid(), signal.SIGKILL)
    return _step(self)


_coupled.Coupling.step = _killed_step
"""
KILL_ROW_BY_ROW = KILL + """
from solver import outputs as _outputs

_outputs.METRICS_BATCH = 1
"""


def segsim(*args: str, cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "solver.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300, env=env)


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> tuple[Path, dict[str, str]]:
    root = tmp_path_factory.mktemp("coupled_case")
    (root / "case.toml").write_text(CASE)
    for hook, text in (("hook", KILL_ROW_BY_ROW), ("hook_batched", KILL)):
        (root / hook).mkdir()
        (root / hook / "sitecustomize.py").write_text(text)
    env = {**os.environ, "SEGSIM_CACHE": str(root / "cache")}
    proc = segsim("run", "case.toml", "--ranks", "1", "--out", "ref", cwd=root, env=env)
    assert proc.returncode == 0, proc.stderr
    # the settle is shown from its start, before the bar's first step
    assert "segsim: settling the bed: none cached as" in proc.stderr
    assert "settled bed made" in proc.stderr
    for hook, out in (("hook", "killed"), ("hook_batched", "killed_batched")):
        killed = {**env, "PYTHONPATH": str(root / hook)}
        proc = segsim("run", "case.toml", "--ranks", "1", "--out", out, cwd=root, env=killed)
        assert proc.returncode == 1, proc.stderr
    return root, env


@pytest.mark.mpi
def test_outputs_of_a_finished_run(work):
    import xarray as xr

    root, _ = work
    out = root / "ref"
    assert {"case.toml", "particles.h5", "summary.json", "metrics.zarr", "figures",
            "snapshots.h5", "snapshots.xmf"} <= {p.name for p in out.iterdir()}
    # a run to a set end keeps a checkpoint there, to be extended from
    from solver.io.checkpoint import read_checkpoint_meta

    assert read_checkpoint_meta(out / "checkpoint.h5")["time"] == pytest.approx(0.054,
                                                                              abs=1e-12)
    ds = xr.open_zarr(out / "metrics.zarr")
    assert set(ds.dims) == {"time", "species", "band", "x", "mode"}
    assert list(ds["species"].values) == ["S", "L"]
    assert ds["time"].size == 7 and ds.attrs["complete"] is True
    # the liquid step (0.45 ms) lands on every metrics time and on the end, t/T = 0.3
    np.testing.assert_allclose(np.diff(ds["time"]), 0.009, rtol=1e-12)
    assert float(ds["time"][-1]) == pytest.approx(0.3 * 0.18, abs=1e-13)
    assert ds["distribution"].attrs["units"] == "%"
    np.testing.assert_allclose(ds["distribution"].sum("band"), 100.0)
    np.testing.assert_allclose(ds["t_over_T"], ds["time"] / 0.18)
    assert ds.attrs["case"]["drive"]["u0"] == 0.15
    # the bed quantities beside the segregation metrics, every one at every time
    np.testing.assert_array_equal(ds["mode"], np.arange(1, 9))
    for name, (dims, units, _) in BED_VARIABLES.items():
        assert ds[name].dims == ("time", *dims) and ds[name].attrs["units"] == units, name
        if name != "axial_concentration":        # t = 0 has no liquid step: NaN allowed
            assert np.isfinite(ds[name].isel(time=slice(1, None)).values).all(), name
    # 90 grains in 30 bins leave some bins without a grain's centre: NaN there, else
    # shares summing to 1
    share = ds["axial_concentration"].values
    empty = np.isnan(share).all(axis=1)
    assert empty.sum() < 0.3 * empty.size
    np.testing.assert_allclose(np.nansum(share, axis=1)[~empty], 1.0, rtol=1e-14)
    # the drive pushes the bed along +x in the first 0.3 periods: θ, q > 0 after t = 0
    assert (ds["shields_number"].isel(time=slice(1, None)) > 0).all()
    assert (ds["bedload_flux"].isel(time=slice(1, None)) > 0).all()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_particles"] == 90 and set(summary["phase_s"]) >= {"liquid", "dem"}
    # the DEM's own split (each the largest over the ranks) lies within its phase; it
    # stepped, and built its lists at least once
    phase = summary["phase_s"]
    assert phase["dem_contacts"] > 0.0
    for k in ("contacts", "exchange", "rebuild"):
        assert 0.0 <= phase[f"dem_{k}"] <= phase["dem"], k
    assert isinstance(summary["dem_rebuilds"], int) and summary["dem_rebuilds"] >= 1
    assert (summary["steps"], summary["dt_liquid_s"], summary["dt_dem_s"]) == \
        (120, 100 * 4.5e-6, 4.5e-6)
    assert summary["dt_dem_contact_s"] == pytest.approx(4.6517e-6, rel=1e-4)
    assert summary["periods"] == pytest.approx(0.3, abs=1e-14)
    # the headline numbers of the last record, as the store holds them
    final = summary["final_metrics"]
    assert final["time_s"] == float(ds["time"][-1])
    assert final["segregation_index"] == float(ds["segregation_index"][-1])
    for i, name in enumerate(("S", "L")):
        assert final["mean_height_m"][name] == float(ds["mean_height"][-1, i])
        assert final["visible_fraction"][name] == float(ds["visible_fraction"][-1, i])
        assert final["shields_number"][name] == float(ds["shields_number"][-1, i])
    assert final["bed_height_m"] == float(ds["bed_height"][-1])
    theta = ds["shields_number"].values
    assert summary["peak_shields_number"] == {"S": float(np.nanmax(np.abs(theta[:, 0]))),
                                              "L": float(np.nanmax(np.abs(theta[:, 1])))}
    # ψ = U0² / ((s − 1) g d), S = ρf U0 ω / ((ρs − ρf) g) of U0 = 0.15, T = 0.18, s = 2
    s1 = 1996.4 / 998.2 - 1.0
    assert summary["mobility_number"]["S"] == pytest.approx(0.15**2 / (s1 * 9.81 * 0.002),
                                                            rel=1e-12)
    assert summary["mobility_number"]["L"] == pytest.approx(0.15**2 / (s1 * 9.81 * 0.003),
                                                            rel=1e-12)
    assert summary["sleath_number"]["S"] == pytest.approx(
        0.15 * 2 * np.pi / 0.18 / (s1 * 9.81), rel=1e-12)
    # progress.json: written at the first step and then at most once a second
    progress = json.loads((out / "progress.json").read_text())
    assert progress["target_t_over_T"] == pytest.approx(0.3)
    assert 0.0 <= progress["t_over_T"] <= 0.3 + 1e-9
    assert progress["time_s"] == pytest.approx(0.18 * progress["t_over_T"])
    pngs = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert {"top_view.png", "segregation.png", "distribution_change.png"} <= set(pngs)
    # every output says what computed it: the same provenance in each
    import h5py
    from PIL import Image

    from solver.provenance import provenance

    prov = provenance(1)
    # the commit is read when the run starts: a commit made since (during a local test
    # run) moves HEAD, so it is compared as a commit, the rest as equal
    commit = ds.attrs["provenance"]["git_commit"]
    assert commit is None or (len(commit) == 40 and int(commit, 16) >= 0)
    prov["git_commit"] = commit
    assert ds.attrs["provenance"] == prov and summary["provenance"] == prov
    for name in ("particles.h5", "snapshots.h5"):
        with h5py.File(out / name, "r") as f:
            assert json.loads(f.attrs["provenance"]) == prov, name
    # the t = 0 snapshot shows the bed in the liquid fraction (deposited before it), as
    # the next one does
    with h5py.File(out / "snapshots.h5", "r") as f:
        first, second = (f["snapshots"][n]["liquid"]["liquid_fraction"][...]
                         for n in sorted(f["snapshots"])[:2])
    assert first.min() < 0.95 and abs(first.min() - second.min()) < 0.05
    for png in pngs:
        text = Image.open(out / "figures" / png).text
        assert json.loads(text["Source"]) == prov, png
        assert text["Software"].startswith(f"segsim {prov['segsim_version']} (source "
                                           f"{prov['source_digest']}"), png


@pytest.mark.mpi
def test_the_liquid_momentum_budget_closes(work):
    """The liquid's axial momentum over its last step before each metrics time: its rate
    of change against the drive, the pipe wall's friction and the particles' force.

    The issue's criterion is closure to 1% of the drive. What the three leave out is the
    pressure's net force (the liquid's share of the grains' dynamic-pressure force), the
    explicit transpose stress, the semi-Lagrangian advection's error and the liquid the
    grains displace: measured together at most 3.1e-5 of the drive's peak on this run, so
    it is held to 1e-4 too, which would still fail if the wall friction (1.2e-3 of the
    peak) or the particles' force (2.1e-4) were missing or of the wrong sign. The stored
    momentum must be the integral of the stored rate: the trapezoid over each 9 ms
    interval errs by up to (ω Δt)²/12 = 0.8% of the increments' scale for this drive, and
    the rate is taken over the last 0.47 ms step rather than at the time itself (another
    ~ω Δt_f / 2 = 0.8%): 2% of the largest increment.
    """
    root, _ = work
    m = read_metrics(root / "ref" / "metrics.zarr")
    drive, wall = m["liquid_drive_force"], m["liquid_wall_force"]
    particles, rate = m["liquid_particle_force"], m["liquid_momentum_rate"]
    assert np.all(np.isnan(drive[:1])) and np.isfinite(drive[1:]).all()   # no step at t = 0
    peak = np.abs(drive[1:]).max()
    assert peak > 0.5                            # N: ρ Φ V U0 ω at the start, about 0.9 N
    residual = np.abs(rate - drive - wall - particles)[1:]
    assert np.all(residual <= 0.01 * peak), residual / peak
    assert np.all(residual <= 1e-4 * peak), residual / peak
    assert np.all(wall[1:] < 0) and np.abs(wall[1:]).max() > 1e-3 * peak
    assert np.all(particles[1:] < 0) and np.abs(particles[1:]).max() > 1.5e-4 * peak
    t, momentum = m["time"], m["liquid_momentum"]
    assert momentum[0] == 0.0                    # the liquid starts at rest
    increments = np.diff(momentum)[1:]
    trapezoid = 0.5 * (rate[1:-1] + rate[2:]) * np.diff(t)[1:]
    assert np.all(np.abs(increments - trapezoid) <= 0.02 * np.abs(increments).max())


def _same_outputs(out: Path, ref: Path) -> None:
    """The metrics (and bed quantities) of run directory ``out`` are those of ``ref`` bit
    for bit, and its snapshot files hold the same snapshots, each once, at the same
    positions."""
    import h5py

    got, want = read_metrics(out / "metrics.zarr"), read_metrics(ref / "metrics.zarr")
    for name in ("time", *VARIABLES, *BED_VARIABLES):
        assert np.array_equal(got[name], want[name], equal_nan=True), name
    for name in ("particles.h5", "snapshots.h5"):
        with h5py.File(out / name) as a, h5py.File(ref / name) as b:
            assert sorted(a["snapshots"]) == sorted(b["snapshots"])
            for key in a["snapshots"]:
                assert np.array_equal(a["snapshots"][key]["pos"][()],
                                      b["snapshots"][key]["pos"][()])


@pytest.mark.mpi
@pytest.mark.parametrize("killed, rows", [("killed", 4), ("killed_batched", 3)])
def test_killed_run_resumes_to_the_uninterrupted_metrics(work, killed, rows):
    """Written row by row the killed run's store holds 0, 9, 18 and 27 ms, the last after
    the checkpoint (the resume drops it); written in batches it holds the rows up to the
    checkpoint's, 0, 9 and 18 ms. Either way the resumed run ends as the uninterrupted one."""
    root, env = work
    out = root / f"resumed_{killed}"
    shutil.copytree(root / killed, out)
    assert (out / "checkpoint.h5").exists() and not (out / "summary.json").exists()
    assert read_metrics(out / "metrics.zarr")["time"].size == rows
    proc = segsim("run", "case.toml", "--ranks", "1", "--out", out.name, "--resume",
                  cwd=root, env=env)
    assert proc.returncode == 0, proc.stderr
    _same_outputs(out, root / "ref")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resumed_from"]["time_s"] == pytest.approx(0.018, abs=5e-4)
    import h5py

    with h5py.File(out / "snapshots.h5") as a, h5py.File(root / "ref" / "snapshots.h5") as b:
        last = sorted(a["snapshots"])[-1]
        assert np.array_equal(a[f"snapshots/{last}/liquid/velocity"][()],
                              b[f"snapshots/{last}/liquid/velocity"][()])


@pytest.mark.mpi
def test_a_finished_run_extended_equals_the_longer_run(work):
    """Run to t/T = 0.2, then ``--resume --set run.periods=0.3``: the run continues from the
    checkpoint it kept at its end and ends with the metrics and snapshots of the run made
    to 0.3 at once (``ref``), bit for bit (its end, 36 ms, is a checkpoint time of the
    longer run too, so both rebuild their lists there). A --resume whose --set changes
    another field, or gives no later end, is refused naming it, and changes nothing."""
    root, env = work
    out = root / "extended"
    quick = ("--ranks", "1", "--out", "extended", "--set", "output.figures=False")
    proc = segsim("run", "case.toml", *quick, "--set", "run.periods=0.2", cwd=root, env=env)
    assert proc.returncode == 0, proc.stderr
    assert (out / "summary.json").is_file() and (out / "checkpoint.h5").is_file()
    assert read_metrics(out / "metrics.zarr")["time"].size == 5
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    proc = segsim("run", "case.toml", *quick, "--resume", "--set", "run.periods=0.3",
                  "--set", "drive.u0=0.2", cwd=root, env=env)
    assert proc.returncode == 2
    assert "--resume: --set drive.u0=0.2 makes the case another than the one checkpointed" \
        in proc.stderr and "(differs in drive.u0)" in proc.stderr, proc.stderr
    assert "resume with the case file" not in proc.stderr    # the file is not to blame
    proc = segsim("run", "case.toml", *quick, "--resume", "--set", "run.periods=0.2",
                  cwd=root, env=env)
    assert proc.returncode == 2 and "the run finished at t/T = 0.2: give a later end" in \
        proc.stderr, proc.stderr
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before

    proc = segsim("run", "case.toml", *quick, "--resume", "--set", "run.periods=0.3",
                  cwd=root, env=env)
    assert proc.returncode == 0, proc.stderr
    assert "extending the finished run of case 'tiny_flow' from its end at t = 0.036" in \
        proc.stderr
    _same_outputs(out, root / "ref")
    got = read_metrics(out / "metrics.zarr")
    assert got["attrs"]["complete"] is True and got["attrs"]["case"]["run"]["periods"] == 0.3
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resumed_from"]["time_s"] == pytest.approx(0.036, abs=1e-12)
    assert summary["periods"] == pytest.approx(0.3, abs=1e-12)
    assert "periods = 0.3" in (out / "case.toml").read_text()


@pytest.mark.mpi
def test_second_run_reuses_the_settled_bed_and_a_bad_case_names_the_field(work):
    root, env = work
    (root / "faster.toml").write_text(tiny_case_toml(drive={"u0": 0.2}, run={"periods": 0.05}))
    proc = segsim("run", "faster.toml", "--ranks", "1", "--out", "faster", cwd=root, env=env)
    assert proc.returncode == 0, proc.stderr
    assert "settled bed from the cache" in proc.stderr     # only the drive differs
    # the tiny case's [output] figures = false: no figures (the ref run above drew them)
    assert not (root / "faster" / "figures").exists() and (root / "ref" / "figures").is_dir()
    (root / "bad.toml").write_text(tiny_case_toml(drive={"u0": -0.1}))
    proc = segsim("run", "bad.toml", "--out", "bad", cwd=root, env=env)
    assert proc.returncode == 2 and "drive.u0: must be >= 0" in proc.stderr
    assert not (root / "bad").exists()


# Test-only fault injection: one liquid velocity turns NaN at the end of the 30th coupled
# step (t = 30 x 0.45 ms = 13.5 ms), as a blow-up would.
BLOW_UP = """
import numpy as np

from solver.coupling import coupled as _coupled

_step = _coupled.Coupling.step
_calls = [0]


def _blown_step(self):
    _step(self)
    _calls[0] += 1
    if _calls[0] == 30:
        self.liquid.u[0, self.liquid.g.owned][2, 3, 4] = np.nan


_coupled.Coupling.step = _blown_step
"""


@pytest.mark.mpi
def test_a_blow_up_stops_the_run_at_once_naming_phase_quantity_and_time(work, tmp_path):
    root, env = work
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(BLOW_UP)
    proc = segsim("run", "case.toml", "--ranks", "2", "--out", str(tmp_path / "blown"),
                  cwd=root, env={**env, "PYTHONPATH": str(hook)})
    assert proc.returncode == 1, proc.stderr[-2000:]
    report = json.loads((tmp_path / "blown" / "error.json").read_text())
    assert report["status"] == "failed" and report["error_type"] == "BlowUp"
    # found by the health check of that very step (it runs every 10 steps)
    assert report["message"].startswith("liquid: velocity is no longer finite at t = ")
    assert report["step"] == 30 and report["time_s"] == pytest.approx(30 * 0.45e-3,
                                                                       rel=1e-12)
    assert "liquid: velocity is no longer finite" in proc.stderr
    assert not (tmp_path / "blown" / "summary.json").exists()
