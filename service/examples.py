"""Example request bodies for the OpenAPI page: the shipped reference case."""

from __future__ import annotations

from functools import cache
from typing import Any


@cache
def reference_case() -> dict[str, Any]:
    """``solver/cases/oscillating_pipe.toml`` as the JSON body of ``POST /cases``."""
    from solver.cases.run import resolve_case_path
    from solver.cases.schema import read_case_data

    return read_case_data(resolve_case_path("oscillating_pipe"))


def reference_sweep() -> dict[str, Any]:
    """A sweep of the reference case over the period and the particle density."""
    return {"sweep": {"name": "period-density", "base": "oscillating_pipe"},
            "axis": [{"field": "drive.period", "values": [0.18, 0.36]},
                     {"field": "species[*].density", "values": [1996.4, 2650.0]}]}
