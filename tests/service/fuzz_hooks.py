"""Schemathesis hooks of the API fuzz (tests/service/test_fuzz.py), loaded by
``SCHEMATHESIS_HOOKS=tests.service.fuzz_hooks``: a check that a refused request wrote
nothing into the service's data directory (``$SEGSIM_FUZZ_DATA``).

A request's synchronous writes are a job record (``DATA/jobs/``) and a sweep's inline
base (``DATA/bases/``); the case directories are the Dask tasks' (written when an
accepted case starts, which may be during a later request). So before each call the two
are counted, and after a 4xx answer they must be as they were. The fuzz runs one request
at a time (``--workers 1``), so nothing else writes them between the two looks.
"""

from __future__ import annotations

import os
from pathlib import Path

import schemathesis

_before: dict[str, tuple[int, int]] = {}


def _written() -> tuple[int, int]:
    data = Path(os.environ["SEGSIM_FUZZ_DATA"])
    return tuple(len(list(d.iterdir())) if d.is_dir() else 0
                 for d in (data / "jobs", data / "bases"))


@schemathesis.hook
def before_call(context, case, kwargs) -> None:
    _before[case.id] = _written()


@schemathesis.check
def nothing_written_for_a_refusal(ctx, response, case) -> bool | None:
    """A request answered 4xx leaves no job record and no base behind."""
    before = _before.pop(case.id, None)
    if before is None or not 400 <= response.status_code < 500:
        return None
    after = _written()
    if after != before:
        raise AssertionError(f"{case.method} {case.path} answered {response.status_code} "
                             f"but wrote (job records, bases) {before} -> {after}")
    return True
