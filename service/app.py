"""The FastAPI application: ``create_app(settings)``; ``segsim serve`` runs it in uvicorn."""

from __future__ import annotations

import asyncio
from contextlib import asynccontextmanager

from fastapi import FastAPI

import solver
from service.jobs import Service
from service.routes import cases, health, pages, sweeps
from service.settings import Settings

DESCRIPTION = """
Submit segsim cases and parameter sweeps, follow them, and fetch their segregation metrics
(stored in zarr). A case body is the case file's fields as JSON, validated by the same
schema (docs/cli.md); a sweep body is the sweep file's (docs/sweeps.md). Cases are named by
the content address of what they compute, so the same case is run once.
"""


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
    for r in (cases.router, sweeps.router, health.router, pages.router):
        app.include_router(r)

    original = app.openapi

    def openapi() -> dict:
        if app.openapi_schema is None:
            from solver.cases.schema import CaseSpec

            schema = original()
            defs = CaseSpec.model_json_schema(ref_template="#/components/schemas/{model}")
            components = schema.setdefault("components", {}).setdefault("schemas", {})
            components.update(defs.pop("$defs", {}))
            components["CaseSpec"] = defs
        return app.openapi_schema

    app.openapi = openapi
    return app
