"""``/shipped``: the cases shipped with segsim, as JSON: what a ``base`` may name, and the
values a case built on one starts from (the page's new-case form shows them)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException

from service.deps import ReadAuthorized, errors
from service.examples import shipped_case
from service.jobs import shipped
from service.models import ShippedCase

router = APIRouter(prefix="/shipped", tags=["shipped"], dependencies=[ReadAuthorized])


@router.get("", response_model=list[ShippedCase], responses=errors(401),
            summary="The shipped cases: the names a base may give, with their fields")
def list_shipped() -> list[dict[str, Any]]:
    return [shipped_case(name) for name in shipped()]


@router.get("/{name}", response_model=ShippedCase, responses=errors(401, 404),
            summary="A shipped case's fields as JSON (what its case file sets)")
def get_shipped(name: str) -> dict[str, Any]:
    """The case file's fields as its TOML gives them (a field it leaves out takes the
    schema's default, ``/openapi.json``'s ``CaseSpec``): the body ``POST /cases`` takes,
    and the values ``{"base": name, "set": {...}}`` changes."""
    if name not in shipped():
        raise HTTPException(404, f"no shipped case {name!r}; shipped: {', '.join(shipped())}")
    return shipped_case(name)
