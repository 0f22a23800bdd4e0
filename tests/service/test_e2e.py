"""End to end: ``segsim serve`` as a real uvicorn process against real ``dask scheduler``
and ``dask worker`` processes on loopback. A case and a sweep submitted over HTTP give
the numbers of a direct ``segsim run``; 50 concurrent submissions are all accepted or
cleanly refused, none lost, with ``/health`` answering throughout; the page renders
in a real headless browser."""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import numpy as np
import pytest

from solver.cases.schema import default_ranks
from solver.io.metrics import VARIABLES, read_metrics
from tests.cases.tiny_case import tiny_case, tiny_case_toml
from tests.service.conftest import MAX_QUEUED, wait_for

pytestmark = pytest.mark.mpi


def _finished(url: str, path: str, timeout: float = 300) -> dict:
    def done():
        v = httpx.get(f"{url}{path}", timeout=10).json()
        return v if v["state"] in ("finished", "failed", "cancelled") else None

    view = wait_for(done, timeout, path, every=0.5)
    assert view["state"] == "finished", view
    return view


def test_one_case_gives_one_result_directly_in_a_sweep_and_over_http(server, tmp_path):
    """The same case, none of them told a rank count: a direct ``segsim run``, a one-case
    ``segsim sweep`` (its own local cluster: a task key of the service's scheduler is not
    shared) and the service each run it on the same ranks (2, capped at the cores) and
    give the same metrics, bit for bit. All three keep their beds in the one cache
    (``SEGSIM_CACHE``, here this module's): the bed the direct run settles, the sweep and
    the service take from it, without a bed task."""
    url, data, _ = server
    cache = Path(os.environ["SEGSIM_CACHE"]) / "beds"
    (tmp_path / "case.toml").write_text(tiny_case_toml(output={"figures": True}))
    proc = subprocess.run([sys.executable, "-m", "solver.cli", "run", "case.toml",
                           "--out", "direct"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "settled bed made" in proc.stderr
    beds = sorted(cache.glob("*.h5"))
    assert len(beds) == 1

    (tmp_path / "one.toml").write_text('[sweep]\nname = "one"\nbase = "case.toml"\n'
                                       '[[point]]\n"run.seed" = 2\n', encoding="utf-8")
    proc = subprocess.run([sys.executable, "-m", "solver.cli", "sweep", "one.toml",
                           "--out", "sweep"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert json.loads((tmp_path / "sweep" / "sweep.json").read_text())["bed_tasks"] == 0
    (swept,) = (tmp_path / "sweep" / "cases").iterdir()
    assert "settled bed from the cache" in (swept / "run.log").read_text()

    r = httpx.post(f"{url}/cases", json=tiny_case(output={"figures": True}), timeout=30)
    assert r.status_code == 202, r.text
    cid = r.json()["id"]
    assert cid == swept.name                            # one content address
    _finished(url, f"/cases/{cid}")
    assert "settled bed from the cache" in (data / "cases" / cid / "run.log").read_text()
    assert sorted(cache.glob("*.h5")) == beds           # settled once for all three
    got = httpx.get(f"{url}/cases/{cid}/metrics", timeout=30).json()

    direct = read_metrics(tmp_path / "direct" / "metrics.zarr")
    assert got["coords"]["time"]["data"] == direct["time"].tolist()
    for name in VARIABLES:
        np.testing.assert_array_equal(np.array(got["variables"][name]["data"], dtype=float),
                                      direct[name], err_msg=name)
        np.testing.assert_array_equal(read_metrics(swept / "out" / "metrics.zarr")[name],
                                      direct[name], err_msg=name)
    for out in (data / "cases" / cid / "out", swept / "out", tmp_path / "direct"):
        assert json.loads((out / "summary.json").read_text())["ranks"] == default_ranks()


def test_a_sweep_over_http(server):
    url, data, _ = server
    body = {"sweep": {"name": "e2e"}, "base_case": tiny_case(),
            "axis": [{"field": "mix.large_fraction", "values": [0.4, 0.6]}]}
    r = httpx.post(f"{url}/sweeps", json=body, timeout=30)
    assert r.status_code == 202, r.text
    sid = r.json()["id"]
    view = _finished(url, f"/sweeps/{sid}")
    assert [c["state"] for c in view["cases"]] == ["finished", "finished"]
    table = httpx.get(f"{url}/sweeps/{sid}/metrics", timeout=30).json()
    for i, c in enumerate(view["cases"]):
        store = read_metrics(data / "cases" / c["case_id"] / "out" / "metrics.zarr")
        assert table["variables"]["segregation_index"]["data"][i] == \
            store["segregation_index"][-1]
        assert table["variables"]["mean_height"]["data"][i] == \
            store["mean_height"][-1].tolist()
    png = httpx.get(f"{url}/sweeps/{sid}/figures/sweep_large_fraction.png", timeout=30)
    assert png.status_code == 200 and png.content[:4] == b"\x89PNG"


def test_fifty_concurrent_submissions(server):
    """25 distinct cases and 25 duplicates of them, all at once, with a queue of 12 (less
    what the earlier tests left active): each answer is 202, 200 (the duplicate's id) or
    429; nothing accepted is lost; /health answers every call meanwhile. (Its latency is
    a performance figure, measured by benchmarks/service_health.py, not asserted here: on a
    2-core machine whose cores the starting cases fill, a timed assertion tests the load.
    That /health never waits on the scheduler is asserted in test_api.py.)"""
    url, _, _ = server
    distinct = [tiny_case(run={"seed": 100 + i, "periods": 1.0}) for i in range(25)]
    bodies = distinct + distinct

    latencies: list[float] = []
    unhealthy: list[str] = []
    stop_polling = threading.Event()

    def poll_health() -> None:
        with httpx.Client(timeout=10) as c:
            while not stop_polling.is_set():
                t0 = time.perf_counter()
                h = c.get(f"{url}/health")
                if h.status_code != 200 or not h.json()["scheduler_reachable"]:
                    unhealthy.append(h.text)
                latencies.append(time.perf_counter() - t0)
                time.sleep(0.02)

    poller = threading.Thread(target=poll_health, daemon=True)
    poller.start()
    try:
        with httpx.Client(timeout=60) as c, ThreadPoolExecutor(50) as pool:
            answers = list(pool.map(lambda b: c.post(f"{url}/cases", json=b), bodies))
        time.sleep(2.0)   # and while the accepted ones start
    finally:
        stop_polling.set()
        poller.join(timeout=30)
    codes = [a.status_code for a in answers]
    assert set(codes) <= {200, 202, 429}, codes
    accepted = {a.json()["id"] for a in answers if a.status_code in (200, 202)}
    assert 1 <= len(accepted) <= MAX_QUEUED
    assert codes.count(202) == len(accepted)           # each accepted case queued once
    listed = {c["id"] for c in httpx.get(f"{url}/cases", params={"limit": 1000},
                                         timeout=30).json()}
    assert accepted <= listed                           # none lost
    for a, b in zip(answers[:25], answers[25:], strict=True):
        if a.status_code != 429 and b.status_code != 429:
            assert a.json()["id"] == b.json()["id"]     # a duplicate is the same case
    assert len(latencies) >= 20 and not unhealthy, unhealthy[:3]
    p95 = statistics.quantiles(latencies, n=20)[-1]
    print(f"\n/health: p95 {1e3 * p95:.1f} ms, median {1e3 * statistics.median(latencies):.1f}"
          f" ms over {len(latencies)} calls; answers {sorted(set(codes))}: "
          f"{codes.count(202)} x 202, {codes.count(200)} x 200, {codes.count(429)} x 429")
    for cid in accepted:                                # leave nothing running
        httpx.delete(f"{url}/cases/{cid}", timeout=30)


@pytest.mark.skipif(shutil.which("chromium") is None,
                    reason="no chromium (.ci/run installs Debian's)")
def test_the_page_in_a_headless_browser(server, tmp_path):
    url, _, _ = server
    shot = tmp_path / "page.png"
    proc = subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu",
                           "--virtual-time-budget=8000", f"--screenshot={shot}",
                           "--window-size=1280,900", f"{url}/"], capture_output=True,
                          text=True, timeout=120)
    assert shot.is_file(), proc.stderr[-2000:]
    from matplotlib.image import imread

    img = imread(shot)
    assert img.shape[:2] == (900, 1280)
    # not a blank page: the tables and thumbnails make many distinct pixels
    assert img[..., :3].std() > 0.05
    Path(os.environ.get("SEGSIM_SCREENSHOT_COPY", tmp_path / "copy.png")).write_bytes(
        shot.read_bytes())
    dom = subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu",
                          "--virtual-time-budget=8000", "--dump-dom", f"{url}/"],
                         capture_output=True, text=True, timeout=120).stdout
    assert "finished" in dom and "tiny_flow" in dom and "scheduler tcp://" in dom
