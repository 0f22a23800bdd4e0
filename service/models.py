"""The HTTP API's request and response bodies as pydantic models: what the OpenAPI document
(``/openapi.json``) says each route takes and answers.

The case body itself is the case schema's (:class:`solver.cases.schema.CaseSpec`), which
the routes validate through :func:`solver.cases.schema.parse_case` so that a 422 names each
field by its dotted path; here it is only published, with this service's limits
(:func:`case_components`) added to the bounds the schema already carries.
"""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

#: A job's state (service.jobs module docstring): ``settling`` is a queued or running case
#: whose bed is being settled.
State = Literal["queued", "settling", "running", "finished", "failed", "cancelled",
                "interrupted"]
#: A case's state in a sweep's table: ``pending`` until its task ends (``settling`` while
#: its bed is being settled, ``running`` while its run holds the case's lock).
SweepCaseState = Literal["pending", "settling", "running", "finished", "failed",
                         "cancelled", "interrupted"]
#: Job ids: 16 hex digits, the content address of what the job computes.
JOB_ID = r"^[0-9a-f]{16}$"
#: A dotted case field, as ``--set`` and sweep files name it: ``drive.u0``,
#: ``species[1].count``, ``species[*].density``.
DOTTED_FIELD = (r"^[A-Za-z_][A-Za-z0-9_]*(\[([0-9]+|\*)\])?"
                r"(\.[A-Za-z_][A-Za-z0-9_]*(\[([0-9]+|\*)\])?)*$")


class _Answer(BaseModel):
    # answers carry what the service knows; a field it adds later is not an error
    model_config = ConfigDict(extra="allow", populate_by_name=True)


class ErrorMessage(_Answer):
    """An error (400, 401, 404, 409, 429): what went wrong, in a sentence."""

    detail: str = Field(description="what went wrong")


class FieldError(_Answer):
    """One invalid field of a request."""

    loc: list[str | int] = Field(description="where: ['body', 'species[0].diameter'], "
                                             "['query', 'limit'], ...")
    msg: str = Field(description="what is wrong with it")
    type: str = Field(description="the kind of error (value_error, missing, ...)")


class ValidationErrors(_Answer):
    """A 422: every invalid field, each named by its dotted path."""

    detail: list[FieldError]


class Progress(_Answer):
    """A running case's progress, from its run's ``progress.json``; a settling case's, its
    bed's settle (``time_s``, ``target_time_s``, ``eta_s``)."""

    t_over_T: float | None = Field(None, description="simulated time / drive period (null "
                                                     "for a steady drive)")
    target_t_over_T: float | None = Field(None, description="where the run stops, in t/T")
    steps_per_s: float | None = Field(None, description="DEM steps per second of wall time")
    eta_s: float | None = Field(None, description="wall time left (s)")
    time_s: float | None = Field(None, description="settling: the bed's settle's simulated "
                                                   "time so far (s)")
    target_time_s: float | None = Field(None, description="settling: its longest (s), "
                                                          "bed.max_time")


class CaseLinks(_Answer):
    """Where a case's outputs are (null until the case has them)."""

    self_: str = Field(alias="self", description="the case")
    metrics: str | None = Field(None, description="its metrics as JSON")
    metrics_zip: str | None = Field(None, alias="metrics.zarr.zip",
                                    description="its metrics.zarr, zipped")


class CaseView(_Answer):
    """A case: its record and its live state."""

    id: str = Field(pattern=JOB_ID, description="the case's content address")
    kind: Literal["case"] = "case"
    state: State
    name: str | None = Field(None, description="case.name")
    ranks: int | None = Field(None, description="the MPI ranks it runs on")
    reason: str | None = Field(None, description="why it failed, was cancelled or "
                                                 "interrupted")
    submitted: str | None = Field(None, description="when (ISO 8601, UTC); null for a case "
                                                    "a sweep ran")
    updated: str | None = Field(None, description="when its record last changed (ISO 8601)")
    host: str | None = Field(None, description="where its last run ran")
    wall_s: float | None = Field(None, description="its run's wall time (s)")
    from_sweep: bool = Field(False, description="true: run by a sweep, never submitted "
                                                "on its own")
    progress: Progress | None = Field(None, description="while it runs")
    links: CaseLinks
    figures: dict[str, str] = Field(description="figure name -> its PNG's path")


class SweepCaseLinks(_Answer):
    self_: str = Field(alias="self", description="the case")


class SweepCaseRow(_Answer):
    """One case of a sweep: its axis values, state and final segregation index."""

    case_id: str = Field(pattern=JOB_ID)
    state: SweepCaseState
    values: dict[str, float | int | str | bool] = Field(
        description="the case's coordinates along the sweep's dimensions")
    segregation_index: float | None = Field(None, description="at the case's end")
    links: SweepCaseLinks


class SweepLinks(_Answer):
    self_: str = Field(alias="self", description="the sweep")
    metrics: str = Field(description="the consolidated sweep.zarr as JSON")


class SweepView(_Answer):
    """A sweep: its record, its cases and their table."""

    id: str = Field(pattern=JOB_ID, description="the sweep's content address")
    kind: Literal["sweep"] = "sweep"
    state: State
    name: str | None = None
    n_cases: int | None = Field(None, description="cases in the sweep")
    dims: list[str] = Field(default_factory=list, description="its dimensions")
    reason: str | None = None
    submitted: str | None = None
    updated: str | None = None
    wall_s: float | None = None
    cases: list[SweepCaseRow] = Field(description="one row per case (empty until its "
                                                  "store exists)")
    figures: dict[str, str]
    links: SweepLinks


class Array(_Answer):
    """One coordinate or variable of a store: its data as nested lists (NaN as null)."""

    dims: list[str]
    units: str | None = None
    long_name: str | None = None
    dtype: str | None = Field(None, description="the store's numpy dtype (float64, int64, "
                                                "<U1 ...): the client casts the data back")
    data: Any = Field(description="nested lists of numbers (null for NaN) or strings")


class MetricsJSON(_Answer):
    """A metrics store as JSON: the store's numbers, unrounded."""

    attrs: dict[str, Any] = Field(description="the store's attributes (the case among them)")
    coords: dict[str, Array]
    variables: dict[str, Array]


class Health(_Answer):
    """The service's view of its cluster, its disk and its jobs (from memory)."""

    status: Literal["ok", "degraded"] = Field(description="ok: the scheduler is reachable "
                                                          "and has workers")
    scheduler: str = Field(description="its address, or 'local'")
    scheduler_reachable: bool
    workers: int = Field(ge=0)
    mpi_slots: float = Field(ge=0, description="MPI_SLOTS of all workers together")
    free_disk_bytes: int = Field(ge=0, description="free space in the data directory")
    jobs: dict[str, int] = Field(description="jobs by state")


class ShippedCaseLinks(_Answer):
    self_: str = Field(alias="self", description="the shipped case")


class ShippedCase(_Answer):
    """A case shipped with segsim (``solver/cases/*.toml``): a name a ``base`` may give,
    and its fields as its case file sets them."""

    name: str = Field(description="what ``base`` names it by")
    description: str = Field("", description="case.description")
    case: dict[str, Any] = Field(description="the case file's fields as JSON (a field it "
                                             "leaves out takes the CaseSpec schema's default)")
    links: ShippedCaseLinks


class CaseFromBase(BaseModel):
    """A case as a base and fields set on it: ``{"base": "oscillating_pipe", "set":
    {"drive.u0": 0.3}}``. ``base``: a shipped case's name or a whole case; ``set``: dotted
    field -> value, the override language of ``segsim run --set`` and of sweep files
    (``species[*].density`` sets every species'; null removes a field, which then takes
    its default)."""

    model_config = ConfigDict(extra="forbid")

    base: str | dict[str, Any] = Field(description="a shipped case's name, or a case")
    set: dict[str, Any] = Field(default_factory=dict,
                                description="dotted case field -> value")


def case_components(shipped: list[str], *, max_particles: int, max_grid_cells: int,
                    max_simulated_s: float, max_ranks: int) -> dict[str, dict[str, Any]]:
    """The OpenAPI components of a case body at this service: the case schema
    (``CaseSpec`` and its sections, with their bounds) narrowed by the service's limits
    where one field alone can carry them, and ``CaseFromBase`` (``base`` one of the
    ``shipped`` case names, or a ``CaseSpec``; ``set`` keys dotted field names).

    A case can still be refused for what no one field says (the grains filling the pipe,
    the mix's particle total, a grain wider than the pipe, an estimate beyond reason):
    the 422 names the field then.
    """
    from solver.cases.schema import CaseSpec

    schema = CaseSpec.model_json_schema(ref_template="#/components/schemas/{model}")
    components: dict[str, dict[str, Any]] = schema.pop("$defs", {})
    components["CaseSpec"] = schema
    case = components["CaseSection"]
    case["properties"]["kind"] = {"const": "oscillating-flow", "type": "string",
                                  "title": "Kind", "description": "this service runs "
                                  "oscillating-flow cases (it returns their metrics)"}
    case["required"] = sorted({*case.get("required", []), "kind"})

    def cap(section: str, name: str, most: float) -> None:
        prop = components[section]["properties"][name]
        for number in prop.get("anyOf", [prop]):
            if number.get("type") in ("number", "integer"):
                number["maximum"] = min(number.get("maximum", most), most)

    cap("SpeciesSection", "count", max_particles)
    cap("GeometrySection", "n_cross", max(4, math.isqrt(max_grid_cells // 4)))
    cap("GeometrySection", "n_axial", max(4, max_grid_cells // 16))
    cap("RunSection", "end_time", max_simulated_s)
    cap("BedSection", "max_time", max_simulated_s)
    cap("RunSection", "ranks", max_ranks)
    _mark_units(components)
    from_base = CaseFromBase.model_json_schema(ref_template="#/components/schemas/{model}")
    from_base["properties"]["base"] = {
        "anyOf": [{"type": "string", "enum": shipped}, {"$ref": "#/components/schemas/CaseSpec"}],
        "description": "a shipped case's name, or a whole case"}
    from_base["properties"]["set"]["propertyNames"] = {"pattern": DOTTED_FIELD}
    components["CaseFromBase"] = from_base
    return components


def _mark_units(components: dict[str, dict[str, Any]]) -> None:
    """Give every numeric field of the case schema its units as ``x-units`` ("m/s", "1"
    for none), from the schema's one table (:data:`solver.cases.schema.FIELD_UNITS`), so
    that a form built from the document shows them without reading descriptions."""
    from solver.cases.schema import field_units

    def walk(model: str, prefix: str) -> None:
        for name, prop in components[model]["properties"].items():
            dotted = f"{prefix}{name}"
            inner = [s for s in (prop, *prop.get("anyOf", []), prop.get("items", {}))
                     if "$ref" in s]
            if inner:
                array = prop.get("type") == "array"
                walk(inner[0]["$ref"].rsplit("/", 1)[1], f"{dotted}{'[*]' if array else ''}.")
            elif (units := field_units(dotted)) is not None:
                prop["x-units"] = units

    walk("CaseSpec", "")


def sweep_components(shipped: list[str], max_ranks: int) -> dict[str, dict[str, Any]]:
    """The OpenAPI components of a sweep body (``SweepBody``): the sweep file's schema
    (:class:`solver.sweep.spec.SweepFile`), its base a shipped case (``sweep.base``) or
    the case itself (``base_case``, a ``CaseSpec``), ranks up to this service's
    ``max_ranks``; fields named as dotted case fields."""
    from solver.sweep.spec import SweepFile

    schema = SweepFile.model_json_schema(ref_template="#/components/schemas/{model}")
    components: dict[str, dict[str, Any]] = schema.pop("$defs", {})
    section = components["SweepSection"]
    section["properties"]["base"] = {
        "type": "string", "enum": shipped,
        "description": "a shipped case's name (or give the case itself as base_case)"}
    section["required"] = [r for r in section["required"] if r != "base"]
    section["properties"]["ranks"]["maximum"] = max_ranks
    components["AxisSection"]["properties"]["field"]["pattern"] = DOTTED_FIELD
    schema["properties"]["set"]["propertyNames"] = {"pattern": DOTTED_FIELD}
    points = schema["properties"]["point"]["anyOf"][0]["items"]
    points["propertyNames"] = {"pattern": DOTTED_FIELD}
    schema["properties"]["base_case"] = {
        "$ref": "#/components/schemas/CaseSpec",
        "description": "the base case itself, instead of a shipped one in sweep.base"}
    schema["title"] = "SweepBody"
    components["SweepBody"] = schema
    return components
