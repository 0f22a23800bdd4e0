"""``/``: the page (cases and sweeps, the new-case and new-sweep forms, each case's and
sweep's view, drawn in the browser from the API's JSON), and its scripts under
``/static/``. They hold no data, so they are open to all, as the OpenAPI document is."""

from __future__ import annotations

import re
from importlib import resources

from fastapi import APIRouter, HTTPException
from fastapi.responses import HTMLResponse, Response

router = APIRouter(tags=["page"])
#: The page's files: a name of letters, digits and _ (no path), of a type it serves.
STATIC = re.compile(r"^[a-z0-9_]{1,64}\.(js|css)$")
MEDIA = {"js": "text/javascript", "css": "text/css"}


def _static(name: str) -> str:
    return resources.files("service").joinpath(f"static/{name}").read_text(encoding="utf-8")


@router.get("/", response_class=HTMLResponse, include_in_schema=False)
def index() -> HTMLResponse:
    return HTMLResponse(_static("index.html"))


@router.get("/static/{name}", include_in_schema=False)
def static(name: str) -> Response:
    m = STATIC.fullmatch(name)
    if not m:
        raise HTTPException(404, f"no page file {name!r}")
    try:
        text = _static(name)
    except (FileNotFoundError, IsADirectoryError):
        raise HTTPException(404, f"no page file {name!r}") from None
    return Response(text, media_type=MEDIA[m[1]], headers={"Cache-Control": "no-cache"})
