"""Validation cases: each compares a measured quantity with its analytic answer.

Cases register themselves with :func:`validation_case`; ``segsim validate`` and the
pytest suite both call :func:`run_case`, so a user checks an install with exactly the
code the tests run.
"""

from solver.validation.registry import (
    Measurement,
    ValidationCase,
    all_cases,
    get_case,
    run_case,
    validation_case,
)

__all__ = [
    "Measurement",
    "ValidationCase",
    "all_cases",
    "get_case",
    "run_case",
    "validation_case",
]
