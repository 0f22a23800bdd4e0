"""The command line's side of the override language (``solver.cases.schema.apply_overrides``):
``--set KEY=VALUE`` items parsed into overrides, and the names of the cases shipped with
segsim that a bare name may give. Light (no numpy, no pydantic), so that ``segsim`` and the
service's client verbs parse their command line without the solver's imports."""

from __future__ import annotations

import ast
from typing import Any


class UsageError(ValueError):
    """Bad command-line input: printed as ``segsim: <message>``, exit 2."""


def parse_value(text: str) -> Any:
    """``--set`` values: Python literals (1, 2.5, True, [1, 2]), the case file's TOML
    booleans ``true`` / ``false``, or else plain strings."""
    if text in ("true", "false"):
        return text == "true"
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def parse_sets(items: list[str]) -> dict[str, Any]:
    """``--set KEY=VALUE`` items as {key: value}; raises :class:`UsageError` on a malformed
    one (no ``=``, no key)."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise UsageError(f"--set {item}: expected KEY=VALUE (e.g. --set steps=20000)")
        out[key.strip()] = parse_value(value.strip())
    return out


def shipped_cases() -> list[str]:
    """The names of the case files shipped with segsim (``segsim run NAME`` finds them)."""
    from importlib import resources

    return sorted(f.name.removesuffix(".toml") for f in resources.files("solver.cases").iterdir()
                  if f.name.endswith(".toml"))
