"""A Python client of the segsim service (``segsim serve``), on httpx.

::

    from service.client import Client

    with Client("http://127.0.0.1:8000") as api:           # token: SEGSIM_API_TOKEN
        case = api.submit_case("case.toml")                # or a dict, or base= and set=
        case = api.wait(case["id"])                        # a progress bar of t/T
        ds = api.metrics(case["id"])                       # xarray.Dataset: the store's numbers
        sweep = api.wait_sweep(api.submit_sweep("sweep.toml")["id"])
        table = api.sweep_table(sweep["id"])               # pandas.DataFrame, a row a case

Every call answers the service's JSON (the models of :mod:`service.models`) as dicts, or
raises :class:`ServiceError` with the status and the service's message (a 422's, field
by field). ``segsim submit``, ``segsim status`` and ``segsim fetch`` (service/cli.py)
are this client on the command line.
"""

from __future__ import annotations

import io
import os
import time
import tomllib
import zipfile
from pathlib import Path
from typing import Any

import httpx

#: Where the client looks when given no URL.
DEFAULT_SERVER = "http://127.0.0.1:8000"
#: Job states that do not change any more on their own.
ENDED = ("finished", "failed", "cancelled", "interrupted")


class ServiceError(Exception):
    """The service refused a call: ``status`` (400 ... 429, or 5xx) and its ``detail``
    (a sentence, or a 422's list of {loc, msg, type})."""

    def __init__(self, status: int, detail: Any, method: str, path: str):
        self.status, self.detail = status, detail
        super().__init__(f"{method} {path}: {status}: " + "; ".join(self.messages()))

    def messages(self) -> list[str]:
        """The problems, one a line: ``species[0].diameter: must be > 0 (got -0.002)``."""
        if isinstance(self.detail, list):
            return [f"{_where(d.get('loc', []))}: {d.get('msg')}" for d in self.detail]
        return [str(self.detail)]


def _where(loc: list[Any]) -> str:
    parts = [str(p) for p in loc if p != "body"]
    return ".".join(parts) or "body"


def read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A TOML file (a case or a sweep file) as a dict."""
    return tomllib.loads(Path(path).read_text(encoding="utf-8"))


def sweep_body(sweep: dict[str, Any], directory: Path | None = None) -> dict[str, Any]:
    """A sweep file's contents as the body of ``POST /sweeps``: a base that is a case file
    (relative to ``directory``, the sweep file's) goes along as ``base_case``, since the
    service reads no file of its clients; a shipped case's name stays ``sweep.base``."""
    body = {k: dict(v) if isinstance(v, dict) else v for k, v in sweep.items()}
    base = body.get("sweep", {}).get("base")
    if isinstance(base, str) and directory is not None:
        path = Path(base) if Path(base).is_absolute() else directory / base
        if path.is_file():
            body["base_case"] = read_toml(path)
            del body["sweep"]["base"]
    return body


def dataset(metrics: dict[str, Any]):
    """The metrics JSON of ``/cases/{id}/metrics`` or ``/sweeps/{id}/metrics`` as an
    :class:`xarray.Dataset`: each array cast back to the store's dtype (null as NaN), so
    that its numbers are the store's, bit for bit."""
    import numpy as np
    import xarray as xr

    def array(a: dict[str, Any]):
        dtype = np.dtype(a["dtype"]) if a.get("dtype") else None
        data = a["data"]
        if dtype is not None and dtype.kind in "fc":
            return np.array(data, dtype=float).astype(dtype)   # None -> NaN
        return np.array(data, dtype=dtype)

    def attrs(a: dict[str, Any]) -> dict[str, Any]:
        return {k: a[k] for k in ("units", "long_name") if a.get(k) is not None}

    coords = {n: (c["dims"], array(c), attrs(c)) for n, c in metrics["coords"].items()}
    data_vars = {n: (v["dims"], array(v), attrs(v)) for n, v in metrics["variables"].items()}
    return xr.Dataset(data_vars, coords=coords, attrs=metrics.get("attrs", {}))


class Client:
    """The service at ``url`` (default ``$SEGSIM_SERVER``, else 127.0.0.1:8000), with the
    bearer ``token`` (default ``$SEGSIM_API_TOKEN``) on every call; ``timeout`` (s) of
    one request."""

    def __init__(self, url: str | None = None, token: str | None = None,
                 timeout: float = 60.0):
        self.url = (url or os.environ.get("SEGSIM_SERVER") or DEFAULT_SERVER).rstrip("/")
        token = token if token is not None else os.environ.get("SEGSIM_API_TOKEN")
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.http = httpx.Client(base_url=self.url, headers=headers, timeout=timeout)

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.http.close()

    def request(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        """One call; raises :class:`ServiceError` for an error status (httpx's own
        errors, a refused connection say, pass through)."""
        r = self.http.request(method, path, **kwargs)
        if r.status_code >= 400:
            try:
                detail = r.json().get("detail", r.text)
            except ValueError:
                detail = r.text
            raise ServiceError(r.status_code, detail, method, path)
        return r

    def health(self) -> dict[str, Any]:
        return self.request("GET", "/health").json()

    # -- cases ----------------------------------------------------------------------------
    def submit_case(self, case: str | os.PathLike[str] | dict[str, Any] | None = None, *,
                    base: str | dict[str, Any] | None = None,
                    set: dict[str, Any] | None = None) -> dict[str, Any]:
        """Submit a case: ``case`` a case file (TOML) or a case as a dict; or ``base``, a
        shipped case's name (or a case), with the fields ``set`` on it by dotted name
        (``{"drive.u0": 0.3}``, the override language of ``segsim run --set``); a
        ``case`` with ``set`` is its base. Answers the case (202: queued; the same case
        submitted before: its id again, nothing new runs)."""
        data = read_toml(case) if isinstance(case, str | os.PathLike) else case
        if base is None and not set:
            body = data
        else:
            body = {"base": base if base is not None else data, "set": set or {}}
        if body is None:
            raise ValueError("give a case (a file or a dict), or a base")
        return self.request("POST", "/cases", json=body).json()

    def case(self, case_id: str) -> dict[str, Any]:
        return self.request("GET", f"/cases/{case_id}").json()

    def cases(self, state: str | list[str] | None = None, *, newest_first: bool = False,
              page: int = 500) -> list[dict[str, Any]]:
        """Every case (in these states), a page of ``page`` at a time."""
        out: list[dict[str, Any]] = []
        params: dict[str, Any] = {"limit": page, "order": "newest" if newest_first
                                  else "oldest"}
        if state is not None:
            params["state"] = [state] if isinstance(state, str) else list(state)
        while True:
            r = self.request("GET", "/cases", params={**params, "offset": len(out)})
            out += r.json()
            if len(out) >= int(r.headers.get("x-total-count", 0)) or not r.json():
                return out

    def cancel(self, case_id: str) -> dict[str, Any]:
        return self.request("DELETE", f"/cases/{case_id}").json()

    def resume(self, case_id: str) -> dict[str, Any]:
        return self.request("POST", f"/cases/{case_id}/resume").json()

    def wait(self, case_id: str, timeout: float | None = None, poll: float = 1.0,
             progress: bool = True) -> dict[str, Any]:
        """Wait until the case has ended (finished, failed, cancelled or interrupted) and
        answer it; ``progress``: a bar of t/T on stderr meanwhile. Raises TimeoutError
        after ``timeout`` s."""
        return self._wait(f"/cases/{case_id}", timeout, poll, progress)

    def metrics(self, case_id: str, variables: list[str] | None = None,
                t_min: float | None = None, t_max: float | None = None):
        """The case's metrics as an :class:`xarray.Dataset` (:func:`dataset`); times in
        [``t_min``, ``t_max``] (s)."""
        params = {k: v for k, v in (("variables", variables), ("t_min", t_min),
                                    ("t_max", t_max)) if v is not None}
        return dataset(self.request("GET", f"/cases/{case_id}/metrics",
                                    params=params).json())

    def download_metrics(self, case_id: str, out: str | os.PathLike[str]) -> Path:
        """The case's ``metrics.zarr``, unzipped into ``out``: its path."""
        r = self.request("GET", f"/cases/{case_id}/metrics.zarr.zip")
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(io.BytesIO(r.content)) as z:
            for name in z.namelist():   # the archive is the service's, but check anyway
                if name.startswith("/") or ".." in Path(name).parts:
                    raise ServiceError(502, f"unsafe name in the archive: {name}", "GET",
                                       f"/cases/{case_id}/metrics.zarr.zip")
            z.extractall(out)
        return out / "metrics.zarr"

    def figure(self, case_id: str, name: str) -> bytes:
        """A figure of the case (PNG bytes)."""
        return self.request("GET", f"/cases/{case_id}/figures/{name}.png").content

    # -- sweeps ---------------------------------------------------------------------------
    def submit_sweep(self, sweep: str | os.PathLike[str] | dict[str, Any]) -> dict[str, Any]:
        """Submit a sweep: a sweep file (its base a shipped case, or a case file that goes
        along inline, :func:`sweep_body`) or its contents as a dict."""
        if isinstance(sweep, str | os.PathLike):
            body = sweep_body(read_toml(sweep), Path(sweep).parent)
        else:
            body = sweep
        return self.request("POST", "/sweeps", json=body).json()

    def sweep(self, sweep_id: str) -> dict[str, Any]:
        return self.request("GET", f"/sweeps/{sweep_id}").json()

    def cancel_sweep(self, sweep_id: str) -> dict[str, Any]:
        return self.request("DELETE", f"/sweeps/{sweep_id}").json()

    def wait_sweep(self, sweep_id: str, timeout: float | None = None, poll: float = 2.0,
                   progress: bool = True) -> dict[str, Any]:
        """Wait until the sweep has ended; ``progress``: a bar of its cases."""
        return self._wait(f"/sweeps/{sweep_id}", timeout, poll, progress)

    def sweep_table(self, sweep_id: str):
        """The sweep's cases as a :class:`pandas.DataFrame`, one row a case: its axis
        values, ``case_id``, ``state`` and final ``segregation_index``."""
        import pandas as pd

        rows = [{**c["values"], "case_id": c["case_id"], "state": c["state"],
                 "segregation_index": c["segregation_index"]}
                for c in self.sweep(sweep_id)["cases"]]
        return pd.DataFrame(rows)

    def sweep_metrics(self, sweep_id: str, variables: list[str] | None = None):
        """The consolidated ``sweep.zarr`` as an :class:`xarray.Dataset`."""
        params = {"variables": variables} if variables else {}
        return dataset(self.request("GET", f"/sweeps/{sweep_id}/metrics",
                                    params=params).json())

    # -- waiting --------------------------------------------------------------------------
    def _wait(self, path: str, timeout: float | None, poll: float, progress: bool
              ) -> dict[str, Any]:
        from tqdm import tqdm

        deadline = None if timeout is None else time.monotonic() + timeout
        sweep = path.startswith("/sweeps/")
        with tqdm(total=1.0, disable=not progress, unit="case" if sweep else "run",
                  bar_format="{desc} {percentage:3.0f}%|{bar}| {postfix}") as bar:
            while True:
                view = self.request("GET", path).json()
                bar.set_description_str(f"{view['id'][:8]} {view['state']}")
                done, note = _progress(view)
                bar.n = done
                bar.set_postfix_str(note, refresh=True)
                if view["state"] in ENDED:
                    return view
                if deadline is not None and time.monotonic() > deadline:
                    raise TimeoutError(f"{path} is still {view['state']} after {timeout:g} s")
                time.sleep(poll)


def _progress(view: dict[str, Any]) -> tuple[float, str]:
    """(the share done, a note) of a case or sweep view."""
    if view["kind"] == "sweep":
        cases = view.get("cases") or []
        ended = sum(c["state"] not in ("pending", "running") for c in cases)
        return (ended / len(cases) if cases else 0.0), f"{ended}/{len(cases)} cases"
    if view["state"] == "finished":
        return 1.0, "finished"
    p = view.get("progress") or {}
    t, target = p.get("t_over_T"), p.get("target_t_over_T")
    if t is None or not target:
        return 0.0, view["state"]
    eta = f", ETA {p['eta_s']:.0f} s" if p.get("eta_s") is not None else ""
    speed = f", {p['steps_per_s']:.0f} steps/s" if p.get("steps_per_s") else ""
    return min(1.0, t / target), f"t/T {t:.2f}/{target:.2f}{speed}{eta}"
