"""The grid validation cases (reduced), as `segsim validate --reduced` runs them."""

import pytest

from solver.validation import run_case

CASES = ["pipe-volume", "free-stream", "interface-interpolation", "point-location"]


@pytest.mark.validation
@pytest.mark.parametrize("name", CASES)
def test_case_passes(name):
    ms = run_case(name, reduced=True)
    assert ms
    failed = [(m.name, m.measured, m.expected, m.tolerance) for m in ms if not m.passed]
    assert not failed, failed


@pytest.mark.validation
@pytest.mark.slow
@pytest.mark.parametrize("name", CASES)
def test_case_passes_full(name):
    ms = run_case(name)
    failed = [(m.name, m.measured, m.expected, m.tolerance) for m in ms if not m.passed]
    assert not failed, failed
