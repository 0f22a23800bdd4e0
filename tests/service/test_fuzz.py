"""A property-based fuzz of the HTTP API from its own OpenAPI document (Schemathesis),
against a real ``segsim serve`` (uvicorn, real ``dask scheduler`` and ``dask worker``
processes) whose limits are so tiny that an accepted case costs next to nothing (at most
2 grains, 64 grid cells, 1 ms of simulated time, 1 rank, 2 at a time).

Every check Schemathesis has runs: no 5xx; every status, content type, header and body
as the document declares them; schema-invalid requests refused; the token enforced where
the document says it is; a 405's ``Allow`` the path's methods; and
(tests/service/fuzz_hooks.py) a refused request writes nothing. Two are left out, each
for a reason of the API's design, not to hide a failure:

- ``positive_data_acceptance`` (every schema-valid body accepted): a case can be refused
  for what no JSON Schema can say of one field, a grain wider than the pipe or a mix
  that fills it, an estimate beyond reason, the particles of all species together over
  the limit, the queue full;
- ``use_after_free`` (a resource gone after its DELETE): ``DELETE /cases/{id}`` cancels
  a case, it does not delete it; the case, its state and what it wrote stay.

Afterwards the service must still be healthy. The default suite's fuzz runs 45 s of
requests; the slow one 10 minutes.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from tests.service.conftest import serving

pytestmark = pytest.mark.mpi

ROOT = Path(__file__).resolve().parents[2]
TOKEN = "fuzz-token"
TINY_LIMITS = {"SEGSIM_MAX_PARTICLES": "2", "SEGSIM_MAX_GRID_CELLS": "64",
               "SEGSIM_MAX_SIMULATED_S": "0.001", "SEGSIM_MAX_QUEUED": "2",
               "SEGSIM_MAX_RANKS": "1", "SEGSIM_API_TOKEN": TOKEN}
EXCLUDED = ("positive_data_acceptance", "use_after_free")


#: A case within the tiny limits: 2 grains, 4 x 4 cells, 1 ms of run after 1 ms of settle.
MICRO = """
[case]
name = "micro"
kind = "oscillating-flow"

[geometry]
n_cross = 4
n_axial = 4
first_cell = 0.006

[[species]]
name = "S"
diameter = 0.002
density = 1996.4
count = 1

[[species]]
name = "L"
diameter = 0.003
density = 1996.4
count = 1

[contact]
k_n = 5000.0
restitution = 0.5
friction = 0.5

[coupling]
substeps = 100
force_updates = 4
bandwidth = 0.02

[bed]
max_time = 0.001

[run]
end_time = 0.001
metrics_interval = 0.0005
snapshot_interval = 0.001
checkpoint_interval = 0.001
ranks = 1
"""


def _finished_case(case_dir: Path, data: dict, spec, rng) -> None:
    """A finished case's directory without its run: its case file, a metrics store of its
    layout written by the real MetricsWriter (tests/sweep/test_store.py), a summary and a
    figure."""
    import matplotlib.pyplot as plt

    from solver.cases.schema import dump_toml
    from tests.sweep.test_store import _case_store

    case_dir.mkdir(parents=True)
    (case_dir / "case.toml").write_text(dump_toml(data), encoding="utf-8")
    out = case_dir / "out"
    _case_store(out, spec, rng)
    (out / "summary.json").write_text("{}", encoding="utf-8")
    (out / "figures").mkdir()
    plt.imsave(out / "figures" / "segregation.png", rng.random((4, 4)))


def seed(d: Path) -> None:
    """A finished case and a finished sweep of two cases in the data directory ``d /
    'data'``, for the fuzz to find behind the ids the listings give: without them every
    ``{case_id}`` and ``{sweep_id}`` route answers 404 and the fuzz never reads a record,
    a metrics store or a figure. Nothing runs."""
    import tomllib

    import numpy as np

    from service.jobs import JobStore
    from solver.cases.schema import parse_case
    from solver.sweep import parse_sweep
    from solver.sweep.store import create_store, write_case

    data, rng = d / "data", np.random.default_rng(24)
    case = tomllib.loads(MICRO)
    jobs = JobStore(data)
    cid = "000000000000000a"
    _finished_case(data / "cases" / cid, case, parse_case(case), rng)
    jobs.put({"id": cid, "kind": "case", "state": "finished", "name": "micro", "ranks": 1,
              "reason": None, "submitted": "2026-01-01T00:00:00+00:00", "spec": case})
    (d / "micro.toml").write_text(MICRO, encoding="utf-8")
    body = {"sweep": {"name": "micro"}, "base_case": case,
            "axis": [{"field": "drive.u0", "values": [0.1, 0.2]}]}
    sweep = parse_sweep({"sweep": {"name": "micro", "base": str(d / "micro.toml")},
                         "axis": body["axis"]}, "seed")
    out = data / "sweeps" / sweep.sweep_id
    create_store(out, sweep)
    for c in sweep.cases:
        _finished_case(data / "cases" / c.case_id, c.data, c.spec, rng)
        write_case(out, c, {"state": "finished", "host": "seed", "run_wall_s": 1.0},
                   data / "cases" / c.case_id / "out" / "metrics.zarr")
    jobs.put({"id": sweep.sweep_id, "kind": "sweep", "state": "finished", "name": "micro",
              "n_cases": 2, "reason": None, "submitted": "2026-01-01T00:00:01+00:00",
              "spec": body, "dims": list(sweep.dims)})


@pytest.fixture(scope="module")
def fuzz_server(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    seed(d)
    with serving(d, TINY_LIMITS, slots=1) as s:
        yield s


def _fuzz(url: str, data: Path, report: Path, seconds: int) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-c", "from schemathesis.cli import schemathesis; schemathesis()",
           "run", f"{url}/openapi.json", "--max-time", str(seconds), "--workers", "1",
           "--checks", "all", "--exclude-checks", ",".join(EXCLUDED),
           "--header", f"Authorization: Bearer {TOKEN}", "--seed", "24",
           "--request-timeout", "30", "--suppress-health-check", "all",
           "--report", "junit", "--report-dir", str(report)]
    env = {**os.environ, "SCHEMATHESIS_HOOKS": "tests.service.fuzz_hooks",
           "SEGSIM_FUZZ_DATA": str(data),
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    # run elsewhere than the checkout: schemathesis keeps its replay data in the cwd
    return subprocess.run(cmd, capture_output=True, text=True, cwd=report.parent, env=env,
                          timeout=seconds + 240)


def _test_cases(output: str) -> int:
    """How many test cases (requests, and stateful scenarios of a few) the fuzz ran, from
    its summary."""
    m = re.search(r"Test cases:\s*\n\s*(\d+) generated", output)
    return int(m.group(1)) if m else 0


def _check(fuzz_server, tmp_path, seconds: int) -> None:
    url, data, _ = fuzz_server
    report = tmp_path / "report"
    proc = _fuzz(url, data, report, seconds)
    summary = proc.stdout[-6000:]
    print(summary)
    assert proc.returncode == 0, summary + proc.stderr[-3000:]
    n = _test_cases(proc.stdout)
    assert n > 200, summary
    # the service is still fine, and nothing it accepted is left running
    h = httpx.get(f"{url}/health", timeout=10).json()
    assert h["status"] == "ok" and h["scheduler_reachable"], h
    token = {"Authorization": f"Bearer {TOKEN}"}
    for kind in ("cases", "sweeps"):
        active = httpx.get(f"{url}/{kind}", params=[("state", "queued"), ("state", "running"),
                                                    ("limit", 1000)], timeout=30).json()
        for job in active:
            httpx.delete(f"{url}/{kind}/{job['id']}", headers=token, timeout=30)
    print(json.dumps({"test_cases": n, "seconds": seconds, "jobs": h["jobs"]}))


def test_the_api_survives_a_fuzz_from_its_own_openapi_document(fuzz_server, tmp_path):
    _check(fuzz_server, tmp_path, 45)


@pytest.mark.slow
def test_a_long_fuzz(fuzz_server, tmp_path):
    _check(fuzz_server, tmp_path, 600)
