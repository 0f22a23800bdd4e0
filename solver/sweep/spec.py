"""Sweep files: a base case and the axes it is varied along, validated like case files.

A sweep file is TOML::

    [sweep]
    name = "mix-period"
    base = "oscillating_pipe"     # a shipped case, or a path relative to this file
    ranks = 2                     # MPI ranks per case (default: what segsim run takes)
    retries = 2                   # further attempts of a task that raised

    [set]                         # fields set on the base for every case (dotted names)
    "run.periods" = 2.0

    [[axis]]                      # a cartesian product over every [[axis]] ...
    field = "mix.large_fraction"
    values = [0.4, 0.6]

    [[axis]]
    field = "drive.period"
    values = [0.18, 0.36]
    name = "period"               # the dimension's name (default: from the field)

or, instead of ``[[axis]]``, a list of points, each a table of dotted fields::

    [[point]]
    "drive.u0" = 0.1
    "drive.period" = 0.18

An axis field is any case field by its dotted name (``drive.period``, ``species[1].count``,
``contact.friction``), or one of two derived fields:

- ``species[*].<field>``: the field of every species (``species[*].density`` sweeps the
  particle density of the whole mix);
- ``mix.large_fraction``: the large species' share of the solid volume, the total solid
  volume held at the base case's; the two counts are rounded to whole grains (a
  two-species case; the large species is the one of larger diameter).

Each case is the base with ``[set]`` and then its axis values applied, and is validated by
the case schema; a bad axis value gives an error naming the sweep file, the axis and the
value. A case's id is the content address of what it computes (:func:`case_id`), so two
sweeps, or two submissions, that contain the same case share its run.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

import solver
from solver.cases.beds import bed_key
from solver.cases.run import resolve_case_path
from solver.cases.schema import (
    CaseError,
    CaseSpec,
    Name,
    apply_overrides,
    case_ranks,
    expand_every,
    field_units,
    format_errors,
    parse_case,
    read_case_data,
    read_toml,
)
from solver.cases.schema import _describe as describe_error
from solver.provenance import CASE_SOURCE, source_digest

#: At most this many cases in one sweep (a typo in an axis should not queue a million).
MAX_CASES = 4096
#: The derived field of the mix (module docstring).
LARGE_FRACTION = "mix.large_fraction"
#: Fields whose change would change the height bands or axial bins of the metrics, so the
#: consolidated store could not hold every case on one layout.
_LAYOUT_FIELDS = re.compile(r"^(geometry\.pipe_diameter|geometry\.pipe_length|"
                            r"species\[[0-9*]+\]\.diameter)$")

Scalar = float | int | str | bool


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True,
                              populate_by_name=True)


class SweepSection(_Strict):
    """``[sweep]``."""

    name: Name = Field(description="sweep name")
    base: Annotated[str, Field(min_length=1)] = Field(
        description="the base case: a shipped case's name or a path (relative to the sweep "
                    "file)")
    ranks: Annotated[int, Field(ge=1, le=1024)] | None = Field(
        None, description="MPI ranks per case (default: each case's run.ranks, else 2 "
                          "capped at this machine's cores: what segsim run takes)")
    retries: Annotated[int, Field(ge=0, le=10)] = Field(
        2, description="further attempts of a case task that raised (a worker that died is "
                       "rescheduled by the scheduler as well)")


class AxisSection(_Strict):
    """One ``[[axis]]``."""

    field: Annotated[str, Field(min_length=1)] = Field(description="dotted case field")
    values: Annotated[list[Scalar], Field(min_length=1, max_length=MAX_CASES)]
    name: Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")] | None = Field(
        None, description="dimension name in the consolidated store")


class SweepFile(_Strict):
    """A whole sweep file (module docstring)."""

    sweep: SweepSection
    fixed: dict[str, Any] = Field(default_factory=dict, alias="set")
    axis: Annotated[list[AxisSection], Field(min_length=1, max_length=16)] | None = None
    point: Annotated[list[dict[str, Any]], Field(min_length=1, max_length=MAX_CASES)] | None = None


_TOP = ("sweep", "set", "axis", "point")
_SECTIONS = {"sweep": tuple(SweepSection.model_fields), "axis": tuple(AxisSection.model_fields)}


@dataclass(frozen=True)
class SweepCase:
    """One case of a sweep.

    ``index`` is its position along the sweep's dimensions (one index per axis; for a list
    of points, the point's number); ``values`` the axis values by field; ``data`` the case
    as TOML data and ``spec`` validated; ``ranks`` the MPI ranks it runs on; ``case_id``
    and ``bed_key`` its content addresses.
    """

    index: tuple[int, ...]
    values: dict[str, Any]
    data: dict[str, Any]
    spec: CaseSpec
    ranks: int
    case_id: str
    bed_key: str

    @classmethod
    def of(cls, spec: CaseSpec, data: dict[str, Any], ranks: int | None = None,
           index: tuple[int, ...] = (0,), values: dict[str, Any] | None = None,
           default: int | None = None) -> SweepCase:
        """The case ``spec`` (TOML data ``data``) with its rank count and content
        addresses: on ``ranks`` ranks if given, else by the rule ``segsim run`` follows
        (:func:`~solver.cases.schema.case_ranks`: ``run.ranks``, else ``default`` if
        given, else 2 capped at this machine's cores)."""
        n = case_ranks(spec, ranks, default)
        return cls(index, dict(values or {}), data, spec, n, case_id(spec, n), bed_key(spec))


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: its dimensions, coordinates and cases (in index order).

    ``dims``: the dimension names; ``fields``: dimension -> case field (for points, the
    only dimension is ``point`` and ``fields`` maps each coordinate name to its field);
    ``coords``: coordinate name -> values along its dimension; ``ranks``: the most ranks a
    case of it runs on (the MPI slots a worker needs).
    """

    name: str
    source: str
    base: Path
    ranks: int
    retries: int
    dims: tuple[str, ...]
    shape: tuple[int, ...]
    fields: dict[str, str]
    coords: dict[str, list[Any]]
    cases: list[SweepCase]
    text: str = field(repr=False, default="")

    @property
    def sweep_id(self) -> str:
        """Content address of the sweep: its dimensions, coordinates and case ids."""
        return _digest({"dims": self.dims, "fields": self.fields, "coords": self.coords,
                        "cases": [c.case_id for c in self.cases]})

    @property
    def layout_fixed(self) -> bool:
        """True if no axis changes the metrics' bands or bins (module docstring)."""
        return not any(_LAYOUT_FIELDS.match(f) or f == "species[*].diameter"
                       for f in self.fields.values())


def _digest(data: Any, length: int = 16) -> str:
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:length]


def case_id(spec: CaseSpec, ranks: int) -> str:
    """Content address of a case run: sha256 of its physics (every field but the output
    directory, the description and ``run.ranks``), the rank count (results agree across
    rank counts only to round-off), the solver version and a digest of the solver's
    source (:mod:`solver.provenance`: the version alone does not change with the code);
    16 hex digits."""
    return _digest({"case": spec.physics(), "ranks": ranks,
                    "segsim_version": solver.__version__,
                    "source": source_digest(*CASE_SOURCE)})


def _large_fraction(spec: CaseSpec, value: Any, where: str) -> dict[str, Any]:
    """Counts for ``mix.large_fraction = value`` at the base's solid volume."""
    if len(spec.species) != 2:
        raise CaseError(f"{where}: {LARGE_FRACTION} needs a case of two species (the base "
                        f"has {len(spec.species)})")
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value <= 1:
        raise CaseError(f"{where}: must be a number from 0 to 1 (got {value!r})")
    vol = [math.pi / 6.0 * s.diameter**3 for s in spec.species]
    total = sum(s.count * v for s, v in zip(spec.species, vol, strict=True))
    large = 0 if spec.species[0].diameter > spec.species[1].diameter else 1
    small = 1 - large
    return {f"species[{large}].count": round(value * total / vol[large]),
            f"species[{small}].count": round((1.0 - value) * total / vol[small])}


def axis_units(field_name: str) -> str | None:
    """The units of a sweep axis' field (``drive.u0`` -> "m/s"): a case field's from the
    case schema's one table (:data:`~solver.cases.schema.FIELD_UNITS`), "1" for the mix's
    large fraction; None for a field without (a string or a switch)."""
    return "1" if field_name == LARGE_FRACTION else field_units(field_name)


def expand(field_name: str, value: Any, data: dict[str, Any], spec: CaseSpec, where: str
           ) -> dict[str, Any]:
    """The plain dotted overrides that setting ``field_name = value`` means on the case
    ``spec`` (TOML data ``data``): ``mix.large_fraction`` here, ``species[*].<field>`` by
    the case schema's own expansion (:func:`~solver.cases.schema.expand_every`, which
    ``--set`` uses too)."""
    if field_name == LARGE_FRACTION:
        return _large_fraction(spec, value, where)
    return expand_every(data, field_name, value, where)


def _dimension_name(field_name: str) -> str:
    last = field_name.rsplit(".", 1)[-1]
    return re.sub(r"[^A-Za-z0-9]+", "_", last).strip("_") or "axis"


def _full_name(field_name: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", field_name).strip("_")


def _build_case(base_data: dict[str, Any], base_spec: CaseSpec, values: dict[str, Any],
                source: str, ranks: int | None, where: str
                ) -> tuple[dict[str, Any], CaseSpec]:
    overrides: dict[str, Any] = {}
    for f, v in values.items():
        for k, x in expand(f, v, base_data, base_spec, f"{where}: {f}").items():
            if k in overrides:
                raise CaseError(f"{where}: {f} sets {k}, which another field of the sweep "
                                "sets too")
            overrides[k] = x
    data = apply_overrides(base_data, overrides, where)
    return data, parse_case(data, where, ranks=ranks)


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file, and every case it makes.

    Raises
    ------
    CaseError
        naming the file and the offending field (``sweep.ranks``, ``axis[1].values``,
        ``axis[0] drive.perod = 0.18: drive.perod: unknown field ...``); nothing is run.
    """
    p = Path(path)
    raw, text = read_toml(p, "sweep file")
    return parse_sweep(raw, str(p), base_dir=p.parent, text=text)


def parse_sweep(raw: dict[str, Any], source: str = "<sweep>", base_dir: Path | None = None,
                text: str = "") -> Sweep:
    """Validate an already-parsed sweep (see :func:`load_sweep`)."""
    try:
        sf = SweepFile.model_validate(raw)
    except ValidationError as exc:
        problems = []
        for e in exc.errors():
            loc = ["set" if x == "fixed" else x for x in e["loc"]]
            dotted = "".join(f"[{x}]" if isinstance(x, int) else f".{x}" for x in loc)
            if e["type"] == "extra_forbidden":
                allowed = _SECTIONS.get(next((x for x in reversed(loc[:-1])
                                              if isinstance(x, str)), ""), _TOP)
                msg = f"unknown field (allowed: {', '.join(allowed)})"
            else:
                msg = describe_error(e)
            problems.append((dotted.lstrip(".") or "(top level)", msg))
        raise CaseError(format_errors(source, problems)) from None
    if (sf.axis is None) == (sf.point is None):
        raise CaseError(f"{source}: give either [[axis]] tables (a cartesian product) or "
                        "[[point]] tables (a list of points), not "
                        f"{'both' if sf.axis else 'neither'}")
    base_path = Path(sf.sweep.base)
    if base_dir is not None and not base_path.is_absolute() and (base_dir / base_path).exists():
        base_path = base_dir / base_path
    base_path = resolve_case_path(base_path)
    if not base_path.is_file():
        raise CaseError(f"{source}: sweep.base: {sf.sweep.base!r} is neither a case shipped "
                        "with segsim nor a case file (paths are relative to the sweep file)")
    base_data = apply_overrides(read_case_data(base_path), {}, source)
    ranks = sf.sweep.ranks
    base_spec = parse_case(base_data, str(base_path), ranks=ranks)
    if sf.fixed:
        where = f"{source}: set"
        base_data, base_spec = _build_case(base_data, base_spec, dict(sf.fixed), source,
                                           ranks, where)
    if sf.axis is not None:
        dims, fields, coords, combos = _product(sf.axis, source)
    else:
        dims, fields, coords, combos = _points(sf.point, source)
    # Each axis value alone first, so that an unknown field or a bad value is named by its
    # axis rather than by the first combination that contains it.
    if sf.axis is not None:
        for i, ax in enumerate(sf.axis):
            for v in ax.values:
                _build_case(base_data, base_spec, {ax.field: v}, source, ranks,
                            f"{source}: axis[{i}] {ax.field} = {v!r}")
    if len(combos) > MAX_CASES:
        raise CaseError(f"{source}: axis: {len(combos)} cases; at most {MAX_CASES} per sweep")
    cases = []
    for index, values in combos:
        label = ", ".join(f"{f} = {v!r}" for f, v in values.items())
        data, spec = _build_case(base_data, base_spec, values, source, ranks,
                                 f"{source}: case {label}")
        cases.append(SweepCase.of(spec, data, ranks, index, values))
    sweep = Sweep(sf.sweep.name, source, base_path, max(c.ranks for c in cases),
                  sf.sweep.retries, dims,
                  tuple(len(coords[d]) if d in coords else len(combos) for d in dims),
                  fields, coords, cases, text)
    ids = [c.case_id for c in cases]
    if len(set(ids)) != len(ids):
        raise CaseError(f"{source}: two points of the sweep are the same case (the same "
                        "values, or values the schema normalises alike)")
    return sweep


def _product(axes: list[AxisSection], source: str):
    n = math.prod(len(ax.values) for ax in axes)
    if n > MAX_CASES:   # before the product is made: 16 axes of 4096 values would not fit
        raise CaseError(f"{source}: axis: {n} cases; at most {MAX_CASES} per sweep")
    names = [ax.name or _dimension_name(ax.field) for ax in axes]
    for i, ax in enumerate(axes):
        if ax.name is None and names.count(names[i]) > 1:
            names[i] = _full_name(ax.field)
    for i, n in enumerate(names):
        if names.count(n) > 1:
            raise CaseError(f"{source}: axis[{i}].name: {n!r} names two axes; give each a "
                            "name of its own")
        if n in ("species", "band", "x", "point"):
            raise CaseError(f"{source}: axis[{i}].name: {n!r} is a dimension of the metrics; "
                            "choose another name")
    seen: dict[str, int] = {}
    for i, ax in enumerate(axes):
        if ax.field in seen:
            raise CaseError(f"{source}: axis[{i}].field: {ax.field} is axis[{seen[ax.field]}] "
                            "too")
        seen[ax.field] = i
        if len(set(map(repr, ax.values))) != len(ax.values):
            raise CaseError(f"{source}: axis[{i}].values: a value appears twice")
    fields = {n: ax.field for n, ax in zip(names, axes, strict=True)}
    coords = {n: list(ax.values) for n, ax in zip(names, axes, strict=True)}
    combos = [(idx, {ax.field: ax.values[j] for ax, j in zip(axes, idx, strict=True)})
              for idx in itertools.product(*(range(len(ax.values)) for ax in axes))]
    return tuple(names), fields, coords, combos


def _points(points: list[dict[str, Any]], source: str):
    keys = list(points[0])
    for i, pt in enumerate(points):
        if list(pt) != keys and set(pt) != set(keys):
            raise CaseError(f"{source}: point[{i}]: sets {sorted(pt)}, but point[0] sets "
                            f"{sorted(keys)}; every point sets the same fields")
        for k, v in pt.items():
            if not isinstance(v, Scalar):
                raise CaseError(f"{source}: point[{i}].{k}: must be a number, string or "
                                f"boolean (got {v!r})")
    names = [_dimension_name(k) for k in keys]
    names = [_full_name(k) if names.count(n) > 1 else n
             for k, n in zip(keys, names, strict=True)]
    fields = dict(zip(names, keys, strict=True))
    coords = {n: [pt[k] for pt in points] for n, k in fields.items()}
    combos = [((i,), {k: pt[k] for k in keys}) for i, pt in enumerate(points)]
    return ("point",), fields, coords, combos
