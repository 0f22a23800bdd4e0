"""The HTTP API with the real app and a real LocalCluster (no mocks of Dask or zarr):
validation errors that name the field, idempotent submission, metrics that equal the
store, cancel, limits, auth, and ids that cannot leave the data directory."""

from __future__ import annotations

import io
import json
import subprocess
import zipfile

import numpy as np
import pytest

from solver.cases.schema import default_ranks
from solver.io.metrics import read_metrics
from tests.cases.tiny_case import tiny_case
from tests.service.conftest import wait_for

pytestmark = pytest.mark.mpi


def _state(client, cid: str) -> str:
    return client.get(f"/cases/{cid}").json()["state"]


def _processes_of(case_dir) -> list[str]:
    out = subprocess.run(["pgrep", "-af", str(case_dir)], capture_output=True, text=True)
    return [ln for ln in out.stdout.splitlines() if "pgrep" not in ln]


@pytest.mark.parametrize(("change", "field", "words"), [
    ({"foo": 1}, "foo", "unknown field"),
    ({"species": [{"name": "S", "diameter": -0.002, "density": 1996.4, "count": 60}]},
     "species[0].diameter", "must be > 0"),
    ({"drive": {"u0": "fast"}}, "drive.u0", "must be a number"),
    ({"run": {"periods": 500.0}}, "run.periods", "limit is 10 s"),
    ({"species": [{"name": "S", "diameter": 0.002, "density": 1996.4, "count": 21000}]},
     "species", "limit is 20000"),
    ({"geometry": {"n_cross": 100, "n_axial": 100}}, "geometry.n_axial", "grid cells"),
    ({"case": {"name": "dem", "kind": "dem-settling"}}, "case.kind", "oscillating-flow"),
])
def test_invalid_cases_are_422_naming_the_field(make_client, tmp_path, change, field, words):
    client = make_client()
    body = tiny_case()
    body.update(change)
    if change.get("case", {}).get("kind") == "dem-settling":   # a valid DEM-only case
        for k in ("drive", "coupling", "bed", "liquid"):
            body.pop(k, None)
        body["run"] = {"end_time": 0.01}
    r = client.post("/cases", json=body)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert any(d["loc"] == ["body", field] and words in d["msg"] for d in detail), detail
    assert not (tmp_path / "data" / "cases").exists() or \
        not any((tmp_path / "data" / "cases").iterdir())   # nothing written


def test_a_case_runs_once_and_its_metrics_are_the_store(make_client, tmp_path):
    client = make_client()
    r = client.post("/cases", json=tiny_case(output={"figures": True}))
    assert r.status_code == 202, r.text
    cid = r.json()["id"]
    again = client.post("/cases", json=tiny_case(output={"figures": True}))
    assert again.status_code == 200 and again.json()["id"] == cid
    views = []

    def ended() -> bool:
        views.append(client.get(f"/cases/{cid}").json())
        return views[-1]["state"] in ("finished", "failed")

    wait_for(ended, 240, "the case", every=0.1)
    # the module's bed cache is empty: the case shows its bed being settled, with how far
    # the settle is (then it runs), not "queued" throughout
    settling = [v for v in views if v["state"] == "settling"]
    assert settling, [v["state"] for v in views]
    # the settle's progress, not a run's (the typed answer carries a run's fields too,
    # null); its simulated time once the settle has written one
    assert all(v["progress"]["t_over_T"] is None for v in settling)
    assert any(v["progress"]["time_s"] is not None for v in settling)
    assert any(v["progress"]["target_time_s"] == 0.3 for v in settling)   # bed.max_time
    view = client.get(f"/cases/{cid}").json()
    assert view["state"] == "finished", view
    assert view["ranks"] == default_ranks()   # what segsim run takes (no SEGSIM_RANKS)
    case_dir = tmp_path / "data" / "cases" / cid
    assert (case_dir / "run.log").read_text().count("$ ") == 1   # one run for both posts
    store = read_metrics(case_dir / "out" / "metrics.zarr")

    m = client.get(f"/cases/{cid}/metrics").json()
    assert m["coords"]["time"]["data"] == store["time"].tolist()
    for name in ("segregation_index", "mean_height", "distribution_change"):
        np.testing.assert_array_equal(np.array(m["variables"][name]["data"], dtype=float),
                                      store[name], err_msg=name)
    assert m["variables"]["mean_height"]["dims"] == ["time", "species"]
    assert m["attrs"]["case"]["case"]["name"] == "tiny_flow"

    t = store["time"]
    part = client.get(f"/cases/{cid}/metrics", params={
        "variables": ["segregation_index"], "t_min": t[1], "t_max": t[3]}).json()
    assert list(part["variables"]) == ["segregation_index"]
    assert part["variables"]["segregation_index"]["data"] == store[
        "segregation_index"][1:4].tolist()
    bad = client.get(f"/cases/{cid}/metrics", params={"variables": ["nope"]})
    assert bad.status_code == 422 and "nope" in bad.text

    z = client.get(f"/cases/{cid}/metrics.zarr.zip")
    assert z.status_code == 200
    with zipfile.ZipFile(io.BytesIO(z.content)) as zf:
        names = zf.namelist()
        assert "metrics.zarr/zarr.json" in names
        assert any(n.startswith("metrics.zarr/segregation_index/") for n in names)
    png = client.get(f"/cases/{cid}/figures/segregation.png")
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"
    assert set(view["figures"]) >= {"segregation", "top_view", "distribution_change"}
    listed = client.get("/cases").json()
    assert [c["id"] for c in listed] == [cid]


def test_cancel_stops_the_mpi_processes(make_client, tmp_path):
    client = make_client()
    cid = client.post("/cases", json=tiny_case(run={"periods": 6.0})).json()["id"]
    case_dir = tmp_path / "data" / "cases" / cid
    wait_for(lambda: client.get(f"/cases/{cid}").json().get("progress"), 240,
             "the case to run")
    assert _processes_of(case_dir)          # its segsim run and MPI ranks
    r = client.delete(f"/cases/{cid}")
    assert r.status_code == 202
    wait_for(lambda: _state(client, cid) == "cancelled", 60, "the cancel")
    wait_for(lambda: not _processes_of(case_dir), 30, "the processes to end")
    assert not (case_dir / "out" / "summary.json").exists()
    assert client.delete(f"/cases/{cid}").status_code == 409      # nothing to cancel


def test_a_full_queue_is_429_and_writes_nothing(make_client, tmp_path):
    client = make_client(max_queued=1)
    first = client.post("/cases", json=tiny_case(run={"periods": 6.0}))
    assert first.status_code == 202
    other = tiny_case(run={"periods": 6.0, "seed": 7})
    r = client.post("/cases", json=other)
    assert r.status_code == 429 and "queue is full" in r.text
    assert len(list((tmp_path / "data" / "jobs").glob("*.json"))) == 1
    client.delete(f"/cases/{first.json()['id']}")
    wait_for(lambda: _state(client, first.json()["id"]) == "cancelled", 120, "the cancel")


def test_a_token_guards_every_mutating_call(make_client):
    client = make_client(api_token="s3cret")
    body = tiny_case(run={"periods": 0.1})
    assert client.post("/cases", json=body).status_code == 401
    assert client.post("/cases", json=body,
                       headers={"Authorization": "Bearer wrong"}).status_code == 401
    ok = client.post("/cases", json=body, headers={"Authorization": "Bearer s3cret"})
    assert ok.status_code == 202
    cid = ok.json()["id"]
    assert client.get(f"/cases/{cid}").status_code == 200           # reading needs none
    assert client.delete(f"/cases/{cid}").status_code == 401
    assert client.get("/health").status_code == 200
    wait_for(lambda: _state(client, cid) in ("finished", "failed"), 240, "the case")


def test_off_loopback_without_a_token_refuses_to_start(tmp_path):
    from service.app import create_app
    from service.settings import Settings

    with pytest.raises(ValueError, match="SEGSIM_API_TOKEN"):
        create_app(Settings(host="0.0.0.0", data=tmp_path))
    create_app(Settings(host="0.0.0.0", data=tmp_path, api_token="t"))   # with one: fine


@pytest.mark.parametrize("path", [
    "/cases/..%2F..%2Fetc%2Fpasswd", "/cases/../../etc/passwd", "/cases/%2e%2e",
    "/cases/0123456789abcdef", "/cases/0123456789ABCDEF/metrics",
    "/cases/..%2Fjobs/metrics.zarr.zip", "/sweeps/..%2Fcases", "/sweeps/0123456789abcdef",
    # data/cases/../../secret.txt is the file below
    "/cases/..%2F..%2Fsecret.txt", "/cases/..%2F..%2Fsecret.txt/metrics",
])
def test_ids_cannot_leave_the_data_directory(make_client, tmp_path, path):
    client = make_client()
    secret = "segsim-test-secret-5e1f"
    (tmp_path / "secret.txt").write_text(secret)
    r = client.get(path)
    assert r.status_code in (404, 422), (path, r.status_code)
    assert set(r.json()) == {"detail"}, r.text       # an error, not a file's content
    assert secret not in r.text and "root:" not in r.text


def test_figure_names_cannot_leave_the_case(make_client, tmp_path):
    client = make_client()
    cid = client.post("/cases", json=tiny_case()).json()["id"]
    wait_for(lambda: _state(client, cid) in ("finished", "failed"), 240, "the case")
    for name in ("..%2Fcase", "..%2F..%2Fcase", "%2e%2e%2frun"):
        assert client.get(f"/cases/{cid}/figures/{name}.png").status_code == 404


def test_health_and_openapi(make_client):
    client = make_client()
    h = client.get("/health").json()
    assert h["scheduler_reachable"] is True and h["workers"] == 1 and h["mpi_slots"] == 2
    assert h["free_disk_bytes"] > 0 and h["status"] == "ok"
    spec = client.get("/openapi.json").json()
    example = spec["paths"]["/cases"]["post"]["requestBody"]["content"][
        "application/json"]["examples"]["reference"]["value"]
    assert example["case"]["name"] == "oscillating_pipe"
    assert "CaseSpec" in spec["components"]["schemas"]
    page = client.get("/")
    assert page.status_code == 200 and "<h1>segsim</h1>" in page.text


def test_health_answers_from_memory_without_a_scheduler_round_trip(make_client):
    """/health must not wait on the Dask client's loop (a burst of submissions keeps it
    busy): with the scheduler call made to fail, /health still answers from the view the
    service's watcher keeps, and the job counts come from the store's memory."""
    client = make_client()
    service = client.app.state.service

    def no_round_trip(*args, **kwargs):
        raise AssertionError("/health called the scheduler")

    service.client.scheduler_info = no_round_trip
    service._stopped.set()                      # and the watcher no longer refreshes
    cid = client.post("/cases", json=tiny_case(run={"seed": 7})).json()["id"]
    h = client.get("/health")
    assert h.status_code == 200, h.text
    assert h.json()["status"] == "ok" and h.json()["workers"] == 1
    assert sum(h.json()["jobs"].values()) == 1
    client.delete(f"/cases/{cid}")
    end = wait_for(lambda: _state(client, cid) in ("cancelled", "finished")
                   and _state(client, cid), 120, "the cancel")
    assert client.get("/health").json()["jobs"] == {end: 1}


def test_a_sweep_over_http(make_client, tmp_path):
    client = make_client()
    body = {"sweep": {"name": "u0", "base": "base"}, "base_case": tiny_case(),
            "axis": [{"field": "drive.u0", "values": [0.1, 0.3]}]}
    body["sweep"].pop("base")
    r = client.post("/sweeps", json=body)
    assert r.status_code == 202, r.text
    sid = r.json()["id"]
    assert client.post("/sweeps", json=body).json()["id"] == sid
    wait_for(lambda: client.get(f"/sweeps/{sid}").json()["state"] in ("finished", "failed"),
             300, "the sweep")
    view = client.get(f"/sweeps/{sid}").json()
    assert view["state"] == "finished", view
    assert [c["state"] for c in view["cases"]] == ["finished", "finished"]
    assert [c["values"]["u0"] for c in view["cases"]] == [0.1, 0.3]
    m = client.get(f"/sweeps/{sid}/metrics", params={"variables": ["segregation_index"]})
    index = m.json()["variables"]["segregation_index"]["data"]
    assert index == [c["segregation_index"] for c in view["cases"]]
    # each case is a case of the service too, with the same final index
    for c in view["cases"]:
        cm = client.get(f"/cases/{c['case_id']}/metrics",
                        params={"variables": ["segregation_index"]}).json()
        assert cm["variables"]["segregation_index"]["data"][-1] == c["segregation_index"]
    bad = client.post("/sweeps", json={**body, "axis": [{"field": "drive.uo",
                                                         "values": [0.1]}]})
    assert bad.status_code == 422 and "drive.uo" in bad.text
    assert json.loads(bad.text)["detail"]


def test_a_restarted_service_keeps_its_cases_and_resumes_the_interrupted(tmp_path):
    """The service on its own local cluster: stopped while a case runs (its cluster goes,
    so the case's run stops too), started again over the same data directory: the
    finished case is there with its metrics, the running one is interrupted, and one call
    resumes it from its checkpoint."""
    from fastapi.testclient import TestClient

    from service.app import create_app
    from service.settings import Settings

    settings = Settings(data=tmp_path / "data")        # no scheduler: its own cluster
    with TestClient(create_app(settings)) as client:
        done = client.post("/cases", json=tiny_case()).json()["id"]
        wait_for(lambda: _state(client, done) == "finished", 240, "the first case")
        long = client.post("/cases", json=tiny_case(run={
            "periods": 1.5, "checkpoint_interval": 0.018})).json()["id"]
        out = tmp_path / "data" / "cases" / long / "out"
        wait_for(lambda: (out / "checkpoint.h5").is_file(), 240, "a checkpoint")
        before = client.get(f"/cases/{done}/metrics").json()
    wait_for(lambda: not _processes_of(out.parent), 60, "the run to stop with the service")
    with TestClient(create_app(settings)) as client:
        assert _state(client, done) == "finished"
        assert client.get(f"/cases/{done}/metrics").json() == before
        view = client.get(f"/cases/{long}").json()
        assert view["state"] == "interrupted" and "resume" in view["reason"]
        assert client.post(f"/cases/{long}/resume").status_code == 202
        wait_for(lambda: _state(client, long) in ("finished", "failed"), 300, "the resume")
        assert _state(client, long) == "finished"
        summary = json.loads((out / "summary.json").read_text())
        assert summary["resumed_from"] is not None
        assert client.post(f"/cases/{long}/resume").status_code == 409


def test_a_case_no_worker_can_hold_is_422_naming_run_ranks(tmp_path):
    """A case runs on the ranks segsim run takes (2 capped at the cores here); when the
    cluster's largest worker has fewer MPI slots, it is refused naming run.ranks rather
    than queued for ever. (The service's view of the cluster is set by hand: no cluster.)"""
    from service.jobs import Rejected, Service
    from service.settings import Settings

    service = Service(Settings(data=tmp_path / "data"))
    service._cluster_view = {**service._cluster_view, "workers": 1, "most_slots": 1.0}
    if default_ranks() > 1:
        with pytest.raises(Rejected) as err:
            service.submit_case(tiny_case())
        assert err.value.status == 422 and err.value.problems[0][0] == "run.ranks"
        assert "no worker of the cluster has more than 1 MPI_SLOTS" in str(err.value)
    assert service._case(tiny_case(run={"ranks": 1}), "request").ranks == 1
    service._cluster_view = {**service._cluster_view, "most_slots": 4.0}
    assert service._case(tiny_case(), "request").ranks == default_ranks()
    assert not (tmp_path / "data" / "cases").exists()          # nothing was queued
