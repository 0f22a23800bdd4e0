"""The FastAPI application: ``create_app(settings)``; ``segsim serve`` runs it in uvicorn."""

from __future__ import annotations

import asyncio
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

import solver
from service.jobs import Service, shipped
from service.models import case_components, sweep_components
from service.routes import cases, health, pages, sweeps
from service.routes import shipped as shipped_routes
from service.settings import Settings

DESCRIPTION = """
Submit segsim cases and parameter sweeps, follow them, and fetch their segregation metrics
(stored in zarr). A case body is the case file's fields as JSON, validated by the same
schema (docs/cli.md), or a shipped case and fields set on it (`{"base": "oscillating_pipe",
"set": {"drive.u0": 0.3}}`); a sweep body is the sweep file's (docs/sweeps.md). Cases are
named by the content address of what they compute, so the same case is run once.
"""
#: Operations of these tags are open to all (a probe of /health has no token).
PUBLIC_TAGS = {"health"}


#: The methods a route may have (what an Allow header can name).
METHODS = ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE")


def allowed_methods(app: FastAPI, scope: dict[str, Any]) -> list[str]:
    """The methods of every route whose path matches ``scope``'s: a path served by more
    than one route (``GET`` and ``POST /cases``) allows the methods of all of them, where
    Starlette's own 405 names only those of the first. Asked of the router as a request
    of each method would be, so that included routers are searched too."""
    return [m for m in METHODS
            if any(route.matches({**scope, "method": m})[0] == Match.FULL
                   for route in app.router.routes)]


def create_app(settings: Settings | None = None) -> FastAPI:
    """The app over ``settings`` (default: from the environment). The Dask client is made
    at startup (a local cluster unless ``settings.scheduler`` names one)."""
    settings = settings or Settings()
    settings.check_binding()
    service = Service(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        # a synchronous Client, made off the event loop so that it runs its own
        await asyncio.to_thread(service.start)
        try:
            yield
        finally:
            await asyncio.to_thread(service.stop)

    app = FastAPI(title="segsim", version=solver.__version__, description=DESCRIPTION,
                  lifespan=lifespan)
    app.state.service = service
    for r in (cases.router, sweeps.router, shipped_routes.router, health.router,
              pages.router):
        app.include_router(r)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        if exc.status_code == 405:
            return JSONResponse({"detail": "Method Not Allowed"}, status_code=405,
                                headers={"Allow": ", ".join(
                                    allowed_methods(app, request.scope))})
        return await http_exception_handler(request, exc)

    original = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = original()
            components = schema.setdefault("components", {}).setdefault("schemas", {})
            names = shipped()
            components.update(case_components(
                names, max_particles=settings.max_particles,
                max_grid_cells=settings.max_grid_cells,
                max_simulated_s=settings.max_simulated_s, max_ranks=settings.max_ranks))
            components.update(sweep_components(names, settings.max_ranks))
            if settings.api_token:
                _declare_security(schema, settings.reads_need_token)
        return app.openapi_schema

    app.openapi = openapi
    return app


def _declare_security(schema: dict[str, Any], reads: bool) -> None:
    """The bearer token in the OpenAPI document: on every mutating operation, and on the
    reads too when they need it (``Settings.reads_need_token``)."""
    schema["components"].setdefault("securitySchemes", {})["bearer"] = {
        "type": "http", "scheme": "bearer",
        "description": "the service's SEGSIM_API_TOKEN, as 'Authorization: Bearer <token>'"}
    for operations in schema["paths"].values():
        for method, op in operations.items():
            if PUBLIC_TAGS & set(op.get("tags", [])) or (method == "get" and not reads):
                continue
            op["security"] = [{"bearer": []}]
