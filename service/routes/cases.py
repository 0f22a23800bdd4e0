"""``/cases``: submit a case, follow it, cancel or resume it, fetch its metrics and figures."""

from __future__ import annotations

import re
import shutil
import tempfile
from pathlib import Path
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Body, HTTPException, Query, Request, Response
from fastapi.responses import FileResponse
from starlette.background import BackgroundTask

from service.deps import Authorized, ReadAuthorized, ServiceDep, answer, errors
from service.examples import reference_case
from service.models import CaseView, MetricsJSON, State

router = APIRouter(prefix="/cases", tags=["cases"], dependencies=[ReadAuthorized])
FIGURE = re.compile(r"^[A-Za-z0-9_]{1,64}$")
#: The body of ``POST /cases``: a whole case, or a base and fields set on it.
CASE_BODY = {"anyOf": [{"$ref": "#/components/schemas/CaseSpec"},
                       {"$ref": "#/components/schemas/CaseFromBase"}]}
#: Pagination of a listing (``GET /cases``, ``GET /sweeps``).
PAGE_HEADERS = {
    "X-Total-Count": {"description": "how many jobs match, over all pages",
                      "required": True, "schema": {"type": "integer", "minimum": 0}},
    "Link": {"description": "the next page, as <url>; rel=\"next\" (absent on the last)",
             "schema": {"type": "string"}}}
PNG = {"content": {"image/png": {"schema": {"type": "string", "format": "binary"}}}}

Limit = Annotated[int, Query(ge=1, le=1000, description="at most this many")]
Offset = Annotated[int, Query(ge=0, description="skip this many first")]
Order = Annotated[Literal["oldest", "newest"], Query(description="oldest or newest first")]
States = Annotated[list[State] | None, Query(description="only jobs in these states "
                                                     "(repeat for more than one)")]


def page(request: Request, response: Response, total: int, offset: int, limit: int) -> None:
    """Set a listing's pagination headers (:data:`PAGE_HEADERS`)."""
    response.headers["X-Total-Count"] = str(total)
    if offset + limit < total:
        url = request.url.include_query_params(offset=offset + limit, limit=limit)
        response.headers["Link"] = f'<{url.path}?{url.query}>; rel="next"'


@router.post("", status_code=202, dependencies=[Authorized], response_model=CaseView,
             summary="Submit a case: the case file's fields as JSON, or a shipped case and "
                     "fields set on it",
             responses={200: {"model": CaseView, "description": "the same case was "
                              "submitted before: its id, nothing new runs"},
                        202: {"description": "queued"}, **errors(400, 401, 422, 429)},
             openapi_extra={"requestBody": {"required": True, "content": {
                 "application/json": {"schema": CASE_BODY}}}})
def submit_case(service: ServiceDep, response: Response,
                case: Annotated[dict[str, Any], Body(openapi_examples={
                    "reference": {"summary": "the reference case (docs/reference-case.md)",
                                  "value": reference_case()},
                    "base": {"summary": "a shipped case with fields set (the override "
                                        "language of segsim run --set)",
                             "value": {"base": "oscillating_pipe",
                                       "set": {"drive.u0": 0.3, "run.periods": 2.0}}}})]
                ) -> dict[str, Any]:
    """Validate the case by the case-file schema and queue it.

    The body is a whole case, or ``{"base": NAME or a case, "set": {"drive.u0": 0.3}}``.
    202 with its id and links; the same case submitted again gives the same id, 200, and
    no second run. 422 names every invalid field; 429 when the queue is full.
    """
    record, created = answer(service.submit_case, case)
    if not created:
        response.status_code = 200
    return service.case_view(record["id"])


@router.get("", response_model=list[CaseView], summary="The cases, oldest first, a page at "
            "a time", responses={200: {"headers": PAGE_HEADERS}, **errors(401, 422)})
def list_cases(service: ServiceDep, request: Request, response: Response,
               state: States = None, limit: Limit = 100, offset: Offset = 0,
               order: Order = "oldest") -> list[dict[str, Any]]:
    """The cases submitted (``state``: only those in these states), ``limit`` of them from
    ``offset``; ``X-Total-Count`` says how many match, ``Link`` where the next page is."""
    total, views = service.list_views("case", state, offset, limit, order == "newest")
    page(request, response, total, offset, limit)
    return views


@router.get("/{case_id}", response_model=CaseView, responses=errors(401, 404),
            summary="A case's state (t/T and ETA while it runs) and links")
def get_case(case_id: str, service: ServiceDep) -> dict[str, Any]:
    return answer(service.case_view, case_id)


@router.delete("/{case_id}", status_code=202, dependencies=[Authorized],
               response_model=CaseView, responses=errors(401, 404, 409),
               summary="Cancel a queued or running case (its MPI processes too)")
def cancel_case(case_id: str, service: ServiceDep) -> dict[str, Any]:
    """The case stays, cancelled, with what it had written: a cancel is not a delete."""
    answer(service.cancel_case, case_id)
    return answer(service.case_view, case_id)


@router.post("/{case_id}/resume", status_code=202, dependencies=[Authorized],
             response_model=CaseView, responses=errors(401, 404, 409, 422, 429),
             summary="Queue an interrupted, cancelled or failed case again (it continues "
                     "from its last checkpoint)")
def resume_case(case_id: str, service: ServiceDep) -> dict[str, Any]:
    answer(service.resume_case, case_id)
    return answer(service.case_view, case_id)


def _json(a: Any) -> Any:
    """numpy data as JSON: nested lists, NaN (and infinities) as null, integers as
    integers; each number unrounded (JSON's repr of a float64 reads back to the same
    bits)."""
    import numpy as np

    a = np.asarray(a)
    if a.dtype.kind not in "fc":
        return a.tolist()
    out = a.astype(object)
    out[~np.isfinite(a)] = None
    return out.tolist()


def array_json(values: Any, dims: list[str], **attrs: Any) -> dict[str, Any]:
    """One coordinate or variable as the API's :class:`~service.models.Array`."""
    import numpy as np

    values = np.asarray(values)
    return {"dims": dims, **attrs, "dtype": values.dtype.str.lstrip("<>|="),
            "data": _json(values)}


def metrics_json(store: Path, variables: list[str] | None, t_min: float | None,
                 t_max: float | None) -> dict[str, Any]:
    """The metrics store (solver.io.metrics) as JSON, times in [t_min, t_max] (s): every
    coordinate and variable it holds, the bed quantities of a store that has them."""
    import numpy as np

    from solver.io.metrics import BED_VARIABLES, COORDINATES, VARIABLES, read_metrics

    known = {**VARIABLES, **BED_VARIABLES}
    unknown = sorted(set(variables or []) - set(known))
    if unknown:
        raise HTTPException(422, [{"loc": ["query", "variables"], "type": "value_error",
                                   "msg": f"unknown variable(s) {unknown}; known: "
                                          f"{sorted(known)}"}])
    data = read_metrics(store)
    t = data["time"]
    keep = np.ones(t.shape, dtype=bool)
    if t_min is not None:
        keep &= t >= t_min
    if t_max is not None:
        keep &= t <= t_max
    out: dict[str, Any] = {"attrs": dict(data["attrs"]), "coords": {}, "variables": {}}
    for name, (dim, units, _) in COORDINATES.items():
        if name in data:
            values = np.asarray(data[name])
            out["coords"][name] = array_json(values[keep] if dim == "time" else values,
                                             [dim], units=units)
    for name in variables or [n for n in known if n in data]:
        if name not in data:   # a bed quantity an older store does not have
            raise HTTPException(422, [{"loc": ["query", "variables"], "type": "value_error",
                                       "msg": f"{name}: this store has none"}])
        dims, units, long_name = known[name]
        out["variables"][name] = array_json(data[name][keep], ["time", *dims], units=units,
                                            long_name=long_name)
    return out


@router.get("/{case_id}/metrics", response_model=MetricsJSON,
            responses=errors(401, 404, 422), summary="The case's metrics.zarr as JSON")
def get_metrics(case_id: str, service: ServiceDep,
                variables: Annotated[list[str] | None, Query(
                    description="variables to return (default: all)")] = None,
                t_min: Annotated[float | None, Query(description="from this time (s)")] = None,
                t_max: Annotated[float | None, Query(description="to this time (s)")] = None
                ) -> dict[str, Any]:
    store = answer(service.case_out, case_id).metrics
    if not store.is_dir():
        raise HTTPException(404, f"case {case_id} has no metrics yet")
    return metrics_json(store, variables, t_min, t_max)


@router.get("/{case_id}/metrics.zarr.zip", summary="The case's metrics.zarr, zipped",
            response_class=FileResponse, responses={
                200: {"content": {"application/zip": {"schema": {
                    "type": "string", "format": "binary"}}}}, **errors(401, 404)})
def get_metrics_zip(case_id: str, service: ServiceDep) -> FileResponse:
    store = answer(service.case_out, case_id).metrics
    if not store.is_dir():
        raise HTTPException(404, f"case {case_id} has no metrics yet")
    tmp = Path(tempfile.mkdtemp(prefix="segsim-zip-"))
    # the archive holds metrics.zarr/ at its root: unzip and open_zarr("metrics.zarr")
    archive = shutil.make_archive(str(tmp / "metrics.zarr"), "zip", root_dir=store.parent,
                                  base_dir="metrics.zarr")
    return FileResponse(archive, media_type="application/zip",
                        filename=f"{case_id}-metrics.zarr.zip",
                        background=BackgroundTask(shutil.rmtree, tmp, True))


@router.get("/{case_id}/figures/{name}.png", summary="A figure of the case (PNG)",
            response_class=FileResponse, responses={200: PNG, **errors(401, 404)})
def get_figure(case_id: str, name: str, service: ServiceDep) -> FileResponse:
    if not FIGURE.fullmatch(name):
        raise HTTPException(404, f"no figure {name!r}")
    path = answer(service.case_out, case_id).figures / f"{name}.png"
    if not path.is_file():
        raise HTTPException(404, f"case {case_id} has no figure {name!r}")
    return FileResponse(path, media_type="image/png")
