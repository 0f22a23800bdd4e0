"""``/``: a page listing the cases and sweeps with their state and figures."""

from __future__ import annotations

from importlib import resources

from fastapi import APIRouter
from fastapi.responses import HTMLResponse

router = APIRouter(tags=["page"])


@router.get("/", response_class=HTMLResponse, include_in_schema=False)
def index() -> HTMLResponse:
    return HTMLResponse(resources.files("service").joinpath("static/index.html").read_text(
        encoding="utf-8"))
