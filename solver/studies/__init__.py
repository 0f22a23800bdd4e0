"""Validation cases that run whole cases: the movable bed of the reference case against
the laws of sediment transport (docs/validation-bed.md).

They register with the validation registry (:mod:`solver.validation.registry`) like the
cases of :mod:`solver.validation`, but need what only the case layer has (the reference
case file, its settled bed, a run of it with all its outputs), so they live above it:
``segsim validate`` imports :data:`MODULES` beside the registry's own.
"""

from __future__ import annotations

import importlib

#: Modules whose import registers the whole-case validation cases.
MODULES = ("solver.studies.bed", "solver.studies.threshold", "solver.studies.wave_friction",
           "solver.studies.bedload")


def load() -> None:
    """Register the whole-case validation cases (idempotent)."""
    for module in MODULES:
        importlib.import_module(module)
