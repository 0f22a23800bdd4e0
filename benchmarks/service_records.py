"""``GET /cases`` and ``POST /cases`` with thousands of job records, against a real
``segsim serve``; prints JSON.

    .venv/bin/python benchmarks/service_records.py [--records 5000] [--calls 200] [--keep DIR]

Writes ``--records`` job records into a fresh data directory (finished cases of the
tests' tiny case, one seed each, with their real content addresses and specs, as the
service writes them), then starts a ``dask scheduler`` with no worker (a case it queues
waits there, so that nothing runs and loads the machine while it is measured) and
``segsim serve`` over both on a free loopback port, and times, one request after the
other, ``--calls`` of each:

- ``GET /cases`` (its first page of 100), ``GET /cases?limit=1000``,
  ``GET /cases?state=failed`` (a filter over every record), ``GET /cases/{id}``;
- ``POST /cases`` of a case already there (200: validated, found in the index), and of a
  new case (202: validated, admitted against the queue, recorded, submitted to Dask).

Printed per request: ``p50_ms``, ``p95_ms``, ``max_ms`` and the answers by status; the
target is a p95 under 100 ms. The records are read once, when the service starts
(``startup_s``), and every answer after that comes from the index in memory.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from service_health import _free_port  # benchmarks/service_health.py (this directory)

ROOT = Path(__file__).resolve().parents[1]


def _case(seed: int) -> dict:
    sys.path.insert(0, str(ROOT))
    from tests.cases.tiny_case import tiny_case

    return tiny_case(run={"seed": seed})


def write_records(data: Path, n: int) -> list[dict]:
    """``n`` finished-case records (every fifth failed) as the service writes them; their
    request bodies."""
    from service.jobs import JobStore, case_file_data
    from solver.cases.schema import parse_case
    from solver.sweep.spec import SweepCase

    store = JobStore(data)
    bodies = []
    for seed in range(n):
        body = _case(seed)
        spec = parse_case(body)
        case = SweepCase.of(spec, case_file_data(spec), 1)
        store.put({"id": case.case_id, "kind": "case",
                   "state": "failed" if seed % 5 == 0 else "finished",
                   "name": spec.case.name, "ranks": 1, "reason": None,
                   "submitted": f"2026-01-01T{seed // 3600:02d}:{seed // 60 % 60:02d}:"
                                f"{seed % 60:02d}+00:00", "spec": case.data,
                   "host": "bench", "wall_s": 1.0})
        bodies.append(body)
    return bodies


def _stats(ms: list[float], codes: list[int]) -> dict:
    ms = sorted(ms)
    return {"calls": len(ms), "p50_ms": round(statistics.median(ms), 2),
            "p95_ms": round(statistics.quantiles(ms, n=20)[-1], 2), "max_ms": round(ms[-1], 2),
            "answers": {str(k): codes.count(k) for k in sorted(set(codes))}}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--records", type=int, default=5000)
    ap.add_argument("--calls", type=int, default=200)
    ap.add_argument("--keep", default=None, help="work here instead of a temp dir")
    args = ap.parse_args()
    import httpx

    d = Path(args.keep or tempfile.mkdtemp(prefix="segsim-bench-records-"))
    d.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    bodies = write_records(d / "data", args.records)
    written = time.perf_counter() - t0
    sched_file = d / "scheduler.json"
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                               "--scheduler-file", str(sched_file), "--host", "127.0.0.1",
                               "--port", "0", "--dashboard-address", ":0"],
                              stdout=(d / "scheduler.log").open("w"), stderr=subprocess.STDOUT)]
    try:
        while not sched_file.is_file():
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        port = _free_port()
        url = f"http://127.0.0.1:{port}"
        t_start = time.perf_counter()
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "solver.cli", "serve", "--port", str(port), "--data",
             str(d / "data"), "--scheduler", address],
            stdout=(d / "serve.log").open("w"), stderr=subprocess.STDOUT,
            env={**os.environ, "SEGSIM_MAX_QUEUED": str(10 * args.calls)}))
        while True:
            try:
                httpx.get(f"{url}/health", timeout=2).raise_for_status()
                break
            except httpx.HTTPError:
                if procs[-1].poll() is not None:
                    sys.exit(f"segsim serve did not come up; see {d / 'serve.log'}")
                time.sleep(0.1)
        startup = time.perf_counter() - t_start
        results: dict[str, dict] = {}
        with httpx.Client(base_url=url, timeout=60) as c:
            some_id = c.get("/cases", params={"limit": 1}).json()[0]["id"]
            gets = {"GET /cases": ("/cases", {}),
                    "GET /cases?limit=1000": ("/cases", {"limit": 1000}),
                    "GET /cases?state=failed": ("/cases", {"state": "failed"}),
                    "GET /cases/{id}": (f"/cases/{some_id}", {})}
            for label, (path, params) in gets.items():
                ms, codes = [], []
                for _ in range(args.calls):
                    t = time.perf_counter()
                    r = c.get(path, params=params)
                    ms.append(1e3 * (time.perf_counter() - t))
                    codes.append(r.status_code)
                results[label] = _stats(ms, codes)
            for label, chosen in (("POST /cases (a case already there)", bodies),
                                  ("POST /cases (a new case)", [
                                      _case(args.records + i) for i in range(args.calls)])):
                ms, codes = [], []
                for i in range(args.calls):
                    t = time.perf_counter()
                    r = c.post("/cases", json=chosen[(i * 37) % len(chosen)])
                    ms.append(1e3 * (time.perf_counter() - t))
                    codes.append(r.status_code)
                results[label] = _stats(ms, codes)
        print(json.dumps({"records": args.records, "records_written_s": round(written, 1),
                          "startup_s": round(startup, 2), "target_p95_ms": 100.0,
                          **results}, indent=2))
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=60)
            except subprocess.TimeoutExpired:
                p.kill()


if __name__ == "__main__":
    main()
