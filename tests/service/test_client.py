"""The Python client (service/client.py) and its ``segsim submit``, ``status`` and
``fetch`` verbs against a real ``segsim serve`` (a uvicorn process, real ``dask scheduler``
and ``dask worker`` processes: the shared ``server`` of tests/service/conftest.py): a
tiny case submitted, waited for, its metrics an xarray.Dataset whose numbers are the
store's bit for bit; the CLI's exit codes; and the client example of docs/service.md,
run as a user would."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from service.client import Client, ServiceError
from solver.cases.schema import dump_toml
from solver.io.metrics import read_metrics
from tests.cases.tiny_case import tiny_case

pytestmark = pytest.mark.mpi

DOCS = Path(__file__).resolve().parents[2] / "docs" / "service.md"


def _segsim(*args: str, url: str, cwd: Path, timeout: float = 600
            ) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "solver.cli", *args, "--server", url],
                          capture_output=True, text=True, cwd=cwd, timeout=timeout)


def _same_bits(got: np.ndarray, want: np.ndarray, name: str) -> None:
    """The same dtype and values; floats bit for bit (NaN where NaN)."""
    assert got.dtype == want.dtype, name
    if got.dtype.kind != "f":
        np.testing.assert_array_equal(got, want, err_msg=name)
        return
    nan = np.isnan(want)
    assert np.array_equal(np.isnan(got), nan), name
    assert np.array_equal(got[~nan].view(np.uint64), want[~nan].view(np.uint64)), name


def _assert_is_the_store(ds, store: dict) -> None:
    """Every coordinate and variable of the store (read_metrics) in the Dataset ``ds``."""
    names = [n for n in store if n != "attrs"]
    assert set(names) <= set(ds.variables), set(names) - set(ds.variables)
    for name in names:
        _same_bits(ds[name].values, np.asarray(store[name]), name)
    assert ds.attrs["case"] == store["attrs"]["case"]


def _assert_same_store(copy: dict, store: dict) -> None:
    assert copy.keys() == store.keys() and copy["attrs"] == store["attrs"]
    for name in store:
        if name != "attrs":
            _same_bits(np.asarray(copy[name]), np.asarray(store[name]), name)


def test_the_client_submits_waits_and_reads_the_stores_numbers(server, tmp_path, capsys):
    url, data, _ = server
    with Client(url) as api:
        view = api.submit_case(tiny_case(run={"seed": 31}))
        assert view["state"] in ("queued", "running") and view["kind"] == "case"
        cid = view["id"]
        done = api.wait(cid, timeout=300, poll=0.5)
        assert done["state"] == "finished", done
        store = read_metrics(data / "cases" / cid / "out" / "metrics.zarr")
        ds = api.metrics(cid)
        _assert_is_the_store(ds, store)
        assert ds["mean_height"].dims == ("time", "species")
        assert list(ds["species"].values) == ["S", "L"]
        part = api.metrics(cid, variables=["segregation_index"], t_max=float(store["time"][2]))
        assert list(part.data_vars) == ["segregation_index"]
        assert np.array_equal(part["segregation_index"].values, store["segregation_index"][:3])
        # the zipped store, unzipped, is the store too
        copy = api.download_metrics(cid, tmp_path / "copy")
        _assert_same_store(read_metrics(copy), store)
        # the same case again: its id, 200, nothing new
        assert api.submit_case(tiny_case(run={"seed": 31}))["id"] == cid
        assert cid in {c["id"] for c in api.cases(state="finished")}
        with pytest.raises(ServiceError) as bad:
            api.submit_case(tiny_case(species=[{"name": "S", "diameter": -0.002,
                                                "density": 1996.4, "count": 60}]))
        assert bad.value.status == 422
        assert bad.value.messages() == ["species[0].diameter: must be > 0 (got -0.002)"]
        with pytest.raises(ServiceError) as missing:
            api.case("0123456789abcdef")
        assert missing.value.status == 404
    assert f"{cid[:8]} finished" in capsys.readouterr().err    # the progress bar's end


def test_the_cli_verbs(server, tmp_path):
    url, data, _ = server
    case = tmp_path / "case.toml"
    case.write_text(dump_toml(tiny_case(run={"seed": 32})))
    sub = _segsim("submit", str(case), "--wait", "--timeout", "300", url=url, cwd=tmp_path)
    assert sub.returncode == 0, sub.stderr
    cid = sub.stdout.strip()
    assert re.fullmatch(r"[0-9a-f]{16}", cid), sub.stdout
    assert f"case {cid} tiny_flow: finished" in sub.stderr

    st = _segsim("status", cid, url=url, cwd=tmp_path)
    assert st.returncode == 0 and f"case {cid} tiny_flow: finished" in st.stdout, st.stderr
    js = _segsim("status", cid, "--json", url=url, cwd=tmp_path)
    assert '"state": "finished"' in js.stdout

    out = tmp_path / "fetched"
    got = _segsim("fetch", cid, "--out", str(out), url=url, cwd=tmp_path)
    assert got.returncode == 0, got.stderr
    store = read_metrics(data / "cases" / cid / "out" / "metrics.zarr")
    _assert_same_store(read_metrics(out / "metrics.zarr"), store)
    assert (out / "case.json").is_file()

    # the same file with a field set is another case; --set as segsim run's
    other = _segsim("submit", str(case), "--set", "species[0].diameter=-0.002", url=url,
                    cwd=tmp_path)
    assert other.returncode == 2
    assert other.stderr.strip() == \
        "segsim submit: species[0].diameter: must be > 0 (got -0.002)"
    assert _segsim("status", "0123456789abcdef", url=url, cwd=tmp_path).returncode == 2
    assert _segsim("fetch", "0123456789abcdef", "--out", str(tmp_path / "x"), url=url,
                   cwd=tmp_path).returncode == 2
    gone = _segsim("status", cid, url="http://127.0.0.1:9", cwd=tmp_path)
    assert gone.returncode == 3 and "cannot reach the service" in gone.stderr


def test_the_client_example_of_the_docs(server, tmp_path):
    """The ```python block of docs/service.md's client section, run as a script against
    the server: the case and the sweep finish, and what it prints is what the service
    has."""
    url, data, _ = server
    text = DOCS.read_text(encoding="utf-8")
    section = text[text.index("## The Python client"):]
    script = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    (tmp_path / "example.py").write_text(script, encoding="utf-8")
    root = Path(__file__).resolve().parents[2]
    proc = subprocess.run([sys.executable, "example.py"], capture_output=True, text=True,
                          cwd=tmp_path, timeout=1200,
                          env={**os.environ, "SEGSIM_SERVER": url,
                               "PYTHONPATH": str(root)})
    assert proc.returncode == 0, proc.stderr[-3000:]
    m = re.search(r"case (\w+) finished: segregation index (\S+) -> (\S+) at t/T (\S+)",
                  proc.stdout)
    assert m, proc.stdout
    store = read_metrics(data / "cases" / m[1] / "out" / "metrics.zarr")
    assert m[3] == f"{store['segregation_index'][-1]:.4f}"
    assert float(m[4]) == pytest.approx(0.2, abs=0.01)
    rows = [ln.split() for ln in proc.stdout.splitlines()[1:] if ln.strip()]
    assert [r[0] for r in rows[1:]] == ["0.30", "0.51"] and all(r[2] == "finished"
                                                             for r in rows[1:]), proc.stdout
    assert m[1] in {r[1] for r in rows[1:]}   # u0 = 0.51: the single case, shared
