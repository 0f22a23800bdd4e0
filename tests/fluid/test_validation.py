"""The fluid validation cases at reduced size (same physics and tolerances as full size).

Each case compares against an analytic solution or a correlation; the tolerances are set
in solver/fluid/validation.py, with the reasoning in the case docstrings.
"""

import pytest

from solver.validation import run_case

pytestmark = pytest.mark.validation


def _check(name):
    ms = run_case(name, reduced=True)
    failed = [(m.name, m.measured, m.expected, m.tolerance, m.params) for m in ms
              if not m.passed]
    assert ms and not failed, failed


def test_poiseuille():
    _check("poiseuille")


def test_womersley():
    _check("womersley")


def test_continuity():
    _check("continuity")


def test_turbulent_pipe():
    _check("turbulent-pipe")
