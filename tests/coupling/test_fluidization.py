"""The fluidization validation case (tolerances and their reasons in its docstring)."""

import pytest

from solver.validation.registry import run_case


def _check(reduced: bool):
    ms = run_case("fluidization", reduced=reduced)
    by = {m.params["quantity"]: m for m in ms}
    assert set(by) == {"minimum_fluidization_velocity", "plateau", "fixed_bed_rise"}
    failed = [(q, m.measured, m.expected, m.tolerance) for q, m in by.items() if not m.passed]
    assert not failed, failed
    return by


def _bracketed(by):
    """The levels bracket U_mf: fixed ones below it, fluidized ones above it, and the
    fluidized bed has expanded (so the plateau is a fluidized bed's, not a fixed one's)."""
    u_mf = by["minimum_fluidization_velocity"].measured
    levels = by["minimum_fluidization_velocity"].params["levels"]
    for lv in levels:
        if lv["kind"] == "fixed":
            assert lv["u"] < 0.95 * u_mf and lv["dp_over_weight"] < 0.9
        else:
            assert lv["u"] > 1.2 * u_mf and lv["rise_over_d"] > 0.25


def test_fluidization_reduced():
    by = _check(reduced=True)
    _bracketed(by)
    # the bed the check needs: packed in Wen-Yu's range of porosity
    assert 0.38 < by["minimum_fluidization_velocity"].params["porosity"] < 0.43


@pytest.mark.slow
def test_fluidization_full():
    by = _check(reduced=False)
    _bracketed(by)
    assert len(by["minimum_fluidization_velocity"].params["levels"]) == 5
