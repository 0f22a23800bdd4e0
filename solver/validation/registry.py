"""The registry of validation cases.

A case is a function ``f(**params) -> list[Measurement]``. Its defaults are the full-size
check; ``reduced`` holds the overrides the default test suite uses (smaller, same physics,
same tolerance).
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

# Modules whose import registers cases. Kept as names so that ``segsim validate`` loads
# only what it runs and the registry has no import cycles with the physics.
CASE_MODULES = (
    "solver.validation.dem",
    "solver.validation.grid",
    "solver.validation.fluid",
    "solver.validation.coupling",
)


def plain(value: Any) -> Any:
    """numpy scalars and arrays (also inside lists and dicts) as plain Python values."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


@dataclass(frozen=True)
class Measurement:
    """One measured quantity against its expected value.

    ``passed`` is ``|measured - expected| <= tolerance * |expected|`` unless the case sets
    ``absolute=True`` (then ``|measured - expected| <= tolerance``) or gives ``passed``
    itself for a range check (``expected`` is then the range centre, documented in params).
    """

    name: str
    measured: float
    expected: float
    tolerance: float
    params: dict[str, Any] = field(default_factory=dict)
    absolute: bool = False
    passed_override: bool | None = None

    @property
    def rel_error(self) -> float:
        if self.expected == 0.0:
            return abs(self.measured)
        return abs(self.measured - self.expected) / abs(self.expected)

    @property
    def passed(self) -> bool:
        if self.passed_override is not None:
            return bool(self.passed_override)
        if not (math.isfinite(self.measured) and math.isfinite(self.expected)):
            return False
        if self.absolute:
            return abs(self.measured - self.expected) <= self.tolerance
        return self.rel_error <= self.tolerance

    def as_json(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("passed_override")
        d["params"] = plain(self.params)
        d["measured"] = float(self.measured)
        d["expected"] = float(self.expected)
        d["tolerance"] = float(self.tolerance)
        d["rel_error"] = float(self.rel_error)
        d["passed"] = bool(self.passed)
        return d


@dataclass(frozen=True)
class ValidationCase:
    name: str
    func: Callable[..., list[Measurement]]
    description: str
    defaults: dict[str, Any]
    reduced: dict[str, Any]


_REGISTRY: dict[str, ValidationCase] = {}


def validation_case(name: str, *, reduced: dict[str, Any] | None = None, **defaults: Any):
    """Register ``func`` as validation case ``name`` with default parameters."""

    def wrap(func: Callable[..., list[Measurement]]) -> Callable[..., list[Measurement]]:
        if name in _REGISTRY:
            raise ValueError(f"validation case {name!r} registered twice")
        doc = (func.__doc__ or "").strip().splitlines()
        _REGISTRY[name] = ValidationCase(name, func, doc[0] if doc else "", defaults,
                                         reduced or {})
        return func

    return wrap


def _load() -> None:
    for module in CASE_MODULES:
        importlib.import_module(module)


def all_cases() -> dict[str, ValidationCase]:
    _load()
    return dict(_REGISTRY)


def get_case(name: str) -> ValidationCase:
    cases = all_cases()
    if name not in cases:
        raise KeyError(f"unknown validation case {name!r}; known: {', '.join(sorted(cases))}")
    return cases[name]


def _kind(default: Any) -> tuple[str, Callable[[Any], bool]]:
    """What a parameter with this default accepts: (description, test)."""
    if isinstance(default, bool):
        return "True or False", lambda v: isinstance(v, bool)
    if isinstance(default, int):
        return "an integer", lambda v: isinstance(v, int) and not isinstance(v, bool)
    if isinstance(default, float):
        return "a number", lambda v: isinstance(v, int | float) and not isinstance(v, bool)
    if isinstance(default, str):
        return "a string", lambda v: isinstance(v, str)
    if isinstance(default, list | tuple):
        if not default:
            return "a list", lambda v: isinstance(v, list | tuple)
        item, ok = _kind(default[0])
        return (f"a list of {item.removeprefix('an ').removeprefix('a ')}s",
                lambda v: isinstance(v, list | tuple) and all(ok(x) for x in v))
    return "any value", lambda v: True


def check_parameter(case: str, key: str, value: Any, default: Any) -> Any:
    """``value`` checked against the type of the parameter's ``default`` (an integer for an
    integer, a number for a float, a list for a list or tuple, ...); ints become floats and
    lists tuples where the default is one.

    Raises
    ------
    ValueError
        naming the parameter, the case and the value, if the type does not fit.
    """
    what, ok = _kind(default)
    if not ok(value):
        raise ValueError(f"{key}: must be {what}, like its default {default!r} in case "
                         f"{case!r} (got {value!r})")
    if isinstance(default, float) and not isinstance(default, bool):
        return float(value)
    if isinstance(default, tuple):
        return tuple(float(x) if default and isinstance(default[0], float) else x
                     for x in value)
    if isinstance(default, list):
        return list(value)
    return value


def run_case(name: str, reduced: bool = False, **overrides: Any) -> list[Measurement]:
    """Run one case with its defaults, then ``reduced`` overrides, then ``overrides``.

    Raises
    ------
    KeyError
        an unknown case or parameter.
    ValueError
        an override of the wrong type (:func:`check_parameter`).
    """
    case = get_case(name)
    params = dict(case.defaults)
    if reduced:
        params.update(case.reduced)
    unknown = set(overrides) - set(params)
    if unknown:
        raise KeyError(f"case {name!r} has no parameter(s) {sorted(unknown)}; "
                       f"known: {sorted(params)}")
    params.update({k: check_parameter(name, k, v, case.defaults[k])
                   for k, v in overrides.items()})
    # Every measurement carries the case's name; what it measures goes to "quantity".
    out = []
    for m in case.func(**params):
        if m.name != name:
            m = replace(m, name=name, params={"quantity": m.name, **m.params})
        out.append(replace(m, params=plain(m.params)))
    return out
