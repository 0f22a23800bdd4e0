"""``/sweeps``: submit a parameter sweep, follow its cases, cancel them, fetch the
consolidated store."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Body, HTTPException, Query, Request, Response
from fastapi.responses import FileResponse

from service.deps import Authorized, ReadAuthorized, ServiceDep, answer, errors
from service.examples import reference_sweep
from service.models import MetricsJSON, SweepView
from service.routes.cases import (
    FIGURE,
    PAGE_HEADERS,
    PNG,
    Limit,
    Offset,
    Order,
    States,
    array_json,
    page,
)

router = APIRouter(prefix="/sweeps", tags=["sweeps"], dependencies=[ReadAuthorized])


@router.post("", status_code=202, dependencies=[Authorized], response_model=SweepView,
             summary="Submit a sweep (the sweep file's fields as JSON)",
             responses={200: {"model": SweepView, "description": "the same sweep again: "
                              "its id, nothing new runs"},
                        202: {"description": "started"}, **errors(400, 401, 422, 429)},
             openapi_extra={"requestBody": {"required": True, "content": {
                 "application/json": {"schema": {
                     "$ref": "#/components/schemas/SweepBody"}}}}})
def submit_sweep(service: ServiceDep, response: Response,
                 sweep: Annotated[dict[str, Any], Body(openapi_examples={
                     "period-density": {"summary": "the reference case over period x "
                                                   "density (docs/sweeps.md)",
                                        "value": reference_sweep()}})]) -> dict[str, Any]:
    """Validate the sweep like a sweep file (``sweep.base`` a shipped case, or the base
    given inline as ``base_case``) and start it. 202 with its id; the same sweep again:
    200, the same id, nothing new run. 422 names the field; 429 when its cases do not fit
    in the queue."""
    record, created = answer(service.submit_sweep, sweep)
    if not created:
        response.status_code = 200
    return service.sweep_view(record["id"])


@router.get("", response_model=list[SweepView], summary="The sweeps, oldest first, a page "
            "at a time", responses={200: {"headers": PAGE_HEADERS}, **errors(401, 422)})
def list_sweeps(service: ServiceDep, request: Request, response: Response,
                state: States = None, limit: Limit = 100, offset: Offset = 0,
                order: Order = "oldest") -> list[dict[str, Any]]:
    total, views = service.list_views("sweep", state, offset, limit, order == "newest")
    page(request, response, total, offset, limit)
    return views


@router.get("/{sweep_id}", response_model=SweepView, responses=errors(401, 404),
            summary="A sweep: its state, each case's state, the table")
def get_sweep(sweep_id: str, service: ServiceDep) -> dict[str, Any]:
    return answer(service.sweep_view, sweep_id)


@router.delete("/{sweep_id}", status_code=202, dependencies=[Authorized],
               response_model=SweepView, responses=errors(401, 404, 409),
               summary="Cancel every active case of a queued or running sweep")
def cancel_sweep(sweep_id: str, service: ServiceDep) -> dict[str, Any]:
    """The running cases stop at their next check (each keeps its last checkpoint), the
    queued ones when their task starts; the sweep ends ``cancelled``, its finished cases
    kept. A case also submitted on its own (``POST /cases``) and still active is not
    cancelled. ``POST /sweeps/{id}/resume`` runs the rest again."""
    answer(service.cancel_sweep, sweep_id)
    return answer(service.sweep_view, sweep_id)


@router.post("/{sweep_id}/resume", status_code=202, dependencies=[Authorized],
             response_model=SweepView, responses=errors(401, 404, 409, 422, 429),
             summary="Run an interrupted, cancelled or failed sweep again (finished cases "
                     "are kept)")
def resume_sweep(sweep_id: str, service: ServiceDep) -> dict[str, Any]:
    answer(service.resume_sweep, sweep_id)
    return answer(service.sweep_view, sweep_id)


@router.get("/{sweep_id}/metrics", response_model=MetricsJSON,
            responses=errors(401, 404, 422), summary="The consolidated sweep.zarr as JSON")
def get_sweep_metrics(sweep_id: str, service: ServiceDep,
                      variables: Annotated[list[str] | None, Query(
                          description="variables to return (default: all)")] = None
                      ) -> dict[str, Any]:
    from solver.io.sweeps import STORE, open_sweep

    d = answer(service.sweep_dir, sweep_id)
    if not (d / STORE).is_dir():
        raise HTTPException(404, f"sweep {sweep_id} has no store yet")
    ds = open_sweep(d).load()
    names = variables or list(ds.data_vars)
    unknown = sorted(set(names) - set(ds.data_vars))
    if unknown:
        raise HTTPException(422, [{"loc": ["query", "variables"], "type": "value_error",
                                   "msg": f"unknown variable(s) {unknown}; known: "
                                          f"{sorted(ds.data_vars)}"}])
    return {"attrs": dict(ds.attrs),
            "coords": {n: array_json(c.values, list(c.dims), units=c.attrs.get("units"))
                       for n, c in ds.coords.items()},
            "variables": {n: array_json(ds[n].values, list(ds[n].dims),
                                        units=ds[n].attrs.get("units"),
                                        long_name=ds[n].attrs.get("long_name"))
                          for n in names}}


@router.get("/{sweep_id}/figures/{name}.png", summary="A figure of the sweep (PNG)",
            response_class=FileResponse, responses={200: PNG, **errors(401, 404)})
def get_sweep_figure(sweep_id: str, name: str, service: ServiceDep) -> FileResponse:
    if not FIGURE.fullmatch(name):
        raise HTTPException(404, f"no figure {name!r}")
    path = answer(service.sweep_dir, sweep_id) / "figures" / f"{name}.png"
    if not path.is_file():
        raise HTTPException(404, f"sweep {sweep_id} has no figure {name!r}")
    return FileResponse(path, media_type="image/png")
