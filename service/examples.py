"""The shipped cases as JSON: the example bodies of the OpenAPI page (the reference case),
and ``GET /shipped/{name}``'s answers."""

from __future__ import annotations

import copy
from functools import cache
from typing import Any


@cache
def _case_data(name: str) -> dict[str, Any]:
    from solver.cases.run import resolve_case_path
    from solver.cases.schema import read_case_data

    return read_case_data(resolve_case_path(name))


def reference_case() -> dict[str, Any]:
    """``solver/cases/oscillating_pipe.toml`` as the JSON body of ``POST /cases``."""
    return copy.deepcopy(_case_data("oscillating_pipe"))


def shipped_case(name: str) -> dict[str, Any]:
    """The shipped case ``name`` (one of :func:`service.jobs.shipped`) as
    :class:`~service.models.ShippedCase`: its fields as its case file sets them."""
    data = copy.deepcopy(_case_data(name))
    return {"name": name, "description": data.get("case", {}).get("description", ""),
            "case": data, "links": {"self": f"/shipped/{name}"}}


def reference_sweep() -> dict[str, Any]:
    """A sweep of the reference case over the period and the particle density."""
    return {"sweep": {"name": "period-density", "base": "oscillating_pipe"},
            "axis": [{"field": "drive.period", "values": [0.18, 0.36]},
                     {"field": "species[*].density", "values": [1996.4, 2650.0]}]}
